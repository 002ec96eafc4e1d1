"""proxsmc tune: guideline formulas, objectives, the study (resume, seed, constraints), the
files it writes (tuned.toml reproducing the study's numbers) and the refused inputs."""

from __future__ import annotations

import json
import math
import os
import signal

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("optuna")

from proxsmc import load_scenario, simulate, tune  # noqa: E402
from proxsmc.cli import main  # noqa: E402
from proxsmc.params import ParameterError  # noqa: E402
from proxsmc.scenario import to_toml  # noqa: E402
from proxsmc.tuning import suggest_gains  # noqa: E402
from proxsmc.tuning.guidelines import RULES  # noqa: E402
from proxsmc.tuning.objectives import (  # noqa: E402
    aggregate,
    check_constraints,
    parse_constraint,
    parse_objective,
)

VARY = {"plant.mass": "uniform:10:11"}
OBJ = ["rmse:q95", "tv_u_per_s:mean"]


@pytest.fixture(scope="module")
def short():
    """pma-tracking (model 8 kg, true load 10 kg), 0.4 s: a trial is a few ms."""
    return load_scenario("pma-tracking").with_values({"simulation.duration": 0.4})


@pytest.fixture
def short_file(short, tmp_path):
    p = tmp_path / "short.toml"
    p.write_text(to_toml(short.tables))
    return p


# -- guidelines ------------------------------------------------------------------------------
def test_epsmc_guideline_formulas():
    """PMA, model 8 kg, T = 1 ms, sine 34 +- 3 mm at 0.5 Hz: each value from its formula,
    with the model's b typed from the Reynolds coefficients (not from the library)."""
    s = suggest_gains("pma-tracking")
    T, x, M = 1e-3, 0.034, 8.0
    b = (1.39 - 30.7 * x) / M  # eq. (26) at rest, N/kPa and N/(m kPa) over kg
    kp, kd = s.start["controller.KP"], s.start["controller.KD"]
    h, gamma = s.start["controller.H"], s.start["controller.Gamma"]
    assert s.basis.b_op == pytest.approx(b, rel=1e-12)
    assert math.sqrt(kp) * T == pytest.approx(math.pi / 10, rel=1e-12)  # Nyquist / 10
    assert (kd + h) / (2 * math.sqrt(kp)) == pytest.approx(1.0, rel=1e-12)  # critical
    assert h == pytest.approx(2 * 2 * math.pi * 0.5, rel=1e-3)  # twice the sine's w
    assert gamma == pytest.approx(b * (621.0 - 207.0) / 2, rel=1e-12)
    assert s.held == {"controller.m_p": 0.0}
    for k, v in s.start.items():
        lo, hi = s.ranges[k].args
        assert lo < v < hi, k


def test_psmc_and_pid_triple_pole():
    """Kikuuwe's PSMC (model output) and PID: s^3 + K_D s^2 + K_P s + K_I has a triple root
    at -w_c (PID after multiplying the gains by |b_hat|)."""
    for name, scale in (("reproduce-safety-psmc", 1.0), ("reproduce-safety-pid", None)):
        s = suggest_gains(name)
        k = scale or s.basis.b_op
        poly = [1.0, k * s.start["controller.KD"], k * s.start["controller.KP"],
                k * s.start["controller.KI"]]
        roots = np.roots(poly)
        assert np.allclose(roots, -s.basis.w_c, rtol=1e-3), (name, roots)


def _safety(kind, **controller):
    sc = load_scenario(f"reproduce-safety-{kind}")
    if not controller:
        return sc
    table = {k: v for k, v in sc.tables["controller"].items() if k != "type"}
    return sc.with_controller(kind, **{**table, **controller})


