"""The batch engine and sweeps: batch rows equal scalar ``simulate``, reproducible draws,
resume after an interrupt, the CLI's files and its user errors.

The oracle for every sweep row is ``proxsmc.simulate`` of the scenario with that row's
values set (through the scenario's own rules), run one at a time.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

import proxsmc
from proxsmc.batch import make_spec, run_chunk, summarize, sweep
from proxsmc.batch.distributions import parse_distribution, parse_vary_arg, uniforms
from proxsmc.batch.plan import scenario_with
from proxsmc.batch.store import SweepMismatch
from proxsmc.cli import main

RTOL = 1e-9


def _short(name, duration, **values):
    return scenario_with(proxsmc.load_scenario(name), {"simulation.duration": duration,
                                                       **values})


def _rel(a, b) -> float:
    """Largest relative difference (equal NaN/inf count as equal)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    if same.all():
        return 0.0
    d = np.abs(a - b)[~same] / np.maximum(np.abs(b)[~same], 1e-300)
    return float(np.max(d))


def _scalar_metrics(scenario, row, keys):
    res = proxsmc.simulate(scenario_with(scenario, {k: row[k] for k in keys}))
    return np.array([res.metrics[m] for m in proxsmc.METRICS])


def _check_rows_against_scalar(scenario, df, keys, rows=None):
    rows = range(len(df)) if rows is None else rows
    for i in rows:
        row = df.iloc[i]
        want = _scalar_metrics(scenario, row, keys)
        got = row[list(proxsmc.METRICS)].to_numpy(dtype=float)
        assert _rel(got, want) <= RTOL, (i, list(got), list(want))


# -- batch == scalar ----------------------------------------------------------------------
CASES = {
    # (scenario, duration, extra values, vary)
    "pma-epsmc-mass-dist": ("pma-tracking", 0.4,
                            {"disturbance.type": "constant", "disturbance.value": 0.0},
                            {"plant.mass": ("uniform", 8.0, 12.0),
                             "disturbance.value": ("uniform", -2.0, 2.0)}),
    "pma-step-smc-gains": ("pma-step", 0.4,
                           {"controller": None},
                           {"controller.Gamma": ("log-uniform", 5.0, 50.0),
                            "controller.H": ("grid", [3.0, 6.0])}),
    "pendulum-psmc-model": ("pendulum-tracking", 0.5, {"controller": "psmc"},
                            {"model.m": ("normal", 1.3, 0.1),
                             "controller.KI": ("choice", [0.0, 1000.0, 5000.0])}),
    "pendulum-epsmc-length": ("pendulum-tracking", 0.5, {},
                              {"plant.l": ("uniform", 0.3, 0.7),
                               "controller.Gamma": ("uniform", 10.0, 30.0)}),
    "maglev-epsmc-q0": ("maglev-regulation", 0.4, {},
                        {"simulation.q0": ("uniform", 0.011, 0.013),
                         "controller.KD": ("uniform", 300.0, 500.0)}),
    "msd-smcbl-ref": ("msd-tracking", 0.5, {"controller": "smc-bl"},
                      {"reference.offset": ("uniform", -0.05, 0.05),
                       "plant.k": ("uniform", 15.0, 25.0)}),
    "msd-pid-faults": ("msd-tracking", 0.5,
                       {"controller": "pid", "faults.delay.start": 0.1,
                        "faults.delay.samples": 2, "sensor.noise_q": 1e-4},
                       {"faults.delay.samples": ("grid", [1, 3]),
                        "sensor.seed": ("grid", [0, 1, 2])}),
}
GAINS = {
    "smc": {"type": "smc", "T": 0.001, "H": 5.0, "Gamma": 20.0},
    "psmc": {"type": "psmc", "T": 0.001, "KP": 1e4, "KI": 2e4, "KD": 200.0, "H": 0.1,
             "F": 20.0},
    "smc-bl": {"type": "smc-bl", "T": 0.001, "H": 10.0, "Gamma": 20.0, "phi": 0.1},
    "pid": {"type": "pid", "T": 0.001, "KP": 2000.0, "KI": 10000.0, "KD": 60.0},
}


def _case(name):
    scen, duration, extra, vary = CASES[name]
    extra = dict(extra)
    ctrl = extra.pop("controller", "")
    sc = _short(scen, duration, **extra)
    if ctrl is None:
        ctrl = "smc"
    if ctrl:
        tables = dict(sc.tables)
        tables["controller"] = GAINS[ctrl]
        sc = proxsmc.Scenario(tables, source=sc.source, base_dir=sc.base_dir)
    return sc, vary


