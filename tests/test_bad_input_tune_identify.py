"""Bad input on ``proxsmc tune``, ``identify`` and ``compare`` (issue 23): every case the
issue lists is refused with one line and exit status 2 (no traceback), or handled; results
an engineer could misread carry a warning.  The fuzz properties at the end throw random
malformed flags, data files and study folders at the commands and count what happened
(``tests/reliability.py``, rendered in RELIABILITY.md)."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reliability import FIGURES, examples, reliability_session  # noqa: F401

import proxsmc
from proxsmc.cli import main
from proxsmc.identification import design_excitation, experiment_from_arrays
from proxsmc.params import ParameterError

pytest.importorskip("optuna")
pytest.importorskip("filelock")

SHORT = {"simulation.duration": 0.3}  # a short pma-tracking for the studies
CLI = [sys.executable, "-c", "import sys\nfrom proxsmc.cli import main\n"
       "sys.exit(main(sys.argv[1:]))"]  # the command line in a fresh process


def _run(*argv):
    """``main(argv)`` in this process: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def _refused(rc, err, *words):
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("tune: ")]
    FIGURES.add("cli_cases", inputs=1, refused=int(rc == 2), tracebacks=int("Traceback" in err),
                other_status=int(rc not in (0, 1, 2, 130)))
    assert rc == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    path = tmp_path_factory.mktemp("sc") / "short.toml"
    path.write_text(proxsmc.load_scenario("pma-tracking").with_values(SHORT).to_toml())
    return path


@pytest.fixture(scope="module")
def open_loop(tmp_path_factory):
    d = tmp_path_factory.mktemp("ol")
    t = np.arange(101) * 1e-3
    (d / "u.csv").write_text("t,u\n" + "".join(f"{float(a)!r},400.0\n" for a in t))
    (d / "ol.toml").write_text('[plant]\ntype = "pma"\npreset = "reynolds2003"\nmass = 10.0\n'
                               '\n[input]\nfile = "u.csv"\n')
    return d / "ol.toml"


def _pma_record(duration=5.0, noise=2e-6, seed=0):
    """A PMA record from proxsmc's open-loop simulation (as tests/test_identify.py)."""
    from proxsmc import PMA
    from proxsmc.identification.model import Model

    plant = PMA.from_preset(mass=10.0)
    t, u = design_excitation("pma", duration, 1e-3, seed=seed)
    dummy = experiment_from_arrays(t, np.linspace(0.0, 1.0, len(t)), u)
    m = Model(plant)
    q, _, fails = m.simulate(m.theta0, dummy, (plant.static_contraction(u[0]), 0.0), 16)
    assert fails == 0
    q = q + np.random.default_rng(seed + 1).normal(0.0, noise, len(q))
    return t, q, u


def _write_csv(path, t, q, u):
    with open(path, "w") as fh:
        fh.write("t,q,u\n")
        np.savetxt(fh, np.column_stack([t, q, u]), delimiter=",", fmt="%.17g")
    return path


@pytest.fixture(scope="module")
def pma_csv(tmp_path_factory):
    return _write_csv(tmp_path_factory.mktemp("id") / "run.csv", *_pma_record())


# -- the tracebacks of the issue ---------------------------------------------------------------
@pytest.mark.parametrize("extra", [[], ["--suggest"]])
def test_tune_refuses_an_open_loop_scenario(open_loop, tmp_path, extra):
    out = tmp_path / "a" / "b" / "o"
    rc, _, err = _run("tune", open_loop, *extra, *([] if extra else ["--out", out]))
    _refused(rc, err, "open-loop scenario", "ol.toml")
    assert not (tmp_path / "a").exists()  # a refused command leaves no empty folder behind