def test_switching_gains_slopes_and_layers():
    """The safety scenarios (model 10 kg, T = 1 ms, constant set point 37 mm over 3 s): b
    typed from the Reynolds coefficients, w_ref one cycle per run, w_c = pi / (10 T)."""
    T, x, M = 1e-3, 0.037, 10.0
    b = (1.39 - 30.7 * x) / M  # eq. (26) at rest
    du, w_ref, w_c = (621.0 - 207.0) / 2, 2 * math.pi / 3.0, math.pi / (10 * T)
    want = {
        "smc": {"H": 2 * w_ref, "Gamma": b * du},
        "smc-bl": {"H": 2 * w_ref, "Gamma": b * du, "phi": b * du / w_c},
        "psmc": {"H": 1 / (2 * w_ref), "F": b * du, "KP": 3 * w_c**2},
    }
    for kind, values in want.items():
        s = suggest_gains(_safety(kind))
        for k, v in values.items():
            assert s.start[f"controller.{k}"] == pytest.approx(v, rel=1e-12), (kind, k)
    force = suggest_gains(_safety("psmc", output="force"))  # gains in N, not in m/s^2
    assert force.start["controller.F"] == pytest.approx(du, rel=1e-12)
    assert force.start["controller.KP"] == pytest.approx(3 * w_c**2 / b, rel=1e-12)
    assert force.start["controller.KI"] == pytest.approx(w_c**3 / b, rel=1e-12)


def test_epsmc_ranges_cover_the_damping_band():
    """What docs/tuning.md says of the ranges: K_P over [w_lo^2 / 2, 2 w_hi^2]; K_D alone
    spans damping ratios K_D / (2 sqrt(K_P)) of 0.5 to 2 at every K_P = w^2 of the band
    [w_lo, w_hi]; at the ends of K_P's range, from 1/sqrt(2) up and up to sqrt(2)."""
    s = suggest_gains("pma-tracking")
    b = s.basis
    kp, kd = (s.ranges[f"controller.{k}"].args for k in ("KP", "KD"))
    assert kp == pytest.approx((b.w_lo**2 / 2, 2 * b.w_hi**2), rel=1e-12)
    for w in np.geomspace(b.w_lo, b.w_hi, 7):
        assert kd[0] / (2 * w) <= 0.5 * (1 + 1e-12) and kd[1] / (2 * w) >= 2 * (1 - 1e-12), w
    assert kd[0] / (2 * math.sqrt(kp[0])) == pytest.approx(1 / math.sqrt(2), rel=1e-12)
    assert kd[1] / (2 * math.sqrt(kp[1])) == pytest.approx(math.sqrt(2), rel=1e-12)


@pytest.mark.parametrize("kind", sorted(RULES))
def test_every_controller_has_a_guideline(kind):
    if kind == "stsmc":  # no shipped example: pma-tracking with docs/model-free.md's gains
        sc = load_scenario("pma-tracking").with_controller("stsmc", T=1e-3, H=20.0, k1=20.0,
                                                           k2=400.0)
    else:
        sc = load_scenario(f"reproduce-safety-{kind}")
    s = suggest_gains(sc)
    assert s.controller == kind and s.start
    gains = type(sc.run().controller).gains
    for k, v in s.start.items():
        assert k.split(".")[1] in gains
        lo, hi = s.ranges[k].args
        assert 0 < lo < v < hi
    sc.with_values(s.start)  # the starting point is a valid scenario


# -- objectives ------------------------------------------------------------------------------
def test_aggregate_statistics():
    x = np.array([3.0, 1.0, np.nan, 2.0, 10.0])
    fin = x[~np.isnan(x)]
    assert aggregate(x, "rmse", "q95") == pytest.approx(np.quantile(fin, 0.95))
    assert aggregate(x, "rmse", "median") == 2.5
    assert aggregate(x, "rmse", "max") == 10.0 and aggregate(x, "rmse", "min") == 1.0
    assert aggregate(np.array([1.0, np.inf]), "rmse", "mean") == math.inf
    assert aggregate(np.array([1.0, np.nan]), "settling_time", "max") == math.inf  # unsettled
    assert math.isnan(aggregate(np.array([np.nan]), "overshoot", "max"))


