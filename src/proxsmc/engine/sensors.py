"""Velocity from position: the estimators of the measured velocity, each written once.

The measurement chain of :mod:`proxsmc.engine.lockstep` ends with
:func:`velocity_measure`, which turns the measured position ``qm`` (and the velocity
channel ``vm``) at sample ``k`` into the velocity the controller reads:

- ``VEL_TRUE``: ``vm`` itself (a velocity sensor);
- ``VEL_DIFF``: the backward difference ``(qm_k - qm_{k-1}) / T`` (today's behaviour, bit
  for bit: a NaN position gives a NaN velocity, refused by the controller's guard);
- ``VEL_FILTERED``: the backward difference through a Butterworth low-pass of order 1 or 2,
  discretized by the bilinear (Tustin) rule with the cutoff prewarped, so the discrete
  filter is -3 dB at exactly ``cutoff``;
- ``VEL_LEVANT``: Levant's robust exact differentiator (Automatica 34, 1998), first order,
  ``z0' = -lam1 L^(1/2) |z0 - q|^(1/2) sgn(z0 - q) + z1``, ``z1' = -lam0 L sgn(z0 - q)``,
  discretized by the implicit (backward) Euler rule with the set-valued sign solved in
  closed form (Acary & Brogliato 2010; applied to differentiators by Mojallizadeh,
  Brogliato & Acary 2021): no digital chattering, and once on the sliding set the
  estimate is the backward difference, exact for a quadratic position at t_k - T/2.

The filtered and Levant estimators are guarded: a non-finite position leaves their state
untouched and they output their last estimate; the next valid position is differenced
over the whole gap.  Their output is finite at every sample.

Sensor parameter vector ``sp``: filter coefficients (``SP_B0..SP_A2``, the recursion
``y_k = b0 d_k + b1 d_{k-1} + b2 d_{k-2} - a1 y_{k-1} - a2 y_{k-2}``) and the
differentiator's ``L``, ``lam0``, ``lam1``; state ``ss`` (``SS_*``).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit

VEL_TRUE, VEL_DIFF, VEL_FILTERED, VEL_LEVANT = range(4)

SP_B0, SP_B1, SP_B2, SP_A1, SP_A2, SP_L, SP_LAM0, SP_LAM1 = range(8)
N_SPARAM = 8
# state: last valid position, samples since it, past differences, past outputs, z0, z1
SS_QLAST, SS_GAP, SS_D1, SS_D2, SS_Y1, SS_Y2, SS_Z0, SS_Z1 = range(8)
N_SSTATE = 8
# Levant's gains for the first-order differentiator (Levant 1998, 2003: lam0 = 1.1,
# lam1 = 1.5 converge for any |q''| <= L)
LEVANT_LAM0 = 1.1
LEVANT_LAM1 = 1.5


def butterworth_tustin(order: int, cutoff: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the Butterworth low-pass of ``order`` (1 or 2), ``cutoff`` [Hz], by the
    bilinear rule prewarped at the cutoff (sample period ``T`` [s]); ``a[0] = 1``, unit
    gain at DC.  Needs ``0 < cutoff < 1 / (2 T)``."""
    w = math.tan(math.pi * cutoff * T)  # prewarped omega_c T / 2
    if order == 1:
        g = w / (1.0 + w)
        return np.array([g, g, 0.0]), np.array([1.0, (w - 1.0) / (w + 1.0), 0.0])
    if order == 2:
        r2 = math.sqrt(2.0)
        den = 1.0 + r2 * w + w * w
        g = w * w / den
        return (np.array([g, 2.0 * g, g]),
                np.array([1.0, 2.0 * (w * w - 1.0) / den, (1.0 - r2 * w + w * w) / den]))
    raise ValueError(f"order must be 1 or 2, got {order!r}")


def dc_group_delay(b, a) -> float:
    """Group delay at zero frequency [samples] of ``b(z^-1) / a(z^-1)``: the lag of the
    steady response to a ramp (``sum k b_k / sum b_k - sum k a_k / sum a_k``)."""
    k = np.arange(len(b))
    return float(np.dot(k, b) / np.sum(b) - np.dot(np.arange(len(a)), a) / np.sum(a))