@pytest.mark.parametrize("name", list(CASES))
def test_batch_rows_equal_scalar_simulate(name):
    sc, vary = _case(name)
    df = sweep(sc, vary, samples=4, seed=3)
    assert list(df.columns) == ["run", *vary, *proxsmc.METRICS]
    assert len(df) == make_spec(sc, vary, samples=4, seed=3).n_runs
    _check_rows_against_scalar(sc, df, list(vary))


def test_which_keys_take_the_column_path():
    expect = {"pma-epsmc-mass-dist": True, "pma-step-smc-gains": True,
              "pendulum-psmc-model": True, "pendulum-epsmc-length": True,
              "maglev-epsmc-q0": False, "msd-smcbl-ref": False, "msd-pid-faults": False}
    for name, fast in expect.items():
        sc, vary = _case(name)
        plan = make_spec(sc, vary, samples=2).get_plan()
        assert plan.fast == fast, (name, plan.reason)
    sc, vary = _case("msd-smcbl-ref")
    assert "reference" in make_spec(sc, vary).get_plan().reason


def test_kernel_shape_varies_within_a_sweep():
    """T (hence N), the velocity measurement and the controller type differ between runs:
    the chunk is split into kernel calls, rows stay in order and equal the scalar ones."""
    sc = _short("pma-tracking", 0.2)
    vary = {"controller.T": ("grid", [0.001, 0.002]),
            "sensor.velocity": ("choice", ["true", "difference"])}
    spec = make_spec(sc, vary, samples=3, seed=0)
    groups = spec.get_plan().groups(spec.values(0, spec.n_runs), spec.n_runs)
    assert len(groups) >= 3
    df = run_chunk(spec, 0, spec.n_runs)
    _check_rows_against_scalar(sc, df, list(vary))


def test_column_path_equals_scenario_path_and_scalar():
    """Both ways of building the kernel's arrays give the same rows; a column map that
    forgets the model's copy of the mass (a deliberately broken plan) does not."""
    sc = _short("pma-tracking", 0.3, **{"simulation.substeps": 3, "model.mass": 9.0})
    tables = {k: dict(v) for k, v in sc.tables.items()}
    del tables["model"]  # the model follows the plant: plant.mass writes both
    sc = proxsmc.Scenario(tables, source=sc.source, base_dir=sc.base_dir)
    vary = {"plant.mass": ("uniform", 8.0, 12.0), "controller.KP": ("uniform", 2e4, 5e4)}
    spec = make_spec(sc, vary, samples=12, seed=5)
    plan = spec.get_plan()
    assert plan.fast, plan.reason
    assert len(plan.columns["plant.mass"]) >= 3  # plant, model, plant under load change
    fast = run_chunk(spec, 0, spec.n_runs)
    spec.plan = dataclasses.replace(plan, columns=None)
    slow = run_chunk(spec, 0, spec.n_runs)
    assert _rel(fast[list(proxsmc.METRICS)], slow[list(proxsmc.METRICS)]) == 0.0
    _check_rows_against_scalar(sc, fast, list(vary), rows=[0, 5, 11])
    broken = dict(plan.columns, **{"plant.mass": plan.columns["plant.mass"][:1]})
    spec.plan = dataclasses.replace(plan, columns=broken)
    bad = run_chunk(spec, 0, spec.n_runs)
    assert _rel(bad["rmse"], fast["rmse"]) > 1e-3