def test_constraint_parsing_and_infeasible_sets():
    c = parse_constraint("saturated_fraction:max<=0.01")
    assert (c.metric, c.stat, c.op, c.bound) == ("saturated_fraction", "max", "<=", 0.01)
    assert c.violation(0.02) == pytest.approx(0.01) and c.violation(0.0) < 0
    assert parse_objective("rmse:q99.5@a", ["a"]).label == "rmse:q99.5@a"
    for bad in (["rmse:max<=-1"], ["saturated_fraction:mean>=2"],
                ["rmse:max<=1", "rmse:max>=2"]):
        with pytest.raises(ParameterError, match="cannot be met"):
            check_constraints([parse_constraint(t) for t in bad])
    check_constraints([parse_constraint("rmse:max<=2"), parse_constraint("rmse:max>=1")])
    for text, word in (("rmse:q101", "statistic"), ("rmse:avg", "statistic"),
                       ("rmse:max<=x", "not a number"), ("rmse", "expected")):
        with pytest.raises(ParameterError, match=word):
            parse_constraint(text)


# -- the study -------------------------------------------------------------------------------
def _params(study):
    return [tuple(sorted(t.params.items())) for t in study.trials if t.state.name == "COMPLETE"]


def test_same_seed_same_trials_and_common_draws(short):
    a = tune(short, vary=VARY, samples=3, objectives=OBJ, trials=4, seed=3)
    b = tune(short, vary=VARY, samples=3, objectives=OBJ, trials=4, seed=3)
    c = tune(short, vary=VARY, samples=3, objectives=OBJ, trials=4, seed=4)
    assert _params(a.study) == _params(b.study) and _params(a.study) != _params(c.study)
    pd.testing.assert_frame_equal(a.trials.drop(columns="duration_s"),
                                  b.trials.drop(columns="duration_s"))
    # every trial ran on the same loads: the chosen point's runs use the set's draws
    runs = a.runs()["short" if "short" in a.runs() else next(iter(a.runs()))]
    assert np.array_equal(runs["plant.mass"].to_numpy(), a.evaluator.draws()["plant.mass"])
    assert a.start.params == pytest.approx(a.study.trials[0].params)  # enqueued first


def test_interrupted_study_resumes_without_repeating(short, tmp_path):
    """A real SIGINT after the second trial stops the study (KeyboardInterrupt); the same
    call resumes from the SQLite file: the two trials are kept, none is repeated."""
    db = tmp_path / "study.db"
    kw = dict(vary=VARY, samples=2, objectives=OBJ, seed=0, storage=db)

    def ctrl_c(done, feasible, best):
        if done == 2:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        tune(short, trials=6, progress=ctrl_c, **kw)
    first = tune(short, trials=2, **kw)  # already there: nothing new
    assert first.new_trials == 0 and len(first.trials) == 2
    kept = _params(first.study)
    res = tune(short, trials=6, **kw)
    assert res.new_trials == 4 and len(res.trials) == 6
    got = _params(res.study)
    assert got[:2] == kept and len(set(got)) == 6


def test_chosen_point_respects_constraints(short):
    """The bound sits between the trials' values: the chosen point is the best rmse among the
    trials that meet it (checked on the chosen point's own runs), and not the overall best."""
    free = tune(short, vary=VARY, samples=3, objectives=OBJ, trials=12, seed=1)
    tv = free.trials["tv_u_per_s:mean"]
    bound = float(np.median(tv))
    res = tune(short, vary=VARY, samples=3, objectives=OBJ, trials=12, seed=1,
               constraints=[f"tv_u_per_s:mean<={bound!r}", "saturated_fraction:max<=0"])
    df = res.trials
    ok = df[(df["tv_u_per_s:mean"] <= bound) & (df["saturated_fraction:max"] <= 0)]
    assert not ok.empty and (~df["feasible"]).any()
    assert res.chosen.trial == int(ok.sort_values("rmse:q95").iloc[0]["trial"])
    runs = next(iter(res.runs().values()))
    assert runs["tv_u_per_s"].mean() <= bound and runs["saturated_fraction"].max() == 0
    assert res.chosen.objectives[0] == pytest.approx(np.quantile(runs["rmse"], 0.95), rel=1e-12)
    assert df.sort_values("rmse:q95").iloc[0]["trial"] not in set(ok["trial"])  # it mattered
    # the Pareto set: the feasible trials no feasible trial dominates (brute force)
    f = ok[OBJ].to_numpy()
    front = {int(t) for t, v in zip(ok["trial"], f, strict=True)
             if not ((f <= v).all(axis=1) & (f < v).any(axis=1)).any()}
    assert set(res.pareto["trial"]) == front and front


