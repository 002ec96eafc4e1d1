"""What a user must be told about a fit: convergence, identifiability, residual
whiteness, and data that do not excite the plant (one input level, one damping mode,
inputs outside the limits)."""

from __future__ import annotations

import numpy as np

from .result import FitResult
from .stats import POOR_REL_WIDTH

__all__ = ["warnings_of"]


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
    return out


def _excitation_warnings(model, est, states) -> list[str]:
    out = []
    plant = model.plant
    u = np.concatenate([e.u for e in est])
    level = "pressure level" if plant.type_name == "pma" else "input level"
    if np.ptp(u) <= 1e-9 * max(1.0, np.max(np.abs(u))):
        out.append(f"the data never leave one {level} (u = {u[0]:.6g}): the input's "
                   f"effect cannot be told from the constant terms")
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
    from ..laws.plants import mode_of, plant_switch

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

