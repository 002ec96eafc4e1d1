"""The sampled closed loop of an n-joint robot, on the scalar laws of each joint.

The plant is ``M(q) q'' + C(q, q') q' + g(q) + F_v q' = u + d``, ``q`` in R^n, a member of
the class ``q'' = f + B u + d`` with ``B = M^-1`` (the torque ``d`` per joint).  Each joint
runs its own copy of a control law of :mod:`proxsmc.laws.controllers`, the very function the
scalar plants use, through :func:`proxsmc.laws.controllers.controller_step` with the double
integrator ``q_i'' = a_i`` as its model (the mass-spring-damper with ``m = 1``,
``c = k = 0``: ``f_hat = 0``, ``b_hat = 1``, so the law's output *is* the joint's
acceleration command ``a_i``, bit for bit).  A model-based law's commands reach the joints
through the vector model term

    u = M_hat(q) a + C_hat(q, q') q' + g_hat(q) + F_v_hat q'

(computed torque: :func:`joint_torque`), so that with a perfect model each joint's closed
loop is the law's scalar loop on a double integrator.  A law whose output is already a
torque (PID; PSMC with ``output = "force"``; a law fed by the time-delay estimator, which
divides by its constant ``b_bar = 1 / M_bar_ii``) goes to the joint as it is.  The input
limits are then applied to each joint's torque (after the model term: the coupling bound
``Gamma`` holds on the commands ``a``, and the torque's limit may cut it further, which the
``saturated`` signal flags).

``ball``: one isotropic bound ``||f_c|| <= Gamma`` instead of a bound per joint.  The
implicit step of each joint is ``alpha (x_i - x0_i) in Gamma_i Sgn(xstar_i - x_i)``
(:func:`proxsmc.laws.controllers.epsmc_gap`); with one ball it is the vector inclusion of
:func:`proxsmc.laws.controllers.ball_sgn_solve`, whose solution is each joint's own step
with the bound ``Gamma_i = Gamma |d_i| / ||d||``, ``d = xstar - x0``, once
``alpha ||d|| > Gamma`` (and ``Gamma`` itself below it).  So the ball runs the same scalar
law on each joint, with the bound of the step set by the joints together: the saturated
coupling keeps the direction of ``d``.

Each joint's controller, the ball and the model term read the *measured* state
(:func:`measure_joints`): the position plus its noise, through the measurement faults
(quantization, a stuck sensor, a delay: :func:`proxsmc.laws.engine.faulty_measurement`) and
the joint's own velocity estimator (a sensor's, a backward difference, a filtered one,
Levant's differentiator: :mod:`proxsmc.laws.sensors`), the very functions of the scalar
plants' chain; a torque rate limit acts after the limits.

The loop is one function for the compiled and the interpreted tier (:mod:`proxsmc.pyloop`
clones it, and there :func:`joint_accel` / :func:`joint_torque` also reach a Python robot:
a URDF one through Pinocchio).  The plant steps RK4 with ``nsub`` substeps per period on
the ``2 n`` states (the arm is smooth: the closed loop agrees with one stepped by scipy's
Radau at rtol 1e-10 within 1e-8 of each joint's range, ``tests/test_joints.py``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._jit import bind, dispatch, jit
from .controllers import (
    C_T,
    EPSMC,
    N_SIG,
    PSMC,
    SIG_COUPLING,
    SIG_INVALID,
    SIG_P,
    SIG_PDOT,
    SIG_SAT,
    SIG_SIGMA_P,
    SIG_SIGMA_Q,
    controller_reset,
    controller_step,
    epsmc_gap,  # noqa: F401  (proxy_gap's cases call them)
    psmc_gap,  # noqa: F401
)
from .disturbance import NONE as D_NONE
from .disturbance import disturbance_at
from .engine import (
    FP_DELAY_N,
    FS_MASK,
    FS_UPREV,
    MAX_DELAY,
    N_FKIND,
    N_FSTATE,
    fault_on,
    faulty_actuator,
    faulty_measurement,
)
from .plants import MSD
from .sensors import N_SSTATE, velocity_measure

ARM2 = 0  # the joint plants' codes (a Python robot, URDF: negative, proxsmc.pyloop)
ROBOT, ROBOT_MODEL = -1, -2

# the columns recorded per joint and sample: traj[k, J_*, i]
JOINT_SIGNALS = ("q", "qdot", "qd", "qd_dot", "u", "a", "p", "p_dot", "coupling", "sigma_p",
                 "sigma_q", "saturated", "invalid", "d", "q_meas", "qdot_meas", "faults")
(J_Q, J_V, J_QD, J_QDD, J_U, J_A, J_P, J_PDOT, J_COUPLING, J_SIGMA_P, J_SIGMA_Q, J_SAT,
 J_INVALID, J_D, J_QM, J_VM, J_FAULTS) = range(len(JOINT_SIGNALS))
N_JSIG = len(JOINT_SIGNALS)
UNIT_MODEL = np.array([1.0, 0.0, 0.0])  # the mass-spring-damper q'' = u: each joint's model

ACCEL_ARGS = "pp, q, v, u, a"  # a joint plant's forward dynamics writes a = M^-1 (u - n)
TORQUE_ARGS = "pp, q, v, a, u"  # and its model term writes u = M a + n

joint_accel = dispatch(globals(), "joint_accel", "jtype, " + ACCEL_ARGS, {}, "0",
                       "Forward dynamics of joint plant ``jtype``: writes ``a``.",
                       inline="always")
joint_torque = dispatch(globals(), "joint_torque", "jtype, " + TORQUE_ARGS, {}, "0",
                        "Model term of joint plant ``jtype``: writes ``u = M(q) a + "
                        "C q' + g + F_v q'``.", inline="always")


def install_joint_plants(plants) -> None:
    """Build :func:`joint_accel` and :func:`joint_torque` from the compiled joint plants:
    ``(code, accel, torque)`` each (:mod:`proxsmc.plants.joints`)."""
    ns = globals()
    joint_accel.set_cases({code: f"{bind(ns, a, 'jaccel', code)}({ACCEL_ARGS})"
                           for code, a, _ in plants})
    joint_torque.set_cases({code: f"{bind(ns, u, 'jtorque', code)}({TORQUE_ARGS})"
                            for code, _, u in plants})


proxy_gap = dispatch(globals(), "proxy_gap", "ctype, q, v, qd, qd_d, qd_dd, c, s", {
    EPSMC: "epsmc_gap(q, v, qd, qd_d, qd_dd, c, s)",
    PSMC: "psmc_gap(q, v, qd, qd_d, qd_dd, c, s)",
}, "(math.nan, math.nan, math.nan)", "``(x0, xstar, alpha)`` of a proxy law's implicit step.",
    inline="always")


@jit(inline=True)
def _forces(jtype, dk, pp, DP, q, v, u, t, a, tot):
    """The accelerations at ``(q, v)`` under the held torque ``u`` plus the disturbance
    (``dk`` NONE: no disturbance, its table not called)."""
    if dk == D_NONE:
        joint_accel(jtype, pp, q, v, u, a)
        return
    for i in range(q.shape[0]):
        tot[i] = u[i] + disturbance_at(dk, t, DP[i])
    joint_accel(jtype, pp, q, v, tot, a)


@jit(inline=True)
def rk4_joints(jtype, dk, pp, DP, q, v, u, t, h, W):
    """One classical RK4 step of length ``h`` on ``(q, v)`` in place (``W``: (10, n) work;
    ``dk``: the disturbance kind, NONE or DYNAMIC, the kind each joint's vector names)."""
    n = q.shape[0]
    k1v, k2v, k3v, k4v = W[0], W[1], W[2], W[3]
    k2q, k3q, k4q = W[4], W[5], W[6]
    qs, vs, tot = W[7], W[8], W[9]
    _forces(jtype, dk, pp, DP, q, v, u, t, k1v, tot)
    for i in range(n):
        qs[i] = q[i] + 0.5 * h * v[i]
        vs[i] = v[i] + 0.5 * h * k1v[i]
        k2q[i] = vs[i]
    _forces(jtype, dk, pp, DP, qs, vs, u, t + 0.5 * h, k2v, tot)
    for i in range(n):
        qs[i] = q[i] + 0.5 * h * k2q[i]
        vs[i] = v[i] + 0.5 * h * k2v[i]
        k3q[i] = vs[i]
    _forces(jtype, dk, pp, DP, qs, vs, u, t + 0.5 * h, k3v, tot)
    for i in range(n):
        qs[i] = q[i] + h * k3q[i]
        vs[i] = v[i] + h * k3v[i]
        k4q[i] = vs[i]
    _forces(jtype, dk, pp, DP, qs, vs, u, t + h, k4v, tot)
    for i in range(n):
        q[i] = q[i] + h / 6.0 * (v[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i])
        v[i] = v[i] + h / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i])