def test_cli_writes_files_and_tuned_toml_reproduces(short_file, tmp_path, capsys):
    """tuned.toml rerun through simulate at every load of the set gives the study's
    per-run metrics (rtol 1e-9) and its aggregated objectives."""
    out = tmp_path / "out"
    rc = main(["tune", str(short_file), "--vary", "plant.mass=uniform:10:11", "--samples", "3",
               "--objective", "rmse:q95", "--objective", "tv_u_per_s:mean",
               "--constraint", "saturated_fraction:max<=0", "--trials", "5", "--out", str(out),
               "--quiet"])
    assert rc == 0, capsys.readouterr().err
    for f in ("tuned.toml", "trials.parquet", "chosen_runs.parquet", "pareto.png",
              "summary.json", "study.db"):
        assert (out / f).is_file(), f
    summary = json.loads((out / "summary.json").read_text())
    runs = pd.read_parquet(out / "chosen_runs.parquet")
    tuned = load_scenario(out / "tuned.toml")
    for k, v in summary["chosen"]["params"].items():
        assert tuned.tables[k.split(".")[0]][k.split(".")[1]] == v
    sims = [simulate(tuned.with_values({"plant.mass": float(m)})).metrics
            for m in runs["plant.mass"]]
    for name in ("rmse", "tv_u_per_s", "max_abs_error", "saturated_fraction", "peak_coupling"):
        np.testing.assert_allclose([s[name] for s in sims], runs[name], rtol=1e-9, atol=0)
    rmse = [s["rmse"] for s in sims]
    assert summary["chosen"]["objectives"]["rmse:q95"] == pytest.approx(
        np.quantile(rmse, 0.95), rel=1e-9)
    trials = pd.read_parquet(out / "trials.parquet")
    assert len(trials) == 5 and {"controller.KP", "rmse:q95", "feasible"} <= set(trials)
    # the same command again: nothing new, same choice
    rc = main(["tune", str(short_file), "--vary", "plant.mass=uniform:10:11", "--samples", "3",
               "--objective", "rmse:q95", "--objective", "tv_u_per_s:mean",
               "--constraint", "saturated_fraction:max<=0", "--trials", "5", "--out", str(out),
               "--quiet", "--no-figure"])
    assert rc == 0 and "0 new" in capsys.readouterr().out


