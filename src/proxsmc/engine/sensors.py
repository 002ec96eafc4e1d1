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
differentiator's ``L``, ``lam0``, ``lam1``; state ``ss`` (``SS_*``).  The guarded
estimators' own steps live with their descriptors (:mod:`proxsmc.sensors.filtered`,
:mod:`proxsmc.sensors.levant`), reached through :func:`velocity_step`.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import bind, dispatch, jit

VEL_TRUE, VEL_DIFF, VEL_FILTERED, VEL_LEVANT = range(4)

SP_B0, SP_B1, SP_B2, SP_A1, SP_A2, SP_L, SP_LAM0, SP_LAM1 = range(8)
N_SPARAM = 8
# state: last valid position, samples since it, past differences, past outputs, z0, z1
SS_QLAST, SS_GAP, SS_D1, SS_D2, SS_Y1, SS_Y2, SS_Z0, SS_Z1 = range(8)
N_SSTATE = 8

STEP_ARGS = "qm, qlast, h, sp, ss"  # a guarded estimator's step (filtered, levant)
# filled from the velocity estimators' descriptors by install_velocity_estimators
velocity_step = dispatch(globals(), "velocity_step", "mode, " + STEP_ARGS, {}, "math.nan",
                         "One step of the guarded velocity estimator ``mode`` to the valid "
                         "position ``qm`` from ``qlast``, ``h`` [s] before: the new estimate.",
                         inline="always")


def install_velocity_estimators(estimators) -> None:
    """Build :func:`velocity_step` from the velocity estimators' descriptors: ``(code,
    step)`` each (``step`` None: a mode :func:`velocity_update` handles itself, the velocity
    channel or the plain difference; :mod:`proxsmc.sensors`)."""
    ns = globals()
    velocity_step.set_cases({code: f"{bind(ns, fn, 'vel', code)}({STEP_ARGS})"
                             for code, fn in estimators if fn is not None})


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
    v = velocity_step(mode, qm, ss[SS_QLAST], ss[SS_GAP] * T, sp, ss)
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