@jit(nrt=False)
def advance_joints(jtype, dk, pp, DP, q, v, u, t, h, nsub, W):
    """``nsub`` RK4 steps of length ``h`` from ``t`` (:func:`rk4_joints`; compiled without
    reference counting, its views of ``W`` cost nothing)."""
    for j in range(nsub):
        rk4_joints(jtype, dk, pp, DP, q, v, u, t + j * h, h, W)


class JointMeasure(NamedTuple):
    """Each joint's measurement chain (:func:`measure_joints`): its inputs and its state
    (numba types a NamedTuple field by field; :func:`joint_measure` allocates the state)."""

    vel: np.ndarray  # (n,) int64: the velocity mode, VEL_* of proxsmc.laws.sensors
    SP: np.ndarray  # (n, N_SPARAM) the velocity estimator's vector
    NZ: np.ndarray  # (n, 2, N + 1) the noise on q and q' (the sensor's and the drawn faults'),
    # or (n, 2, 0): none
    faults: bool  # any fault window in FP
    FP: np.ndarray  # (n, N_FPARAM) the fault vector (proxsmc.faults.Faults.vector)
    SS: np.ndarray  # (n, N_SSTATE) the velocity estimator's state (reset at k = 0)
    FS: np.ndarray  # (n, N_FSTATE) the faults' state
    BQ: np.ndarray  # (n, nbuf) the delay line of q
    BV: np.ndarray  # (n, nbuf) and of q'
    NB: np.ndarray  # (n,) int64: each joint's delay line length
    QH: np.ndarray  # (n,) the last valid (finite) measured q: the model term's state
    VH: np.ndarray  # (n,) and q'


