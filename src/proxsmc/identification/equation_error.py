"""Equation-error first estimate, where the plant is linear in its free parameters.

With velocity and acceleration from a Savitzky-Golay differentiator of the
measured position, ``q'' = f + b u`` becomes a linear regression in the free
parameters whenever ``f + b u`` is affine in them (the PMA given its mass:
``M (q'' + g) = F0 + F1 u - (B0 + B1 u) q' - (K0 + K1 u) q`` in each damping
mode).  The regressors are the partial derivatives of the plant's own law
(finite differences of :meth:`Model.accel`, exact for an affine law), so no
equation is restated; affinity is checked at random parameters, and a plant
that is not affine in its free parameters gets no equation-error estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from .model import Model

__all__ = ["EquationError", "equation_error", "derivatives"]

WINDOW_S = 0.015  # differentiator window [s]
JUMP_FRACTION = 0.02  # input changes above this share of its range are steps


@dataclass
class EquationError:
    """The estimate (``theta``, None when not used) and why it was not used."""

    theta: np.ndarray | None
    reason: str = ""
    samples: int = 0


def derivatives(q: np.ndarray, T: float, window_s: float = WINDOW_S):
    """Smoothed (q, q', q'') by a cubic Savitzky-Golay filter over ``window_s`` seconds."""
    w = max(7, int(round(window_s / T)) | 1)  # odd
    w = min(w, len(q) if len(q) % 2 else len(q) - 1)
    qs = savgol_filter(q, w, 3, deriv=0)
    v = savgol_filter(q, w, 3, deriv=1, delta=T)
    a = savgol_filter(q, w, 3, deriv=2, delta=T)
    return qs, v, a, w


def _samples(experiments, window_s):
    """The regression samples: away from the record's ends and from input steps (where
    the smoothed acceleration blurs a jump)."""
    cols = {"q": [], "v": [], "u": [], "a": []}
    for e in experiments:
        qs, v, a, w = derivatives(e.q, e.T, window_s)
        keep = np.ones(len(e), dtype=bool)
        keep[: w // 2 + 1] = False
        keep[-(w // 2 + 1):] = False
        span = np.ptp(e.u)
        if span > 0:
            jumps = np.flatnonzero(np.abs(np.diff(e.u)) > JUMP_FRACTION * span)
            for j in jumps:
                keep[max(j - w // 2 - 1, 0): j + w // 2 + 2] = False
        for name, x in (("q", qs), ("v", v), ("u", e.u), ("a", a)):
            cols[name].append(x[keep])
    return {k: np.concatenate(v) for k, v in cols.items()}


def equation_error(model: Model, experiments, window_s: float = WINDOW_S,
                   seed: int = 0) -> EquationError:
    """Least-squares fit of ``q''`` to the plant law, linear in the free parameters."""
    d = _samples(experiments, window_s)
    n = len(d["q"])
    p = len(model.free)
    if n < 4 * p:
        return EquationError(None, f"too few samples away from input steps ({n})")
    th0 = model.theta0
    scale = np.where(np.abs(th0) > 0, np.abs(th0), 1.0)
    a0 = model.accel(th0, d["q"], d["v"], d["u"])
    phi = np.empty((n, p))
    for i in range(p):
        th = th0.copy()
        th[i] += 0.1 * scale[i]
        phi[:, i] = (model.accel(th, d["q"], d["v"], d["u"]) - a0) / (0.1 * scale[i])
    bad = _nonlinear(model, d, th0, scale, a0, phi, seed)
    if bad:
        return EquationError(None, f"the plant law is not linear in {', '.join(bad)}")
    cols = phi * scale
    norms = np.linalg.norm(cols, axis=0)
    used = norms > 1e-12 * max(norms.max(), 1e-300)
    dz = np.zeros(p)
    sol, *_ = np.linalg.lstsq(cols[:, used] / norms[used], d["a"] - a0, rcond=1e-10)
    dz[used] = sol / norms[used]
    return EquationError(th0 + dz * scale, "", n)


def _nonlinear(model, d, th0, scale, a0, phi, seed) -> list[str]:
    """Free parameters in which the law is not affine (checked one at a time, then all
    together at random points)."""
    rng = np.random.default_rng(seed)
    bad = []
    ref = np.max(np.abs(phi * scale), axis=0) + 1e-300
    for i, name in enumerate(model.free):
        th = th0.copy()
        th[i] -= 0.3 * scale[i]
        err = model.accel(th, d["q"], d["v"], d["u"]) - (a0 - phi[:, i] * 0.3 * scale[i])
        if np.max(np.abs(err)) > 1e-6 * ref[i] * 0.3:
            bad.append(name)
    if not bad:
        for _ in range(2):
            dth = rng.uniform(-0.3, 0.3, len(th0)) * scale
            err = model.accel(th0 + dth, d["q"], d["v"], d["u"]) - (a0 + phi @ dth)
            if np.max(np.abs(err)) > 1e-6 * np.max(np.abs(phi @ dth) + 1e-300):
                bad.append("the free parameters jointly")
                break
    return bad
