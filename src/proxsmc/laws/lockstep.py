"""The closed loop of many runs stepped in lockstep: the one simulation loop of proxsmc.

This module is a *template*: the constants of the specialization block below (plant,
model, law and disturbance types, integrator, velocity measurement, whether sensor noise
and faults are present) are module globals, which numba compiles as constants.
:mod:`proxsmc.laws.specialize` writes a copy of this file with the block set for one
kernel key into the cache folder and imports it, so each specialization is compiled once
(lazily, when a run needs it) and cached on disk; the dispatch on the types folds away and
the fault, noise and valve-lag code of a run without them is compiled out (``if FAULTS:``
on a constant), not branched around.  The laws themselves are not copied: the loop calls
the functions of :mod:`proxsmc.laws` (plant, controller, integrator, metrics).

Layout: the runs of a call are lanes ``j = 0..B-1``; the plant state is held as structure
of arrays (``q[j]``, ``v[j]``, the plant parameters as columns ``P[:, j]``), and every
sample does (A) the measurement, controller, actuator and metrics of each lane, then (B)
the plant over the sample period.  Without faults, an RK4 run's plant update is the
innermost loop over lanes, straight-line code with the damping mode selected by
arithmetic, so LLVM vectorizes it; the rare substeps across a mode switch are redone
after it, lane by lane, by the switch-locating :func:`proxsmc.laws.integrate.advance`.
A Radau (stiff) or faulty run integrates lane by lane.  No allocation or random draw
happens inside the time loop (noise is drawn beforehand), and every step is a pure
per-lane function of its inputs, so a GPU backend (one thread per lane) can reuse the
same laws.  A lane's result does not depend on the other lanes: one run simulated alone
(``B = 1``, :func:`proxsmc.simulate`) equals its row in a sweep bit for bit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from proxsmc._jit import jit
from proxsmc.laws.controllers import (
    N_SIG,
    N_STATE,
    controller_reset,
    controller_reset_inline,
    controller_step,
    controller_step_inline,
)
from proxsmc.laws.disturbance import D_A1, D_A2, disturbance_at, sine_phase, sine_value
from proxsmc.laws.disturbance import NONE as D_NONE
from proxsmc.laws.disturbance import SINE as D_SINE
from proxsmc.laws.engine import (
    F_DELAY,
    F_LOAD,
    F_QUANT,
    F_RATE,
    F_STUCK,
    F_VALVE,
    FP_DELAY_N,
    FP_QUANT_STEP,
    FP_RATE,
    FP_VALVE_TAU,
    MAX_DELAY,
    N_ACC,
    N_BASE,
    N_FKIND,
    fault_on,
    metrics_add,
    metrics_finish,
    metrics_start,
)
from proxsmc.laws.integrate import NO_JAC, RK4, advance, hold, rk4_core
from proxsmc.laws.plants import PMA, mode_of, plant_has_modes, plant_switch
from proxsmc.laws.sensors import N_SSTATE, VEL_TRUE, velocity_measure

# --- specialization (set per kernel by proxsmc.laws.specialize) ---
GENERIC = True  # True: every choice below is read from the kernel's ``kind`` argument
PTYPE = PMA
MTYPE = PMA
CTYPE = 0
DTYPE = D_NONE
METHOD = RK4
VEL = VEL_TRUE
NOISE = False
FAULTS = False
# --- end of specialization ---

LANES = 64  # lanes per block of the parallel kernel (a block's state stays in the caches)
MIN_BLOCKS = 16  # blocks a parallel call is split into at least (when it has the runs)
# per-lane fault state
FS_STUCK_Q, FS_STUCK_V, FS_UVALVE, FS_UPREV, FS_MASK = range(5)
N_FSTATE = 5


@jit(inline=True)
def _faulty_measurement(fp, T, k, qm, vm, fs, buf_q, buf_v):
    """Faults of the measurement chain at sample k (mask in fs): quantization -> stuck ->
    delay. Returns (qm, vm)."""
    mask = int(fs[FS_MASK])
    if mask & (1 << F_QUANT) and fp[FP_QUANT_STEP] > 0.0 and math.isfinite(qm):
        qm = fp[FP_QUANT_STEP] * math.floor(qm / fp[FP_QUANT_STEP] + 0.5)
    if mask & (1 << F_STUCK):
        if math.isnan(fs[FS_STUCK_Q]):
            fs[FS_STUCK_Q] = qm
            fs[FS_STUCK_V] = vm
        qm = fs[FS_STUCK_Q]
        vm = fs[FS_STUCK_V]
    else:
        fs[FS_STUCK_Q] = math.nan
    nbuf = buf_q.shape[0]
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
    return qm, vm


@jit(inline=True)
def _faulty_actuator(fp, T, k, u, fs):
    """Rate limit, then the valve's state at t_k. Returns u (what is held)."""
    mask = int(fs[FS_MASK])
    if k > 0 and mask & (1 << F_RATE):
        du = fp[FP_RATE] * T
        u = min(max(u, fs[FS_UPREV] - du), fs[FS_UPREV] + du)
    if math.isnan(fs[FS_UVALVE]) or not mask & (1 << F_VALVE):
        fs[FS_UVALVE] = u
    fs[FS_UPREV] = u
    return u