@pytest.mark.filterwarnings("ignore::proxsmc.RangeWarning")
def test_substeps_follow_the_plant_per_run():
    """Without [simulation] substeps every run gets the plant's own default substeps, on
    both paths; a column path that kept the scenario's substeps would not be exact.  (RK4:
    the exact step takes one substep at every mass.)"""
    sc = scenario_with(_short("pma-tracking", 0.1), {"simulation.integrator": "rk4"})
    vary = {"plant.mass": ("grid", [3.0, 8.0, 12.0])}
    spec = make_spec(sc, vary)
    plan = spec.get_plan()
    assert plan.fast and plan.substep_keys == ("plant.mass",)
    nsub = [scenario_with(sc, {"plant.mass": m}).run().substeps for m in (3.0, 8.0, 12.0)]
    assert len(set(nsub)) == 3
    for p in (plan, dataclasses.replace(plan, columns=None)):
        groups = p.groups(spec.values(0, 3), 3)  # one lockstep group per substep count
        got = {int(i): g.shape[3] for g in groups for i in g.index}
        assert [got[i] for i in range(3)] == nsub
        for g in groups:
            assert g.vectors["nsub"][:, 0].tolist() == [g.shape[3]] * g.size
    df = run_chunk(spec, 0, 3)
    _check_rows_against_scalar(sc, df, ["plant.mass"])
    spec.plan = dataclasses.replace(plan, substep_keys=())
    bad = run_chunk(spec, 0, 3)
    assert _rel(bad["rmse"], df["rmse"]) > 0.0


def test_recorded_trajectories_equal_scalar():
    sc, vary = _case("pma-epsmc-mass-dist")
    spec = make_spec(sc, vary, samples=5, seed=2)
    vals = spec.values(0, spec.n_runs)
    got = spec.trajectories([1, 4])
    for r, res in got.items():
        ref = proxsmc.simulate(scenario_with(sc, {k: vals[k][r] for k in vary}))
        for col in proxsmc.COLUMNS:
            assert _rel(res[col], ref[col]) <= RTOL, (r, col)
        assert res.metrics == pytest.approx(ref.metrics, rel=RTOL, nan_ok=True)


def test_metrics_only_memory_is_per_run_small():
    """A chunk keeps O(runs) memory: the reference and noise are shared, no trajectories."""
    sc = _short("pma-tracking", 1.0, **{"simulation.substeps": 1})
    vary = {"controller.KP": ("uniform", 2e4, 5e4), "controller.Gamma": ("uniform", 10, 30)}
    spec = make_spec(sc, vary, samples=512, seed=0)
    (g,) = spec.get_plan().groups(spec.values(0, 512), 512)
    assert g.ref.shape[0] == 1 and g.noise.shape[0] == 1
    run_chunk(spec, 0, 512)  # warm up (compiles the parallel kernel)
    tracemalloc.start()
    run_chunk(spec, 0, 512)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    trajectories = 512 * 1001 * len(proxsmc.COLUMNS) * 8
    assert peak < 3e6 < trajectories / 10, peak


# -- distributions ------------------------------------------------------------------------
def test_grid_product_and_order():
    sc = _short("pma-tracking", 0.1)
    vary = {"controller.KP": ("grid", [1e4, 2e4, 4e4]), "controller.H": ("grid", [4.0, 6.0]),
            "plant.mass": ("uniform", 9.0, 11.0)}
    spec = make_spec(sc, vary, samples=5, seed=0)
    assert spec.n_runs == 3 * 2 * 5
    v = spec.values(0, spec.n_runs)
    pairs = list(zip(v["controller.KP"], v["controller.H"], strict=True))
    assert sorted(set(pairs)) == sorted((a, b) for a in (1e4, 2e4, 4e4) for b in (4.0, 6.0))
    assert all(pairs.count(p) == 5 for p in set(pairs))
    assert pairs[:10] == [(1e4, 4.0)] * 5 + [(1e4, 6.0)] * 5  # last key fastest
    # common random numbers: the same masses at every grid point
    m = v["plant.mass"].reshape(6, 5)
    assert np.all(m == m[0])


def test_random_kinds_within_bounds_and_distributed():
    n = 20000
    c = np.arange(n)
    u = parse_distribution(("uniform", 8.0, 12.0)).draw(7, "plant.mass", c)
    assert u.min() >= 8.0 and u.max() < 12.0
    assert stats.kstest((u - 8.0) / 4.0, "uniform").pvalue > 1e-3
    lu = parse_distribution(("log-uniform", 1e3, 1e5)).draw(7, "controller.KP", c)
    assert lu.min() >= 1e3 and lu.max() <= 1e5
    assert stats.kstest((np.log(lu) - np.log(1e3)) / np.log(100.0), "uniform").pvalue > 1e-3
    nr = parse_distribution(("normal", 10.0, 0.5)).draw(7, "plant.mass", c)
    assert stats.kstest((nr - 10.0) / 0.5, "norm").pvalue > 1e-3
    ch = parse_distribution(("choice", [1, 2, 5])).draw(7, "sensor.seed", c)
    assert set(np.unique(ch)) == {1, 2, 5}
    assert stats.chisquare(np.bincount(ch)[[1, 2, 5]]).pvalue > 1e-3
    # two keys are independent streams
    u2 = parse_distribution(("uniform", 8.0, 12.0)).draw(7, "model.mass", c)
    assert abs(stats.pearsonr(u, u2).statistic) < 0.05