def joint_measure(vel, SP, NZ, FP) -> JointMeasure:
    """A fresh :class:`JointMeasure` for one run: the inputs given, the state allocated."""
    n = vel.shape[0]
    faults = bool(np.isfinite(FP[:, 0:2 * N_FKIND:2]).any())
    NB = (np.clip(FP[:, FP_DELAY_N], 0, MAX_DELAY).astype(np.int64) + 1 if faults
          else np.ones(n, dtype=np.int64))
    FS = np.full((n, N_FSTATE), math.nan)
    FS[:, FS_UPREV] = 0.0
    nbuf = int(NB.max())
    return JointMeasure(vel=vel, SP=SP, NZ=NZ, faults=faults, FP=FP,
                        SS=np.zeros((n, N_SSTATE)), FS=FS, BQ=np.zeros((n, nbuf)),
                        BV=np.zeros((n, nbuf)), NB=NB, QH=np.full(n, math.nan),
                        VH=np.full(n, math.nan))


@jit(inline=True)
def sense_joints(k, T, q, v, m, qm, vm):
    """The sensors' side of each joint's measurement at sample ``k`` into ``qm``, ``vm``
    (``m``: a :class:`JointMeasure`): the true state plus its noise -> quantization -> stuck
    sensor -> delay (the faults whose window holds ``t_k``:
    :func:`proxsmc.laws.engine.faulty_measurement`).  What a rig sends (``proxsmc rig``)."""
    noisy = m.NZ.shape[2] > 0
    t = k * T
    for i in range(q.shape[0]):
        qi = q[i]
        vi = v[i]
        if noisy:
            qi = qi + m.NZ[i, 0, k]
            vi = vi + m.NZ[i, 1, k]
        if m.faults:
            mask = 0
            for kind in range(N_FKIND):
                if fault_on(m.FP[i], kind, t, T):
                    mask |= 1 << kind
            m.FS[i, FS_MASK] = mask
            qi, vi = faulty_measurement(m.FP[i], T, k, qi, vi, m.FS[i], m.BQ[i, :m.NB[i]],
                                        m.BV[i, :m.NB[i]])
        qm[i] = qi
        vm[i] = vi


