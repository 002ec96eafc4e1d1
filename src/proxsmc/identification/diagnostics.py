"""What a user must be told about a fit: convergence, identifiability, residual
whiteness, and data that do not excite the plant (one input level, one damping mode,
inputs outside the limits)."""

from __future__ import annotations

import numpy as np

from .data import IdentificationError
from .result import FIT_MIN_PERCENT, FitResult
from .stats import POOR_REL_WIDTH

__all__ = ["warnings_of", "check_input_varies", "check_plausible", "motion_rate",
           "PROPORTIONAL_COS", "MAX_PERIOD_RATE", "MAX_OUTSIDE_SHARE", "FIT_MIN_PERCENT"]

PROPORTIONAL_COS = 1.0 - 1e-9  # regressor columns this aligned act as one parameter
MAX_PERIOD_RATE = 1.0  # refused: T * w above this (w: the plant's motion rate, rad/s)
MAX_OUTSIDE_SHARE = 0.5  # refused: this share of the positions outside the plant's range


def motion_rate(plant) -> float:
    """The rate [rad/s] of the plant's motion, for judging a record's sample period: per
    mode and input (the ends and the middle of the input range) the slower eigenvalue's
    magnitude of the state Jacobian at the middle of the operating range (an oscillating
    pair: its natural frequency); the largest of these.  NaN where it cannot be computed
    (a plant without compiled equations, a range without a middle)."""
    if not getattr(plant, "compiled", False):
        return float("nan")
    lo, hi = plant.operating_range()
    q = 0.5 * (lo + hi) if np.isfinite(lo) and np.isfinite(hi) else 0.0
    rates = []
    for a, b in plant._jacobians(q, 0.0):  # q'' = f + b u linearized: (dq''/dq, dq''/dq')
        lam = np.roots([1.0, -b, -a])  # eigenvalues of [[0, 1], [a, b]]
        mags = np.abs(lam)
        if np.all(np.isfinite(mags)) and mags.max() > 0:
            rates.append(float(mags[mags > 0].min()))
    return max(rates) if rates else float("nan")


def check_plausible(plant, records) -> None:
    """Refuse records whose sample period or positions do not fit the plant: a period
    longer than the plant's motion allows (``T * motion_rate > MAX_PERIOD_RATE``: times
    logged in ms, or the wrong plant), or most positions outside the plant's declared
    measurement range (positions in mm for a plant in m, the wrong column)."""
    w = motion_rate(plant)
    unit = plant.units.get("q", "q-unit")
    hint = f"in {unit}" + (", not mm" if unit == "m" else "")
    lo, hi = plant.q_range
    for e in records:
        if np.isfinite(w) and e.T * w > MAX_PERIOD_RATE:
            raise IdentificationError(
                f"{e.source}: the sample period {e.T:.4g} s is too long for a {plant.type_name} "
                f"plant, whose motion has a rate of about {w:.3g} rad/s (at most "
                f"{MAX_PERIOD_RATE / w:.3g} s between samples); is the t column in seconds "
                f"(not ms)? is it the right --plant?")
        if np.isfinite(lo) and np.isfinite(hi):
            out = float(np.mean((e.q < lo) | (e.q > hi)))
            if out > MAX_OUTSIDE_SHARE:
                raise IdentificationError(
                    f"{e.source}: {100 * out:.0f} % of the positions (from {float(e.q.min()):.4g} "
                    f"to {float(e.q.max()):.4g}) are outside the {plant.type_name} plant's "
                    f"measurement range [{lo:g}, {hi:g}] {unit}; are they {hint}? is --q-column "
                    f"the position? is it the right --plant?")


