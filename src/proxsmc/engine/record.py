"""The closed loop's record: its columns, its metrics, the fault vector's layout and the fault
chain (each fault kind's step is its descriptor's, :mod:`proxsmc.faults`).

The loop every run goes through is :mod:`proxsmc.engine.lockstep` (specialized per kernel
key); the metrics are accumulated in it by the functions here (one definition, used by
the scalar and batch paths and by :func:`trajectory_metrics` on a recorded run).  The
previous, generic engine (Radau only, run-time dispatch) is compared against from its git
commit (``benchmarks/run.py --old-commit``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._jit import bind, dispatch, jit
from .controllers import (
    SIG_BCLAMP,
    SIG_COUPLING,
    SIG_INVALID,
    SIGNALS,
)
from .sensors import (  # noqa: F401  (the velocity modes, re-exported for the callers)
    N_SPARAM,
    N_SSTATE,
    VEL_DIFF,
    VEL_FILTERED,
    VEL_LEVANT,
    VEL_TRUE,
    velocity_measure,
)


class LaneWork(NamedTuple):
    """The work arrays of the generic lockstep kernel, for B lanes (numba types a NamedTuple
    field by field: the kernel reads them by name, at no cost)."""

    q: np.ndarray  # (B,) positions
    v: np.ndarray  # (B,) velocities
    P: np.ndarray  # (N_PPARAM, B) the plant's parameters, a row per entry
    D: np.ndarray  # (N_DPARAM, B) the disturbance's
    R: np.ndarray  # (3, B) the reference qd, qd', qd'' at t_k
    fails: np.ndarray  # (B,) failed implicit steps
    dead: np.ndarray  # (B,) bool: the lane stopped (non-finite state)
    FS: np.ndarray  # (B, N_FSTATE) the faults' state
    NB: np.ndarray  # (B,) int64: the delay buffer's length
    BQ: np.ndarray  # (B, nbuf) the delayed positions
    BV: np.ndarray  # (B, nbuf) the delayed velocities
    alone: np.ndarray  # (B,) the substep from which a lane goes on alone (a switch inside)
    U: np.ndarray  # (B,) the held input
    QM: np.ndarray  # (B,) the measured position
    VM: np.ndarray  # (B,) the measured velocity
    S: np.ndarray  # (B, N_STATE) the controllers' state
    SS: np.ndarray  # (B, N_SSTATE) the velocity estimators' state
    SIG: np.ndarray  # (B, N_SIG) the controllers' signals
    ACC: np.ndarray  # (B, N_ACC) the metrics' accumulators


class BlockWork(NamedTuple):
    """The work arrays of a specialized lockstep kernel: :class:`LaneWork`'s first twelve,
    then one block ``W`` (a row per entry: U, QM, VM, the controller state S, the sensor
    state SS, the signals SIG, the accumulators ACC, then the controller, model, sensor,
    limit and metric parameters; one base pointer, so that the lane loops need no alias
    checks between their arrays and vectorize)."""

    q: np.ndarray
    v: np.ndarray
    P: np.ndarray
    D: np.ndarray
    R: np.ndarray
    fails: np.ndarray
    dead: np.ndarray
    FS: np.ndarray
    NB: np.ndarray
    BQ: np.ndarray
    BV: np.ndarray
    alone: np.ndarray
    W: np.ndarray  # (rows, B rounded up to a row length)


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


def any_fault(fp: np.ndarray) -> bool:
    """Whether a fault vector (or a stack of them, one per row) opens any fault window."""
    return bool(np.isfinite(fp[..., 0:2 * N_FKIND:2]).any())


def no_faults() -> np.ndarray:
    """A fault vector with every window empty."""
    fp = np.zeros(N_FPARAM)
    fp[0:2 * N_FKIND:2] = np.inf
    return fp


# the fault state of a lane (or a robot's joint): the stuck sensor's held values, the valve's
# output, the last input (rate limit), the bit mask of the faults active at this sample
FS_STUCK_Q, FS_STUCK_V, FS_UVALVE, FS_UPREV, FS_MASK = range(5)
N_FSTATE = 5


MEASURE_ARGS = "fp, T, k, mask, qm, vm, fs, buf_q, buf_v"  # a measurement fault's step
ACTUATE_ARGS = "fp, T, k, mask, u, fs"  # an actuator fault's step
# filled from the fault kinds' descriptors by install_faults (proxsmc.faults): each step
# applies its fault when its bit is in ``mask`` (and keeps its state in ``fs`` either way)
measurement_fault = dispatch(globals(), "measurement_fault", "kind, " + MEASURE_ARGS, {},
                             "(qm, vm)", "The measurement fault ``kind``'s step: ``(qm, vm)``.",
                             inline="always")
actuator_fault = dispatch(globals(), "actuator_fault", "kind, " + ACTUATE_ARGS, {}, "u",
                          "The actuator fault ``kind``'s step: the input ``u`` it passes on.",
                          inline="always")


def install_faults(kinds) -> None:
    """Build :func:`measurement_fault` and :func:`actuator_fault` from the fault kinds'
    descriptors: ``(index, stage, step)`` each (``stage`` "measurement" or "actuator";
    ``step`` None: none in the loop, a fault drawn into the noise beforehand)."""
    ns = globals()
    measure, actuate = {}, {}
    for index, stage, fn in kinds:
        if fn is None:
            continue
        if stage == "measurement":
            measure[index] = f"{bind(ns, fn, 'fmeas', index)}({MEASURE_ARGS})"
        else:
            actuate[index] = f"{bind(ns, fn, 'fact', index)}({ACTUATE_ARGS})"
    measurement_fault.set_cases(measure)
    actuator_fault.set_cases(actuate)


@jit(inline=True)
def faulty_measurement(fp, T, k, qm, vm, fs, buf_q, buf_v):
    """Faults of the measurement chain at sample k (mask in ``fs``, state ``FS_*``):
    quantization -> stuck -> delay (``buf_q``, ``buf_v``: the delay line), each its
    descriptor's step (:mod:`proxsmc.faults`).  Returns ``(qm, vm)``.  One definition for the
    lockstep loop, the robots' joints and the rig emulator."""
    mask = int(fs[FS_MASK])
    qm, vm = measurement_fault(F_QUANT, fp, T, k, mask, qm, vm, fs, buf_q, buf_v)
    qm, vm = measurement_fault(F_STUCK, fp, T, k, mask, qm, vm, fs, buf_q, buf_v)
    return measurement_fault(F_DELAY, fp, T, k, mask, qm, vm, fs, buf_q, buf_v)