def test_tune_refuses_study_files_that_are_no_study(short, tmp_path):
    text = tmp_path / "text"
    text.mkdir()
    (text / "study.db").write_text("hello\n")
    folder = tmp_path / "folder"
    (folder / "study.db").mkdir(parents=True)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    con = sqlite3.connect(foreign / "study.db")
    con.execute("CREATE TABLE parts (name TEXT)")
    con.commit()
    con.close()
    before = (foreign / "study.db").read_bytes()
    t0 = time.perf_counter()
    for out, word in ((text, "not an SQLite database"), (folder, "is a folder"),
                      (foreign, "another program")):
        rc, _, err = _run("tune", short, "--trials", 1, "--out", out)
        _refused(rc, err, "study.db", word)
    assert time.perf_counter() - t0 < 30.0  # refused before any run (no compile, no study)
    assert (foreign / "study.db").read_bytes() == before  # another program's file untouched
    assert (text / "study.db").read_text() == "hello\n"


def test_a_study_locked_by_another_process_is_refused(short, tmp_path):
    """Another process holds the lock (as a second ``proxsmc tune`` would): refused at once
    with a message naming it; after that process ends, the same command runs."""
    from proxsmc.tuning.study import lock_path

    out = tmp_path / "o"
    out.mkdir()
    lock = lock_path(out / "study.db")
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom filelock import FileLock\n"
         f"l = FileLock({str(lock.resolve())!r}); l.acquire(); print('held', flush=True)\n"
         "sys.stdin.read()"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        rc, _, err = _run("tune", short, "--trials", 2, "--out", out, "--quiet", "--no-figure")
        _refused(rc, err, "another proxsmc tune is running", "study.db")
        assert not (out / "study.db").exists()
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    rc, _, err = _run("tune", short, "--trials", 2, "--out", out, "--quiet", "--no-figure")
    assert rc == 0, err


def test_two_tunes_started_at_once_on_a_new_folder(short, tmp_path):
    """The issue's race (sqlite IntegrityError in one of them): now one runs, the other is
    refused with the lock's message or, if it starts after the first ended, resumes."""
    out = tmp_path / "new"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    cmd = [*CLI, "tune", str(short), "--trials", "3", "--out",
           str(out), "--quiet", "--no-figure"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=env) for _ in range(2)]
    res = [(p.wait(timeout=600), p.stderr.read()) for p in procs]
    for p in procs:
        p.stdout.close()
        p.stderr.close()
    for rc, err in res:
        assert "Traceback" not in err, err
        assert rc == 0 or (rc == 2 and "another proxsmc tune is running" in err), err
    assert any(rc == 0 for rc, _ in res)
    assert (out / "tuned.toml").is_file()


def test_design_refuses_an_astronomic_duration(tmp_path):
    t0 = time.perf_counter()
    rc, _, err = _run("identify", "--design", "pma", "--duration", "1e7", "--out",
                      tmp_path / "x.csv")
    _refused(rc, err, "--duration", "samples")
    assert time.perf_counter() - t0 < 5.0 and not (tmp_path / "x.csv").exists()


def test_identify_refuses_a_column_that_is_not_a_position(pma_csv, tmp_path):
    rc, _, err = _run("identify", pma_csv, "--q-column", "u", "--fix", "mass=10",
                      "--out", tmp_path / "f")
    _refused(rc, err, "run.csv", "measurement range", "--q-column")
    assert not (tmp_path / "f").exists()


def test_a_closed_pipe_ends_quietly():
    """``proxsmc examples | head -1``: no BrokenPipeError, nothing on stderr."""
    import shlex

    p = subprocess.run(shlex.join([*CLI, "examples"]) + " | head -1", shell=True,
                       capture_output=True, text=True, timeout=120)
    assert p.stdout.split()[0] in proxsmc.example_names()
    assert p.stderr == "", p.stderr


