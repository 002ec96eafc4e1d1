"""The checks of ``verify`` and their report, shared by the scalar plants
(:mod:`.certificate`) and the n-joint robots (:mod:`.joints`): the statuses and
tolerances, the assumptions' wording, :class:`Check` and :class:`VerifyReport`, and the
three checks on the sampled runs (V non-increasing, the identity (20), the storage balance
(23)).  Their pass criteria are explained in :mod:`.certificate`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .lyapunov import fit_order

__all__ = ["Check", "VerifyReport", "PASS", "FAIL", "NA", "TOL_INCREASE", "TOL_IDENTITY",
           "MIN_ORDER", "TOL_POINTWISE", "ASSUMPTIONS"]


PASS, FAIL, NA = "pass", "fail", "not applicable"
TOL_INCREASE = 1e-2
TOL_IDENTITY = 5e-2
MIN_ORDER = 0.5
TOL_POINTWISE = 1e-9


# assumption name -> what it says (for the report)
ASSUMPTIONS = {
    "controller": "the controller is the paper's extended PSMC (epsmc)",
    "model_based": "the law compensates f with the nominal model (estimator = 'model', not a "
                   "time-delay or RBF estimate of f + d)",
    "exact_model": "the nominal model equals the plant (f and b known exactly)",
    "no_saturation": "the input never saturates (controller or actuator limit)",
    "b_not_clamped": "b_hat is never clamped (b stays away from zero)",
    "exact_state": "the controller measures the true state (no noise, no sensor model)",
    "velocity_measured": "the velocity is measured, not estimated from the position (sensor "
                         "velocity = 'true')",
    "no_faults": "no fault or actuator dynamics is active (valve lag, delay, ...)",
    "finite": "the run stays finite",
    "smooth_reference": "the reference is twice differentiable (no jump in qd or qd')",
    "d_zero": "the disturbance d is zero",
}


THEOREM1_NEEDS = ("controller", "model_based", "exact_model", "no_saturation", "b_not_clamped",
                  "exact_state", "velocity_measured", "no_faults", "finite", "smooth_reference",
                  "d_zero")


THEOREM2_NEEDS = THEOREM1_NEEDS[:-1]


CONTINUOUS_NEEDS = ("controller", "model_based", "exact_state", "velocity_measured", "no_faults",
                    "finite")


@dataclass
class Check:
    """One check: its status (pass / fail / not applicable), why, and its figures."""

    name: str
    title: str
    status: str
    reason: str
    values: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "title": self.title, "status": self.status,
                "pass": None if self.status == NA else self.status == PASS,
                "reason": self.reason, "values": self.values}


@dataclass
class VerifyReport:
    """What ``verify`` found: assumptions per run, the checks, the ladder of periods."""

    scenario: str
    controller: str
    periods: list[float]
    assumptions: dict[str, dict[str, Any]]
    checks: list[Check]
    series: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def passed(self) -> bool:
        """True when every applicable check holds (exit status 0)."""
        return all(c.status != FAIL for c in self.checks)

    def check(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "controller": self.controller,
                "periods": self.periods, "pass": self.passed,
                "assumptions": self.assumptions,
                "checks": [c.to_dict() for c in self.checks],
                "tolerances": {"increase": TOL_INCREASE, "identity": TOL_IDENTITY,
                               "min_order": MIN_ORDER, "pointwise": TOL_POINTWISE}}

    def to_json(self) -> str:
        return json.dumps(_jsonable(self.to_dict()), indent=2, allow_nan=False)

    def format(self) -> str:
        """A human-readable summary (one line per assumption and per check)."""
        lines = [f"scenario {self.scenario}: controller {self.controller}, T = "
                 + ", ".join(f"{t:g}" for t in self.periods) + " s"]
        for name, a in self.assumptions.items():
            mark = "yes" if a["holds"] else "NO "
            lines.append(f"  [{mark}] {ASSUMPTIONS[name]}" + (f" -- {a['detail']}"
                                                             if a["detail"] else ""))
        for c in self.checks:
            lines.append(f"{c.status.upper():>15}  {c.title}")
            lines.append(f"{'':>15}  {c.reason}")
        lines.append("verify: " + ("every applicable check holds" if self.passed
                                   else "a check FAILED"))
        return "\n".join(lines)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | np.ndarray):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    return obj


def _reference_jumps(data) -> int:
    """Sample intervals where qd (or qd') changes by more than its derivative explains.

    For a twice-differentiable reference the trapezoid rule gives
    ``qd_{k+1} - qd_k = T (qd'_k + qd'_{k+1}) / 2`` up to a term of order T^3; a jump of
    the reference (an ideal step) shows as a mismatch far above ``T^2 max |qd''|``.
    """
    t = np.asarray(data["t"], dtype=float)
    dt = np.diff(t)
    if dt.size == 0:
        return 0
    n = 0
    for pos, rate in (("qd", "qd_dot"), ("qd_dot", "qd_ddot")):
        x, v = np.asarray(data[pos], dtype=float), np.asarray(data[rate], dtype=float)
        mismatch = np.abs(np.diff(x) - dt * 0.5 * (v[1:] + v[:-1]))
        slope = np.max(np.abs(np.diff(v)) / dt)  # bounds the next derivative
        tol = dt**2 * slope + 1e-12 * (1.0 + float(np.max(np.abs(x))))
        n += int(np.count_nonzero(mismatch > tol))
    return n


def _broken(assumptions, needs) -> str:
    missing = [ASSUMPTIONS[k] for k in needs if not assumptions[k]["holds"]]
    if not missing:
        return ""
    dets = [assumptions[k]["detail"] for k in needs if not assumptions[k]["holds"]
            and assumptions[k]["detail"]]
    return ("the certificate does not apply: the theorem assumes that "
            + "; ".join(missing) + (" (" + "; ".join(dets) + ")" if dets else ""))


def _shrinks(values, periods) -> tuple[float, bool]:
    order = fit_order(periods, values)
    return order, bool(math.isfinite(order) and order >= MIN_ORDER)


def _fmt(x) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.3g}"


_TITLES = {
    "theorem1.nonincreasing": "Theorem 1: V of eq. (12)-(15) does not increase",
    "theorem1.identity": "Theorem 1: V' matches eq. (20)",
    "theorem2.passivity": "Theorem 2: V(t) - V(0) <= integral of y d (eq. 23)",
    "continuous.convergence": "the discrete controller converges to the continuous law (11)",
    "continuous.identity": "eq. (23) holds pointwise along the continuous loop",
}


def _check_increase(a, periods, d20) -> Check:
    name = "theorem1.nonincreasing"
    inc = [d["worst_increase"] for d in d20]
    order = fit_order(periods, inc)
    values = {"worst_increase": inc, "order": order, "tolerance": TOL_INCREASE}
    why = _broken(a, THEOREM1_NEEDS)
    if why:
        return Check(name, _TITLES[name], NA, why, values)
    ok = math.isfinite(inc[0]) and inc[0] <= TOL_INCREASE
    reason = (f"worst rate of increase of V between samples at T = {periods[0]:g} s: "
              f"{_fmt(inc[0])} of the peak dissipation rate (tolerance {TOL_INCREASE:g}); "
              f"at T = {periods[-1]:g} s: {_fmt(inc[-1])}; fitted order {_fmt(order)}")
    return Check(name, _TITLES[name], PASS if ok else FAIL, reason, values)


def _check_identity(a, periods, d20) -> Check:
    name = "theorem1.identity"
    l1 = [d["residual_l1"] for d in d20]
    mx = [d["residual_max"] for d in d20]
    order, shrinks = _shrinks(l1, periods)
    values = {"residual_l1": l1, "residual_max": mx, "order": order,
              "order_max": fit_order(periods, mx), "tolerance": TOL_IDENTITY,
              "min_order": MIN_ORDER}
    why = _broken(a, THEOREM1_NEEDS)
    if why:
        return Check(name, _TITLES[name], NA, why, values)
    small = math.isfinite(l1[-1]) and l1[-1] <= TOL_IDENTITY
    reason = (f"defect of (20), integrated, relative to the terms: {_fmt(l1[0])} at "
              f"T = {periods[0]:g} s, {_fmt(l1[-1])} at T = {periods[-1]:g} s (tolerance "
              f"{TOL_IDENTITY:g}); fitted order {_fmt(order)} (at least {MIN_ORDER:g})")
    return Check(name, _TITLES[name], PASS if small and shrinks else FAIL, reason, values)


def _check_passivity(a, periods, d23, bal) -> Check:
    name = "theorem2.passivity"
    m = [b["min_margin"] for b in bal]
    fin = [b["final_margin"] for b in bal]
    l1 = [d["residual_l1"] for d in d23]
    order, shrinks = _shrinks(l1, periods)
    tol = abs(m[-1] - m[-2]) if all(math.isfinite(x) for x in m[-2:]) else math.inf
    values = {"min_margin": m, "final_margin": fin, "margin_tolerance": tol,
              "residual_l1": l1, "order": order, "tolerance": TOL_IDENTITY}
    why = _broken(a, THEOREM2_NEEDS)
    if why:
        return Check(name, _TITLES[name], NA, why, values)
    ok = (math.isfinite(m[-1]) and m[-1] >= -tol and math.isfinite(l1[-1])
          and l1[-1] <= TOL_IDENTITY and shrinks)
    reason = (f"smallest margin integral(y d) - (V - V0) at the samples of T = {periods[0]:g} s "
              f"after the first, relative to the terms: "
              f"{_fmt(m[0])} at T = {periods[0]:g} s, {_fmt(m[-1])} at T = {periods[-1]:g} s "
              f"(must be >= {-tol:.3g}, its discretisation error); margin at the end "
              f"{_fmt(fin[-1])}; defect of (23) {_fmt(l1[-1])}, fitted order {_fmt(order)}")
    return Check(name, _TITLES[name], PASS if ok else FAIL, reason, values)
