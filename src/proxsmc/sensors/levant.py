"""Levant's robust exact differentiator (Automatica 34, 1998), first order, implicit Euler
with the set-valued sign in closed form: its descriptor and its compiled step."""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit
from ..engine import sensors as S
from ..engine.sensors import SP_L, SP_LAM0, SP_LAM1, SS_Z0, SS_Z1
from .base import VelocityEstimator

# Levant's gains for the first-order differentiator (Levant 1998, 2003: lam0 = 1.1,
# lam1 = 1.5 converge for any |q''| <= L)
LEVANT_LAM0 = 1.1
LEVANT_LAM1 = 1.5


@jit(inline=True)
def levant_update(q, h, sp, ss):
    """One implicit-Euler step of Levant's differentiator over ``h`` [s] to the position
    ``q``: solves ``e = r - a |e|^(1/2) sgn(e) - c Sgn(e)``, ``e = z0_new - q``, exactly;
    returns the new derivative estimate ``z1``."""
    L = sp[SP_L]
    a = h * sp[SP_LAM1] * math.sqrt(L)
    c = h * h * sp[SP_LAM0] * L
    r = ss[SS_Z0] + h * ss[SS_Z1] - q
    if abs(r) <= c:
        e = 0.0
        s = r / c
    else:
        m = abs(r) - c
        x = 2.0 * m / (a + math.sqrt(a * a + 4.0 * m))  # the root of x^2 + a x = m
        s = 1.0 if r > 0.0 else -1.0
        e = s * x * x
    ss[SS_Z0] = q + e
    ss[SS_Z1] = ss[SS_Z1] - h * sp[SP_LAM0] * L * s
    return ss[SS_Z1]


@jit(inline=True)
def levant_step(qm, qlast, h, sp, ss):
    """:func:`levant_update` to ``qm`` over ``h`` (the step of the table)."""
    return levant_update(qm, h, sp, ss)


class Levant(VelocityEstimator):
    """Levant's robust exact differentiator, implicit Euler."""

    name = "levant"
    code = S.VEL_LEVANT
    step = levant_step
    keys = ("L",)
    required = {"L": "a bound of |q''| [q-unit/s^2] (the differentiator's Lipschitz "
                     "constant)"}

    @classmethod
    def vector(cls, sensor, T: float) -> np.ndarray:
        sp = np.zeros(S.N_SPARAM)
        sp[S.SP_L] = sensor.L
        sp[S.SP_LAM0] = LEVANT_LAM0
        sp[S.SP_LAM1] = LEVANT_LAM1
        return sp

    @classmethod
    def describe(cls, sensor) -> str:
        return f" (L = {sensor.L:g})"