# -- wrong or misleading -----------------------------------------------------------------------
def test_compare_takes_every_registered_controller(tmp_path, short):
    from proxsmc.cli.compare import all_controllers, parse_controllers
    from proxsmc.controllers import CONTROLLERS

    assert all_controllers() == tuple(CONTROLLERS) and "stsmc" in all_controllers()
    assert parse_controllers("stsmc,epsmc") == ["stsmc", "epsmc"]
    st_sc = tmp_path / "st.toml"
    st_sc.write_text(proxsmc.load_scenario(short).with_controller(
        "stsmc", T=1e-3, H=20.0, k1=20.0, k2=400.0).to_toml())
    rc, out, err = _run("compare", st_sc, "--json")
    _handled(rc, err)
    assert rc == 0, err
    doc = json.loads(out)
    assert "stsmc" in doc  # the scenario's own controller is never left out
    rc, out, err = _run("compare", short, "--controllers", "stsmc", "--json")
    assert rc == 0, err
    m = json.loads(out)["stsmc"]
    assert m["diverged"] == 0 and m["saturated_fraction"] < 0.5
    rc, _, err = _run("compare", short, "--controllers", "stsmcc")
    _refused(rc, err, "did you mean 'stsmc'")
    msd = tmp_path / "msd.toml"
    msd.write_text(proxsmc.load_scenario("msd-tracking").with_values(
        {"simulation.duration": 0.2}).to_toml())
    rc, _, err = _run("compare", msd, "--controllers", "stsmc", "--out", tmp_path / "c")
    _refused(rc, err, "no default gains for 'stsmc'", "--gains stsmc:")
    assert not (tmp_path / "c").exists()  # refused before the folder is made


def test_tuning_an_optional_key_the_scenario_leaves_unset(tmp_path):
    sc = tmp_path / "tde.toml"
    sc.write_text(proxsmc.load_scenario("pma-tracking").with_values(
        {**SHORT, "controller.estimator": "tde"}).to_toml())
    out = tmp_path / "o"
    rc, _, err = _run("tune", sc, "--param", "controller.tde_cutoff=log-uniform:5:100",
                      "--no-default-params", "--trials", 2, "--out", out, "--quiet",
                      "--no-figure")
    _handled(rc, err)
    assert rc == 0, err
    assert "nan" not in err.lower()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["original"]["params"] == {}  # unset: not a NaN value the user never gave
    assert 5.0 <= summary["chosen"]["params"]["controller.tde_cutoff"] <= 100.0


