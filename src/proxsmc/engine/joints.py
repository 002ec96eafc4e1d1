"""The sampled closed loop of an n-joint robot, on the scalar laws of each joint.

The plant is ``M(q) q'' + C(q, q') q' + g(q) + F_v q' = u + d``, ``q`` in R^n, a member of
the class ``q'' = f + B u + d`` with ``B = M^-1`` (the torque ``d`` per joint).  Each joint
runs its own copy of a control law of :mod:`proxsmc.controllers`, the very function the
scalar plants use, through :func:`proxsmc.engine.controllers.controller_step` with the double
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
(:func:`proxsmc.controllers.epsmc.epsmc_gap`); with one ball it is the vector inclusion of
:func:`proxsmc.engine.controllers.ball_sgn_solve`, whose solution is each joint's own step
with the bound ``Gamma_i = Gamma |d_i| / ||d||``, ``d = xstar - x0``, once
``alpha ||d|| > Gamma`` (and ``Gamma`` itself below it).  So the ball runs the same scalar
law on each joint, with the bound of the step set by the joints together: the saturated
coupling keeps the direction of ``d``.

Each joint's controller, the ball and the model term read the *measured* state
(:func:`measure_joints`): the position plus its noise, through the measurement faults
(quantization, a stuck sensor, a delay: :func:`proxsmc.engine.record.faulty_measurement`) and
the joint's own velocity estimator (a sensor's, a backward difference, a filtered one,
Levant's differentiator: :mod:`proxsmc.engine.sensors`), the very functions of the scalar
plants' chain; a torque rate limit acts after the limits.

The loop is one function for the compiled and the interpreted tier (:mod:`proxsmc.engine.pyloop`
clones it, and there :func:`joint_accel` / :func:`joint_torque` also reach a Python robot:
a URDF one through Pinocchio).  The plant steps RK4 with ``nsub`` substeps per period on
the ``2 n`` states (the arm is smooth: the closed loop agrees with one stepped by scipy's
Radau at rtol 1e-10 within 1e-8 of each joint's range, ``tests/test_joints.py``).

This module is also a template, as :mod:`proxsmc.engine.lockstep` is: a run's specialized
kernel is this file copied into the cache folder and imported under its key's name
(:class:`proxsmc.engine.kernel_key.JointKey`, :func:`proxsmc.engine.specialize.joint_runner`),
whose constants (``SPECIAL``, ``K_*``) the loops read in place of their arguments, so that
numba compiles the one law, plant and feature set the run has, with ``n`` fixed.  Its entry
points: :func:`joint_loop` (one run, its whole record) and :func:`joint_lanes` (a sweep's
runs, each reduced to its metrics as it goes), one loop (:func:`_run`) for both.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from proxsmc._jit import bind, dispatch, jit, py, stack_array
from proxsmc.engine.controllers import (
    C_T,
    EPSMC,
    EST_ANY,
    N_SIG,
    SIG_COUPLING,
    SIG_INVALID,
    SIG_P,
    SIG_PDOT,
    SIG_SAT,
    SIG_SIGMA_P,
    SIG_SIGMA_Q,
    controller_reset,
    controller_step,
    controller_step_inline,
)
from proxsmc.engine.disturbance import NONE as D_NONE
from proxsmc.engine.disturbance import disturbance_at
from proxsmc.engine.kernel_key import key_of
from proxsmc.engine.plants import MSD
from proxsmc.engine.record import (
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
from proxsmc.engine.sensors import N_SSTATE, velocity_measure

ARM2 = 0  # the joint plants' codes (a Python robot, URDF: negative, proxsmc.engine.pyloop)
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
TIP_ARGS = "pp, q, qd, floor"  # and its end effector's error in the plane [m] (see tip_error)
GAP_ARGS = "q, v, qd, qd_d, qd_dd, c, s"  # a proxy law's implicit step (Controller.gap)

# the specialization (proxsmc.engine.kernel_key.JointKey): a specialized kernel is this file
# copied and imported under its key's name (proxsmc.engine.specialize.module_for); its loops
# read the codes, the features and the number of joints from the constants below, which numba
# compiles as constants (the dispatches then compile the one case they name, the branches of
# the features a run lacks fold away, the loops over joints have a constant length).  As
# itself the module is the generic kernel, which reads them all from its arguments
_KEY = key_of(__name__)
SPECIAL = _KEY is not None
K_JTYPE = _KEY.jtype if SPECIAL else ARM2
K_MTYPE = _KEY.mtype if SPECIAL else ARM2
K_CTYPE = _KEY.ctype if SPECIAL else EPSMC
K_EST = _KEY.est if SPECIAL else EST_ANY
K_DK = _KEY.dk if SPECIAL else D_NONE
K_VEL = _KEY.vel if SPECIAL else 0
K_VEL_ANY = not SPECIAL or K_VEL < 0  # each joint's velocity mode read at run time
K_NOISE = _KEY.noise if SPECIAL else False
K_FAULTS = _KEY.faults if SPECIAL else False
K_THROUGH = _KEY.through_model if SPECIAL else True
K_BALL = _KEY.ball if SPECIAL else False
K_N = _KEY.n if SPECIAL else 1

if SPECIAL:  # the template's tables, where the joint plants are registered
    from proxsmc.engine.joints import joint_accel, joint_torque, proxy_gap, tip_error
else:
    joint_accel = dispatch(globals(), "joint_accel", "jtype, " + ACCEL_ARGS, {}, "0",
                           "Forward dynamics of joint plant ``jtype``: writes ``a``.",
                           inline="always")
    joint_torque = dispatch(globals(), "joint_torque", "jtype, " + TORQUE_ARGS, {}, "0",
                            "Model term of joint plant ``jtype``: writes ``u = M(q) a + "
                            "C q' + g + F_v q'``.", inline="always")
    tip_error = dispatch(globals(), "tip_error", "jtype, " + TIP_ARGS, {}, "math.nan",
                         "The distance [m] between joint plant ``jtype``'s end effector at "
                         "``q`` and at ``qd`` in the plane, or a value below ``floor`` when "
                         "a bound shows the distance is below it (NaN: the plant has no end "
                         "effector).", inline="always")
    proxy_gap = dispatch(globals(), "proxy_gap", "ctype, " + GAP_ARGS, {},
                         "(math.nan, math.nan, math.nan)", "``(x0, xstar, alpha)`` of a proxy "
                         "law's implicit step.", inline="always")


def install_joint_plants(plants) -> None:
    """Build :func:`joint_accel`, :func:`joint_torque` and :func:`tip_error` from the
    compiled joint plants: ``(code, accel, torque, tip)`` each (``tip`` None: none;
    :mod:`proxsmc.plants.joints`)."""
    ns = globals()
    joint_accel.set_cases({code: f"{bind(ns, a, 'jaccel', code)}({ACCEL_ARGS})"
                           for code, a, _, _ in plants})
    joint_torque.set_cases({code: f"{bind(ns, u, 'jtorque', code)}({TORQUE_ARGS})"
                            for code, _, u, _ in plants})
    tip_error.set_cases({code: f"{bind(ns, x, 'jtip', code)}({TIP_ARGS})"
                         for code, _, _, x in plants if x is not None})


def install_proxy_gaps(laws) -> None:
    """Build :func:`proxy_gap` from the proxy laws: ``(code, gap)`` each (the descriptors'
    ``gap``, :mod:`proxsmc.controllers`)."""
    ns = globals()
    proxy_gap.set_cases({code: f"{bind(ns, g, 'gap', code)}({GAP_ARGS})" for code, g in laws})


@jit(inline=True)
def _forces(jtype, dk, pp, DP, q, v, u, t, a, tot):
    """The accelerations at ``(q, v)`` under the held torque ``u`` plus the disturbance
    (``dk`` NONE: no disturbance, its table not called)."""
    jt = jtype if not SPECIAL else K_JTYPE
    dkind = dk if not SPECIAL else K_DK
    if dkind == D_NONE:
        joint_accel(jt, pp, q, v, u, a)
        return
    for i in range(q.shape[0] if not SPECIAL else K_N):
        tot[i] = u[i] + disturbance_at(dkind, t, DP[i])
    joint_accel(jt, pp, q, v, tot, a)


@jit(inline=True)
def rk4_joints(jtype, dk, pp, DP, q, v, u, t, h, W):
    """One classical RK4 step of length ``h`` on ``(q, v)`` in place (``W``: (10, n) work;
    ``dk``: the disturbance kind, NONE or DYNAMIC, the kind each joint's vector names)."""
    n = q.shape[0] if not SPECIAL else K_N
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


# a specialized kernel inlines the sample and the plant's step into its loop (:func:`_run`,
# compiled without reference counting); the generic one calls them, compiled once each and
# shared with their Python callers (the rig loop, the Gymnasium environment, the emulator),
# which would otherwise compile them a second time
_INLINE = SPECIAL


@jit(inline=_INLINE, nrt=_INLINE)
def advance_joints(jtype, dk, pp, DP, q, v, u, t, h, nsub, W):
    """``nsub`` RK4 steps of length ``h`` from ``t`` (:func:`rk4_joints`)."""
    for j in range(nsub):
        rk4_joints(jtype, dk, pp, DP, q, v, u, t + j * h, h, W)


class JointMeasure(NamedTuple):
    """Each joint's measurement chain (:func:`measure_joints`): its inputs and its state
    (numba types a NamedTuple field by field; :func:`measure_state` allocates the state)."""

    vel: np.ndarray  # (n,) int64: the velocity mode, VEL_* of proxsmc.engine.sensors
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


if SPECIAL:  # the template's class: a chain built in Python is the same type as one built here
    from proxsmc.engine.joints import JointMeasure  # noqa: F811


@jit(inline=True)
def measure_state(vel, SP, NZ, FP):
    """A fresh :class:`JointMeasure` for one run: the inputs given, the state allocated
    (each joint's delay line as long as its delay, ``FP[i, FP_DELAY_N]`` samples, plus one)."""
    n = vel.shape[0]
    faults = False
    for i in range(n):
        for kind in range(N_FKIND):
            if math.isfinite(FP[i, 2 * kind]):
                faults = True
    NB = np.ones(n, dtype=np.int64)
    if faults:
        for i in range(n):
            d = FP[i, FP_DELAY_N]
            NB[i] = 1 + (int(min(d, MAX_DELAY)) if d > 0.0 else 0)
    nbuf = 1
    for i in range(n):
        nbuf = max(nbuf, NB[i])
    FS = np.full((n, N_FSTATE), math.nan)
    for i in range(n):
        FS[i, FS_UPREV] = 0.0
    return JointMeasure(vel, SP, NZ, faults, FP, np.zeros((n, N_SSTATE)), FS,
                        np.zeros((n, nbuf)), np.zeros((n, nbuf)), NB, np.full(n, math.nan),
                        np.full(n, math.nan))


def joint_measure(vel, SP, NZ, FP) -> JointMeasure:
    """:func:`measure_state` called from Python (interpreted: what a run's setup, the rig
    loop and the Gymnasium environment use)."""
    return py(measure_state)(vel, SP, NZ, FP)


@jit(inline=True)
def sense_joints(k, T, q, v, m, qm, vm):
    """The sensors' side of each joint's measurement at sample ``k`` into ``qm``, ``vm``
    (``m``: a :class:`JointMeasure`): the true state plus its noise -> quantization -> stuck
    sensor -> delay (the faults whose window holds ``t_k``:
    :func:`proxsmc.engine.record.faulty_measurement`).  What a rig sends (``proxsmc rig``)."""
    noisy = m.NZ.shape[2] > 0
    t = k * T
    for i in range(q.shape[0] if not SPECIAL else K_N):
        qi = q[i]
        vi = v[i]
        if K_NOISE or (not SPECIAL and noisy):
            qi = qi + m.NZ[i, 0, k]
            vi = vi + m.NZ[i, 1, k]
        if K_FAULTS or (not SPECIAL and m.faults):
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
    estimator (:func:`proxsmc.engine.sensors.velocity_measure`, reset at the first sample
    ``k0``).  A finite measurement becomes the joint's held state ``m.QH``, ``m.VH`` (the
    model term's: a lost sample holds it)."""
    sense_joints(k, T, q, v, m, qm, vm)
    for i in range(q.shape[0] if not SPECIAL else K_N):
        mode = m.vel[i] if K_VEL_ANY else K_VEL
        vm[i] = velocity_measure(k - k0, mode, qm[i], vm[i], T, m.SP[i], m.SS[i])
        if math.isfinite(qm[i]) and math.isfinite(vm[i]):
            m.QH[i] = qm[i]
            m.VH[i] = vm[i]


@jit
def ball_bounds(ctype, bound_at, q, v, R, k, C, S, G):
    """The per-joint bounds ``G`` of the ball proxy at sample ``k`` (see the module): the
    joints' bound ``C[i, bound_at]`` (all equal: the law's scalar ``Gamma``) where
    ``alpha ||d|| <= Gamma``, else ``Gamma |d_i| / ||d||``.  A non-finite gap (a refused
    measurement, or a proxy not started) leaves every joint its own bound."""
    n = q.shape[0] if not SPECIAL else K_N
    ct = ctype if not SPECIAL else K_CTYPE
    gam = C[0, bound_at]
    n2 = 0.0
    alpha = 1.0
    for i in range(n):
        G[i] = gam
        x0, xstar, alpha = proxy_gap(ct, q[i], v[i], R[0, i, k], R[1, i, k], R[2, i, k],
                                     C[i], S[i])
        d = xstar - x0
        n2 += d * d
    if not math.isfinite(n2):
        return False
    norm = math.sqrt(n2)
    if alpha * norm <= gam:
        return False
    for i in range(n):
        x0, xstar, _ = proxy_gap(ct, q[i], v[i], R[0, i, k], R[1, i, k], R[2, i, k],
                                 C[i], S[i])
        G[i] = gam * (abs(xstar - x0) / norm)
    return True


@jit(inline=_INLINE, nrt=_INLINE)
def _sample(k, k0, t, mtype, ctype, mp, C, S, R, q, v, a, u, G, sig, ulo, uhi, dk, DP,
            through_model, ball, bound_at, m, qm, vm, rec):
    """Sample ``k`` of :func:`joint_loop`: the measurement (:func:`measure_joints` into
    ``qm``, ``vm``), each joint's law on it, the model term at the last valid measured
    state, the limits, the actuator's faults (a rate limit), the record ``rec[J_*, i]``
    (the sample's row of the loop's record; compiled without reference counting: its views
    of the joints' rows cost nothing).  ``k0``: the first sample of the run (0; a rig's
    first answered one), where the laws and the velocity estimators start from the
    measurement."""
    n = q.shape[0] if not SPECIAL else K_N
    ct = ctype if not SPECIAL else K_CTYPE
    dkind = dk if not SPECIAL else K_DK
    measure_joints(k, k0, C[0, C_T], q, v, m, qm, vm)  # (C_T: the joints' sample period)
    if k == k0:  # each law starts from the first measurement, as the scalar loop's
        for i in range(n):
            controller_reset(ct, qm[i], vm[i], C[i], S[i])
    if K_BALL or (not SPECIAL and ball):
        ball_bounds(ct, bound_at, qm, vm, R, k, C, S, G)
    for i in range(n):
        gam = C[i, bound_at]
        if K_BALL or (not SPECIAL and ball):
            C[i, bound_at] = G[i]
        if SPECIAL:  # the law's case alone, inlined (its estimator a constant)
            a[i] = controller_step_inline(ct, t, qm[i], vm[i], R[0, i, k], R[1, i, k],
                                          R[2, i, k], MSD, UNIT_MODEL, C[i], S[i], sig[i],
                                          K_EST)
        else:
            a[i] = controller_step(ct, t, qm[i], vm[i], R[0, i, k], R[1, i, k], R[2, i, k],
                                   MSD, UNIT_MODEL, C[i], S[i], sig[i])
        C[i, bound_at] = gam
    if (SPECIAL and K_THROUGH) or (not SPECIAL and through_model):
        joint_torque(mtype if not SPECIAL else K_MTYPE, mp, m.QH, m.VH, a, u)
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
        if K_FAULTS or (not SPECIAL and m.faults):
            ui = faulty_actuator(m.FP[i], C[0, C_T], k, ui, m.FS[i])
        u[i] = ui
        rec[J_Q, i] = q[i]
        rec[J_V, i] = v[i]
        rec[J_QD, i] = R[0, i, k]
        rec[J_QDD, i] = R[1, i, k]
        rec[J_U, i] = ui
        rec[J_A, i] = a[i]
        rec[J_P, i] = sig[i, SIG_P]
        rec[J_PDOT, i] = sig[i, SIG_PDOT]
        rec[J_COUPLING, i] = sig[i, SIG_COUPLING]
        rec[J_SIGMA_P, i] = sig[i, SIG_SIGMA_P]
        rec[J_SIGMA_Q, i] = sig[i, SIG_SIGMA_Q]
        rec[J_SAT, i] = max(sat, sig[i, SIG_SAT])
        rec[J_INVALID, i] = sig[i, SIG_INVALID]
        rec[J_D, i] = 0.0 if dkind == D_NONE else disturbance_at(dkind, t, DP[i])
        rec[J_QM, i] = qm[i]
        rec[J_VM, i] = vm[i]
        rec[J_FAULTS, i] = (m.FS[i, FS_MASK] if K_FAULTS or (not SPECIAL and m.faults)
                            else 0.0)


@jit(inline=True)
def _finite(q, v, n):
    ok = True
    for i in range(n):
        ok = ok and math.isfinite(q[i]) and math.isfinite(v[i])
    return ok


@jit(nrt=False)
def _run(jtype, mtype, ctype, pp, mp, C, S, R, x0, T, N, nsub, ulo, uhi, dk, DP,
         through_model, ball, bound_at, m, rec, setpoint, band, M, Rm, last, q, v, a, u, G, W,
         qm, vm, sig):
    """The loop of :func:`joint_loop` (``rec`` of N + 1 rows: sample ``k`` recorded into
    ``rec[k]``; ``M`` empty) and of a run of :func:`joint_lanes` (``rec`` of two rows:
    sample ``k`` into ``rec[k % 2]``, reduced to its metrics ``M``, ``Rm`` by
    :func:`joint_metrics_row` as it goes); ``q`` .. ``sig``: its work arrays.  One call per
    run, compiled without reference counting (and in a specialized kernel, with the sample
    and the plant's step inlined: nothing is passed, counted or allocated per sample; its
    work arrays and the sample's record row in its own frame, :func:`proxsmc._jit.stack_array`,
    in place of the arguments, the row copied into ``rec`` where the record is kept: 352 ->
    270 ns a sample of the arm's sweep, the same bits).  The
    two uses differ in their arrays' sizes only, not in their types: one compile serves
    both."""
    n = ulo.shape[0] if not SPECIAL else K_N
    if SPECIAL:  # the work arrays in this call's frame (_jit.stack_array): in registers
        q, v, a, u = (stack_array((K_N,)), stack_array((K_N,)), stack_array((K_N,)),
                      stack_array((K_N,)))
        G, qm, vm = stack_array((K_N,)), stack_array((K_N,)), stack_array((K_N,))
        W, sig = stack_array((10, K_N)), stack_array((K_N, N_SIG))
    for i in range(n):
        q[i] = x0[i]
        v[i] = x0[n + i]
        a[i] = 0.0
        u[i] = 0.0
        G[i] = 0.0
        for j in range(N_SIG):
            sig[i, j] = math.nan
    ring = rec.shape[0] <= N
    if SPECIAL:  # the sample's row and the last torques in the frame too (in registers:
        # the record's row is copied into rec where it is kept; a phi between a frame array
        # and rec would let LLVM assume nothing of either)
        one = stack_array((N_JSIG, K_N))
        uprev = stack_array((K_N,))
    metrics = M.shape[0] > 0
    if metrics:
        joint_metrics_start(M, Rm, last)
    h = T / nsub
    dead = 0
    for k in range(N + 1):
        t = k * T
        if SPECIAL:
            row = one
        else:
            row = rec[k & 1] if ring else rec[k]
            uprev = rec[(k + 1) & 1, J_U] if ring else rec[k - 1 if k > 0 else 0, J_U]
        _sample(k, 0, t, mtype, ctype, mp, C, S, R, q, v, a, u, G, sig, ulo, uhi, dk, DP,
                through_model, ball, bound_at, m, qm, vm, row)
        if SPECIAL and not ring:
            for j in range(N_JSIG):
                for i in range(K_N):
                    rec[k, j, i] = one[j, i]
        if metrics:
            joint_metrics_row(k, row, uprev, setpoint, x0, band, jtype, pp, M, Rm, last)
        if SPECIAL:
            for i in range(K_N):
                uprev[i] = one[J_U, i]
        if k == N:
            break
        advance_joints(jtype, dk, pp, DP, q, v, u, t, h, nsub, W)
        if dead == 0 and not _finite(q, v, n):
            dead = k + 1
    if metrics:
        joint_metrics_finish(N + 1, T, setpoint, x0, M, Rm, last)
    return dead


@jit(inline=True)
def _work(n):
    """:func:`_run`'s work arrays for ``n`` joints: ``q, v, a, u, G, W, qm, vm, sig``."""
    return (np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n),
            np.zeros((10, n)), np.zeros(n), np.zeros(n), np.zeros((n, N_SIG)))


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
    n = ulo.shape[0] if not SPECIAL else K_N
    q, v, a, u, G, W, qm, vm, sig = _work(n)
    return _run(jtype, mtype, ctype, pp, mp, C, S, R, x0, T, N, nsub, ulo, uhi, dk, DP,
                through_model, ball, bound_at, m, traj, np.zeros(n), 0.0,
                np.zeros((0, N_JM)), np.zeros(N_JR), np.zeros(n, dtype=np.int64), q, v, a, u,
                G, W, qm, vm, sig)