def test_draws_reproducible_and_seeded():
    a = uniforms(0, "plant.mass", np.arange(100))
    assert np.array_equal(a, uniforms(0, "plant.mass", np.arange(100)))
    assert np.array_equal(a[40:60], uniforms(0, "plant.mass", np.arange(40, 60)))
    assert not np.any(a == uniforms(1, "plant.mass", np.arange(100)))
    assert np.all((a > 0) & (a < 1))


def test_rows_independent_of_chunking_and_key_order():
    sc = _short("pma-tracking", 0.1, **{"simulation.substeps": 2})
    vary = {"plant.mass": ("uniform", 8.0, 12.0), "controller.KP": ("grid", [2e4, 4e4])}
    one = sweep(sc, vary, samples=20, seed=9, chunk_size=64)
    many = sweep(sc, vary, samples=20, seed=9, chunk_size=7)
    pd.testing.assert_frame_equal(one, many)
    again = sweep(sc, dict(reversed(vary.items())), samples=20, seed=9)
    pd.testing.assert_frame_equal(one, again[one.columns])
    other = sweep(sc, vary, samples=20, seed=10)
    assert not np.array_equal(one["plant.mass"], other["plant.mass"])


def test_spec_pickles_to_the_same_rows():
    import pickle

    sc, vary = _case("pma-epsmc-mass-dist")
    spec = make_spec(sc, vary, samples=6, seed=4)
    back = pickle.loads(pickle.dumps(spec))
    pd.testing.assert_frame_equal(run_chunk(spec, 2, 5), run_chunk(back, 2, 5))


@pytest.mark.parametrize("spec, message", [
    (("uniform", 12.0, 8.0), "lo < hi"),
    (("normal", 1.0, 0.0), "std must be > 0"),
    (("log-uniform", 0.0, 1.0), "lo > 0"),
    (("uniform", 1.0), "takes lo and hi"),
    (("grid", []), "at least one value"),
    (("beta", 1.0, 2.0), "unknown distribution 'beta'"),
    ("uniform:8", "takes lo and hi"),
    ("grid:", "KIND:ARGS"),
    ("uniform:a:b", "lo must be a number"),
])
def test_bad_distributions_are_refused(spec, message):
    with pytest.raises(proxsmc.ParameterError, match=message):
        parse_distribution(spec, "plant.mass")


def test_vary_arg_parsing():
    key, d = parse_vary_arg("controller.KP=grid:1e4,2e4,4e4")
    assert key == "controller.KP" and d.values == (1e4, 2e4, 4e4)
    key, d = parse_vary_arg("sensor.seed=grid:0,1,2")
    assert d.values == (0, 1, 2) and all(isinstance(v, int) for v in d.values)
    _, d = parse_vary_arg("sensor.velocity=choice:true,difference")
    assert d.kind == "choice"


# -- CLI ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def scen_file(tmp_path_factory):
    sc = _short("pma-tracking", 0.2, **{"disturbance.type": "constant",
                                        "disturbance.value": 0.0})
    p = tmp_path_factory.mktemp("sw") / "short.toml"
    p.write_text(sc.to_toml())
    return p


def _cli(capsys, *argv):
    rc = main(["sweep", *[str(a) for a in argv]])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("vary, message", [
    ("plant.mass", "expected KEY=KIND:ARGS"),
    ("plant.mass=uniform:12:8", "lo < hi"),
    ("plant.mass=gauss:1:2", "unknown distribution 'gauss'"),
    ("plant.mas=uniform:8:12", "did you mean 'mass'"),
    ("plant.mass=uniform:-1:2", "mass must be > 0"),
    ("simulation.substeps=uniform:1:3", "substeps must be a positive integer"),
    ("nosuch.key=uniform:1:2", "unknown table [nosuch]"),
    ("mass=uniform:1:2", "not a dotted scenario key"),
])
def test_bad_vary_exits_2_with_one_line(scen_file, tmp_path, capsys, vary, message):
    rc, out, err = _cli(capsys, scen_file, "--vary", vary, "--out", tmp_path / "o")
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("proxsmc sweep: error:"), err
    assert message in err
    assert "Traceback" not in err