def test_no_feasible_trial(short_file, tmp_path, capsys):
    """Exit 1, said on stderr; no tuned*.toml (those of an earlier study there removed)."""
    out = tmp_path / "none"
    out.mkdir()
    for stale in ("tuned.toml", "tuned-other.toml", "chosen_runs.parquet"):
        (out / stale).write_text("from an earlier study")
    (out / "notes.txt").write_text("the user's")
    rc = main(["tune", str(short_file), "--objective", "rmse:max", "--constraint",
               "rmse:max<=1e-12", "--trials", "3", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1 and "none of the 3 trials meets the constraints" in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "pareto.png", "study.db",
                                                      "study.db.lock", "summary.json",
                                                      "trials.parquet"]
    assert json.loads((out / "summary.json").read_text())["chosen"] is None


@pytest.mark.parametrize("extra, words", [
    (["--param", "controller.KPP=uniform:1:2"], ["KPP", "unknown key"]),
    (["--param", "controller.KP=uniform:5:5"], ["param controller.KP", "lo < hi"]),
    (["--param", "controller.KP=normal:5:1"], ["controller.KP", "search range"]),
    (["--objective", "rmsee:q95"], ["rmsee", "unknown metric"]),
    (["--objective", "rmse:q200"], ["q200", "statistic"]),
    (["--objective", "overshoot:max"], ["overshoot:max", "undefined"]),
    (["--constraint", "saturated_fraction:max<=-0.1"], ["saturated_fraction", "cannot be met"]),
    (["--vary", "controller.KP=uniform:1e4:2e4"], ["controller.KP", "both tuned"]),
    (["--samples", "4"], ["samples", "uncertain set"]),
    (["--objective", "rmse:q95@nope"], ["nope", "no scenario"]),
    (["--param", "controller.KP=uniform:1:2", "--param", "controller.KP=uniform:1:3"],
     ["--param controller.KP", "given twice"]),
    (["--param", "controller.KP"], ["--param", "expected KEY=KIND:ARGS"]),
    (["--sampler", "cmaes"], ["sampler", "cmaes", "tpe"]),
    (["--json"], ["--json goes with --suggest"]),
])
def test_bad_inputs_exit_2(short_file, tmp_path, capsys, extra, words):
    rc = main(["tune", str(short_file), "--trials", "2", "--out", str(tmp_path / "o"),
               "--quiet", *extra])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err and all(w in err for w in words), err


@pytest.mark.parametrize("kw, word", [({"sampler": "cmaes"}, "sampler"),
                                      ({"pick": "best"}, "pick"),
                                      ({"objectives": ["rmse:avg"]}, "statistic")])
def test_bad_inputs_refused_before_any_run(short, monkeypatch, kw, word):
    from proxsmc.tuning.evaluate import Evaluator

    def ran(self, values):
        raise AssertionError("a run before the inputs were checked")

    monkeypatch.setattr(Evaluator, "__call__", ran)
    with pytest.raises(ParameterError, match=word):
        tune(short, trials=2, **kw)


def test_study_of_another_scenario_refused(short, short_file, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["tune", str(short_file), "--trials", "2", "--out", str(out), "--quiet"]) == 0
    other = tmp_path / "other.toml"
    other.write_text(to_toml(short.with_values({"reference.frequency": 0.25}).tables))
    capsys.readouterr()
    rc = main(["tune", str(other), "--trials", "2", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "another configuration" in err and "scenarios" in err


def test_progress_line():
    """The sweep's progress line counting trials: done/total, feasible, best, time left."""
    import io

    from proxsmc.tuning.study import ProgressLine

    buf = io.StringIO()
    line = ProgressLine(4, 1, "rmse:q95", stream=buf, every=0.0)
    line(2, 0, None)
    line(4, 2, (1.5e-5, 3))
    got = buf.getvalue().splitlines()
    assert got[0].startswith("tune: 2/4 trials, 0 feasible, no feasible yet, ")
    assert got[1].startswith("tune: 4/4 trials, 2 feasible, best rmse:q95 1.5e-05 (trial 3), ")
    assert got[1].rstrip().endswith("left 00:00") and "s/trial" in got[1]


def test_suggest_cli(capsys):
    assert main(["tune", "--suggest", "pma-tracking", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["controller"] == "epsmc" and "controller.KP" in d["ranges"]
    assert main(["tune", "--suggest", "reproduce-safety-pid"]) == 0  # the widest numbers
    rows = capsys.readouterr().out.splitlines()[2:]
    assert rows[-1].startswith("start checked on the scenario: rmse ")  # the start was run
    rows = rows[:-1]
    s = suggest_gains("reproduce-safety-pid")
    assert rows[0].split() == ["key", "start", "search", "range", "rule"]
    col, rule = rows[0].index("search range"), rows[0].index("rule")
    for row in rows[1:]:  # aligned columns, the printed range is the range to 4 digits
        key, start, rng = row.split()[:3]
        assert row.index(rng) == col and row[col - 2:col] == "  "
        assert row.index(s.rules[key]) == rule and row[rule - 2:rule] == "  "
        kind, lo, hi = rng.split(":")
        assert kind == s.ranges[key].kind
        assert (float(lo), float(hi)) == pytest.approx(s.ranges[key].args, rel=5e-4)
        assert float(start) == pytest.approx(s.start[key], rel=5e-5)


def test_reproduce_tuning_experiment():
    """Experiment 6 of proxsmc reproduce: the tuned gains' rows are those gains simulated on
    the shortened cases, and on the study's cases they meet the study's constraints."""
    from proxsmc.reproduce.experiments import QUICK
    from proxsmc.reproduce.tuning import CASES, LABEL, STUDY_CASES, run_tuning

    ex = run_tuning(quick=True, say=lambda line: None, trials=12)
    res = ex.info["result"]
    assert res.chosen is not None and len(res.trials) == 12
    labels = {r.controller for r in ex.records}
    assert labels == {"printed", "hand-tuned", LABEL}
    for case in CASES:
        sc = load_scenario(CASES[case]).with_values({"simulation.duration": QUICK["robustness"],
                                                     **res.chosen.params})
        got = ex.get(case, LABEL).metrics
        want = simulate(sc).metrics
        assert got["rmse"] == want["rmse"] and got["tv_u_per_s"] == want["tv_u_per_s"], case
        if case in STUDY_CASES:
            assert got["saturated_fraction"] == 0.0
            assert got["tv_u_per_s"] <= ex.info["tv_bound"]


def test_tracking_and_recovery_tuned_together(short):
    """Two scenarios with the same tuned values: a target with @ uses one scenario's runs,
    a pooled one leaves out the NaN overshoot of the sine (so it is the step's)."""
    rec = load_scenario("reproduce-safety-epsmc").with_values({"simulation.duration": 0.5})
    res = tune([short, rec], vary=VARY, samples=2, trials=5, seed=0,
               objectives=["rmse:mean@pma-tracking", "tv_u_per_s:max"],
               constraints=["overshoot:max<=0.5", "saturated_fraction:max@pma-tracking<=0"])
    runs = res.runs()
    assert set(runs) == {"pma-tracking", "reproduce-safety-epsmc"}
    assert runs["pma-tracking"]["overshoot"].isna().all()
    c = res.chosen
    assert c.objectives[0] == pytest.approx(runs["pma-tracking"]["rmse"].mean(), rel=1e-12)
    tv = np.concatenate([df["tv_u_per_s"].to_numpy() for df in runs.values()])
    assert c.objectives[1] == pytest.approx(tv.max(), rel=1e-12)
    assert c.constraints["overshoot:max<=0.5"] == pytest.approx(
        runs["reproduce-safety-epsmc"]["overshoot"].max(), rel=1e-12)
    assert set(res.tuned_scenarios) == set(runs)


def test_start_of_a_named_held_key_and_of_an_added_key(short):
    """m_p (held at 0 by the guideline) tuned by params starts at 0, not mid-range; a key
    the guideline does not give starts mid-range (geometric for log-uniform)."""
    res = tune(short, params={"controller.m_p": "uniform:0:0.01",
                              "plant.mass": "log-uniform:9.5:10.5"}, trials=1, seed=0)
    assert res.start.params["controller.m_p"] == 0.0
    assert res.start.params["plant.mass"] == pytest.approx(math.sqrt(9.5 * 10.5), rel=1e-12)
    assert res.study.trials[0].params == pytest.approx(res.start.params)
    # without --vary a trial is one run (the batch engine's simulate_runs): simulate agrees
    got, want = next(iter(res.runs().values())).iloc[0], simulate(res.tuned).metrics
    for name in ("rmse", "tv_u_per_s", "max_abs_error", "peak_coupling"):
        assert got[name] == pytest.approx(want[name], rel=1e-9, abs=0), name


def test_a_held_key_in_the_uncertain_set_is_not_held(short):
    res = tune(short, vary={"controller.m_p": "uniform:0.001:0.002"}, samples=2, trials=1)
    assert "controller.m_p" not in res.space.held and "controller.m_p" not in res.config["held"]
    runs = next(iter(res.runs().values()))
    assert np.array_equal(runs["controller.m_p"], res.evaluator.draws()["controller.m_p"])
    assert runs["controller.m_p"].min() >= 0.001


def test_pick(short):
    kw = dict(vary=VARY, samples=2, objectives=OBJ, trials=6, seed=2)
    res = tune(short, pick="objective:2", **kw)
    assert res.chosen.objectives[1] == res.trials["tv_u_per_s:mean"].min()
    res = tune(short, pick="trial:3", **kw)
    assert res.chosen.trial == 3
    for bad in ("trial:99", "objective:3", "best"):
        with pytest.raises(ParameterError, match="pick"):
            tune(short, pick=bad, **kw)


def test_cli_ctrl_c_then_same_command_resumes(short_file, tmp_path):
    """The real thing: SIGINT to a running `proxsmc tune` -> exit 130 with a message; the
    same command then finishes the study, keeping the finished trials.  (More trials than
    the machine could finish before the signal lands, however fast or loaded it is.)"""
    MANY = 100_000
    import subprocess
    import sys
    import time

    out = tmp_path / "o"
    cmd = [sys.executable, "-c", "import sys; from proxsmc.cli import main; sys.exit(main())",
           "tune", str(short_file), "--vary",
           "plant.mass=uniform:10:11", "--samples", "2", "--trials", str(MANY), "--out", str(out),
           "--no-figure"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    p = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    before = []
    for _ in range(50):  # warnings may come first; the progress line comes after trial 1
        line = p.stderr.readline()
        before.append(line)
        if line.startswith("tune: ") or not line:
            break
    assert line.startswith(f"tune: 1/{MANY}"), "".join(before)
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    err = "".join(before) + err
    assert p.returncode == 130, err
    assert "run the same command again to resume" in err and "Traceback" not in err
    import optuna

    study = optuna.load_study(study_name="proxsmc-tune", storage=f"sqlite:///{out / 'study.db'}")
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert 1 <= len(done) < MANY
    cmd[cmd.index(str(MANY))] = str(len(done) + 2)
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"{len(done) + 2} trials" in r.stdout and "2 new" in r.stdout, r.stdout + r.stderr


@pytest.mark.parametrize("cut", [0, 2])
def test_ctrl_c_inside_a_trials_batch_call(short, tmp_path, monkeypatch, cut):
    """A SIGINT that lands in the sweep of trial ``cut`` abandons that trial (failed, not
    counted, no traceback printed); the same call resumes to the full count of finished
    trials; a cut-short trial 0 (the guideline's start) is run again first."""
    import proxsmc.tuning.evaluate as ev

    real, calls = ev.run_sweep, []

    def interrupted(spec, **kw):
        calls.append(1)
        kill = len(calls) == 3 + cut  # start, original, trials 0 .. cut - 1, then trial cut

        def progress(done, total):
            if kill and done == 0:
                os.kill(os.getpid(), signal.SIGINT)  # inside the sweep's own handler
        return real(spec, progress=progress)

    import logging

    logged = []
    catcher = logging.Handler()
    catcher.emit = logged.append
    logging.getLogger("optuna").addHandler(catcher)
    monkeypatch.setattr(ev, "run_sweep", interrupted)
    kw = dict(vary=VARY, samples=2, objectives=OBJ, seed=0, storage=tmp_path / "s.db")
    try:
        with pytest.raises(KeyboardInterrupt):
            tune(short, trials=5, **kw)
    finally:
        logging.getLogger("optuna").removeHandler(catcher)
    assert not [r for r in logged if r.exc_info], "optuna logged the interrupt's traceback"
    monkeypatch.setattr(ev, "run_sweep", real)
    res = tune(short, trials=5, **kw)
    states = [t.state.name for t in res.study.trials]
    assert states[:cut + 1] == ["COMPLETE"] * cut + ["FAIL"] and states.count("COMPLETE") == 5
    assert res.new_trials == 5 - cut and len(res.trials) == 5
    first = next(t for t in res.study.trials if t.state.name == "COMPLETE")
    assert first.params == pytest.approx(res.start.params)