@jit(inline=True)
def faulty_actuator(fp, T, k, u, fs):
    """Rate limit, then the valve's state at t_k (each its descriptor's step). Returns u
    (what is held)."""
    mask = int(fs[FS_MASK])
    u = actuator_fault(F_RATE, fp, T, k, mask, u, fs)
    u = actuator_fault(F_VALVE, fp, T, k, mask, u, fs)
    fs[FS_UPREV] = u
    return u



@jit(inline=True)
def fault_on(fp, kind, t, T):
    """Sample time t inside the window [start, start + duration) (to 1e-9 T: float sums)."""
    t0 = fp[2 * kind]
    tol = 1e-9 * T
    return t >= t0 - tol and t < t0 + fp[2 * kind + 1] - tol

# metric parameters: step target, step size (target - q0), settling band (fraction of |step|)
MP_TARGET, MP_DELTA, MP_BAND = range(3)



# metric accumulator layout (running sums of the lockstep loop, also used by the Gym environment)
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
    accumulated exactly as the lockstep loop does (no integrator failures, not diverged)."""
    acc = np.empty(N_ACC)
    metrics_start(acc)
    N = q.shape[0] - 1
    for k in range(N + 1):
        metrics_add(acc, k, q[k], qd[k], u[k], sig[k], u_min, u_max, T, met_par)
    metrics_finish(acc, N, T, met_par, 0, 0.0, met)
