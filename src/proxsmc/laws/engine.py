"""The sampled-data closed loop, one run or many, with metrics accumulated online.

``run_one`` is the whole simulation of one run: measure at t_k, compute u_k,
saturate, hold it over [t_k, t_{k+1}] while the plant integrates.  The
metrics are accumulated in the loop (one definition, used by the scalar and
batch paths).  ``run_batch`` runs many of them side by side on all cores.
"""

from __future__ import annotations

import math

import numpy as np
import numba

from .._jit import DISABLED, jit
from .controllers import (N_SIG, N_STATE, SIG_COUPLING, SIG_BCLAMP, SIGNALS, controller_reset,
                          controller_step)
from .disturbance import disturbance
from .integrate import hold_interval

BASE_COLUMNS = ("t", "q", "qdot", "u", "qd", "qd_dot", "qd_ddot", "e", "d", "q_meas",
                "qdot_meas")
COLUMNS = BASE_COLUMNS + SIGNALS
N_COL = len(COLUMNS)
N_BASE = len(BASE_COLUMNS)

METRICS = ("rmse", "max_abs_error", "iae", "tv_u_per_s", "saturated_fraction", "overshoot",
           "settling_time", "peak_coupling", "max_abs_u", "b_clamped_fraction",
           "integrator_failures", "diverged")
(M_RMSE, M_MAXE, M_IAE, M_TV, M_SATF, M_OVER, M_SETTLE, M_PEAKC, M_MAXU, M_BCLF, M_FAIL,
 M_DIV) = range(len(METRICS))
N_MET = len(METRICS)

# metric parameters: step target, step size (target - q0), settling band (fraction of |step|)
MP_TARGET, MP_DELTA, MP_BAND = range(3)

VEL_TRUE, VEL_DIFF = 0, 1


@jit
def run_one(ptype, pp, mtype, mp, ctype, cp, dp, ref, q0, v0, T, N, nsub, vel_mode, noise,
            u_min, u_max, met_par, traj, met):
    """Simulate k = 0..N; write the trajectory (if traj has N+1 rows) and the metrics."""
    record = traj.shape[0] == N + 1
    has_noise = noise.shape[1] == N + 1
    s = np.zeros(N_STATE)
    sig = np.empty(N_SIG)
    q = q0
    v = v0
    qm_prev = 0.0
    sse = 0.0
    maxe = 0.0
    iae = 0.0
    tv = 0.0
    nsat = 0
    nbcl = 0
    peakc = 0.0
    maxu = 0.0
    u_prev = 0.0
    target = met_par[MP_TARGET]
    delta = met_par[MP_DELTA]
    band = met_par[MP_BAND] * abs(delta)
    is_step = not math.isnan(target) and delta != 0.0
    sdir = 1.0 if delta > 0.0 else -1.0
    over = 0.0
    last_out = -1
    fails = 0
    diverged = 0.0
    nk = 0
    for k in range(N + 1):
        t = k * T
        qm = q
        vm = v
        if has_noise:
            qm += noise[0, k]
            vm += noise[1, k]
        if vel_mode == VEL_DIFF and k > 0:
            vm = (qm - qm_prev) / T
        qm_prev = qm
        qd = ref[0, k]
        qd_d = ref[1, k]
        qd_dd = ref[2, k]
        if k == 0:
            controller_reset(ctype, qm, vm, cp, s)
        uc = controller_step(ctype, t, qm, vm, qd, qd_d, qd_dd, mtype, mp, cp, s, sig)
        u = min(max(uc, u_min), u_max)  # actuator saturation
        if u <= u_min or u >= u_max:
            nsat += 1
        e = qd - q
        nk += 1
        sse += e * e
        maxe = max(maxe, abs(e))
        iae += abs(e) * T
        if k > 0:
            tv += abs(u - u_prev)
        u_prev = u
        maxu = max(maxu, abs(u))
        c = sig[SIG_COUPLING]
        if not math.isnan(c):
            peakc = max(peakc, abs(c))
        if sig[SIG_BCLAMP] == 1.0:
            nbcl += 1
        if is_step:
            over = max(over, sdir * (q - target))
            if abs(q - target) > band:
                last_out = k
        if record:
            row = traj[k]
            row[0] = t
            row[1] = q
            row[2] = v
            row[3] = u
            row[4] = qd
            row[5] = qd_d
            row[6] = qd_dd
            row[7] = e
            row[8] = disturbance(t, dp)
            row[9] = qm
            row[10] = vm
            for i in range(N_SIG):
                row[N_BASE + i] = sig[i]
        if k < N:
            q, v, ok = hold_interval(ptype, pp, q, v, t, T, nsub, u, dp)
            if not ok:
                fails += 1
            if not (math.isfinite(q) and math.isfinite(v)):
                diverged = 1.0
                if record:
                    for j in range(k + 1, N + 1):
                        for i in range(traj.shape[1]):
                            traj[j, i] = math.nan
                break
    met[M_RMSE] = math.sqrt(sse / nk)
    met[M_MAXE] = maxe
    met[M_IAE] = iae
    met[M_TV] = tv / (N * T)
    met[M_SATF] = nsat / nk
    if is_step:
        met[M_OVER] = max(over, 0.0) / abs(delta)
        met[M_SETTLE] = (last_out + 1) * T if last_out < N else math.nan
    else:
        met[M_OVER] = math.nan
        met[M_SETTLE] = math.nan
    met[M_PEAKC] = peakc
    met[M_MAXU] = maxu
    met[M_BCLF] = nbcl / nk
    met[M_FAIL] = fails
    met[M_DIV] = diverged
    if diverged == 1.0:
        for i in (M_RMSE, M_MAXE, M_IAE, M_TV):
            met[i] = math.inf
        met[M_OVER] = math.nan
        met[M_SETTLE] = math.nan


def _run_batch(ptype, pp, mtype, mp, ctype, cp, dp, ref, x0, T, N, nsub, vel_mode, noise,
               ulim, met_par, traj, met):
    """Run B scenarios (rows of the parameter arrays) in parallel; see run_one.

    ``ref`` and ``noise`` may have a leading size of 1 (shared by every run);
    ``traj`` has a leading size of B to record trajectories, 0 otherwise.
    """
    B = pp.shape[0]
    record = traj.shape[0] == B
    for i in numba.prange(B):
        r = ref[0] if ref.shape[0] == 1 else ref[i]
        nz = noise[0] if noise.shape[0] == 1 else noise[i]
        tr = traj[i] if record else np.empty((0, N_COL))
        run_one(ptype, pp[i], mtype, mp[i], ctype, cp[i], dp[i], r, x0[i, 0], x0[i, 1], T, N,
                nsub[i], vel_mode, nz, ulim[i, 0], ulim[i, 1], met_par[i], tr, met[i])


run_batch = jit(_run_batch, parallel=True)