def warnings_of(res: FitResult, model, est, states) -> list[str]:
    """The warnings of a fit; ``states`` are the fitted model's simulated (q, v) of each
    estimation record."""
    out = []
    if not res.converged:
        out.append(f"the fit did not converge: {res.message}")
    bad = [n for n, s in zip(res.free, res.se, strict=True) if not np.isfinite(s)]
    if bad:
        out.append(f"not identifiable from these data: {', '.join(bad)} (the Jacobian has "
                   f"rank {res.rank} of {res.n_unknowns}); their values are the start values "
                   f"moved arbitrarily")
    rel = res.half_width / np.maximum(np.abs(res.values), 1e-300)
    poor = [n for n, r, s in zip(res.free, rel, res.se, strict=True)
            if np.isfinite(s) and r > POOR_REL_WIDTH]
    if poor:
        out.append(f"poorly determined (95 % interval wider than the value): {', '.join(poor)}")
    at = [n for n, v, a, b in zip(res.free, res.values, res.lower, res.upper, strict=True)
          if min(v - a, b - v) <= 1e-6 * max(b - a, 1e-300)]
    if at:
        out.append(f"at a bound: {', '.join(at)} (widen --bounds or check the model)")
    for r in res.records + res.validation:
        w = r.whiteness
        if w["white"] is False:
            out.append(f"{r.source}: the residual is not white (Ljung-Box p = "
                       f"{w['p_value']:.2g} over {w['lags']} lags): the model does not explain "
                       f"the data's structure, and the intervals, which assume it does, are "
                       f"too narrow")
    out += _excitation_warnings(model, est, states)
    lo, hi = model.plant.q_range
    for e in est:
        if np.isfinite(lo) and np.isfinite(hi) and np.any((e.q < lo) | (e.q > hi)):
            n = int(np.sum((e.q < lo) | (e.q > hi)))
            out.append(f"{e.source}: {n} positions are outside the plant's measurement range "
                       f"[{lo:g}, {hi:g}]")
    for r in res.records + res.validation:
        if not r.fit_percent >= FIT_MIN_PERCENT:
            out.append(f"{r.source}: a failed fit: the model explains {r.fit_percent:.1f} % of "
                       f"the {r.role} record (below {FIT_MIN_PERCENT:g} %); check the plant "
                       f"type, the units and the records")
    return out


def check_input_varies(model, est) -> None:
    """Refuse records whose input never changes when, under that constant input, some
    free parameters act only together: their columns of the law's partial derivatives
    (:func:`~.equation_error.regressors` at the smoothed samples) are proportional, so no
    data of this kind can tell them apart (the PMA's K0 and K1 at one pressure)."""
    from .equation_error import derivatives, regressors

    u = np.concatenate([e.u for e in est])
    if np.ptp(u) > 0.0:
        return
    parts = [derivatives(e.q, e.T)[:2] for e in est]
    q = np.concatenate([p[0] for p in parts])
    v = np.concatenate([p[1] for p in parts])
    _, phi = regressors(model, q, v, u)
    norms = np.linalg.norm(phi, axis=0)
    live = np.flatnonzero(norms > 1e-12 * max(norms.max(), 1e-300))
    unit = phi[:, live] / norms[live]
    cos = np.abs(unit.T @ unit)
    pairs = [f"{model.free[live[i]]} and {model.free[live[j]]}" for i in range(len(live))
             for j in range(i + 1, len(live)) if cos[i, j] > PROPORTIONAL_COS]
    if pairs:
        raise IdentificationError(
            f"not excited: the input is constant (u = {float(u[0]):.6g} in every record), so "
            f"{', '.join(pairs)} act only together and cannot be told apart; vary the input "
            f"(proxsmc identify --design) or fit fewer parameters (--free, --fix)")


def _excitation_warnings(model, est, states) -> list[str]:
    out = []
    plant = model.plant
    u = np.concatenate([e.u for e in est])
    level = "pressure level" if plant.type_name == "pma" else "input level"
    if np.ptp(u) <= 1e-9 * max(1.0, np.max(np.abs(u))):
        out.append(f"the data never leave one {level} (u = {u[0]:.6g}): the fitted model "
                   f"is checked at that level only")
    if np.any(u < plant.u_min) or np.any(u > plant.u_max):
        out.append(f"the input leaves the plant's limits [{plant.u_min:.6g}, "
                   f"{plant.u_max:.6g}] (min {u.min():.6g}, max {u.max():.6g})")
    if _switches(plant):
        modes = _modes_visited(plant, states)
        if len(modes) < 2:
            what = "damping mode" if plant.type_name == "pma" else "mode"
            out.append(f"the data never leave one {what} (mode {modes.pop()}): the other "
                       f"mode's parameters are not determined")
    return out


def _modes_visited(plant, states) -> set:
    """Modes of the fitted model's simulated states, counting only samples clearly off the
    switching surface (|s| above 1e-6 of its largest value: not rounding at rest)."""
    from ..engine.plants import mode_of, plant_switch

    pp = plant.to_array()
    modes = set()
    for q, v in states:
        step = max(1, len(q) // 5000)
        if plant.compiled:
            sw = np.array([plant_switch(plant.ptype, a, b, pp) for a, b in
                           zip(q[::step], v[::step], strict=True)])
        else:
            sw = np.array([plant.switch(a, b) for a, b in zip(q[::step], v[::step],
                                                               strict=True)])
        big = np.abs(sw) > 1e-6 * max(np.max(np.abs(sw)), 1e-300)
        modes |= {int(mode_of(x)) for x in sw[big]}
    return modes or {1}


def _switches(plant) -> bool:
    from ..plants import PMA, UserPlant

    return isinstance(plant, PMA) or (isinstance(plant, UserPlant) and plant.switches)