@jit
def run_lanes(kind, pp, mp, cp, dp, sp, ref, x0, T, N, nsub, noise, ulim, met_par, fp, pp_load,
              traj, met):
    """Simulate B runs (rows of the parameter arrays) k = 0..N in lockstep; write the
    metrics (B, N_MET) and, if ``traj`` has B rows, the trajectories (B, N+1, N_COL).

    ``kind`` (int64: plant, model, law, disturbance types, integrator, velocity mode, noise,
    faults; :meth:`proxsmc.laws.specialize.KernelKey.kind`) is read by the generic kernel;
    a specialized one has these as constants and ignores it.

    ``ref`` (3, N+1 samples), ``noise`` (2, N+1 or 0), ``fp`` and ``pp_load`` have a leading
    size of 1 (shared) or B.  Measurement chain at t_k: true state + noise -> quantization ->
    stuck sensor -> delay -> velocity measurement.  Actuator chain: controller -> saturation
    -> rate limit -> held, through the valve lag if active; during a load change the plant's
    parameters are ``pp_load``."""
    ptype = kind[0] if GENERIC else PTYPE
    mtype = kind[1] if GENERIC else MTYPE
    ctype = kind[2] if GENERIC else CTYPE
    dtype = kind[3] if GENERIC else DTYPE
    method = kind[4] if GENERIC else METHOD
    vel = kind[5] if GENERIC else VEL
    has_noise = (kind[6] != 0) if GENERIC else NOISE
    faults = (kind[7] != 0) if GENERIC else FAULTS
    B = pp.shape[0]
    record = traj.shape[0] == B
    q = x0[:, 0].copy()
    v = x0[:, 1].copy()
    P = np.ascontiguousarray(pp.T)
    D = np.ascontiguousarray(dp.T)
    U = np.zeros(B)
    S = np.zeros((B, N_STATE))
    SS = np.zeros((B, N_SSTATE))
    sig = np.empty(N_SIG)
    acc = np.empty((B, N_ACC))
    fails = np.zeros(B)
    dead = np.zeros(B, dtype=np.bool_)
    q_start = np.empty(B)
    v_start = np.empty(B)
    crossed = np.zeros(B, dtype=np.bool_)
    FS = np.full((B, N_FSTATE), math.nan)
    FS[:, FS_UPREV] = 0.0
    NB = np.ones(B, dtype=np.int64)  # delay buffer length of each lane
    nbuf = 1  # their maximum (a loop: NB.max() alone compiles for 0.4 s on a first start)
    if faults:
        for j in range(B):
            fj = 0 if fp.shape[0] == 1 else j
            NB[j] = min(max(int(fp[fj, FP_DELAY_N]), 0), MAX_DELAY) + 1
            nbuf = max(nbuf, NB[j])
    BQ = np.zeros((B, nbuf))
    BV = np.zeros((B, nbuf))
    for j in range(B):
        metrics_start(acc[j])
    shared = _sine_shared(D)
    alive = B
    for k in range(N + 1):
        t = k * T
        # (A) measurement, controller, actuator, metrics: lane by lane
        for j in range(B):
            if dead[j]:
                continue
            qm = q[j]
            vm = v[j]
            if has_noise:
                ni = 0 if noise.shape[0] == 1 else j
                qm += noise[ni, 0, k]
                vm += noise[ni, 1, k]
            fj = 0 if fp.shape[0] == 1 else j
            if faults:
                mask = 0
                for kind in range(N_FKIND):
                    if fault_on(fp[fj], kind, t, T):
                        mask |= 1 << kind
                FS[j, FS_MASK] = mask
                qm, vm = _faulty_measurement(fp[fj], T, k, qm, vm, FS[j], BQ[j, :NB[j]],
                                             BV[j, :NB[j]])
            vm = velocity_measure(k, vel, qm, vm, T, sp[j], SS[j])
            ri = 0 if ref.shape[0] == 1 else j
            qd = ref[ri, 0, k]
            qd_d = ref[ri, 1, k]
            qd_dd = ref[ri, 2, k]
            if GENERIC:  # calls (compiled once, shared with Controller.step)
                if k == 0:
                    controller_reset(ctype, qm, vm, cp[j], S[j])
                uc = controller_step(ctype, t, qm, vm, qd, qd_d, qd_dd, mtype, mp[j], cp[j],
                                     S[j], sig)
            else:  # inlined: no call, constants folded
                if k == 0:
                    controller_reset_inline(ctype, qm, vm, cp[j], S[j])
                uc = controller_step_inline(ctype, t, qm, vm, qd, qd_d, qd_dd, mtype, mp[j],
                                            cp[j], S[j], sig)
            u = min(max(uc, ulim[j, 0]), ulim[j, 1])
            if faults:
                u = _faulty_actuator(fp[fj], T, k, u, FS[j])
            U[j] = u
            metrics_add(acc[j], k, q[j], qd, u, sig, ulim[j, 0], ulim[j, 1], T, met_par[j])
            if record:
                row = traj[j, k]
                row[0] = t
                row[1] = q[j]
                row[2] = v[j]
                row[3] = u
                row[4] = qd
                row[5] = qd_d
                row[6] = qd_dd
                row[7] = qd - q[j]
                row[8] = disturbance_at(dtype, t, dp[j])
                row[9] = qm
                row[10] = vm
                row[11] = FS[j, FS_UVALVE] if faults else u
                row[12] = FS[j, FS_MASK] if faults else 0.0
                for i in range(N_SIG):
                    row[N_BASE + i] = sig[i]
        if k == N:
            break
        # (B) the plant over [t_k, t_k+1]
        # lane by lane through the integrator (the generic kernel; a stiff or a faulty run),
        # else the vectorized RK4 loop: the same substeps and switch search, the same bits
        if GENERIC or faults or method != RK4 or ptype < 0:
            for j in range(B):
                if dead[j]:
                    continue
                ppk = pp[j]
                tau = 0.0
                u_start = U[j]
                if faults:
                    mask = int(FS[j, FS_MASK])
                    if mask & (1 << F_LOAD):
                        ppk = pp_load[0] if pp_load.shape[0] == 1 else pp_load[j]
                    if mask & (1 << F_VALVE):
                        tau = fp[0 if fp.shape[0] == 1 else j, FP_VALVE_TAU]
                        u_start = FS[j, FS_UVALVE]
                q[j], v[j], ok = hold(method, ptype, dtype, ppk, q[j], v[j], t, T, nsub, U[j],
                                      u_start, tau, dp[j])
                if faults and tau > 0.0:
                    FS[j, FS_UVALVE] = U[j] + (FS[j, FS_UVALVE] - U[j]) * math.exp(-T / tau)
                if not ok:
                    fails[j] += 1.0
        else:
            _rk4_lanes(ptype, dtype, P, D, q, v, U, t, T, nsub, q_start, v_start, crossed, dead,
                       pp, dp, shared)
        for j in range(B):
            if not dead[j] and not (math.isfinite(q[j]) and math.isfinite(v[j])):
                dead[j] = True
                alive -= 1
                if record:
                    for kk in range(k + 1, N + 1):
                        for i in range(traj.shape[2]):
                            traj[j, kk, i] = math.nan
        if alive == 0:
            break
    for j in range(B):
        metrics_finish(acc[j], N, T, met_par[j], fails[j], 1.0 if dead[j] else 0.0, met[j])