@jit(nogil=True)
def joint_lanes(lo, hi, jtype, mtype, ctype, PP, MP, CC, SS, RR, ri, X0, T, N, nsub, ULO,
                UHI, dk, DPP, through_model, ball, bound_at, VEL, SPP, NZZ, zi, FPP, SETP,
                band, MET, RMET, DEAD):
    """The runs ``lo .. hi-1`` of a sweep, one after the other, reduced to their metrics:
    run ``b`` is :func:`joint_loop` on its arrays (``PP[b]``, ``MP[b]``, ``CC[b]``,
    ``SS[b]``, ``RR[ri[b]]``, ``X0[b]``, ``ULO[b]``, ``UHI[b]``, ``DPP[b]``, the
    measurement chain's ``VEL[b]``, ``SPP[b]``, ``NZZ[zi[b]]``, ``FPP[b]``: the same
    samples, the same bits), recording each sample into a two-row buffer that
    :func:`joint_metrics_row` reduces as it goes (``SETP[b]``: each joint's set point, NaN
    for a moving reference; ``band``: the settling band), so that no run's record is kept.
    ``MET[b]`` (n, N_JM), ``RMET[b]`` (N_JR), ``DEAD[b]``: as :func:`joint_metric_sums`
    and :func:`joint_loop` give them.  Releases the GIL: threads run disjoint ranges."""
    n = ULO.shape[1] if not SPECIAL else K_N
    q, v, a, u, G, W, qm, vm, sig = _work(n)
    rec = np.zeros((2, N_JSIG, n))
    last = np.zeros(n, dtype=np.int64)
    for b in range(lo, hi):
        m = measure_state(VEL[b], SPP[b], NZZ[zi[b]], FPP[b])
        DEAD[b] = _run(jtype, mtype, ctype, PP[b], MP[b], CC[b], SS[b], RR[ri[b]], X0[b], T,
                       N, nsub, ULO[b], UHI[b], dk, DPP[b], through_model, ball, bound_at, m,
                       rec, SETP[b], band, MET[b], RMET[b], last, q, v, a, u, G, W, qm, vm,
                       sig)