def test_cli_writes_table_summary_figures_trajectories(scen_file, tmp_path, capsys):
    out = tmp_path / "o"
    rc, stdout, err = _cli(capsys, scen_file, "--samples", "6", "--vary",
                           "plant.mass=uniform:8:12", "--vary", "controller.KP=grid:2e4,4e4",
                           "--seed", "1", "--out", out, "--csv", "--keep", "0,worst:2",
                           "--quiet")
    assert rc == 0, err
    df = pd.read_parquet(out / "runs.parquet")
    assert len(df) == 12
    pd.testing.assert_frame_equal(df, pd.read_csv(out / "runs.csv"), check_dtype=False,
                                  check_exact=True)
    api = sweep(scen_file, {"plant.mass": ("uniform", 8.0, 12.0),
                            "controller.KP": ("grid", [2e4, 4e4])}, samples=6, seed=1)
    pd.testing.assert_frame_equal(df, api)
    for name in ("histograms.png", "scatter.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 12 and summary["seed"] == 1
    for m in proxsmc.METRICS:
        x = df[m].to_numpy(dtype=float)
        q = summary["metrics"][m]["quantiles"]
        if np.isfinite(x).any():
            assert q["0.5"] == pytest.approx(np.median(x[np.isfinite(x)]), rel=1e-12)
            assert q["0"] == np.nanmin(x) and q["1"] == np.nanmax(x)
    worst = summary["worst"]["rmse"]
    assert [w["value"] for w in worst] == sorted(df["rmse"], reverse=True)[:5]
    for w in worst:
        row = df[df["run"] == w["run"]].iloc[0]
        assert w["values"] == {"plant.mass": row["plant.mass"],
                               "controller.KP": row["controller.KP"]}
    kept = sorted(int(p.stem.split("-")[1]) for p in (out / "trajectories").glob("*.csv"))
    top2 = df.sort_values("rmse", ascending=False)["run"].iloc[:2].tolist()
    assert kept == sorted({0, *top2})
    traj = pd.read_csv(out / "trajectories" / f"run-{top2[0]:06d}.csv")
    ref = proxsmc.simulate(scenario_with(proxsmc.load_scenario(scen_file),
                                         {k: df.loc[top2[0], k] for k in
                                          ("plant.mass", "controller.KP")}))
    assert _rel(traj["q"], ref["q"]) <= RTOL


def test_summary_ranks_diverged_first_and_counts_nan():
    df = pd.DataFrame({"run": [0, 1, 2, 3], "plant.mass": [8.0, 9.0, 10.0, 11.0],
                       "rmse": [0.1, np.inf, 0.3, 0.2], "overshoot": [np.nan] * 4,
                       "diverged": [0.0, 1.0, 0.0, 0.0]})
    s = summarize(df, ["plant.mass"])
    assert s["diverged"] == 1
    assert [w["run"] for w in s["worst"]["rmse"]] == [1, 2, 3, 0]
    assert s["worst"]["rmse"][0]["value"] is None
    assert s["worst"]["rmse"][0]["non_finite"] == "inf"
    assert s["metrics"]["rmse"]["inf"] == 1 and s["metrics"]["rmse"]["finite"] == 3
    assert s["metrics"]["rmse"]["quantiles"]["1"] == 0.3
    assert s["metrics"]["overshoot"]["nan"] == 4 and s["worst"]["overshoot"] == []
    json.dumps(s, allow_nan=False)


# -- resume -------------------------------------------------------------------------------
def _stop_after(n_chunks, chunk_size):
    def progress(done, total):
        if done >= n_chunks * chunk_size:
            raise KeyboardInterrupt
    return progress


def test_resume_after_interrupt_computes_nothing_twice(tmp_path):
    sc = _short("pma-tracking", 0.1, **{"simulation.substeps": 2})
    vary = {"plant.mass": ("uniform", 8.0, 12.0), "controller.Gamma": ("grid", [10.0, 20.0])}
    out = tmp_path / "sw"
    with pytest.raises(KeyboardInterrupt):
        sweep(sc, vary, samples=20, seed=0, out=out, chunk_size=8,
              progress=_stop_after(2, 8))
    files = sorted((out / "chunks").glob("*.parquet"))
    assert [p.name for p in files] == ["chunk-000000.parquet", "chunk-000001.parquet"]
    stamps = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in files}
    df = sweep(sc, vary, samples=20, seed=0, out=out, chunk_size=8)
    info = df.attrs["sweep"]
    assert info["reused_chunks"] == [0, 1] and info["computed_chunks"] == [2, 3, 4]
    for p in files:
        assert (p.stat().st_mtime_ns, p.read_bytes()) == stamps[p.name]
    whole = sweep(sc, vary, samples=20, seed=0)
    pd.testing.assert_frame_equal(df, whole)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "runs.parquet"), whole)
    # a third call computes nothing
    again = sweep(sc, vary, samples=20, seed=0, out=out, chunk_size=8)
    assert again.attrs["sweep"]["computed_chunks"] == []
    # another sweep is refused in that folder
    with pytest.raises(SweepMismatch, match="seed"):
        sweep(sc, vary, samples=20, seed=1, out=out, chunk_size=8)
    with pytest.raises(SweepMismatch, match="scenario_sha256"):
        sweep(scenario_with(sc, {"controller.H": 4.0}), vary, samples=20, seed=0, out=out,
              chunk_size=8)


