"""The command line: simulate / compare / examples, their files, figures and user errors."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import proxsmc
from proxsmc.cli import main
from proxsmc.cli.compare import DEFAULT_GAINS, all_controllers
from proxsmc.plotting import plot_compare, plot_result

PNG = b"\x89PNG\r\n\x1a\n"


def _write(path: Path, scenario) -> Path:
    path.write_text(scenario.to_toml())
    return path


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """pma-tracking, 1 s, with epsmc gains that differ from compare's defaults."""
    sc = proxsmc.load_scenario("pma-tracking").with_values(
        {"simulation.duration": 1.0, "controller.Gamma": 15.0, "controller.H": 4.0})
    return _write(tmp_path_factory.mktemp("sc") / "short.toml", sc)


def _metrics_equal(a: dict, b: dict) -> bool:
    return list(a) == list(b) and all(
        (x is None or math.isnan(x)) and (y is None or math.isnan(y)) or x == y
        for x, y in zip(a.values(), b.values(), strict=True))


def _run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


# -- simulate -----------------------------------------------------------------------------
def test_simulate_writes_trajectory_metrics_scenario_plot(short, tmp_path, capsys):
    out = tmp_path / "run"
    rc, stdout, err = _run(capsys, "simulate", short, "--out", out, "--plot")
    assert rc == 0, err
    assert "trajectory.csv" in stdout
    ref = proxsmc.simulate(proxsmc.load_scenario(short))
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == list(proxsmc.COLUMNS)
    arr = np.array(rows[1:], dtype=float)
    assert arr.shape == (1001, len(proxsmc.COLUMNS))
    assert np.array_equal(arr, np.column_stack([ref[c] for c in proxsmc.COLUMNS]),
                          equal_nan=True)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics.pop("integrator") == {"method": ref.scenario["simulation"]["integrator"],
                                         "substeps": ref.scenario["simulation"]["substeps"]}
    assert list(metrics) == list(proxsmc.METRICS)
    assert _metrics_equal(metrics, ref.metrics)
    assert None in metrics.values()  # overshoot of a sine reference: NaN written as null
    assert (out / "trajectory.png").read_bytes()[:8] == PNG
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_written_scenario_round_trips(short, tmp_path, capsys):
    out = tmp_path / "run"
    assert _run(capsys, "simulate", short, "--out", out)[0] == 0
    text = (out / "scenario.toml").read_text()
    assert tomllib.loads(text)["model"] == {"mass": 8.0}  # the model error is kept
    again = proxsmc.simulate(proxsmc.load_scenario(out / "scenario.toml"))
    first = proxsmc.simulate(proxsmc.load_scenario(short))
    assert _metrics_equal(again.metrics, first.metrics)
    for c in proxsmc.COLUMNS:
        assert np.array_equal(again[c], first[c], equal_nan=True), c


def test_simulate_json_and_table(short, capsys):
    ref = proxsmc.simulate(proxsmc.load_scenario(short)).metrics
    rc, out, _ = _run(capsys, "simulate", short, "--json")
    doc = json.loads(out)
    assert doc.pop("integrator")["method"] in ("exact", "rk4", "radau")
    assert rc == 0 and _metrics_equal(doc, ref)
    rc, out, _ = _run(capsys, "simulate", short)
    assert rc == 0
    names = [line.split()[0] for line in out.strip().splitlines()]
    assert names == list(proxsmc.METRICS)


def test_simulate_mat_format(short, tmp_path, capsys):
    from scipy.io import loadmat

    out = tmp_path / "run"
    assert _run(capsys, "simulate", short, "--out", out, "--format", "mat")[0] == 0
    assert not (out / "trajectory.csv").exists()
    m = loadmat(out / "trajectory.mat")
    ref = proxsmc.simulate(proxsmc.load_scenario(short))
    assert set(proxsmc.COLUMNS) <= set(m)
    for c in proxsmc.COLUMNS:
        assert np.array_equal(m[c][:, 0], ref[c], equal_nan=True), c
    assert set(m["metrics"].dtype.names) == set(proxsmc.METRICS)