def sensor_vector(mode: int, T: float, cutoff: float | None = None, order: int | None = None,
                  L: float | None = None) -> np.ndarray:
    """The parameter vector ``sp`` of a velocity estimator (unused entries 0)."""
    sp = np.zeros(N_SPARAM)
    if mode == VEL_FILTERED:
        b, a = butterworth_tustin(int(order), float(cutoff), float(T))
        sp[SP_B0:SP_B2 + 1] = b
        sp[SP_A1] = a[1]
        sp[SP_A2] = a[2]
    elif mode == VEL_LEVANT:
        sp[SP_L] = L
        sp[SP_LAM0] = LEVANT_LAM0
        sp[SP_LAM1] = LEVANT_LAM1
    return sp


def estimator_lag(mode: int, T: float, sp) -> float:
    """Low-frequency lag [s] of the estimate behind the true velocity: what a ramp in
    velocity (a quadratic position) sees in steady state."""
    if mode == VEL_TRUE:
        return 0.0
    if mode == VEL_FILTERED:
        b = [sp[SP_B0], sp[SP_B1], sp[SP_B2]]
        a = [1.0, sp[SP_A1], sp[SP_A2]]
        return T * (0.5 + dc_group_delay(b, a))
    return 0.5 * T  # the backward difference; Levant on its sliding set is the same


@jit(inline=True)
def velocity_reset(mode, q0, v0, sp, ss):
    """State at the first sample: at rest on ``q0`` moving at ``v0`` (0 if not finite)."""
    v = v0 if math.isfinite(v0) else 0.0
    ss[SS_QLAST] = q0 if (mode == VEL_DIFF or math.isfinite(q0)) else math.nan
    ss[SS_GAP] = 1.0
    ss[SS_D1] = v
    ss[SS_D2] = v
    ss[SS_Y1] = v
    ss[SS_Y2] = v
    ss[SS_Z0] = ss[SS_QLAST]
    ss[SS_Z1] = v


@jit(inline=True)
def filtered_update(d, sp, ss):
    """One sample of the low-pass on the difference ``d``; returns the new estimate."""
    y = (sp[SP_B0] * d + sp[SP_B1] * ss[SS_D1] + sp[SP_B2] * ss[SS_D2]
         - sp[SP_A1] * ss[SS_Y1] - sp[SP_A2] * ss[SS_Y2])
    ss[SS_D2] = ss[SS_D1]
    ss[SS_D1] = d
    ss[SS_Y2] = ss[SS_Y1]
    ss[SS_Y1] = y
    return y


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
def velocity_update(mode, qm, vm, T, sp, ss):
    """The velocity estimate at a sample after the first (see the module docstring)."""
    if mode == VEL_TRUE:
        return vm
    if mode == VEL_DIFF:
        v = (qm - ss[SS_QLAST]) / T
        ss[SS_QLAST] = qm
        return v
    last = ss[SS_Y1] if mode == VEL_FILTERED else ss[SS_Z1]
    if not math.isfinite(qm):
        ss[SS_GAP] += 1.0
        return last
    if math.isnan(ss[SS_QLAST]):  # the first valid position: nothing to difference yet
        ss[SS_QLAST] = qm
        ss[SS_Z0] = qm
        ss[SS_GAP] = 1.0
        return last
    h = ss[SS_GAP] * T
    if mode == VEL_FILTERED:
        v = filtered_update((qm - ss[SS_QLAST]) / h, sp, ss)
    else:
        v = levant_update(qm, h, sp, ss)
    ss[SS_QLAST] = qm
    ss[SS_GAP] = 1.0
    return v


@jit(inline=True)
def velocity_measure(k, mode, qm, vm, T, sp, ss):
    """The velocity the controller reads at sample ``k``: resets the estimator at k = 0
    (where the velocity channel ``vm`` is passed through, made finite for the filtered and
    Levant estimators), updates it afterwards."""
    if k == 0:
        velocity_reset(mode, qm, vm, sp, ss)
        if mode == VEL_FILTERED or mode == VEL_LEVANT:
            return ss[SS_Y1]
        return vm
    return velocity_update(mode, qm, vm, T, sp, ss)


@jit
def velocity_series(mode, q, v0, T, sp):
    """The estimates over a whole position series ``q`` (k = 0..n-1), starting at ``v0``
    (for tests, the C export's check and offline use)."""
    n = q.shape[0]
    out = np.empty(n)
    ss = np.zeros(N_SSTATE)
    for k in range(n):
        out[k] = velocity_measure(k, mode, q[k], v0 if k == 0 else math.nan, T, sp, ss)
    return out
