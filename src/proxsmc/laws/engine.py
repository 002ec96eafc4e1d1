"""The metrics and fault layouts of the closed loop, and the previous, generic engine.

The loop every run goes through is :mod:`proxsmc.laws.lockstep` (specialized per kernel
key).  ``run_one`` / ``run_batch`` below are the previous engine (Radau only, dispatch on
the types at run time), kept for old-versus-new comparisons in ``benchmarks/``.

``run_one`` is the whole simulation of one run: measure at t_k, compute u_k,
saturate, hold it over [t_k, t_{k+1}] while the plant integrates.  The
metrics are accumulated in the loop (one definition, used by the scalar and
batch paths).  ``run_batch`` runs many of them side by side on all cores.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .._jit import jit
from .controllers import (
    N_SIG,
    N_STATE,
    SIG_BCLAMP,
    SIG_COUPLING,
    SIG_INVALID,
    SIGNALS,
    controller_reset,
    controller_step,
)
from .disturbance import disturbance
from .integrate import hold_interval_lag
from .sensors import (  # noqa: F401  (the velocity modes, re-exported for the callers)
    N_SPARAM,
    N_SSTATE,
    VEL_DIFF,
    VEL_FILTERED,
    VEL_LEVANT,
    VEL_TRUE,
    velocity_measure,
)

# u: the input sent to the actuator (saturated, rate limited) and held over the interval;
# u_plant: the input the plant sees at t_k (differs from u behind a valve lag);
# faults: bit mask of the faults active at t_k (see FAULT_BITS)
BASE_COLUMNS = ("t", "q", "qdot", "u", "qd", "qd_dot", "qd_ddot", "e", "d", "q_meas",
                "qdot_meas", "u_plant", "faults")
COLUMNS = BASE_COLUMNS + SIGNALS
N_COL = len(COLUMNS)
N_BASE = len(BASE_COLUMNS)

METRICS = ("rmse", "max_abs_error", "iae", "tv_u_per_s", "saturated_fraction", "overshoot",
           "settling_time", "peak_coupling", "max_abs_u", "b_clamped_fraction",
           "invalid_samples", "integrator_failures", "diverged")
(M_RMSE, M_MAXE, M_IAE, M_TV, M_SATF, M_OVER, M_SETTLE, M_PEAKC, M_MAXU, M_BCLF, M_INV, M_FAIL,
 M_DIV) = range(len(METRICS))
N_MET = len(METRICS)

# Fault vector: one (start, duration) window per fault kind, then the kinds' parameters.
# Noise bursts, spikes and dropouts are drawn beforehand into the noise array (additive,
# NaN for a dropout); their windows are here for the log only.
FAULT_KINDS = ("noise_burst", "spikes", "dropout", "stuck", "delay", "quantization",
               "rate_limit", "valve", "load_change")
FAULT_BITS = {name: 1 << i for i, name in enumerate(FAULT_KINDS)}
(F_BURST, F_SPIKE, F_DROP, F_STUCK, F_DELAY, F_QUANT, F_RATE, F_VALVE, F_LOAD) = range(9)
N_FKIND = len(FAULT_KINDS)
FP_DELAY_N = 2 * N_FKIND  # delay in samples
FP_QUANT_STEP = FP_DELAY_N + 1  # quantization step of the position measurement
FP_RATE = FP_DELAY_N + 2  # actuator rate limit, u-unit/s
FP_VALVE_TAU = FP_DELAY_N + 3  # valve time constant, s
N_FPARAM = FP_DELAY_N + 4
MAX_DELAY = 10000


def no_faults() -> np.ndarray:
    """A fault vector with every window empty."""
    fp = np.zeros(N_FPARAM)
    fp[0:2 * N_FKIND:2] = np.inf
    return fp


@jit(inline=True)
def fault_on(fp, kind, t, T):
    """Sample time t inside the window [start, start + duration) (to 1e-9 T: float sums)."""
    t0 = fp[2 * kind]
    tol = 1e-9 * T
    return t >= t0 - tol and t < t0 + fp[2 * kind + 1] - tol

# metric parameters: step target, step size (target - q0), settling band (fraction of |step|)
MP_TARGET, MP_DELTA, MP_BAND = range(3)



# metric accumulator layout (running sums of run_one, also used by the Gym environment)
(A_SSE, A_MAXE, A_IAE, A_TV, A_NSAT, A_NBCL, A_NINV, A_PEAKC, A_MAXU, A_UPREV, A_OVER,
 A_LASTOUT, A_NK) = range(13)
N_ACC = 13


@jit
def metrics_start(acc):
    for i in range(N_ACC):
        acc[i] = 0.0
    acc[A_PEAKC] = math.nan  # stays NaN for laws without a coupling (smc, smc-bl, pid)
    acc[A_LASTOUT] = -1.0


@jit(inline=True)
def metrics_add(acc, k, q, qd, u, sig, u_min, u_max, T, met_par):
    """Account sample k: true position q, reference qd, applied input u, signals sig."""
    e = qd - q
    acc[A_NK] += 1.0
    acc[A_SSE] += e * e
    acc[A_MAXE] = max(acc[A_MAXE], abs(e))
    acc[A_IAE] += abs(e) * T
    if k > 0:
        acc[A_TV] += abs(u - acc[A_UPREV])
    acc[A_UPREV] = u
    acc[A_MAXU] = max(acc[A_MAXU], abs(u))
    if u <= u_min or u >= u_max:
        acc[A_NSAT] += 1.0
    c = sig[SIG_COUPLING]
    if not math.isnan(c):
        acc[A_PEAKC] = abs(c) if math.isnan(acc[A_PEAKC]) else max(acc[A_PEAKC], abs(c))
    if sig[SIG_BCLAMP] == 1.0:
        acc[A_NBCL] += 1.0
    if sig[SIG_INVALID] == 1.0:
        acc[A_NINV] += 1.0
    target = met_par[MP_TARGET]
    delta = met_par[MP_DELTA]
    if not math.isnan(target) and delta != 0.0:
        sdir = 1.0 if delta > 0.0 else -1.0
        acc[A_OVER] = max(acc[A_OVER], sdir * (q - target))
        if abs(q - target) > met_par[MP_BAND] * abs(delta):
            acc[A_LASTOUT] = k


@jit
def metrics_finish(acc, N, T, met_par, fails, diverged, met):
    """The metrics of :data:`METRICS` from the accumulator (N + 1 samples of period T)."""
    nk = acc[A_NK]
    met[M_RMSE] = math.sqrt(acc[A_SSE] / nk)
    met[M_MAXE] = acc[A_MAXE]
    met[M_IAE] = acc[A_IAE]
    met[M_TV] = acc[A_TV] / (N * T)
    met[M_SATF] = acc[A_NSAT] / nk
    target = met_par[MP_TARGET]
    delta = met_par[MP_DELTA]
    if not math.isnan(target) and delta != 0.0:
        met[M_OVER] = max(acc[A_OVER], 0.0) / abs(delta)
        last_out = int(acc[A_LASTOUT])
        met[M_SETTLE] = (last_out + 1) * T if last_out < N else math.nan
    else:
        met[M_OVER] = math.nan
        met[M_SETTLE] = math.nan
    met[M_PEAKC] = acc[A_PEAKC]
    met[M_MAXU] = acc[A_MAXU]
    met[M_BCLF] = acc[A_NBCL] / nk
    met[M_INV] = acc[A_NINV]
    met[M_FAIL] = fails
    met[M_DIV] = diverged
    if diverged == 1.0:
        for i in (M_RMSE, M_MAXE, M_IAE, M_TV):
            met[i] = math.inf
        met[M_OVER] = math.nan
        met[M_SETTLE] = math.nan


@jit
def trajectory_metrics(q, qd, u, sig, T, u_min, u_max, met_par, met):
    """The metrics of a recorded run (arrays over k = 0..N, ``sig`` of shape (N+1, N_SIG)),
    accumulated exactly as :func:`run_one` does (no integrator failures, not diverged)."""
    acc = np.empty(N_ACC)
    metrics_start(acc)
    N = q.shape[0] - 1
    for k in range(N + 1):
        metrics_add(acc, k, q[k], qd[k], u[k], sig[k], u_min, u_max, T, met_par)
    metrics_finish(acc, N, T, met_par, 0, 0.0, met)


@jit
def run_one(ptype, pp, mtype, mp, ctype, cp, dp, ref, q0, v0, T, N, nsub, vel_mode, sp, noise,
            u_min, u_max, met_par, fp, pp_load, traj, met):
    """Simulate k = 0..N; write the trajectory (if traj has N+1 rows) and the metrics.

    Measurement chain at t_k: true state + noise (incl. bursts, spikes, NaN dropouts) ->
    quantization -> stuck sensor -> delay -> velocity (:func:`.sensors.velocity_measure`:
    true, backward difference, filtered difference or Levant's differentiator, parameter
    vector ``sp``).
    Actuator chain: controller output -> saturation [u_min, u_max] -> rate limit -> held over
    the interval, reaching the plant through the valve lag if active. During a load change
    the plant's parameters are ``pp_load``.
    """
    record = traj.shape[0] == N + 1
    has_noise = noise.shape[1] == N + 1
    s = np.zeros(N_STATE)
    sig = np.empty(N_SIG)
    ndelay = int(fp[FP_DELAY_N])
    nbuf = min(max(ndelay, 0), MAX_DELAY) + 1
    buf_q = np.zeros(nbuf)
    buf_v = np.zeros(nbuf)
    q = q0
    v = v0
    ss = np.zeros(N_SSTATE)
    stuck_q = math.nan
    stuck_v = math.nan
    u_valve = math.nan
    acc = np.empty(N_ACC)
    metrics_start(acc)
    u_prev = 0.0
    fails = 0
    diverged = 0.0
    for k in range(N + 1):
        t = k * T
        mask = 0
        for kind in range(N_FKIND):
            if fault_on(fp, kind, t, T):
                mask |= 1 << kind
        # -- measurement chain
        qm = q
        vm = v
        if has_noise:
            qm += noise[0, k]
            vm += noise[1, k]
        if mask & (1 << F_QUANT) and fp[FP_QUANT_STEP] > 0.0 and math.isfinite(qm):
            qm = fp[FP_QUANT_STEP] * math.floor(qm / fp[FP_QUANT_STEP] + 0.5)
        if mask & (1 << F_STUCK):
            if math.isnan(stuck_q):
                stuck_q = qm
                stuck_v = vm
            qm = stuck_q
            vm = stuck_v
        else:
            stuck_q = math.nan
        slot = k % nbuf
        buf_q[slot] = qm
        buf_v[slot] = vm
        if mask & (1 << F_DELAY) and nbuf > 1:
            old = (k - (nbuf - 1)) % nbuf
            if k >= nbuf - 1:
                qm = buf_q[old]
                vm = buf_v[old]
            else:
                qm = buf_q[0]
                vm = buf_v[0]
        vm = velocity_measure(k, vel_mode, qm, vm, T, sp, ss)
        qd = ref[0, k]
        qd_d = ref[1, k]
        qd_dd = ref[2, k]
        if k == 0:
            controller_reset(ctype, qm, vm, cp, s)
        # -- controller and actuator chain
        uc = controller_step(ctype, t, qm, vm, qd, qd_d, qd_dd, mtype, mp, cp, s, sig)
        u = min(max(uc, u_min), u_max)
        if k > 0 and mask & (1 << F_RATE):
            du = fp[FP_RATE] * T
            u = min(max(u, u_prev - du), u_prev + du)
        if math.isnan(u_valve) or not mask & (1 << F_VALVE):
            u_valve = u
        u_prev = u
        metrics_add(acc, k, q, qd, u, sig, u_min, u_max, T, met_par)
        e = qd - q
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
            row[11] = u_valve
            row[12] = mask
            for i in range(N_SIG):
                row[N_BASE + i] = sig[i]
        if k < N:
            ppk = pp_load if mask & (1 << F_LOAD) else pp
            tau = fp[FP_VALVE_TAU] if mask & (1 << F_VALVE) else 0.0
            q, v, ok = hold_interval_lag(ptype, ppk, q, v, t, T, nsub, u, u_valve, tau, dp)
            if tau > 0.0:
                u_valve = u + (u_valve - u) * math.exp(-T / tau)
            if not ok:
                fails += 1
            if not (math.isfinite(q) and math.isfinite(v)):
                diverged = 1.0
                if record:
                    for j in range(k + 1, N + 1):
                        for i in range(traj.shape[1]):
                            traj[j, i] = math.nan
                break
    metrics_finish(acc, N, T, met_par, fails, diverged, met)


def _run_batch(ptype, pp, mtype, mp, ctype, cp, dp, ref, x0, T, N, nsub, vel_mode, sp, noise,
               ulim, met_par, fp, pp_load, traj, met):
    """Run B scenarios (rows of the parameter arrays) in parallel; see run_one.

    ``sp`` is (B, N_SPARAM); ``ref``, ``noise``, ``fp`` and ``pp_load`` may have a leading
    size of 1 (shared by every run); ``traj`` has a leading size of B to record
    trajectories, 0 otherwise.
    """
    B = pp.shape[0]
    record = traj.shape[0] == B
    for i in numba.prange(B):
        r = ref[0] if ref.shape[0] == 1 else ref[i]
        nz = noise[0] if noise.shape[0] == 1 else noise[i]
        f = fp[0] if fp.shape[0] == 1 else fp[i]
        pl = pp_load[0] if pp_load.shape[0] == 1 else pp_load[i]
        tr = traj[i] if record else np.empty((0, N_COL))
        run_one(ptype, pp[i], mtype, mp[i], ctype, cp[i], dp[i], r, x0[i, 0], x0[i, 1], T, N,
                nsub[i], vel_mode, sp[i], nz, ulim[i, 0], ulim[i, 1], met_par[i], f, pl, tr,
                met[i])


run_batch = jit(_run_batch, parallel=True)