@jit(inline=True)
def _rk4_lanes(ptype, dtype, P, D, q, v, U, t, T, nsub, q_start, v_start, crossed, dead, pp,
               dp, shared):
    """The plant of every lane over one sample period by nsub RK4 substeps, the lane loop
    innermost (vectorized); a substep whose end is in another mode is redone by
    ``advance``, which locates the switch.  ``shared``: every lane's sine disturbance has the
    same frequency and phase, so its sine is evaluated once for all lanes."""
    B = q.shape[0]
    h = T / nsub
    s0 = sh = s1 = 0.0
    for i in range(nsub):
        ts = t + i * h
        th = ts + 0.5 * h
        t1 = ts + h
        if dtype == D_SINE and shared:
            s0 = math.sin(sine_phase(ts, D[:, 0]))
            sh = math.sin(sine_phase(th, D[:, 0]))
            s1 = math.sin(sine_phase(t1, D[:, 0]))
        for j in range(B):
            p = P[:, j]
            dj = D[:, j]
            if dtype == D_SINE and shared:
                d0 = sine_value(s0, dj)
                dh = sine_value(sh, dj)
                d1 = sine_value(s1, dj)
            else:
                d0 = disturbance_at(dtype, ts, dj)
                dh = disturbance_at(dtype, th, dj)
                d1 = disturbance_at(dtype, t1, dj)
            q0 = q[j]
            v0 = v[j]
            u = U[j]
            mode = mode_of(plant_switch(ptype, q0, v0, p))
            q1, v1 = rk4_core(ptype, p, q0, v0, ts, h, mode, u, u, u, d0, dh, d1)
            q_start[j] = q0
            v_start[j] = v0
            q[j] = q1
            v[j] = v1
            crossed[j] = mode_of(plant_switch(ptype, q1, v1, p)) != mode
        if plant_has_modes(ptype):
            for j in range(B):
                if crossed[j] and not dead[j]:
                    q[j], v[j], _, _ = advance(RK4, ptype, dtype, pp[j], q_start[j], v_start[j],
                                               ts, h, (U[j], 0.0, ts, 0.0), dp[j], NO_JAC)


