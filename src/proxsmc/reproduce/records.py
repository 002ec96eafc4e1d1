"""What the experiments of ``proxsmc reproduce`` share: the controllers and cases they run,
the record of one run with its derived metrics, and how a run is recorded.

Below :mod:`.experiments` (which runs them all) and the modules of single experiments
(:mod:`.modelfree`, :mod:`.tuning`) and of the report, which all read from here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..scenario import load_scenario
from ..simulate import SimulationResult, simulate

__all__ = ["RunRecord", "Experiment", "CONTROLLERS", "SAFETY_CONTROLLERS", "LABELS", "PROXY",
           "EXPERIMENTS", "ROBUSTNESS_CASES", "derived_metrics", "coupling"]

CONTROLLERS = ("epsmc", "psmc", "smc", "smc-bl", "pid")
# the safety experiment also runs the plain PID without anti-windup: the classic failure
SAFETY_CONTROLLERS = CONTROLLERS + ("pid-windup",)
LABELS = {"epsmc": "EPSMC (paper)", "psmc": "PSMC (Kikuuwe)", "smc": "SMC",
          "smc-bl": "SMC, boundary layer", "pid": "PID", "pid-windup": "PID, no anti-windup"}
PROXY = ("epsmc", "psmc")
EXPERIMENTS = ("tracking", "safety", "robustness", "theorems", "modelfree", "tuning", "robot")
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


def _controller_tables() -> dict[str, dict]:
    return {c: dict(load_scenario(f"reproduce-safety-{c}").tables["controller"])
            for c in CONTROLLERS}