# the metrics of each joint, computed in one pass over a run's record (proxsmc.robot
# names them: metricinfo.JOINT_METRIC_INFO): JM_*[i] per joint, JR_* of the run
(JM_RMSE, JM_MAXE, JM_IAE, JM_OVER, JM_SETTLE, JM_URMS, JM_UPEAK, JM_TV, JM_PEAKC,
 JM_SAT) = range(10)
N_JM = 10
JR_SE, JR_MAXNORM, JR_PEAKCNORM, JR_ANYSAT, JR_TIP = range(5)
N_JR = 5


@jit(inline=True)
def joint_metrics_start(M, Rm, last_out):
    """Zero the sums of :func:`joint_metrics_row` (``last_out``: each joint's last sample
    outside the settling band, -1 before any)."""
    for i in range(M.shape[0]):
        for j in range(N_JM):
            M[i, j] = 0.0
        M[i, JM_PEAKC] = -1.0
        last_out[i] = -1
    for j in range(N_JR):
        Rm[j] = 0.0
    Rm[JR_PEAKCNORM] = -1.0
    Rm[JR_TIP] = -1.0


@jit(inline=True)
def joint_metrics_row(k, row, uprev, setpoint, q0, band, jtype, pp, M, Rm, last_out):
    """Add sample ``k`` (its record ``row[J_*, i]``; ``uprev``: sample ``k - 1``'s torques) to the
    sums of :func:`joint_metric_sums`; the end effector's error from the plant ``jtype``'s
    :func:`tip_error` (parameters ``pp``; computed where it may exceed the largest so far)."""
    n = M.shape[0] if not SPECIAL else K_N
    e2 = 0.0
    c2 = 0.0
    cfin = False
    anysat = False
    for i in range(n):
        q = row[J_Q, i]
        e = row[J_QD, i] - q
        ae = abs(e)
        M[i, JM_RMSE] += e * e
        e2 += e * e
        if ae > M[i, JM_MAXE]:
            M[i, JM_MAXE] = ae
        M[i, JM_IAE] += ae
        u = row[J_U, i]
        M[i, JM_URMS] += u * u
        if abs(u) > M[i, JM_UPEAK]:
            M[i, JM_UPEAK] = abs(u)
        if k > 0:
            M[i, JM_TV] += abs(u - uprev[i])
        c = row[J_COUPLING, i]
        if math.isfinite(c):
            cfin = True
            c2 += c * c
            if abs(c) > M[i, JM_PEAKC]:
                M[i, JM_PEAKC] = abs(c)
        if row[J_SAT, i] > 0.0:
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
    if e2 > Rm[JR_MAXNORM]:  # (the squares: the root of the largest at the end, the same
        Rm[JR_MAXNORM] = e2  # bits as the largest root, the root being monotonic)
    if cfin and c2 > Rm[JR_PEAKCNORM]:
        Rm[JR_PEAKCNORM] = c2
    if anysat:
        Rm[JR_ANYSAT] += 1.0
    jt = jtype if not SPECIAL else K_JTYPE
    d = tip_error(jt, pp, row[J_Q], row[J_QD], Rm[JR_TIP])
    if d > Rm[JR_TIP]:
        Rm[JR_TIP] = d


