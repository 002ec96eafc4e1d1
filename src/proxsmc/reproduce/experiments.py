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

Everything reported comes out of these runs; nothing here holds a result.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..analysis import verify
from ..scenario import load_scenario
from ..simulate import SimulationResult, simulate

__all__ = ["RunRecord", "Experiment", "CONTROLLERS", "SAFETY_CONTROLLERS", "LABELS", "run_all",
           "derived_metrics", "coupling", "EXPERIMENTS"]

CONTROLLERS = ("epsmc", "psmc", "smc", "smc-bl", "pid")
# the safety experiment also runs the plain PID without anti-windup: the classic failure
SAFETY_CONTROLLERS = CONTROLLERS + ("pid-windup",)
LABELS = {"epsmc": "EPSMC (paper)", "psmc": "PSMC (Kikuuwe)", "smc": "SMC",
          "smc-bl": "SMC, boundary layer", "pid": "PID", "pid-windup": "PID, no anti-windup"}
PROXY = ("epsmc", "psmc")
EXPERIMENTS = ("tracking", "safety", "robustness", "theorems", "modelfree", "tuning")
ROBUSTNESS_CASES = {"light-model": "model load -20 % (8 kg)",
                    "heavy-model": "model load +20 % (12 kg)",
                    "disturbance": "disturbance d(t), exact model"}
# simulated durations [s] in quick mode (the test suite); None keeps the file's
QUICK = {"tracking": 2.0, "safety": 1.5, "robustness": 2.0}
FINE_T = 1e-4  # printed gains again at this period: is what they do a sampling effect?

Progress = Callable[[str], None]


@dataclass
class RunRecord:
    """One simulated run of an experiment, with the metrics derived from its trajectory."""

    experiment: str
    case: str
    controller: str
    scenario: str
    result: SimulationResult
    gains: dict[str, Any]
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def metrics(self) -> dict[str, float]:
        return {**self.result.metrics, **self.extra}

    def row(self) -> dict[str, Any]:
        """One row of metrics.csv."""
        gains = ";".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                         for k, v in self.gains.items())
        return {"experiment": self.experiment, "case": self.case,
                "controller": self.controller, "scenario": self.scenario, "gains": gains,
                **self.metrics}


@dataclass
class Experiment:
    key: str
    title: str
    records: list[RunRecord] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)
    elapsed: float = 0.0

    def get(self, case: str, controller: str) -> RunRecord:
        for r in self.records:
            if r.case == case and r.controller == controller:
                return r
        raise KeyError((case, controller))


def derived_metrics(result: SimulationResult, controller) -> dict[str, float]:
    """Metrics computed from a trajectory on top of the simulator's own.

    - ``peak_accel``: largest mean acceleration of the load over a sample interval
      ``|q'_{k+1} - q'_k| / T`` [q-unit/s^2] (times the mass: the peak net force);
    - ``coupling_bound``: Gamma (extended PSMC) or F (Kikuuwe's PSMC), NaN otherwise;
    - ``coupling_ratio``: ``peak_coupling / coupling_bound`` (at most 1: the safety bound);
    - ``ring_hz``: the strongest frequency of the tracking error above three times the
      reference's (NaN for set points): an oscillation the loop adds;
    - ``final_abs_error``: ``|qd - q|`` at the last sample [q-unit].
    """
    d = result.data
    T = float(d["t"][1] - d["t"][0])
    acc = np.abs(np.diff(d["qdot"])) / T
    bound = {"epsmc": "Gamma", "psmc": "F"}.get(controller.type_name)
    b = float(getattr(controller, bound)) if bound else math.nan
    peak_c = result.metrics["peak_coupling"]
    ring = math.nan
    f_ref = result.scenario.get("reference", {}).get("frequency")
    if f_ref:
        e = d["e"] - np.mean(d["e"])
        spec = np.abs(np.fft.rfft(e * np.hanning(len(e))))
        freq = np.fft.rfftfreq(len(e), T)
        band = freq > 3.0 * float(f_ref)
        if band.any() and np.any(spec[band] > 0):
            ring = float(freq[band][np.argmax(spec[band])])
    return {"peak_accel": float(np.max(acc)) if acc.size else math.nan,
            "coupling_bound": b,
            "coupling_ratio": peak_c / b if bound and b > 0 else math.nan,
            "ring_hz": ring, "final_abs_error": float(abs(d["e"][-1]))}


def coupling(KP: float, KD: float, H: float) -> dict[str, float]:
    """What the extended PSMC's gains make of the proxy-to-muscle coupling.

    ``zeta = (K_D + H) / (2 sqrt(K_P))`` its damping ratio [-], ``f_coupling_hz =
    sqrt(K_P) / (2 pi)`` its natural frequency [Hz], ``ring_decay_s = 2 / (K_D + H)`` the
    time constant a ringing decays with [s], ``recovery_s = 1 / H`` the time constant the
    proxy approaches the reference with [s]; K_P in 1/s^2, K_D and H in 1/s (a zero
    denominator gives inf).
    """
    w = math.sqrt(KP)
    return {"zeta": (KD + H) / (2.0 * w) if w else math.inf,
            "f_coupling_hz": w / (2.0 * math.pi),
            "recovery_s": 1.0 / H if H else math.inf,
            "ring_decay_s": 2.0 / (KD + H) if KD + H else math.inf}


def _gains(controller) -> dict[str, Any]:
    d = controller.to_dict()
    keep = {k: v for k, v in d.items() if k not in ("type", "on_invalid", "u_safe", "b_min")
            and v is not None}
    if controller.type_name == "psmc":
        keep.pop("u0", None)
    return keep


def _shorten(sc, experiment: str, quick: bool):
    if quick and QUICK.get(experiment):
        return sc.with_values({"simulation.duration": QUICK[experiment]})
    return sc


def _record(experiment, case, sc, source, label=None) -> RunRecord:
    res = simulate(sc)
    ctrl = sc.run().controller
    return RunRecord(experiment, case, label or ctrl.type_name, source, res, _gains(ctrl),
                     derived_metrics(res, ctrl))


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


def _controller_tables() -> dict[str, dict]:
    return {c: dict(load_scenario(f"reproduce-safety-{c}").tables["controller"])
            for c in CONTROLLERS}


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


RUNNERS = {"tracking": run_tracking, "safety": run_safety, "robustness": run_robustness,
           "theorems": run_theorems, "modelfree": run_modelfree,
           "tuning": run_tuning}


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