@pytest.mark.parametrize("fmt", ["npz", "json"])
def test_simulate_other_formats(short, tmp_path, capsys, fmt):
    out = tmp_path / "run"
    assert _run(capsys, "simulate", short, "--out", out, "--format", fmt)[0] == 0
    path = out / f"trajectory.{fmt}"
    if fmt == "npz":
        with np.load(path) as z:
            assert set(proxsmc.COLUMNS) <= set(z.files)
    else:
        assert list(json.loads(path.read_text())["signals"]) == list(proxsmc.COLUMNS)


# -- user errors: exit 2, one line, no traceback ---------------------------------------------
BAD_SCENARIOS = {
    "unknown_key": ("[controller]\n", "[controller]\nGama = 20.0\n", "did you mean 'Gamma'"),
    "wrong_type": ("KP = 40000.0", 'KP = "stiff"', "KP must be a number"),
    "unknown_table": ("[reference]", "[referense]", "did you mean 'reference'"),
    "not_toml": (None, "this is not = = toml [", "not valid TOML"),
    "empty": (None, "", "empty"),
}


@pytest.mark.parametrize("case", list(BAD_SCENARIOS))
def test_bad_scenario_exits_2(short, tmp_path, capsys, case):
    old, new, message = BAD_SCENARIOS[case]
    text = short.read_text()
    text = new if old is None else text.replace(old, new, 1)
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    rc, out, err = _run(capsys, "simulate", bad, "--out", tmp_path / "o")
    assert rc == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert out == ""


@pytest.mark.parametrize("mass", ["1e-300", "1e-200"])
def test_plant_too_fast_to_integrate_exits_2(tmp_path, capsys, mass):
    """Escape found by the property suite: a mass of 1e-300 made the spectral radius
    infinite and Plant.suggest_substeps raised OverflowError (a traceback, exit 1)."""
    from importlib import resources

    text = (resources.files("proxsmc") / "examples" / "msd-tracking.toml").read_text()
    lines = text.splitlines()
    at = next(i for i, line in enumerate(lines) if line.replace(" ", "").startswith("m="))
    lines[at] = f"m = {mass}"
    bad = tmp_path / "tiny.toml"
    bad.write_text("\n".join(lines) + "\n")
    rc, out, err = _run(capsys, "simulate", bad)
    assert rc == 2 and out == ""
    assert "too fast to integrate" in err and f"m={float(mass)!r}" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_missing_table_is_named(short, tmp_path, capsys):
    text = short.read_text()
    start = text.index("[reference]")
    end = text.index("\n[", start)
    bad = tmp_path / "noref.toml"
    bad.write_text(text[:start] + text[end + 1:])
    rc, _, err = _run(capsys, "simulate", bad)
    assert rc == 2 and "missing table [reference]" in err and "Traceback" not in err