@jit(inline=True)
def joint_metrics_finish(K, T, setpoint, q0, M, Rm, last_out):
    """The metrics from the sums of ``K`` samples (see :func:`joint_metric_sums`)."""
    for i in range(M.shape[0]):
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
    Rm[JR_MAXNORM] = math.sqrt(Rm[JR_MAXNORM])
    Rm[JR_PEAKCNORM] = math.sqrt(Rm[JR_PEAKCNORM]) if Rm[JR_PEAKCNORM] >= 0.0 else math.nan
    if not Rm[JR_TIP] >= 0.0:  # (no end effector: NaN throughout)
        Rm[JR_TIP] = math.nan


@jit(nogil=True)
def joint_metric_sums(traj, T, setpoint, q0, band, jtype, pp, M, Rm):
    """One pass over ``traj`` (N + 1, N_JSIG, n): ``M[i, JM_*]`` per joint (RMS, max and
    integral of |e|, overshoot past the set point ``setpoint[i]`` as a share of the step
    (NaN for a moving reference: ``setpoint[i]`` NaN), the settling time into
    ``band |step|`` (NaN if the run ends outside), RMS, peak and total variation per second
    of the torque, the peak |coupling| (NaN: none), the share of samples at a limit) and
    ``Rm[JR_*]`` of the run (sum of e^2 over joints and samples, max ||e||, max ||f_c||
    (NaN: none), share of samples with any joint at a limit, the largest distance between
    the end effector at ``q`` and at ``q_d``, plant ``jtype`` with parameters ``pp`` (NaN:
    the plant has no end effector in the plane))."""
    K = traj.shape[0]
    last_out = np.empty(traj.shape[2], dtype=np.int64)
    joint_metrics_start(M, Rm, last_out)
    for k in range(K):
        joint_metrics_row(k, traj[k], traj[k - 1 if k > 0 else 0, J_U], setpoint, q0, band,
                          jtype, pp, M, Rm, last_out)
    joint_metrics_finish(K, T, setpoint, q0, M, Rm, last_out)