@jit(inline=True)
def _sine_shared(D):
    """Whether every lane's sine has the frequency and phase of the first."""
    for j in range(D.shape[1]):
        if D[D_A1, j] != D[D_A1, 0] or D[D_A2, j] != D[D_A2, 0]:
            return False
    return True


def _run_blocks(kind, pp, mp, cp, dp, sp, ref, x0, T, N, nsub, noise, ulim, met_par, fp,
                pp_load, traj, met):
    """run_lanes over blocks of at most LANES runs (fewer when there are fewer than
    LANES * MIN_BLOCKS runs, so that every core gets some), spread over the cores (metrics only:
    ``traj`` empty).  Each block gets C-contiguous copies, so run_lanes is the very
    function (same types, same compiled code) that one run alone goes through."""
    B = pp.shape[0]
    # at least MIN_BLOCKS blocks, so every thread of up to MIN_BLOCKS gets lanes (not
    # numba.get_num_threads(): it would make this function uncacheable, a compile per process)
    size = min(LANES, max(1, (B + MIN_BLOCKS - 1) // MIN_BLOCKS))
    nblk = (B + size - 1) // size
    for b in numba.prange(nblk):
        lo = b * size
        hi = min(lo + size, B)
        r = ref if ref.shape[0] == 1 else np.ascontiguousarray(ref[lo:hi])
        nz = noise if noise.shape[0] == 1 else np.ascontiguousarray(noise[lo:hi])
        f = fp if fp.shape[0] == 1 else np.ascontiguousarray(fp[lo:hi])
        pl = pp_load if pp_load.shape[0] == 1 else np.ascontiguousarray(pp_load[lo:hi])
        m = np.empty((hi - lo, met.shape[1]))
        run_lanes(kind, np.ascontiguousarray(pp[lo:hi]), np.ascontiguousarray(mp[lo:hi]),
                  np.ascontiguousarray(cp[lo:hi]), np.ascontiguousarray(dp[lo:hi]),
                  np.ascontiguousarray(sp[lo:hi]), r, np.ascontiguousarray(x0[lo:hi]), T, N,
                  nsub, nz, np.ascontiguousarray(ulim[lo:hi]),
                  np.ascontiguousarray(met_par[lo:hi]), f, pl, traj, m)
        met[lo:hi] = m


run_blocks = jit(_run_blocks, parallel=True)