@pytest.mark.parametrize("argv, message", [
    (["simulate", "pma-trackin"], "did you mean 'pma-tracking'"),
    (["simulate", "{short}", "--plot"], "--plot needs --out"),
    (["simulate", "{short}", "--out", "{file}/sub"], "is a file, not a folder"),
    (["simulate", "{short}", "--out", "{file}"], "exists and is not a folder"),
    (["compare", "{short}", "--controllers", "epsmc,smcc"], "did you mean 'smc'"),
    (["compare", "{short}", "--controllers", "epsmc,epsmc"], "listed twice"),
    (["compare", "{short}", "--controllers", "smc", "--gains", "smc:Gama=3"],
     "did you mean 'Gamma'"),
    (["compare", "{short}", "--controllers", "smc", "--gains", "smc-bl:phi=1"],
     "not in --controllers"),
    (["compare", "{short}", "--controllers", "smc", "--gains", "smc:H"], "is not KEY=VALUE"),
    (["compare", "{short}", "--controllers", "smc", "--gains", "smc:H=-1"], "H must be >"),
    (["compare", "maglev-regulation", "--controllers", "pid"], "no default gains for 'pid'"),
    (["examples", "pma-stpe"], "did you mean 'pma-step'"),
])
def test_user_errors_exit_2(short, tmp_path, capsys, argv, message):
    file = tmp_path / "a-file"
    file.write_text("x")
    argv = [a.format(short=short, file=file) for a in argv]
    rc, out, err = _run(capsys, *argv)
    assert rc == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_bad_flag_value_exits_2(short, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", str(short), "--format", "xls", "--out", "/tmp/never"])
    assert exc.value.code == 2
    assert "invalid choice: 'xls'" in capsys.readouterr().err


def _entry_point() -> str:
    exe = Path(sys.executable).with_name("proxsmc")
    found = str(exe) if exe.exists() else shutil.which("proxsmc")
    if found is None:
        pytest.skip("the proxsmc entry point is not installed (pip install -e .)")
    return found


def test_installed_entry_point(short, tmp_path):
    exe = _entry_point()
    ok = subprocess.run([exe, "simulate", str(short), "--json"], capture_output=True,
                        text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    ref = proxsmc.simulate(proxsmc.load_scenario(short)).metrics
    doc = json.loads(ok.stdout)
    doc.pop("integrator")
    assert _metrics_equal(doc, ref)
    bad = tmp_path / "bad.toml"
    bad.write_text(short.read_text().replace("[controller]\n", "[controller]\nKPP = 1.0\n"))
    err = subprocess.run([exe, "simulate", str(bad)], capture_output=True, text=True,
                         timeout=120)
    assert err.returncode == 2
    assert "unknown key 'KPP'" in err.stderr and "did you mean 'KP'" in err.stderr
    assert "Traceback" not in err.stderr and len(err.stderr.strip().splitlines()) == 1


# -- compare ------------------------------------------------------------------------------
def test_compare_files_and_gains(short, tmp_path, capsys):
    out = tmp_path / "cmp"
    rc, stdout, err = _run(capsys, "compare", short, "--controllers", "epsmc,smc,pid",
                           "--gains", "smc:Gamma=30", "--out", out)
    assert rc == 0, err
    assert (out / "compare.png").read_bytes()[:8] == PNG
    with open(out / "metrics.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["controller", *proxsmc.METRICS]
    assert [r[0] for r in rows[1:]] == ["epsmc", "smc", "pid"]
    sc = proxsmc.load_scenario(short)
    T = sc.controller.T
    expect = {  # the scenario's own epsmc gains; defaults (+ override) for the others
        "epsmc": proxsmc.simulate(sc),
        "smc": proxsmc.simulate(sc.with_controller("smc", T=T, **{**DEFAULT_GAINS["pma"]["smc"],
                                                                   "Gamma": 30.0})),
        "pid": proxsmc.simulate(sc.with_controller("pid", T=T, **DEFAULT_GAINS["pma"]["pid"])),
    }
    for row in rows[1:]:
        got = {n: (math.nan if v == "" else float(v)) for n, v in zip(proxsmc.METRICS, row[1:],
                                                                   strict=True)}
        assert _metrics_equal(got, expect[row[0]].metrics), row[0]
    md = (out / "metrics.md").read_text()
    assert "| controller | rmse |" in md and "Gamma = 30.0" in md and "Gamma = 15.0" in md
    assert md.splitlines()[0] in stdout


def test_compare_json(short, capsys):
    rc, out, _ = _run(capsys, "compare", short, "--controllers", "smc-bl,psmc", "--json")
    assert rc == 0
    doc = json.loads(out)
    assert list(doc) == ["smc-bl", "psmc"] and doc["psmc"].pop("integrator")["substeps"] >= 1
    assert list(doc["psmc"]) == list(proxsmc.METRICS)


def test_epsmc_beats_smc_on_pma_tracking(capsys):
    """The issue's requirement on the shipped example: same H and Gamma, >= 10x less input
    variation and no worse rmse."""
    rc, out, _ = _run(capsys, "compare", "pma-tracking", "--controllers", "epsmc,smc", "--json")
    assert rc == 0
    m = json.loads(out)
    sc = proxsmc.load_scenario("pma-tracking")
    assert DEFAULT_GAINS["pma"]["smc"] == {"H": sc.controller.H, "Gamma": sc.controller.Gamma}
    assert m["epsmc"]["tv_u_per_s"] * 10 <= m["smc"]["tv_u_per_s"]
    assert m["epsmc"]["rmse"] <= m["smc"]["rmse"]


def _span(r):
    qd = r["qd"]
    return max(float(np.ptp(qd)), abs(float(qd[-1]) - float(r["q"][0])))


@pytest.mark.parametrize("example", ["pma-tracking", "pma-step", "pendulum-tracking",
                                     "maglev-regulation", "msd-tracking"])
def test_default_gains_are_stable_on_the_examples(example):
    sc = proxsmc.load_scenario(example)
    dur = min(sc.run().duration, 2.0)
    sc = sc.with_values({"simulation.duration": dur})
    plant = sc.plant
    for name, gains in DEFAULT_GAINS[plant.type_name].items():
        r = proxsmc.simulate(sc.with_controller(name, T=sc.controller.T, **gains))
        assert r.metrics["diverged"] == 0.0, name
        assert np.all(np.isfinite(r["q"])) and plant.check_range(r["q"]) is None, name
        tail = np.abs(r["e"][len(r["e"]) // 2:])
        assert tail.max() < 0.2 * _span(r), (name, tail.max(), _span(r))
    assert set(DEFAULT_GAINS[plant.type_name]) <= set(all_controllers())


# -- examples -----------------------------------------------------------------------------
def test_examples_lists_every_shipped_scenario(capsys):
    rc, out, _ = _run(capsys, "examples")
    assert rc == 0
    lines = out.strip().splitlines()
    names = proxsmc.example_names()
    assert [line.split()[0] for line in lines] == names
    assert {"pma-tracking", "pma-step", "pendulum-tracking", "maglev-regulation",
            "msd-tracking"} <= set(names)
    for line in lines:
        assert len(line.split(None, 1)) == 2 and "(no description)" not in line
    rc, out, _ = _run(capsys, "examples", "pma-step")
    assert rc == 0 and tomllib.loads(out)["reference"]["type"] == "constant"


# -- figures ------------------------------------------------------------------------------
def _legend(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_plot_result_axes_and_labels(short, tmp_path):
    sc = proxsmc.load_scenario(short)
    fig = plot_result(proxsmc.simulate(sc), path=tmp_path / "a.png", title="short")
    assert (tmp_path / "a.png").read_bytes()[:8] == PNG
    axes = fig.axes
    assert [a.get_ylabel() for a in axes] == ["position [m]", "error [m]", "input [kPa]",
                                              "proxy [m]"]
    assert axes[-1].get_xlabel() == "time [s]"
    assert _legend(axes[0]) == ["reference $q_d$", "position $q$"]
    assert _legend(axes[3]) == ["position $q$", "proxy $p$"]
    assert fig._suptitle.get_text() == "short"
    smc = proxsmc.simulate(sc.with_controller("smc", T=sc.controller.T, H=5.0, Gamma=20.0))
    assert len(smc.plot().axes) == 3  # no proxy: no proxy axis


def test_plot_compare_one_line_per_controller(short):
    sc = proxsmc.load_scenario(short)
    results = {"epsmc": proxsmc.simulate(sc),
               "smc": proxsmc.simulate(sc.with_controller("smc", T=sc.controller.T, H=5.0,
                                                          Gamma=20.0))}
    fig = plot_compare(results, title="cmp")
    axes = fig.axes
    assert [a.get_ylabel() for a in axes] == ["position [m]", "error [m]", "input [kPa]"]
    assert _legend(axes[0]) == ["reference", "epsmc", "smc"]
    assert _legend(axes[1]) == _legend(axes[2]) == ["epsmc", "smc"]
    line = next(ln for ln in axes[2].get_lines() if ln.get_label() == "smc")
    assert np.array_equal(line.get_ydata(), results["smc"]["u"])