@jit(inline=True)
def measure_joints(k, k0, T, q, v, m, qm, vm):
    """The state each joint's controller reads at sample ``k`` into ``qm``, ``vm``, the
    scalar plants' chain per joint: :func:`sense_joints`, then the joint's velocity
    estimator (:func:`proxsmc.laws.sensors.velocity_measure`, reset at the first sample
    ``k0``).  A finite measurement becomes the joint's held state ``m.QH``, ``m.VH`` (the
    model term's: a lost sample holds it)."""
    sense_joints(k, T, q, v, m, qm, vm)
    for i in range(q.shape[0]):
        vm[i] = velocity_measure(k - k0, m.vel[i], qm[i], vm[i], T, m.SP[i], m.SS[i])
        if math.isfinite(qm[i]) and math.isfinite(vm[i]):
            m.QH[i] = qm[i]
            m.VH[i] = vm[i]


@jit
def ball_bounds(ctype, bound_at, q, v, R, k, C, S, G):
    """The per-joint bounds ``G`` of the ball proxy at sample ``k`` (see the module): the
    joints' bound ``C[i, bound_at]`` (all equal: the law's scalar ``Gamma``) where
    ``alpha ||d|| <= Gamma``, else ``Gamma |d_i| / ||d||``.  A non-finite gap (a refused
    measurement, or a proxy not started) leaves every joint its own bound."""
    n = q.shape[0]
    gam = C[0, bound_at]
    n2 = 0.0
    alpha = 1.0
    for i in range(n):
        G[i] = gam
        x0, xstar, alpha = proxy_gap(ctype, q[i], v[i], R[0, i, k], R[1, i, k], R[2, i, k],
                                     C[i], S[i])
        d = xstar - x0
        n2 += d * d
    if not math.isfinite(n2):
        return False
    norm = math.sqrt(n2)
    if alpha * norm <= gam:
        return False
    for i in range(n):
        x0, xstar, _ = proxy_gap(ctype, q[i], v[i], R[0, i, k], R[1, i, k], R[2, i, k],
                                 C[i], S[i])
        G[i] = gam * (abs(xstar - x0) / norm)
    return True


@jit(nrt=False)
def _sample(k, k0, t, mtype, ctype, mp, C, S, R, q, v, a, u, G, sig, ulo, uhi, dk, DP,
            through_model, ball, bound_at, m, qm, vm, traj):
    """Sample ``k`` of :func:`joint_loop`: the measurement (:func:`measure_joints` into
    ``qm``, ``vm``), each joint's law on it, the model term at the last valid measured
    state, the limits, the actuator's faults (a rate limit), the record (compiled without
    reference counting: its views of the joints' rows cost nothing).  ``k0``: the first
    sample of the run (0; a rig's first answered one), where the laws and the velocity
    estimators start from the measurement."""
    n = q.shape[0]
    measure_joints(k, k0, C[0, C_T], q, v, m, qm, vm)  # (C_T: the joints' sample period)
    if k == k0:  # each law starts from the first measurement, as the scalar loop's
        for i in range(n):
            controller_reset(ctype, qm[i], vm[i], C[i], S[i])
    if ball:
        ball_bounds(ctype, bound_at, qm, vm, R, k, C, S, G)
    for i in range(n):
        gam = C[i, bound_at]
        if ball:
            C[i, bound_at] = G[i]
        a[i] = controller_step(ctype, t, qm[i], vm[i], R[0, i, k], R[1, i, k], R[2, i, k],
                               MSD, UNIT_MODEL, C[i], S[i], sig[i])
        C[i, bound_at] = gam
    if through_model:
        joint_torque(mtype, mp, m.QH, m.VH, a, u)
    else:
        for i in range(n):
            u[i] = a[i]
    for i in range(n):
        sat = 0.0
        ui = u[i]
        if not math.isfinite(ui):
            ui = 0.5 * (ulo[i] + uhi[i])  # (no valid measurement yet, or the state diverged)
        if ui > uhi[i]:
            ui = uhi[i]
            sat = 1.0
        elif ui < ulo[i]:
            ui = ulo[i]
            sat = 1.0
        if m.faults:
            ui = faulty_actuator(m.FP[i], C[0, C_T], k, ui, m.FS[i])
        u[i] = ui
        traj[k, J_Q, i] = q[i]
        traj[k, J_V, i] = v[i]
        traj[k, J_QD, i] = R[0, i, k]
        traj[k, J_QDD, i] = R[1, i, k]
        traj[k, J_U, i] = ui
        traj[k, J_A, i] = a[i]
        traj[k, J_P, i] = sig[i, SIG_P]
        traj[k, J_PDOT, i] = sig[i, SIG_PDOT]
        traj[k, J_COUPLING, i] = sig[i, SIG_COUPLING]
        traj[k, J_SIGMA_P, i] = sig[i, SIG_SIGMA_P]
        traj[k, J_SIGMA_Q, i] = sig[i, SIG_SIGMA_Q]
        traj[k, J_SAT, i] = max(sat, sig[i, SIG_SAT])
        traj[k, J_INVALID, i] = sig[i, SIG_INVALID]
        traj[k, J_D, i] = 0.0 if dk == D_NONE else disturbance_at(dk, t, DP[i])
        traj[k, J_QM, i] = qm[i]
        traj[k, J_VM, i] = vm[i]
        traj[k, J_FAULTS, i] = m.FS[i, FS_MASK] if m.faults else 0.0


