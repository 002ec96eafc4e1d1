"""The closed loop of many runs stepped in lockstep: the one simulation loop of proxsmc.

This module is a *template*: the constants of its specialization (plant, model, law and
disturbance types, integrator, velocity measurement, whether sensor noise and faults are
present) are module globals, which numba compiles as constants, read from the kernel key
its module name carries (:mod:`proxsmc.engine.kernel_key`).  :mod:`proxsmc.engine.specialize`
copies this file for one kernel key into the cache folder and imports it under the key's
name, so each specialization is compiled once
(lazily, when a run needs it) and cached on disk; the dispatch on the types folds away and
the fault, noise and valve-lag code of a run without them is compiled out (``if FAULTS:``
on a constant), not branched around.  The laws themselves are not copied: the loop calls
the functions of :mod:`proxsmc.engine` (plant, controller, integrator, metrics).

Layout: the runs of a call are lanes ``j = 0..B-1``; the plant state is held as structure
of arrays (``q[j]``, ``v[j]``, the plant parameters as columns ``P[:, j]``), and every
sample does (A) the measurement, controller, actuator and metrics of each lane, then (B)
the plant over the sample period.  Without faults, an RK4 run's plant update is the
innermost loop over lanes, straight-line code with the damping mode selected by
arithmetic, so LLVM vectorizes it; the rare substeps across a mode switch are redone
after it, lane by lane, by the switch-locating :func:`proxsmc.engine.integrate.advance`.
A Radau (stiff) or faulty run integrates lane by lane.  The compiled loop allocates
nothing (its work arrays come from :func:`workspace`, as a GPU kernel's buffers would) and
draws no random number (noise is drawn beforehand), and every step is a pure per-lane
function of its inputs, so a GPU backend (one thread per lane) can reuse the same laws.
A lane's result does not depend on the other lanes: one run simulated alone (``B = 1``,
:func:`proxsmc.simulate`) equals its row in a sweep bit for bit.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

from proxsmc._jit import jit, py
from proxsmc.engine.controllers import (
    EST_ANY,
    N_SIG,
    N_STATE,
    controller_reset,
    controller_reset_inline,
    controller_step,
    controller_step_inline,
)
from proxsmc.engine.disturbance import CONSTANT as D_CONSTANT
from proxsmc.engine.disturbance import D_A1, D_A2, disturbance_at, sine_phase, sine_value
from proxsmc.engine.disturbance import NONE as D_NONE
from proxsmc.engine.disturbance import SINE as D_SINE
from proxsmc.engine.integrate import (
    EXACT,
    NO_JAC,
    RADAU,
    RK4,
    advance,
    exact_forcing,
    hold,
    hold_const,
    propagate,
    propagator_matrix,
    propagator_series,
    rk4_core,
    series_ok,
    sine_at,
)
from proxsmc.engine.kernel_key import key_of
from proxsmc.engine.plants import PMA, mode_of, plant_switch
from proxsmc.engine.record import (
    F_LOAD,
    F_VALVE,
    FP_DELAY_N,
    FP_VALVE_TAU,
    FS_MASK,
    FS_UPREV,
    FS_UVALVE,
    MAX_DELAY,
    N_ACC,
    N_BASE,
    N_FKIND,
    N_FSTATE,
    BlockWork,
    LaneWork,
    fault_on,
    faulty_actuator,
    faulty_measurement,
    metrics_add,
    metrics_finish,
    metrics_start,
)
from proxsmc.engine.sensors import N_SSTATE, VEL_TRUE, velocity_measure

# the specialization: this module's key (proxsmc.engine.kernel_key).  A specialized kernel is
# this file copied and imported under its key's name; as itself, the generic kernel, which
# reads every choice from its ``kind`` argument (the constants below are then unused
# defaults; EST_ANY: the estimator from the controller's parameters)
_KEY = key_of(__name__)
GENERIC = _KEY is None
PTYPE = PMA if GENERIC else _KEY.ptype
MTYPE = PMA if GENERIC else _KEY.mtype
CTYPE = 0 if GENERIC else _KEY.ctype
DTYPE = D_NONE if GENERIC else _KEY.dtype
METHOD = RK4 if GENERIC else _KEY.method
VEL = VEL_TRUE if GENERIC else _KEY.vel
NOISE = False if GENERIC else _KEY.noise
FAULTS = False if GENERIC else _KEY.faults
EST = EST_ANY if GENERIC else _KEY.est

# lanes per block of the parallel kernel: each sample of a block has a fixed cost (the calls of
# the lane loops, the disturbance's sine), so larger blocks pay it less per lane; on the
# 2-core benchmark machine, 256-lane blocks ran the PMA sweep kernel at 0.65-0.72 of the
# yardstick over both cores, 64-lane ones at 0.47-0.50 (a 256-lane work block is ~0.3 MB)
LANES = 256
MIN_BLOCKS = 4  # blocks a parallel call is split into at least (when it has the runs)


@jit(inline=True)
def _lane_major(X, j):
    """Lane j's vector of a (B, n) array (the generic kernel's layout: what the compiled
    ``controller_step`` takes)."""
    return X[j]


@jit(inline=True)
def _entry_major(X, j):
    """Lane j's vector of an (n, B) array (a specialized kernel's layout: structure of
    arrays, the lane loops read consecutive lanes from each row, so they vectorize)."""
    return X[:, j]


_lane = _lane_major if GENERIC else _entry_major


@jit(inline=True)
def _row_length(B):
    """Row length of the work block for B lanes: B rounded up to whole cache lines, an odd
    number of them (rows a power of two apart in memory would share the same cache sets:
    the controller loop ran 2.5x slower at B = 512 than at B = 520)."""
    n = (B + 7) // 8
    return 8 * (n if n % 2 == 1 else n + 1)


def run_lanes(kind, pp, mp, cp, dp, sp, ref, x0, T, N, nsub, noise, ulim, met_par, fp, pp_load,
              traj, met):
    """Simulate B runs (rows of the parameter arrays) k = 0..N in lockstep; write the
    metrics (B, N_MET) and, if ``traj`` has B rows, the trajectories (B, N_COL, N+1: each
    signal's samples contiguous).  The compiled loop (:func:`_run_lanes`) allocates nothing:
    its work arrays are :func:`workspace`'s.

    ``kind`` (int64: plant, model, law, disturbance types, integrator, velocity mode, noise,
    faults; :meth:`proxsmc.engine.specialize.KernelKey.kind`) is read by the generic kernel;
    a specialized one has these as constants and ignores it.

    ``ref`` (3, N+1 samples), ``noise`` (2, N+1 or 0), ``fp`` and ``pp_load`` have a leading
    size of 1 (shared) or B.  Measurement chain at t_k: true state + noise -> quantization ->
    stuck sensor -> delay -> velocity measurement.  Actuator chain: controller -> saturation
    -> rate limit -> held, through the valve lag if active; during a load change the plant's
    parameters are ``pp_load``."""
    faults = kind[7] != 0 if GENERIC else FAULTS
    _run_lanes(kind, pp, mp, cp, dp, sp, ref, x0, T, N, nsub, noise, ulim, met_par, fp, pp_load,
               traj, met, workspace(faults, pp, mp, cp, dp, sp, x0, ulim, met_par, fp))


def workspace(faults, pp, mp, cp, dp, sp, x0, ulim, met_par, fp):
    """The work arrays of :func:`_run_lanes` for the B runs of ``pp``'s rows, initialized:
    the generic kernel's :class:`~proxsmc.engine.record.LaneWork` or a specialized kernel's
    :class:`~proxsmc.engine.record.BlockWork` (named fields).  Allocated here, not in the
    compiled loop: numpy's allocation functions compiled for every shape and dtype it asked
    for were about 1.3 s of a first start."""
    B = pp.shape[0]
    FS = np.full((B, N_FSTATE), math.nan)
    FS[:, FS_UPREV] = 0.0
    if faults:  # each lane's delay buffer length (MAX_DELAY samples at most)
        n = np.broadcast_to(fp[:, FP_DELAY_N], (B,))
        NB = np.clip(n, 0, MAX_DELAY).astype(np.int64) + 1
    else:
        NB = np.ones(B, dtype=np.int64)
    nbuf = int(NB.max()) if B else 1
    common = (x0[:, 0].copy(), x0[:, 1].copy(), np.ascontiguousarray(pp.T),
              np.ascontiguousarray(dp.T), np.empty((3, B)), np.zeros(B),
              np.zeros(B, dtype=np.bool_), FS, NB, np.zeros((B, nbuf)), np.zeros((B, nbuf)),
              np.empty(B))
    if GENERIC:
        return LaneWork(*common, U=np.zeros(B), QM=np.empty(B), VM=np.empty(B),
                        S=np.zeros((B, N_STATE)), SS=np.zeros((B, N_SSTATE)),
                        SIG=np.empty((B, N_SIG)), ACC=np.empty((B, N_ACC)))
    parts = (cp, mp, sp, ulim, met_par)
    o = 3 + N_STATE + N_SSTATE + N_SIG + N_ACC
    W = np.zeros((o + sum(x.shape[1] for x in parts), py(_row_length)(B)))
    for x in parts:
        W[o:o + x.shape[1], :B] = x.T
        o += x.shape[1]
    return BlockWork(*common, W=W)


@jit(nogil=True)
def _run_lanes(kind, pp, mp, cp, dp, sp, ref, x0, T, N, nsub, noise, ulim, met_par, fp, pp_load,
               traj, met, ws):
    """:func:`run_lanes` in its work arrays ``ws`` (:func:`workspace`)."""
    # the choices: read from ``kind`` by the generic kernel, the constants of a specialized
    # one (passed on as literals: each proxsmc._jit.dispatch they reach compiles its one case)
    if GENERIC:
        ptype = kind[0]
        mtype = kind[1]
        ctype = kind[2]
        dtype = kind[3]
        method = kind[4]
        vel = kind[5]
        has_noise = kind[6] != 0
        faults = kind[7] != 0
    else:
        ptype = PTYPE
        mtype = MTYPE
        ctype = CTYPE
        dtype = DTYPE
        method = METHOD
        vel = VEL
        has_noise = NOISE
        faults = FAULTS
    B = pp.shape[0]
    record = traj.shape[0] == B
    q = ws.q
    v = ws.v
    P = ws.P  # the plant's parameters, entry-major (a row per entry)
    D = ws.D  # the disturbance's
    R = ws.R  # the reference at t_k of each lane
    fails = ws.fails
    dead = ws.dead
    FS = ws.FS
    NB = ws.NB  # delay buffer length of each lane
    BQ = ws.BQ
    BV = ws.BV
    alone = ws.alone  # the substep from which a lane goes on alone (a switch inside)
    if GENERIC:  # lane-major vectors (``_lane``): each lane's as controller_step takes them
        U = ws.U
        QM = ws.QM
        VM = ws.VM
        S = ws.S
        SS = ws.SS
        SIG = ws.SIG
        ACC = ws.ACC
        CP = cp
        MP = mp
        SP = sp
        UL = ulim
        MPAR = met_par
    else:  # entry-major: one work block, a row per entry (one base pointer: the lane loops
        # need no alias checks between their arrays, and vectorize)
        W = ws.W
        U = W[0]
        QM = W[1]
        VM = W[2]
        o = 3
        S = W[o:o + N_STATE]
        o += N_STATE
        SS = W[o:o + N_SSTATE]
        o += N_SSTATE
        SIG = W[o:o + N_SIG]
        o += N_SIG
        ACC = W[o:o + N_ACC]
        o += N_ACC
        CP = W[o:o + cp.shape[1]]
        o += cp.shape[1]
        MP = W[o:o + mp.shape[1]]
        o += mp.shape[1]
        SP = W[o:o + sp.shape[1]]
        o += sp.shape[1]
        UL = W[o:o + ulim.shape[1]]
        o += ulim.shape[1]
        MPAR = W[o:o + met_par.shape[1]]
    for j in range(B):
        metrics_start(_lane(ACC, j))
    shared = _sine_shared(D) if (dtype if GENERIC else DTYPE) == D_SINE else False
    alive = B
    for k in range(N + 1):
        t = k * T
        # (A) measurement, controller, actuator, metrics: a loop over the lanes each, a
        # function of its own compiled without reference counting (each lane view would cost
        # two atomic updates; in the generic kernel this halves a lone simulate's time, at
        # about 1.3 s more of its first compile: controller_step is compiled once more, for
        # callers without reference counting)
        _measure_lanes_nrt(k, T, vel, has_noise, faults, q, v, noise, fp, FS, BQ, BV, NB, SP, SS,
                           ref, dead, QM, VM, R)
        if k == 0:
            for j in range(B):
                if GENERIC:
                    controller_reset(ctype, QM[j], VM[j], _lane(CP, j), _lane(S, j))
                else:
                    controller_reset_inline(ctype, QM[j], VM[j], _lane(CP, j), _lane(S, j))
        _control_lanes_nrt(k, t, T, ctype, mtype, faults, QM, VM, R, CP, MP, S, SIG, UL, fp, FS,
                           dead, U)
        _metric_lanes_nrt(k, T, q, R, U, SIG, UL, MPAR, dead, ACC)
        if record:
            _record_lanes_nrt(k, t, dtype, faults, q, v, U, R, QM, VM, SIG, FS, dp, dead, traj)
        if k == N:
            break
        # (B) the plant over [t_k, t_k+1]: lane by lane through the integrator (the generic
        # kernel, a Radau or a faulty run), else the vectorized exact or RK4 loop (the same
        # substeps and switch search, the same bits)
        if GENERIC:
            _hold_lanes(method, ptype, dtype, faults, pp, pp_load, dp, fp, FS, q, v, U, t, T,
                        nsub, dead, fails)
        elif FAULTS or METHOD == RADAU or PTYPE < 0:  # (module constants: numba folds each
            # test before it inlines anything, so only the branch taken is compiled)
            _hold_lanes(method, ptype, dtype, faults, pp, pp_load, dp, fp, FS, q, v, U, t, T,
                        nsub, dead, fails)
        elif METHOD == EXACT:
            if DTYPE == D_NONE or DTYPE == D_CONSTANT or (DTYPE == D_SINE and shared):
                _exact_lanes(ptype, dtype, P, D, alone, q, v, U, t, T, nsub, dead, fails, pp,
                             dp)
            else:
                _hold_lanes(method, ptype, dtype, faults, pp, pp_load, dp, fp, FS, q, v, U, t,
                            T, nsub, dead, fails)
        else:
            _rk4_lanes(ptype, dtype, P, D, alone, q, v, U, t, T, nsub, dead, fails, pp, dp,
                       shared)
        for j in range(B):
            if not dead[j] and not (math.isfinite(q[j]) and math.isfinite(v[j])):
                dead[j] = True
                alive -= 1
                if record:
                    for i in range(traj.shape[1]):
                        for kk in range(k + 1, N + 1):
                            traj[j, i, kk] = math.nan
        if alive == 0:
            break
    for j in range(B):
        metrics_finish(_lane(ACC, j), N, T, _lane(MPAR, j), fails[j], 1.0 if dead[j] else 0.0,
                       met[j])


@jit(inline=True)
def _measure_lanes(k, T, vel, has_noise, faults, q, v, noise, fp, FS, BQ, BV, NB, SP, SS, ref,
                   dead, QM, VM, R):
    """The measurement chain of every live lane at t_k: true state + noise -> quantization ->
    stuck sensor -> delay -> velocity measurement, into QM, VM; the reference into R."""
    # the tests below are on module constants in a specialized kernel (``FAULTS or (GENERIC
    # and faults)``: numba folds each operand before it inlines the branch's calls), not on
    # its arguments (literals, which numba types but does not fold)
    t = k * T
    for j in range(q.shape[0]):
        if dead[j]:
            continue
        qm = q[j]
        vm = v[j]
        if NOISE or (GENERIC and has_noise):
            ni = 0 if noise.shape[0] == 1 else j
            qm += noise[ni, 0, k]
            vm += noise[ni, 1, k]
        if FAULTS or (GENERIC and faults):  # (as in _measure_lanes)
            fj = 0 if fp.shape[0] == 1 else j
            mask = 0
            for kind in range(N_FKIND):
                if fault_on(fp[fj], kind, t, T):
                    mask |= 1 << kind
            FS[j, FS_MASK] = mask
            qm, vm = faulty_measurement(fp[fj], T, k, qm, vm, FS[j], BQ[j, :NB[j]],
                                         BV[j, :NB[j]])
        QM[j] = qm
        if GENERIC:
            VM[j] = velocity_measure(k, vel, qm, vm, T, _lane(SP, j), _lane(SS, j))
        else:
            VM[j] = velocity_measure(k, VEL, qm, vm, T, _lane(SP, j), _lane(SS, j))
        ri = 0 if ref.shape[0] == 1 else j
        R[0, j] = ref[ri, 0, k]
        R[1, j] = ref[ri, 1, k]
        R[2, j] = ref[ri, 2, k]


@jit(inline=True)
def _control_lanes(k, t, T, ctype, mtype, faults, QM, VM, R, CP, MP, S, SIG, UL, fp, FS, dead,
                   U):
    """The controller of every live lane at t_k, its output saturated (and through the
    actuator faults) into U, its signals into SIG."""
    for j in range(dead.shape[0]):
        if dead[j]:
            continue
        if GENERIC:  # a call (compiled once, shared with Controller.step: no est, as it)
            uc = controller_step(ctype, t, QM[j], VM[j], R[0, j], R[1, j], R[2, j], mtype,
                                 _lane(MP, j), _lane(CP, j), _lane(S, j), _lane(SIG, j))
        else:  # inlined: no call, constants folded
            uc = controller_step_inline(ctype, t, QM[j], VM[j], R[0, j], R[1, j], R[2, j],
                                        mtype, _lane(MP, j), _lane(CP, j), _lane(S, j),
                                        _lane(SIG, j), EST)
        ul = _lane(UL, j)
        u = min(max(uc, ul[0]), ul[1])
        if FAULTS or (GENERIC and faults):  # (as in _measure_lanes)
            u = faulty_actuator(fp[0 if fp.shape[0] == 1 else j], T, k, u, FS[j])
        U[j] = u


@jit(inline=True)
def _metric_lanes(k, T, q, R, U, SIG, UL, MPAR, dead, ACC):
    """Account sample k of every live lane (a loop of its own, so it vectorizes too)."""
    for j in range(q.shape[0]):
        if dead[j]:
            continue
        ul = _lane(UL, j)
        metrics_add(_lane(ACC, j), k, q[j], R[0, j], U[j], _lane(SIG, j), ul[0], ul[1], T,
                    _lane(MPAR, j))


@jit(inline=True)
def _record_lanes(k, t, dtype, faults, q, v, U, R, QM, VM, SIG, FS, dp, dead, traj):
    """Sample k of every live lane's trajectory."""
    dkind = dtype if GENERIC else DTYPE
    for j in range(q.shape[0]):
        if dead[j]:
            continue
        col = traj[j]  # (N_COL, N+1): each signal's samples contiguous
        col[0, k] = t
        col[1, k] = q[j]
        col[2, k] = v[j]
        col[3, k] = U[j]
        col[4, k] = R[0, j]
        col[5, k] = R[1, j]
        col[6, k] = R[2, j]
        col[7, k] = R[0, j] - q[j]
        col[8, k] = disturbance_at(dkind, t, dp[j])
        col[9, k] = QM[j]
        col[10, k] = VM[j]
        col[11, k] = FS[j, FS_UVALVE] if (FAULTS or (GENERIC and faults)) else U[j]
        col[12, k] = FS[j, FS_MASK] if (FAULTS or (GENERIC and faults)) else 0.0
        sig = _lane(SIG, j)
        for i in range(N_SIG):
            col[N_BASE + i, k] = sig[i]


@jit(inline=True)
def _hold_lanes(method, ptype, dtype, faults, pp, pp_load, dp, fp, FS, q, v, U, t, T, nsub,
                dead, fails):
    """The plant of every live lane over [t, t + T] through the integrator, lane by lane
    (:func:`proxsmc.engine.integrate.hold`), with the load change's parameters and the valve
    lag where those faults are active."""
    for j in range(q.shape[0]):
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
        if GENERIC:  # the method known at run time
            q[j], v[j], ok = hold(method, ptype, dtype, ppk, q[j], v[j], t, T, nsub, U[j],
                                  u_start, tau, dp[j])
        else:  # a constant
            q[j], v[j], ok = hold_const(method, ptype, dtype, ppk, q[j], v[j], t, T, nsub, U[j],
                                        u_start, tau, dp[j])
        if faults and tau > 0.0:
            FS[j, FS_UVALVE] = U[j] + (FS[j, FS_UVALVE] - U[j]) * math.exp(-T / tau)
        if not ok:
            fails[j] += 1.0


@jit(inline=True)
def _rk4_lanes(ptype_, dtype_, P, D, alone, q, v, U, t, T, nsub, dead, fails, pp, dp, shared):
    """The plant of every lane over one sample period by nsub RK4 substeps, the lane loop
    innermost (vectorized: straight-line code, stores to q, v and ``alone`` only); a lane
    whose mode changes within a substep keeps that substep's start state and goes on alone
    from there through ``advance`` (which locates the switch), as ``hold`` does for it.
    ``shared``: every lane's sine disturbance has the same frequency and phase, so its sine
    is evaluated once for all lanes."""
    ptype = PTYPE  # called by a specialized kernel only: its constants (one definition each,
    dtype = DTYPE  # so that numba folds the branches on them; the arguments are not used)
    B = q.shape[0]
    h = T / nsub
    s0 = sh = s1 = 0.0
    for j in range(B):
        alone[j] = -1.0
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
            was = alone[j]
            keep = was < 0.0 and mode_of(plant_switch(ptype, q1, v1, p)) == mode
            alone[j] = was if (was >= 0.0 or keep) else i
            q[j] = q1 if keep else q0
            v[j] = v1 if keep else v0
    _lanes_alone(RK4, ptype, dtype, alone, q, v, U, t, h, nsub, dead, fails, pp, dp)


@jit(inline=True)
def _exact_lanes(ptype_, dtype_, P, D, alone, q, v, U, t, T, nsub, dead, fails, pp, dp):
    """The plant of every lane over one sample period by nsub exact substeps
    (:func:`proxsmc.engine.integrate.exact_step`), the lane loop innermost and fused (the
    coefficients, E = exp(A h) by its series, the particular solution and the step: no call,
    few store streams, so LLVM vectorizes it).  A lane where the series does not reach
    (a stiff plant: the closed form), the step does not apply, or the mode changes within the
    substep, is marked in ``alone`` and goes on alone from that substep's start through
    ``advance`` (closed form, switch located), which is what ``hold`` does for it: the same
    bits as the lane-by-lane kernel."""
    ptype = PTYPE  # called by a specialized kernel only: its constants (one definition each,
    dtype = DTYPE  # so that numba folds the branches on them; the arguments are not used)
    B = q.shape[0]
    h = T / nsub
    w = 2.0 * math.pi * D[D_A1, 0] if dtype == D_SINE else 0.0
    for j in range(B):
        alone[j] = -1.0
    s1 = c1 = 0.0
    if dtype == D_SINE:
        ph = sine_phase(t, D[:, 0])
        s1 = math.sin(ph)
        c1 = math.cos(ph)
    for i in range(nsub):
        s0 = s1
        c0 = c1
        if dtype == D_SINE:
            ph = sine_phase(t + i * h + h, D[:, 0])
            s1 = math.sin(ph)
            c1 = math.cos(ph)
        for j in range(B):
            p = P[:, j]
            q0 = q[j]
            v0 = v[j]
            mode = mode_of(plant_switch(ptype, q0, v0, p))
            cq, cv, qc, ra, rb, _ = exact_forcing(ptype, dtype, p, t, h, mode, U[j], D[:, j])
            ec, es = propagator_series(cq, cv, h)
            E = propagator_matrix(ec, es, cq, cv)
            qs0 = qs1 = qc
            vs0 = vs1 = 0.0
            if dtype == D_SINE:
                a, b = sine_at(ra, rb, w, s0, c0)
                qs0 += a
                vs0 = b
                a, b = sine_at(ra, rb, w, s1, c1)
                qs1 += a
                vs1 = b
            q1, v1 = propagate(E, qs0, vs0, qs1, vs1, q0, v0)
            fits = series_ok(cq, cv, h) and math.isfinite(qc) and math.isfinite(ra)
            same = mode_of(plant_switch(ptype, q1, v1, p)) == mode
            was = alone[j]
            keep = was < 0.0 and fits and same
            # a lane going on alone keeps the state of the start of its first such substep
            alone[j] = was if (was >= 0.0 or keep) else i
            q[j] = q1 if keep else q0
            v[j] = v1 if keep else v0
    _lanes_alone(EXACT, ptype, dtype, alone, q, v, U, t, h, nsub, dead, fails, pp, dp)


@jit(inline=True)
def _lanes_alone(method, ptype, dtype, alone, q, v, U, t, h, nsub, dead, fails, pp, dp):
    """The live lanes marked in ``alone`` (from the vectorized loops above), on from the start
    of their marked substep to the end of the period through ``advance`` (the switch
    located), as ``hold`` does for them; a substep that did not converge counts in fails."""
    for j in range(q.shape[0]):
        if alone[j] >= 0.0 and not dead[j]:
            qj = q[j]
            vj = v[j]
            ok = True
            for i in range(int(alone[j]), nsub):
                qj, vj, conv, _ = advance(method, ptype, dtype, pp[j], qj, vj, t + i * h, h,
                                          (U[j], 0.0, t, 0.0), dp[j], NO_JAC)
                ok = ok and conv
            q[j] = qj
            v[j] = vj
            if not ok:
                fails[j] += 1.0


@jit(inline=True)
def _sine_shared(D):
    """Whether every lane's sine has the frequency and phase of the first."""
    for j in range(D.shape[1]):
        if D[D_A1, j] != D[D_A1, 0] or D[D_A2, j] != D[D_A2, 0]:
            return False
    return True


def run_blocks(kind, pp, mp, cp, dp, sp, ref, x0, T, N, nsub, noise, ulim, met_par, fp,
               pp_load, traj, met):
    """run_lanes over blocks of at most LANES runs (fewer when there are fewer than LANES
    per thread, or per one of MIN_BLOCKS blocks, so that every thread gets some), on
    ``numba.config.NUMBA_NUM_THREADS`` threads (metrics only: ``traj`` empty).  Each block
    gets C-contiguous copies, so the compiled loop is the very function (same types, same
    compiled code) that one run alone goes through.  Plain Python threads around the
    compiled loop, which releases the GIL: no parallel (parfor) kernel to compile, about 5 s
    of a sweep's first start."""
    B = pp.shape[0]
    threads = max(1, int(numba.config.NUMBA_NUM_THREADS))
    size = min(LANES, max(1, -(-B // max(MIN_BLOCKS, threads))))

    def block(lo):
        hi = min(lo + size, B)

        def rows(a):
            return a if a.shape[0] == 1 else np.ascontiguousarray(a[lo:hi])

        m = np.empty((hi - lo, met.shape[1]))
        run_lanes(kind, np.ascontiguousarray(pp[lo:hi]), np.ascontiguousarray(mp[lo:hi]),
                  np.ascontiguousarray(cp[lo:hi]), np.ascontiguousarray(dp[lo:hi]),
                  np.ascontiguousarray(sp[lo:hi]), rows(ref),
                  np.ascontiguousarray(x0[lo:hi]), T, N, nsub, rows(noise),
                  np.ascontiguousarray(ulim[lo:hi]), np.ascontiguousarray(met_par[lo:hi]),
                  rows(fp), rows(pp_load), traj, m)
        met[lo:hi] = m

    starts = range(0, B, size)
    if threads == 1 or len(starts) == 1:
        for lo in starts:
            block(lo)
        return
    with ThreadPoolExecutor(min(threads, len(starts))) as pool:
        for f in [pool.submit(block, lo) for lo in starts]:
            f.result()


# the lane loops of a specialized kernel, compiled without reference counting: a lane view
# (``_lane``) then costs no atomic updates (part (A) of the PMA + epsmc kernel: about 85 -> 40
# ns per lane and sample)
_measure_lanes_nrt = jit(py(_measure_lanes), nrt=False)
_control_lanes_nrt = jit(py(_control_lanes), nrt=False)
_metric_lanes_nrt = jit(py(_metric_lanes), nrt=False)
_record_lanes_nrt = jit(py(_record_lanes), nrt=False)