def test_an_empty_out_is_refused(short, pma_csv, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for argv in (["tune", short, "--out", ""],
                 ["identify", pma_csv, "--fix", "mass=10", "--out", ""],
                 ["simulate", short, "--out", ""]):
        rc, _, err = _run(*argv)
        _refused(rc, err, "--out", "empty")
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def bad_records(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    t, q, u = _pma_record()
    return {"ms": _write_csv(d / "ms.csv", t * 1000.0, q, u),
            "mm": _write_csv(d / "mm.csv", t, q * 1000.0, u),
            "good": _write_csv(d / "good.csv", t, q, u)}


@pytest.mark.parametrize("which, words", [
    ("ms", ["ms.csv", "sample period 1 s is too long", "not ms"]),
    ("mm", ["mm.csv", "outside", "measurement range", "not mm"]),
])
def test_identify_refuses_implausible_records(bad_records, tmp_path, which, words):
    rc, _, err = _run("identify", bad_records[which], "--fix", "mass=10", "--out",
                      tmp_path / "f")
    _refused(rc, err, *words)
    assert not (tmp_path / "f").exists()


def test_the_plausibility_checks_pass_a_good_record(bad_records):
    from proxsmc.identification.data import load_experiment
    from proxsmc.identification.diagnostics import check_plausible, motion_rate
    from proxsmc.plants import make_plant

    pma = make_plant("pma", preset="reynolds2003", mass=10.0)
    check_plausible(pma, [load_experiment(bad_records["good"])])  # no error
    w = motion_rate(pma)
    # the PMA's oscillation at mid range: sqrt(K/M) of the preset at mid pressure, about
    # 40 rad/s (its slow overdamped mode is slower; the fastest of the slow rates counts)
    assert 10.0 < w < 100.0


def test_a_failed_fit_writes_nothing_unless_forced(bad_records, tmp_path):
    out = tmp_path / "f"
    rc, stdout, err = _run("identify", bad_records["good"], "--plant", "msd", "--out", out)
    FIGURES.add("cli_cases", inputs=1, refused=int(rc == 2), tracebacks=int("Traceback" in err))
    assert rc == 2 and "Traceback" not in err
    assert "a failed fit" in err and "--force" in err
    assert "a failed fit" in stdout  # the summary says it too
    assert not out.exists()
    rc, _, err = _run("identify", bad_records["good"], "--plant", "msd", "--out", out,
                      "--force", "--no-plot")
    assert rc == 0, err
    doc = json.loads((out / "fit.json").read_text())
    assert doc["failed_fit"] is True and any("a failed fit" in w for w in doc["warnings"])
    assert "a failed fit" in (out / "identified.toml").read_text()
    from proxsmc.identification import identify

    res = identify(bad_records["good"], "msd")
    assert res.failed_records
    fig = res.plot()
    assert "A FAILED FIT" in fig.axes[0].get_title()
    with pytest.raises(ParameterError, match="a failed fit"):
        res.write(tmp_path / "lib")
    assert not (tmp_path / "lib").exists()


def test_a_good_fit_is_not_called_failed(bad_records, tmp_path):
    rc, _, err = _run("identify", bad_records["good"], "--fix", "mass=10", "--out",
                      tmp_path / "f", "--no-plot")
    assert rc == 0, err
    doc = json.loads((tmp_path / "f" / "fit.json").read_text())
    assert doc["failed_fit"] is False and doc["estimation"][0]["fit_percent"] > 90.0


def test_nonsense_values_are_refused():
    from proxsmc.controllers import EPSMC, STSMC
    from proxsmc.tuning.objectives import check_constraints, parse_constraint

    with pytest.raises(ParameterError, match="tde_cutoff .*Nyquist"):
        EPSMC(T=1e-3, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, estimator="tde", tde_cutoff=2000.0)
    EPSMC(T=1e-3, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, estimator="tde", tde_cutoff=400.0)
    with pytest.raises(ParameterError, match="k2 must be > 0"):
        STSMC(T=1e-3, H=20.0, k1=20.0, k2=0.0)
    with pytest.raises(ParameterError, match="k1 must be > 0"):
        STSMC(T=1e-3, H=20.0, k1=0.0, k2=400.0)
    for text in ("saturated_fraction:max<=2", "rmse:mean>=-1", "diverged:max<=1.5"):
        with pytest.raises(ParameterError, match="always holds"):
            check_constraints([parse_constraint(text)])
    check_constraints([parse_constraint("saturated_fraction:max<=1")])  # the range's edge


def test_messages_carry_no_numpy_reprs_or_stray_units(pma_csv):
    from proxsmc.identification import IdentificationError, identify
    from proxsmc.scenario import scenario_from_dict

    with pytest.raises(IdentificationError) as exc:
        identify(pma_csv, "pma", fix={"mass": 10.0}, bounds={"K0": (1.0, 2.0)}, max_nfev=1)
    assert "np.float64" not in str(exc.value) and "5710" in str(exc.value)
    import tomllib

    doc = tomllib.loads(proxsmc.load_scenario("pma-tracking").to_toml())
    doc["sensor"] = {"velocity": "filtered", "cutoff": 50.0, "order": 3}
    with pytest.raises(ParameterError) as exc:
        scenario_from_dict(doc)
    assert "order must be <= 2, got 3" in str(exc.value)


def test_warnings_print_on_one_line_without_a_path(tmp_path):
    """A RangeWarning from simulate (a reference outside the PMA's reachable band)."""
    sc = proxsmc.load_scenario("pma-tracking").with_values(
        {"simulation.duration": 0.05, "reference.offset": 0.05, "simulation.q0": 0.034})
    path = tmp_path / "far.toml"
    path.write_text(sc.to_toml())
    p = subprocess.run([*CLI, "simulate", str(path)],
                       capture_output=True, text=True, timeout=300,
                       env={**os.environ, "MPLBACKEND": "Agg"})
    lines = p.stderr.strip().splitlines()
    assert lines and all(ln.startswith("proxsmc simulate: warning: RangeWarning: ")
                         for ln in lines), p.stderr
    assert ".py" not in p.stderr


def test_the_fit_progress_line():
    from proxsmc.identification.output_error import FitProgress

    buf = io.StringIO()
    p = FitProgress(60, stream=buf, every=0.0)
    p("residual", 1.5e-6)
    p("jacobian")
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("identify: 1 evaluations, 0 Jacobians (at most 60 evaluations)")
    assert "cost 1.5e-06" in lines[0] and "1 Jacobians" in lines[1]
    quiet = io.StringIO()
    q = FitProgress(60, stream=quiet, every=3600.0)
    q("residual", 1.0)
    assert quiet.getvalue() == ""  # a short fit prints nothing


# -- the guideline's starting point works --------------------------------------------------------
def _rms_amplitude(sc):
    qd = sc.run().ref_array()[0]
    return float(np.std(qd))


def test_the_stsmc_guideline_is_a_working_controller():
    """issue 19 item 7: the theory-derived stsmc start (k2 = 1.1 L > L) on pma-tracking is
    finite, tracks and is not at a limit all the time."""
    from proxsmc.tuning import suggest_gains
    from proxsmc.tuning.guidelines import check_start

    sc = proxsmc.load_scenario("pma-tracking").with_controller("stsmc", T=1e-3, H=5.0,
                                                               k1=1.0, k2=1.0)
    s = suggest_gains(sc)
    b = s.basis
    L = b.accel * b.w_ref
    assert s.start["controller.k2"] == pytest.approx(1.1 * L) and s.start["controller.k2"] > L
    assert s.start["controller.k1"] == pytest.approx(1.5 * math.sqrt(L))
    check = check_start(sc, s)
    m = check["metrics"]
    assert check["working"], check["text"]
    assert m["diverged"] == 0.0 and all(v is not None for v in m.values())
    assert m["rmse"] < 0.3 * _rms_amplitude(sc)  # tracks: the error well below the motion
    assert m["saturated_fraction"] < 0.5


def test_the_psmc_force_guideline_works_and_the_check_can_fail():
    """PSMC with force output on the PMA: the start centres u0 in the input range; with
    u0 = 0 (the old rule) the check says it is not a working controller."""
    from proxsmc.tuning import suggest_gains
    from proxsmc.tuning.guidelines import check_start

    base = proxsmc.load_scenario("pma-tracking").with_values({"simulation.duration": 2.0})
    sc = base.with_controller("psmc", T=1e-3, KP=1.0, KI=0.0, KD=1.0, H=0.1, F=1.0,
                              output="force")
    s = suggest_gains(sc)
    model = sc.run().model
    assert s.held["controller.u0"] == pytest.approx(0.5 * (model.u_min + model.u_max))
    good = check_start(sc, s)
    assert good["working"], good["text"]
    assert good["metrics"]["saturated_fraction"] < 0.1
    assert good["metrics"]["rmse"] < 0.3 * _rms_amplitude(sc)
    from dataclasses import replace

    old = replace(s, held={"controller.u0": 0.0})
    bad = check_start(sc, old)
    assert not bad["working"] and "at a limit" in bad["text"]
    rc, out, err = _run("tune", "--suggest", _save(sc))
    assert rc == 0, err
    assert "controller.u0" in out and "warning" not in out


def _save(sc):
    path = Path(tempfile.mkdtemp()) / "psmc-force.toml"
    path.write_text(sc.to_toml())
    return path


# -- tune's result: range ends, the figure -------------------------------------------------------
def test_a_chosen_value_next_to_a_range_end_is_warned():
    from proxsmc.batch.distributions import Distribution
    from proxsmc.tuning.result import edge_warnings
    from proxsmc.tuning.space import Space

    space = Space({"controller.KP": Distribution("log-uniform", (1e3, 1e6)),
                   "controller.H": Distribution("uniform", (1.0, 11.0))}, {})
    assert edge_warnings(space, {"controller.KP": 3e4, "controller.H": 5.0}) == []
    w = edge_warnings(space, {"controller.KP": 0.99e6, "controller.H": 1.1})
    assert len(w) == 2 and "controller.KP" in w[0] and "upper end" in w[0]
    assert "log scale" in w[0] and "lower end" in w[1] and "--param controller.H" in w[1]


def test_pareto_figure_says_what_it_does_not_draw(short):
    from proxsmc.tuning import tune
    from proxsmc.tuning.figure import pareto_figure

    res = tune(short, params={"controller.KP": "log-uniform:1e3:1e6"}, default_params=False,
               objectives=["rmse:mean", "tv_u_per_s:mean", "settling_time:max"], trials=4,
               sampler="random")
    fig = pareto_figure(res)
    ax = fig.axes[0]
    title = ax.get_title()
    assert "3 objectives" in title and "settling_time:max not shown" in title
    assert ax.get_xlabel() == "rmse:mean [m]" and ax.get_ylabel() == "tv_u_per_s:mean [kPa/s]"
    assert "Pareto front" not in [t.get_text() for t in ax.get_legend().get_texts()]
    df = res.trials.copy()
    df.loc[df.index[0], "rmse:mean"] = math.inf
    res.trials = df
    assert "1 of the 4 trials not drawn" in pareto_figure(res).axes[0].get_title()
    assert not pareto_figure(res).texts
    res.notes = ["controller.KP = 9.9e+05 is at 99.9 % of its search range"]
    assert any("warning: controller.KP" in t.get_text() for t in pareto_figure(res).texts)


# -- fuzz: random malformed flags, data files and study folders ---------------------------------
FLAGS_TUNE = ["--param", "--vary", "--samples", "--objective", "--constraint", "--trials",
              "--seed", "--sampler", "--pick", "--out", "--json", "--suggest",
              "--no-default-params"]
FLAGS_IDENTIFY = ["--plant", "--preset", "--fix", "--free", "--start", "--bounds", "--x0",
                  "--validate", "--q-column", "--loss", "--max-evaluations", "--design",
                  "--duration", "--period", "--seed", "--json", "--force"]
VALUES = ["", "x", "-1", "0", "1", "2", "1e7", "1e400", "nan", "inf", "-inf",
          "controller.KP=log-uniform:1e3:1e6", "controller.KP=uniform:2:1", "controller.KP=",
          "controller.tde_cutoff=uniform:1:10", "plant.mass=uniform:9:11", "plant.mas=normal:1",
          "rmse:q95", "rmse:q101", "saturated_fraction:max<=2", "rmse:mean<=-1", "rmse@x:max",
          "objective:3", "trial:99", "nsga2", "tpe", "bogus", "K0=1:2", "mass=10", "mass=-1",
          "K0,K1", "K9", "0.03,0", "estimate", "1,2,3", "u", "qq", "pma", "msd", "huber",
          "NOPE", "a=b=c", ",,,", "=1", "\u00e9", "1" * 30]


def _count(name, rc, err, half):
    refused = rc == 2
    FIGURES.add(name, inputs=1, refused=int(refused), handled=int(rc in (0, 1, 130)),
                tracebacks=int("Traceback" in err), half_written=half,
                other_status=int(rc not in (0, 1, 2, 130)))


def _handled(rc, err):
    FIGURES.add("cli_cases", inputs=1, handled=int(rc in (0, 1)),
                tracebacks=int("Traceback" in err), other_status=int(rc not in (0, 1, 2, 130)))


def _half_written(folder: Path) -> int:
    """Temporary files left, or files of a refused command (anything but the inputs)."""
    if not folder.exists():
        return 0
    return sum(1 for p in folder.rglob("*") if p.name.endswith(".tmp") or ".tmp" in p.suffixes)


def _main_counting(name, argv, folder):
    """Run the command with ``folder`` as the working folder (a relative --out VALUE lands
    there) and count what happened."""
    try:
        with contextlib.chdir(folder):
            rc, _, err = _run(*argv)
    except SystemExit as exc:  # argparse's usage errors
        rc, err = int(exc.code or 0), ""
    except Exception:
        FIGURES.add(name, inputs=1, escaped_exceptions=1)
        raise
    half = _half_written(folder)
    _count(name, rc, err, half)
    assert "Traceback" not in err and rc in (0, 1, 2, 130), (argv, rc, err)
    assert half == 0, argv
    return rc


def _fuzz(scale: float) -> settings:
    """The profile's settings (tests/reliability.py) scaled, fixtures allowed."""
    return settings(examples(scale), suppress_health_check=[
        HealthCheck.function_scoped_fixture, HealthCheck.too_slow], deadline=None)


@_fuzz(1.0)
@given(data=st.data())
def test_fuzz_tune_flags(short, data):
    flags = data.draw(st.lists(st.tuples(st.sampled_from(FLAGS_TUNE), st.sampled_from(VALUES)),
                               max_size=5))
    with tempfile.TemporaryDirectory() as d:
        argv = ["tune", str(short), "--trials", "2", "--quiet", "--no-figure", "--out",
                str(Path(d) / "o")]
        for flag, value in flags:
            if flag in ("--json", "--suggest", "--no-default-params"):
                argv.append(flag)
            elif flag == "--trials":
                argv += [flag, value if value not in ("1e7", "1" * 30) else "2"]
            else:
                argv += [flag, value]
        rc = _main_counting("fuzz_tune_flags", argv, Path(d))
        if rc != 0:
            assert not list(Path(d).rglob("tuned*.toml")), argv


STUDY_FOLDERS = ["empty file", "text", "random bytes", "folder", "foreign sqlite",
                 "truncated study", "sqlite header only", "a file as --out", "lock file only"]


@_fuzz(0.4)
@given(kind=st.sampled_from(STUDY_FOLDERS), junk=st.binary(min_size=1, max_size=64))
def test_fuzz_study_folders(short, kind, junk):
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "o"
        out.mkdir()
        db = out / "study.db"
        if kind == "empty file":
            db.write_bytes(b"")
        elif kind == "text":
            db.write_text(junk.hex())
        elif kind == "random bytes":
            db.write_bytes(junk)
        elif kind == "folder":
            db.mkdir()
        elif kind == "foreign sqlite":
            con = sqlite3.connect(db)
            con.execute("CREATE TABLE t (x)")
            con.commit()
            con.close()
        elif kind == "truncated study":
            src = _a_study(short)
            db.write_bytes(src[: max(100, len(src) * (junk[0] % 8 + 1) // 10)])
        elif kind == "sqlite header only":
            db.write_bytes(b"SQLite format 3\x00" + junk)
        elif kind == "a file as --out":
            out.rmdir()
            out.write_bytes(junk)
        elif kind == "lock file only":
            (out / "study.db.lock").write_bytes(b"")
        before = db.read_bytes() if db.is_file() else None
        rc = _main_counting("fuzz_study_folders", ["tune", str(short), "--trials", "1",
                                                   "--quiet", "--no-figure", "--out",
                                                   str(out)], Path(d))
        if rc != 0 and before is not None and kind != "empty file":
            assert db.read_bytes() == before, kind  # a refused file is left as it was


_STUDY_BYTES: dict = {}


def _a_study(short) -> bytes:
    if "b" not in _STUDY_BYTES:
        with tempfile.TemporaryDirectory() as d:
            rc, _, err = _run("tune", short, "--trials", 2, "--quiet", "--no-figure", "--out",
                              Path(d) / "o")
            assert rc == 0, err
            _STUDY_BYTES["b"] = (Path(d) / "o" / "study.db").read_bytes()
    return _STUDY_BYTES["b"]


@_fuzz(1.0)
@given(data=st.data())
def test_fuzz_identify_flags(pma_csv, data):
    flags = data.draw(st.lists(st.tuples(st.sampled_from(FLAGS_IDENTIFY),
                                         st.sampled_from(VALUES)), max_size=5))
    with tempfile.TemporaryDirectory() as d:
        design = any(f == "--design" for f, _ in flags)
        argv = ["identify"] + ([] if design else [str(pma_csv)])
        argv += ["--max-evaluations", "30", "--no-plot", "--quiet", "--out",
                 str(Path(d) / ("x.csv" if design else "o"))]
        for flag, value in flags:
            if flag in ("--json", "--force"):
                argv.append(flag)
            elif flag == "--max-evaluations":
                argv += [flag, value if value in ("-1", "0", "1", "2", "x") else "30"]
            elif flag == "--duration":
                argv += [flag, value if value in ("-1", "0", "x", "nan", "inf", "1e7",
                                                  "1e400", "2") else "5"]
            else:
                argv += [flag, value]
        _main_counting("fuzz_identify_flags", argv, Path(d))


def _csv_text(draw):
    """A malformed or odd data file: random text, wrong columns, NaNs, units off."""
    kind = draw(st.sampled_from(["text", "columns", "numbers", "scaled", "short", "nan",
                                 "constant", "irregular", "duplicate t", "no u"]))
    if kind == "text":
        return kind, draw(st.text(max_size=200))
    t, q, u = _BASE
    n = len(t)
    if kind == "columns":
        return kind, "a,b,c\n1,2,3\n"
    if kind == "numbers":
        rows = draw(st.lists(st.lists(st.floats(allow_nan=True, allow_infinity=True),
                                      min_size=3, max_size=3), min_size=0, max_size=150))
        return kind, "t,q,u\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows)
    if kind == "scaled":
        ts, qs = draw(st.sampled_from([1.0, 1e3, 1e-3, 60.0])), draw(
            st.sampled_from([1.0, 1e3, 1e-3, -1.0, 100.0]))
        return kind, _text(t * ts, q * qs, u)
    if kind == "short":
        k = draw(st.integers(1, 120))
        return kind, _text(t[:k], q[:k], u[:k])
    if kind == "nan":
        i = draw(st.integers(0, n - 1))
        q2 = q.copy()
        q2[i] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        return kind, _text(t, q2, u)
    if kind == "constant":
        return kind, _text(t, np.full(n, q[0]), np.full(n, u[0]))
    if kind == "irregular":
        t2 = t.copy()
        t2[n // 2:] += draw(st.floats(1e-5, 1.0))
        return kind, _text(t2, q, u)
    if kind == "duplicate t":
        t2 = t.copy()
        t2[n // 3] = t2[n // 3 - 1]
        return kind, _text(t2, q, u)
    return kind, "t,q\n" + "".join(f"{float(a)!r},{float(b)!r}\n"
                                   for a, b in zip(t, q, strict=True))


def _text(t, q, u):
    return "t,q,u\n" + "".join(f"{float(a)!r},{float(b)!r},{float(c)!r}\n"
                               for a, b, c in zip(t, q, u, strict=True))


_t, _q, _u = _pma_record(duration=4.0)
_BASE = (_t[::4], _q[::4], _u[::4])  # 4 ms: a small file, still plausible for the PMA


@_fuzz(1.0)
@given(data=st.data())
def test_fuzz_identify_data_files(data):
    kind, text = _csv_text(data.draw)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "rec.csv"
        path.write_text(text)
        out = Path(d) / "o"
        rc = _main_counting("fuzz_identify_data", ["identify", str(path), "--fix", "mass=10",
                                                   "--max-evaluations", "30", "--no-plot",
                                                   "--quiet", "--out", str(out)], Path(d))
        if rc != 0:
            assert not out.exists() or not any(out.iterdir()), kind