@jit(nogil=True)
def joint_loop(jtype, mtype, ctype, pp, mp, C, S, R, x0, T, N, nsub, ulo, uhi, dk, DP,
               through_model, ball, bound_at, m, traj):
    """Run ``N`` sample periods of the n-joint closed loop; ``traj[k, J_*, i]`` records
    sample ``k`` (``traj``: (N + 1, N_JSIG, n)).

    ``jtype`` / ``mtype``: the plant's and the model's codes; ``ctype``: the law's, ``C``
    (n, N_CPARAM) its parameter vector per joint and ``S`` (n, N_STATE) its state (reset
    at the first sample, from the first measurement); ``R`` (3, n, N + 1): ``qd, qd',
    qd''`` per joint; ``x0``: ``(q_0, q'_0)``; ``ulo, uhi``: the torque limits; ``dk``
    (NONE, or DYNAMIC: each joint's kind from its row), ``DP`` (n, N_DPARAM): the
    disturbance torque per joint; ``through_model``: the law's outputs are accelerations
    mapped by the model term; ``ball``: one isotropic bound (index ``bound_at`` of ``C``);
    ``m``: the measurement chain (a :class:`JointMeasure`, :func:`measure_joints`).
    Returns the number of samples after which the state was not finite (0: none)."""
    n = ulo.shape[0]
    q = x0[:n].copy()
    v = x0[n:].copy()
    a = np.zeros(n)
    u = np.zeros(n)
    G = np.zeros(n)
    W = np.zeros((10, n))
    qm = np.zeros(n)
    vm = np.zeros(n)
    sig = np.full((n, N_SIG), math.nan)
    h = T / nsub
    dead = 0
    for k in range(N + 1):
        t = k * T
        _sample(k, 0, t, mtype, ctype, mp, C, S, R, q, v, a, u, G, sig, ulo, uhi, dk, DP,
                through_model, ball, bound_at, m, qm, vm, traj)
        if k == N:
            break
        advance_joints(jtype, dk, pp, DP, q, v, u, t, h, nsub, W)
        finite = True
        for i in range(n):
            finite = finite and math.isfinite(q[i]) and math.isfinite(v[i])
        if not finite and dead == 0:
            dead = k + 1
    return dead



# the metrics of each joint, computed in one pass over a run's record (proxsmc.robot
# names them: metricinfo.JOINT_METRIC_INFO): JM_*[i] per joint, JR_* of the run
(JM_RMSE, JM_MAXE, JM_IAE, JM_OVER, JM_SETTLE, JM_URMS, JM_UPEAK, JM_TV, JM_PEAKC,
 JM_SAT) = range(10)
N_JM = 10
JR_SE, JR_MAXNORM, JR_PEAKCNORM, JR_ANYSAT, JR_ANYC = range(5)
N_JR = 5


