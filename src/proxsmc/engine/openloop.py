"""Open-loop simulation: a plant under a sampled input, each sample held over its period.

The plant equations and the integrator are those of the closed loop
(:func:`proxsmc.engine.integrate.hold_interval`); nothing is restated here.  Used
by ``proxsmc simulate`` for scenarios with an ``[input]`` table and by the
output-error fit of :mod:`proxsmc.identification` (one run, or many parameter
vectors side by side for a finite-difference Jacobian).

An optional first-order valve lag (time constant ``tau``) between the held
command and the plant is integrated exactly for the lagged input and applied
through ``nlag`` zero-order holds per sample, each holding the mean of the
lagged input over its part of the period (a data-generation device: it lets
a test produce data from a plant that the fitted model lacks).
"""

from __future__ import annotations

import math

import numba

from .._jit import jit
from .integrate import accel, hold_interval
from .plants import mode_of, plant_switch


@jit
def open_loop(ptype, pp, q0, v0, T, nsub, u, tau, nlag, dp, q_out, v_out):
    """Simulate ``len(u)`` periods from ``(q0, v0)`` at t = 0; ``q_out``, ``v_out`` (length
    ``len(u) + 1``) receive the state at every sample. Returns the number of periods in
    which the integrator did not converge (-1 if the state became non-finite: the rest
    of the outputs are NaN)."""
    n = u.shape[0]
    q, v = q0, v0
    q_out[0] = q
    v_out[0] = v
    fails = 0
    up = u[0]  # lagged input (valve): starts at the first command
    for k in range(n):
        t = k * T
        if tau > 0.0:
            h = T / nlag
            e = math.exp(-h / tau)
            for j in range(nlag):
                mean = u[k] + (up - u[k]) * tau / h * (1.0 - e)  # exact mean over the part
                q, v, ok = hold_interval(ptype, pp, q, v, t + j * h, h, nsub, mean, dp)
                up = u[k] + (up - u[k]) * e
                if not ok:
                    fails += 1
        else:
            q, v, ok = hold_interval(ptype, pp, q, v, t, T, nsub, u[k], dp)
            if not ok:
                fails += 1
        if not (math.isfinite(q) and math.isfinite(v)):
            for j in range(k + 1, n + 1):
                q_out[j] = math.nan
                v_out[j] = math.nan
            return -1
        q_out[k + 1] = q
        v_out[k + 1] = v
    return fails


@jit(parallel=True)
def open_loop_batch(ptype, P, X0, T, nsub, u, dp, Q_out, V_out, fails):
    """``open_loop`` (no lag) for each row of parameters ``P`` and initial states ``X0``
    (rows ``(q0, v0)``), the rows side by side on all cores; states into the rows of
    ``Q_out`` and ``V_out``, failure counts into ``fails``."""
    for i in numba.prange(P.shape[0]):
        fails[i] = open_loop(ptype, P[i], X0[i, 0], X0[i, 1], T, nsub, u, 0.0, 1, dp,
                             Q_out[i], V_out[i])


@jit
def accel_samples(ptype, pp, q, v, u, dp, out):
    """Eq. (1), ``q'' = f + b u``, at each sample ``(q[k], v[k], u[k])`` (t = 0), in the mode
    the plant's switching function selects there (the equation-error regressor)."""
    for k in range(q.shape[0]):
        mode = mode_of(plant_switch(ptype, q[k], v[k], pp))
        out[k] = accel(ptype, pp, q[k], v[k], 0.0, mode, u[k], dp)