def test_cli_ctrl_c_then_resume(scen_file, tmp_path):
    """A real SIGINT to the command: exit 130 with chunks kept; the same command again
    finishes the sweep, reading the finished chunks back, and equals an unbroken run."""
    out = tmp_path / "o"
    scen = tmp_path / "tiny.toml"
    # default substeps: every run is built through the scenario (a few ms), so the 50 chunks
    # take long enough (> 1 s after the second) for the signal to arrive mid-sweep
    scen.write_text(_short("pma-tracking", 0.2).to_toml())
    argv = [sys.executable, "-c", "import sys; from proxsmc.cli import main; sys.exit(main())",
            "sweep", str(scen), "--samples", "800", "--vary", "plant.mass=uniform:8:12",
            "--chunk-size", "16", "--out", str(out), "--no-figures"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if len(list((out / "chunks").glob("*.parquet"))) >= 2:
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "run the same command again to resume" in err
    n_done = len(list((out / "chunks").glob("*.parquet")))
    assert 2 <= n_done < 50
    assert not (out / "runs.parquet").exists()
    again = subprocess.run(argv + ["--quiet"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{n_done} of 50 chunks read back" in again.stdout
    whole = sweep(scen, {"plant.mass": ("uniform", 8.0, 12.0)}, samples=800)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "runs.parquet"), whole)


def test_cli_refuses_another_sweep_in_the_folder(scen_file, tmp_path, capsys):
    out = tmp_path / "o"
    args = [scen_file, "--vary", "plant.mass=uniform:8:12", "--samples", "3", "--out", out,
            "--quiet", "--no-figures"]
    assert _cli(capsys, *args)[0] == 0
    rc, _, err = _cli(capsys, *args[:-4], "--samples", "4", "--out", out, "--quiet")
    assert rc == 2 and "holds another sweep" in err and "samples" in err


def test_batch_kernel_is_cached_on_disk(monkeypatch):
    """Compile once: the batch kernel's compiled code lands in the content-keyed cache
    (compiled for this sweep whatever ran before it in the process: two short runs alone
    would run interpreted)."""
    from proxsmc import _jit
    from proxsmc.engine import tier

    if _jit.DISABLED:
        pytest.skip("JIT disabled")
    monkeypatch.setattr(tier, "MODE", "compiled")
    sweep(_short("pma-tracking", 0.05), {"controller.KP": ("grid", [2e4, 3e4])})
    assert any(Path(_jit.CACHE_DIR).rglob("lockstep*._run_lanes*.nbi"))


def test_warnings_of_many_runs_are_counted_once():
    """A RangeWarning raised while building many runs is reported once, with its count."""
    sc = _short("pma-tracking", 1.6, **{"simulation.substeps": 2})
    vary = {"plant.mass": ("uniform", 8.0, 12.0), "sensor.seed": ("grid", [0, 1])}
    with pytest.warns(proxsmc.RangeWarning) as record:
        sweep(sc, vary, samples=20, seed=0, chunk_size=10)
    counted = [str(w.message) for w in record if str(w.message).startswith("in ")]
    assert len(counted) == 1, [str(w.message) for w in record]
    n = int(counted[0].split()[1])
    assert 0 < n < 40 and counted[0].split()[3] == "40"