@jit(nogil=True)
def joint_metric_sums(traj, T, setpoint, q0, band, M, Rm):
    """One pass over ``traj`` (N + 1, N_JSIG, n): ``M[i, JM_*]`` per joint (RMS, max and
    integral of |e|, overshoot past the set point ``setpoint[i]`` as a share of the step
    (NaN for a moving reference: ``setpoint[i]`` NaN), the settling time into
    ``band |step|`` (NaN if the run ends outside), RMS, peak and total variation per second
    of the torque, the peak |coupling| (NaN: none), the share of samples at a limit) and
    ``Rm[JR_*]`` of the run (sum of e^2 over joints and samples, max ||e||, max ||f_c||
    (NaN: none), share of samples with any joint at a limit, whether any coupling is
    finite)."""
    K = traj.shape[0]
    n = traj.shape[2]
    for i in range(n):
        for j in range(N_JM):
            M[i, j] = 0.0
        M[i, JM_PEAKC] = -1.0
    for j in range(N_JR):
        Rm[j] = 0.0
    Rm[JR_PEAKCNORM] = -1.0
    last_out = np.full(n, -1)
    for k in range(K):
        e2 = 0.0
        c2 = 0.0
        cfin = False
        anysat = False
        for i in range(n):
            q = traj[k, J_Q, i]
            e = traj[k, J_QD, i] - q
            ae = abs(e)
            M[i, JM_RMSE] += e * e
            e2 += e * e
            if ae > M[i, JM_MAXE]:
                M[i, JM_MAXE] = ae
            M[i, JM_IAE] += ae
            u = traj[k, J_U, i]
            M[i, JM_URMS] += u * u
            if abs(u) > M[i, JM_UPEAK]:
                M[i, JM_UPEAK] = abs(u)
            if k > 0:
                M[i, JM_TV] += abs(u - traj[k - 1, J_U, i])
            c = traj[k, J_COUPLING, i]
            if math.isfinite(c):
                cfin = True
                c2 += c * c
                if abs(c) > M[i, JM_PEAKC]:
                    M[i, JM_PEAKC] = abs(c)
            if traj[k, J_SAT, i] > 0.0:
                M[i, JM_SAT] += 1.0
                anysat = True
            sp = setpoint[i]
            if not math.isnan(sp):
                step = sp - q0[i]
                if step != 0.0:
                    over = (q - sp) if step > 0.0 else (sp - q)
                    if over / abs(step) > M[i, JM_OVER]:
                        M[i, JM_OVER] = over / abs(step)
                    if abs(sp - q) > band * abs(step):
                        last_out[i] = k
        Rm[JR_SE] += e2
        if math.sqrt(e2) > Rm[JR_MAXNORM]:
            Rm[JR_MAXNORM] = math.sqrt(e2)
        if cfin:
            Rm[JR_ANYC] = 1.0
            if math.sqrt(c2) > Rm[JR_PEAKCNORM]:
                Rm[JR_PEAKCNORM] = math.sqrt(c2)
        if anysat:
            Rm[JR_ANYSAT] += 1.0
    for i in range(n):
        M[i, JM_RMSE] = math.sqrt(M[i, JM_RMSE] / K)
        M[i, JM_IAE] *= T
        M[i, JM_URMS] = math.sqrt(M[i, JM_URMS] / K)
        M[i, JM_TV] /= (K - 1) * T
        M[i, JM_SAT] /= K
        if M[i, JM_PEAKC] < 0.0:
            M[i, JM_PEAKC] = math.nan
        if math.isnan(setpoint[i]):
            M[i, JM_OVER] = math.nan
            M[i, JM_SETTLE] = math.nan
        elif setpoint[i] == q0[i]:
            M[i, JM_OVER] = 0.0
            M[i, JM_SETTLE] = 0.0
        elif last_out[i] == K - 1:
            M[i, JM_SETTLE] = math.nan
        else:
            M[i, JM_SETTLE] = (last_out[i] + 1) * T
    Rm[JR_ANYSAT] /= K
    if Rm[JR_PEAKCNORM] < 0.0:
        Rm[JR_PEAKCNORM] = math.nan
