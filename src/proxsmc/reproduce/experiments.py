"""The experiments of ``proxsmc reproduce``, each built from shipped scenario files.

1. tracking (Sect. 4 of the paper): ``reproduce-tracking-printed`` /
   ``reproduce-tracking-tuned``, the extended PSMC against SMC with the same
   H and Gamma;
2. safety (large-error recovery): ``reproduce-safety-<controller>`` for the
   five controllers;
3. robustness: ``reproduce-robustness-*`` (model off by -20 % / +20 % load, a
   sinusoidal disturbance), with each controller of experiment 2;
4. Theorems 1 and 2: :func:`proxsmc.analysis.verify` on ``verify-default``,
   ``verify-disturbance`` and ``verify-saturated``;
5. beyond the paper (:mod:`.modelfree`): estimators of f + d, super-twisting and velocity
   from position on the robustness cases and a noisy sensor.
6. tuning: the paper's scenario tuned by ``proxsmc tune`` (:mod:`.tuning`; needs Optuna,
   left out without it).
7. robot (:mod:`.robot`): the two-link arm's recovery from a large error and its tracking
   under a 20 % payload error, the laws per joint through the arm's model.

Everything reported comes out of these runs; nothing here holds a result.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

from ..analysis import verify
from ..scenario import load_scenario
from .records import (  # noqa: F401  (re-exported: the names callers import from here)
    CONTROLLERS,
    EXPERIMENTS,
    FINE_T,
    LABELS,
    PROXY,
    QUICK,
    ROBUSTNESS_CASES,
    SAFETY_CONTROLLERS,
    Experiment,
    Progress,
    RunRecord,
    _controller_tables,
    _gains,
    _record,
    _shorten,
    coupling,
    derived_metrics,
)

__all__ = ["RunRecord", "Experiment", "CONTROLLERS", "SAFETY_CONTROLLERS", "LABELS", "run_all",
           "derived_metrics", "coupling", "EXPERIMENTS"]

def run_tracking(quick: bool, say: Progress) -> Experiment:
    ex = Experiment("tracking", "Tracking a sine on the PMA model (paper, Sect. 4)")
    for case in ("printed", "tuned"):
        name = f"reproduce-tracking-{case}"
        sc = _shorten(load_scenario(name), "tracking", quick)
        c = sc.run().controller
        say(f"tracking: {case} gains, epsmc")
        ex.records.append(_record("tracking", case, sc, name))
        say(f"tracking: {case} gains, smc (same H and Gamma)")
        smc = sc.with_controller("smc", T=c.T, H=c.H, Gamma=c.Gamma)
        ex.records.append(_record("tracking", case, smc, name + " (controller smc)"))
        ex.info[case] = {"KP": c.KP, "KD": c.KD, "H": c.H, "Gamma": c.Gamma, "T": c.T,
                         **coupling(c.KP, c.KD, c.H)}
    name = "reproduce-tracking-printed"
    sc = _shorten(load_scenario(name), "tracking", quick).with_values({"controller.T": FINE_T})
    say(f"tracking: printed gains at T = {FINE_T:g} s, epsmc")
    ex.records.append(_record("tracking", "printed-fine-T", sc, f"{name} (T = {FINE_T:g} s)"))
    band = sc.run().plant.reachable_band()
    ex.info["band"] = band
    return ex


def run_safety(quick: bool, say: Progress) -> Experiment:
    ex = Experiment("safety", "Large-error recovery (safety)")
    for c in SAFETY_CONTROLLERS:
        name = f"reproduce-safety-{c}"
        sc = _shorten(load_scenario(name), "safety", quick)
        say(f"safety: {c}")
        ex.records.append(_record("safety", "recovery", sc, name, label=c))
    run = sc.run()
    ex.info.update(q0=run.q0, target=run.reference.setpoint(), band=run.settle_band,
                   mass=run.plant.mass,
                   reachable=run.plant.reachable_band())
    return ex


def run_robustness(quick: bool, say: Progress) -> Experiment:
    ex = Experiment("robustness", "Robustness: model error and disturbance")
    tables = _controller_tables()
    for case, label in ROBUSTNESS_CASES.items():
        name = f"reproduce-robustness-{case}"
        base = _shorten(load_scenario(name), "robustness", quick)
        for c in CONTROLLERS:
            say(f"robustness: {case}, {c}")
            t = dict(tables[c])
            sc = base.with_controller(t.pop("type"), **t)
            src = name if c == "epsmc" else f"{name} (controller of reproduce-safety-{c})"
            ex.records.append(_record("robustness", case, sc, src))
        ex.info[case] = label
    return ex


VERIFY_RUNS = (("theorem1", "verify-default", 4, True),
               ("theorem2", "verify-disturbance", 4, True),
               ("saturated", "verify-saturated", 2, False))


def run_theorems(quick: bool, say: Progress) -> Experiment:
    ex = Experiment("theorems", "Theorems 1 and 2 on trajectories (proxsmc verify)")
    for case, name, levels, cont in VERIFY_RUNS:
        say(f"theorems: verify {name}")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sc = load_scenario(name)  # verify-saturated warns: it leaves the reachable band
            rep = verify(sc, levels=3 if quick and levels > 3 else levels, continuous=cont,
                         keep_series=True)
        notes = list(dict.fromkeys(str(w.message) for w in caught))
        ex.info[case] = {"scenario": name, "report": rep, "warnings": notes}
        res = rep.series["results"][0]
        ctrl = sc.run().controller
        rec = RunRecord("theorems", case, ctrl.type_name, name, res, _gains(ctrl),
                        derived_metrics(res, ctrl))
        rec.extra.update(_verify_figures(rep))
        ex.records.append(rec)
    return ex


def _verify_figures(rep) -> dict[str, Any]:
    """The headline figures of a verify report, for metrics.csv."""
    values = {c.name: c.values for c in rep.checks}

    def pick(check, key, i=None):
        v = values.get(check, {}).get(key, math.nan)
        if i is not None:
            v = v[i] if isinstance(v, list) and v else math.nan
        return v

    out: dict[str, Any] = {f"{c.name.replace('.', '_')}_status": c.status for c in rep.checks}
    out.update(v_worst_increase=pick("theorem1.nonincreasing", "worst_increase", 0),
               identity20_defect_T=pick("theorem1.identity", "residual_l1", 0),
               identity20_defect_finest=pick("theorem1.identity", "residual_l1", -1),
               identity20_order=pick("theorem1.identity", "order"),
               passivity_min_margin=pick("theorem2.passivity", "min_margin", -1),
               convergence_order=pick("continuous.convergence", "order"))
    return out


def run_modelfree(quick: bool, say: Progress) -> Experiment:
    from .modelfree import run_modelfree as run

    return run(quick, say)


def run_tuning(quick: bool, say: Progress, trials: int | None = None) -> Experiment:
    from .tuning import run_tuning as run

    return run(quick, say, trials)


def run_robot(quick: bool, say: Progress) -> Experiment:
    from .robot import run_robot as run

    return run(quick, say)


RUNNERS = {"tracking": run_tracking, "safety": run_safety, "robustness": run_robustness,
           "theorems": run_theorems, "modelfree": run_modelfree,
           "tuning": run_tuning, "robot": run_robot}


def run_all(quick: bool = False, progress: Progress | None = None,
            tune_trials: int | None = None) -> list[Experiment]:
    """Run the experiments in order; ``progress(line)`` is told what runs next.
    ``tune_trials``: the trial budget of the tuning experiment (0 leaves it out; None: its
    default)."""
    from .tuning import left_out

    out = []
    why = left_out(tune_trials)
    if why and progress:
        progress(f"experiment 6 (tuning) {why}")
    keys = [k for k in EXPERIMENTS if k != "tuning" or not why]
    n = len(keys)
    for i, key in enumerate(keys, start=1):
        def say(msg, i=i):
            if progress:
                progress(f"[{i}/{n}] {msg}...")

        t0 = time.perf_counter()
        extra = {"trials": tune_trials} if key == "tuning" else {}
        ex = RUNNERS[key](quick, say, **extra)
        ex.elapsed = time.perf_counter() - t0
        out.append(ex)
    return out
