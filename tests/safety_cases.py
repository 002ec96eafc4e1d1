"""Random closed loops and the safety invariants checked on every sample of them.

Strategies (hypothesis) draw plants of every built-in type, any controller with random
gains, limits and invalid-measurement policy, a nominal model that may be wrong, a
reference, initial state, sensor and a random ``[faults]`` schedule.  :func:`check_run`
checks one simulated run sample by sample against the promises of the safety issue, with
a scalar replay of the logged measurements through :meth:`proxsmc.Controller.step` as
the independent second path; it returns counts for :mod:`reliability`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hypothesis import strategies as st

from proxsmc import (
    EPSMC,
    PID,
    PMA,
    PSMC,
    SMC,
    STSMC,
    Constant,
    MagLev,
    MassSpringDamper,
    MinJerk,
    Multisine,
    Pendulum,
    Sensor,
    Sine,
    SMCBoundaryLayer,
    Step,
)
from proxsmc.engine import record as E
from proxsmc.engine.controllers import SIGNALS
from proxsmc.faults import FAULT_BITS, Faults
from proxsmc.sensors import VELOCITY_ESTIMATORS

PLANT_KINDS = ("pma", "pendulum", "maglev", "msd")
CONTROLLER_KINDS = ("epsmc", "psmc", "smc", "smc-bl", "stsmc", "pid")
PERIODS = (2.5e-4, 5e-4, 1e-3, 2e-3, 5e-3)
VELOCITIES = tuple(VELOCITY_ESTIMATORS)  # true, difference, filtered, levant
MASS_KEY = {"pma": "mass", "pendulum": "m", "maglev": "m", "msd": "m"}
# where references and initial positions are drawn (inside each plant's declared q_range)
NOMINAL = {"pendulum": (-1.5, 1.5), "maglev": (0.004, 0.03), "msd": (-0.5, 0.5)}
COL = {name: i for i, name in enumerate(E.COLUMNS)}
TINY = np.finfo(float).tiny  # smallest normal float: below it rounding errors are absolute
# tuned gains of every law for the PMA tracking example (T = 1 ms)
PMA_GAINS = {
    "epsmc": (EPSMC, dict(KP=4e4, KD=400.0, H=5.0, Gamma=20.0)),
    "psmc": (PSMC, dict(KP=4e4, KI=2e5, KD=400.0, H=0.05, F=20.0)),
    "smc": (SMC, dict(H=20.0, Gamma=2.0)),
    "smc-bl": (SMCBoundaryLayer, dict(H=20.0, Gamma=2.0, phi=0.01)),
    "pid": (PID, dict(KP=3e4, KI=1e5, KD=300.0, u0=400.0)),
}


def loguniform(lo: float, hi: float, scale: float = 1.0):
    """``scale`` times a log-uniform number in [lo, hi]."""
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: scale * 10.0 ** e)


def nominal_range(plant) -> tuple[float, float]:
    if plant.type_name == "pma":
        return plant.reachable_band()
    return NOMINAL[plant.type_name]


@dataclass
class Case:
    """One random closed loop (the objects ``proxsmc.simulate`` takes)."""

    plant: Any
    controller: Any  # with its nominal model set
    reference: Any
    duration: float
    q0: float | None
    qdot0: float
    sensor: Sensor
    fault_table: dict = field(default_factory=dict)

    @property
    def model(self):
        return self.controller.model

    @property
    def faults(self) -> Faults:
        return Faults.from_table(self.fault_table, self.plant)

    def options(self) -> dict:
        return dict(duration=self.duration, q0=self.q0, qdot0=self.qdot0, sensor=self.sensor,
                    faults=self.faults)


# -- strategies ---------------------------------------------------------------------------
@st.composite
def plants(draw, kind=None):
    kind = kind or draw(st.sampled_from(PLANT_KINDS))
    if kind == "pma":
        u_min = draw(st.floats(150.0, 300.0))
        u_max = draw(st.floats(u_min + 50.0, 700.0))
        return PMA.from_preset("reynolds2003", mass=draw(st.floats(1.0, 35.0)), u_min=u_min,
                               u_max=u_max)
    if kind == "pendulum":
        u_max = draw(loguniform(0.5, 50.0))
        return Pendulum(m=draw(st.floats(0.2, 5.0)), l=draw(st.floats(0.1, 1.5)),
                        c=draw(st.floats(0.0, 2.0)), u_min=-u_max * draw(st.floats(0.2, 1.0)),
                        u_max=u_max)
    if kind == "maglev":
        u_min = draw(st.floats(0.0, 0.5))
        return MagLev(m=draw(st.floats(0.01, 0.2)), k=draw(loguniform(2e-5, 5e-4)),
                      u_min=u_min, u_max=u_min + draw(st.floats(0.5, 10.0)))
    u_max = draw(loguniform(10.0, 500.0))
    return MassSpringDamper(m=draw(st.floats(0.1, 10.0)), c=draw(st.floats(0.0, 20.0)),
                            k=draw(st.floats(0.0, 200.0)), u_min=-u_max, u_max=u_max)


def _zero_or(draw, strategy, p_zero=0.2):
    return 0.0 if draw(st.floats(0.0, 1.0)) < p_zero else draw(strategy)


@st.composite
def controllers(draw, plant, kind=None, T=None):
    """Any controller with random gains, policy and limits, and a (possibly wrong) model."""
    kind = kind or draw(st.sampled_from(CONTROLLER_KINDS))
    T = T or draw(st.sampled_from(PERIODS))
    lo, hi = nominal_range(plant)
    S = hi - lo  # position scale
    U = plant.u_max - plant.u_min  # input scale
    model = plant
    if draw(st.booleans()):
        key = MASS_KEY[plant.type_name]
        model = plant.replace(**{key: getattr(plant, key) * draw(st.floats(0.5, 2.0))})
    common = dict(T=T, model=model, on_invalid=draw(st.sampled_from(("hold", "safe"))))
    if draw(st.booleans()):
        common["u_safe"] = draw(st.floats(plant.u_min, plant.u_max))
    if draw(st.booleans()):
        common["b_min"] = plant.b_min_default * draw(loguniform(1e-2, 1e2))
    if kind != "pid" and not (kind == "psmc") and draw(st.booleans()):
        # an estimator of f + d instead of the model (issue 13)
        common["estimator"] = draw(st.sampled_from(("tde", "rbf")))
        if common["estimator"] == "rbf":
            common.update(rbf_v_max=S * draw(loguniform(0.1, 100.0)), rbf_q_min=lo,
                          rbf_q_max=hi, rbf_gain=draw(loguniform(1e-3, 1e6)),
                          rbf_w_max=draw(loguniform(1e-3, 1e4)))
        if common["estimator"] == "tde" and draw(st.booleans()):
            common["tde_cutoff"] = draw(st.floats(0.5, 0.45 / T))
    if kind == "stsmc":
        disc = draw(st.sampled_from(("implicit", "explicit")))
        extra = {}
        if disc == "implicit" and draw(st.booleans()):
            extra["p_cutoff"] = draw(loguniform(0.1, 0.45 / T))  # the estimate's low-pass
        return STSMC(**common, H=draw(loguniform(0.1, 100.0)), k1=draw(loguniform(1e-2, 1e3)),
                     k2=draw(loguniform(1e-2, 1e5)), discretization=disc, **extra)
    if kind == "epsmc":
        kp = _zero_or(draw, loguniform(1.0, 1e6))
        kd = draw(loguniform(1e-2, 1e4)) if kp == 0.0 else _zero_or(draw, loguniform(1e-2, 1e4))
        return EPSMC(**common, KP=kp, KD=kd, H=draw(loguniform(0.1, 100.0)),
                     Gamma=_zero_or(draw, loguniform(1e-2, 1e5), 0.05),
                     m_p=_zero_or(draw, loguniform(1e-4, 1.0), 0.7))
    if kind == "psmc":
        if draw(st.booleans()):
            g = U / S
            return PSMC(**common, output="force", KP=g * draw(loguniform(0.1, 1e3)),
                        KI=_zero_or(draw, loguniform(0.1, 1e4, g)),
                        KD=g * draw(loguniform(1e-4, 10.0)), H=draw(loguniform(1e-3, 1.0)),
                        F=U * draw(loguniform(1e-2, 2.0)),
                        u0=draw(st.floats(plant.u_min, plant.u_max)))
        return PSMC(**common, KP=draw(loguniform(1.0, 1e6)),
                    KI=_zero_or(draw, loguniform(1.0, 1e7)), KD=draw(loguniform(1e-2, 1e4)),
                    H=draw(loguniform(1e-3, 1.0)), F=draw(loguniform(1e-2, 1e5)))
    if kind == "smc":
        return SMC(**common, H=draw(loguniform(0.1, 100.0)), Gamma=draw(loguniform(1e-2, 1e5)))
    if kind == "smc-bl":
        return SMCBoundaryLayer(**common, H=draw(loguniform(0.1, 100.0)),
                                Gamma=draw(loguniform(1e-2, 1e5)),
                                phi=S * draw(loguniform(1e-4, 10.0)))
    g = U / S
    return PID(**common, KP=g * draw(loguniform(1e-2, 1e3)),
               KI=_zero_or(draw, loguniform(1e-2, 1e4, g)),
               KD=_zero_or(draw, loguniform(1e-4, 10.0, g)),
               u0=draw(st.floats(plant.u_min, plant.u_max)))


@st.composite
def references(draw, plant, duration):
    lo, hi = nominal_range(plant)
    if draw(st.floats(0.0, 1.0)) < 0.1:  # sometimes leave the operating range
        w = 0.5 * (hi - lo)
        lo, hi = lo - w, hi + w
    kind = draw(st.sampled_from(("sine", "constant", "step", "min-jerk", "multisine")))
    point = st.floats(lo, hi)
    if kind == "sine":
        amp = draw(st.floats(0.0, 0.5 * (hi - lo)))
        mid = 0.5 * (lo + hi)
        return Sine(amplitude=amp, frequency=draw(st.floats(0.0, 5.0)),
                    offset=draw(st.floats(min(lo + amp, mid), max(hi - amp, mid))),
                    phase=draw(st.floats(-math.pi, math.pi)))
    if kind == "constant":
        return Constant(value=draw(point))
    if kind == "step":
        return Step(initial=draw(point), final=draw(point),
                    time=draw(st.floats(0.0, duration)),
                    rise_time=_zero_or(draw, st.floats(1e-3, duration), 0.5))
    if kind == "min-jerk":
        return MinJerk(start=draw(point), end=draw(point), t_start=draw(st.floats(0.0, duration)),
                       duration=draw(st.floats(1e-3, duration)))
    n = draw(st.integers(1, 3))
    amp = (hi - lo) / (2 * n)
    return Multisine(amplitudes=[draw(st.floats(0.0, amp)) for _ in range(n)],
                     frequencies=[draw(st.floats(0.0, 10.0)) for _ in range(n)],
                     phases=[draw(st.floats(-math.pi, math.pi)) for _ in range(n)],
                     offset=0.5 * (lo + hi))


def _window(draw, duration):
    w = {"start": draw(st.floats(0.0, duration))}
    if draw(st.booleans()):
        w["duration"] = draw(st.floats(1e-4, duration))
    return w


@st.composite
def fault_tables(draw, plant, duration, T):
    """A random ``[faults]`` table (each fault kind present or not)."""
    lo, hi = nominal_range(plant)
    S = hi - lo
    U = plant.u_max - plant.u_min
    params = {
        "noise_burst": lambda: dict(std_q=_zero_or(draw, loguniform(1e-5, 0.1, S)),
                                    std_qdot=_zero_or(draw, loguniform(1e-4, 10.0, S))),
        "spikes": lambda: dict(magnitude=S * draw(loguniform(1e-3, 3.0)),
                               rate=draw(loguniform(1.0, 1.0 / T))),
        "dropout": lambda: dict(probability=draw(st.floats(0.0, 1.0))),
        "stuck": dict,
        "delay": lambda: dict(samples=draw(st.integers(1, 30))),
        "quantization": lambda: dict(step=S * draw(loguniform(1e-4, 0.3))),
        "rate_limit": lambda: dict(rate=U * draw(loguniform(0.1, 1e3))),
        "valve": lambda: dict(tau=draw(loguniform(1e-4, 0.2))),
        "load_change": lambda: {MASS_KEY[plant.type_name]: getattr(
            plant, MASS_KEY[plant.type_name]) * draw(st.floats(0.3, 3.0))},
    }
    table: dict = {}
    if not draw(st.booleans()):
        return table
    table["seed"] = draw(st.integers(0, 2**32))
    for kind, make in params.items():
        if draw(st.booleans()):
            table[kind] = {**_window(draw, duration), **make()}
    return table


@st.composite
def cases(draw, plant_kind=None, controller_kind=None, T=None, N=None, velocity=None):
    """A random closed loop; the keyword arguments fix what a batch must share."""
    plant = draw(plants(plant_kind))
    ctrl = draw(controllers(plant, controller_kind, T))
    T = ctrl.T
    N = N or draw(st.integers(20, 300))
    duration = N * T
    lo, hi = nominal_range(plant)
    S = hi - lo
    r = draw(st.floats(0.0, 1.0))
    if r < 0.3:
        q0 = None  # on the reference
    elif r < 0.95:
        q0 = draw(st.floats(lo, hi))
    else:  # outside the declared measurement range: every sample refused
        qlo, qhi = plant.q_range
        q0 = draw(st.sampled_from((qlo - 0.1 * S, qhi + 0.1 * S)))
    velocity = velocity or draw(st.sampled_from(VELOCITIES))
    estimator = {}
    if velocity == "filtered":
        estimator = dict(cutoff=draw(st.floats(0.001, 0.45)) / T,
                         order=draw(st.sampled_from((1, 2))))
    elif velocity == "levant":
        estimator = dict(L=draw(loguniform(1e-2, 1e4, S)))
    sensor = Sensor(noise_q=_zero_or(draw, loguniform(1e-6, 1e-2, S), 0.6),
                    noise_qdot=_zero_or(draw, loguniform(1e-4, 1.0, S), 0.6),
                    velocity=velocity, seed=draw(st.integers(0, 2**32)), **estimator)
    return Case(plant=plant, controller=ctrl, reference=draw(references(plant, duration)),
                duration=duration, q0=q0, qdot0=_zero_or(draw, st.floats(-S, S), 0.5),
                sensor=sensor, fault_table=draw(fault_tables(plant, duration, T)))


# -- checks -------------------------------------------------------------------------------
def data_of(traj: np.ndarray) -> dict[str, np.ndarray]:
    """Columns of a kernel trajectory array, by name."""
    return {name: traj[:, i] for name, i in COL.items()}


def measurement_invalid(data: dict, model) -> np.ndarray:
    """Samples a controller must refuse, from the logged measurement (independent rule)."""
    qlo, qhi = model.q_range
    q, v = data["q_meas"], data["qdot_meas"]
    finite = np.isfinite(q) & np.isfinite(v)
    for name in ("qd", "qd_dot", "qd_ddot"):
        finite &= np.isfinite(data[name])
    with np.errstate(invalid="ignore"):
        inside = (q >= qlo) & (q <= qhi)
    return ~(finite & inside)


def coupling_bound(ctrl) -> float | None:
    """Gamma (EPSMC, massless proxy) or F (PSMC): the bound of the coupling signal."""
    if isinstance(ctrl, EPSMC) and ctrl.m_p == 0.0:
        return ctrl.Gamma
    if isinstance(ctrl, PSMC):
        return ctrl.F
    return None


def fault_windows(table: dict) -> dict[str, tuple[float, float]]:
    out = {}
    for name in FAULT_BITS:
        if name in table:
            w = table[name]
            out[name] = (w["start"], w.get("duration", math.inf))
    return out


def replay(ctrl, data: dict, n: int) -> dict[str, Any]:
    """Feed the logged measurements and references through ``Controller.step`` (the scalar
    path) and check the invalid-measurement policy at every sample.

    Returns the outputs ``u``, every signal by name, and violation counts.
    """
    c = ctrl.replace()  # a fresh copy with its own state
    model = c.model
    u_safe = c.u_safe if c.u_safe is not None else model.u_min
    bad_meas = measurement_invalid(data, model)
    t, qm, vm = data["t"], data["q_meas"], data["qdot_meas"]
    qd, qd1, qd2 = data["qd"], data["qd_dot"], data["qd_ddot"]
    c.reset(qm[0], vm[0])
    u_out = np.empty(n)
    sigs = np.empty((n, len(SIGNALS)))
    last_valid = math.nan
    policy_bad = state_bad = flag_bad = 0
    for k in range(n):
        before = c.state
        u = c.step(t[k], qm[k], vm[k], qd[k], qd1[k], qd2[k])
        s = c.signals
        sigs[k] = [s[name] for name in SIGNALS]
        u_out[k] = u
        if s["invalid"] == 1.0:
            hold = c.on_invalid == "hold" and not math.isnan(last_valid)
            policy_bad += not (u == (last_valid if hold else u_safe))
            state_bad += not np.array_equal(c.state[:3], before[:3], equal_nan=True)
        else:
            last_valid = u
        if bad_meas[k]:
            flag_bad += s["invalid"] != 1.0
            state_bad += not np.array_equal(c.state, before, equal_nan=True)
    out = {name: sigs[:, i] for i, name in enumerate(SIGNALS)}
    out.update(u=u_out, bad_meas=bad_meas, policy_violations=policy_bad,
               state_corruptions=state_bad, unflagged_invalid=flag_bad)
    return out


def check_signals(ctrl, d: dict, sig: dict, u: np.ndarray) -> dict[str, float]:
    """Output limits, coupling bound and b_hat guard on one controller's outputs/signals.

    ``d`` holds the measurements (``t``, ``q_meas``, ``qdot_meas``), ``sig`` the signals.
    """
    model = ctrl.model
    counts: dict[str, float] = {}
    counts["nonfinite_outputs"] = int(np.sum(~np.isfinite(u)))
    with np.errstate(invalid="ignore"):
        counts["out_of_range_outputs"] = int(np.sum(~((u >= model.u_min) & (u <= model.u_max))))
    # the coupling bound; for the massless EPSMC the logged coupling is the real one
    bound = coupling_bound(ctrl)
    cpl = sig["coupling"]
    has = ~np.isnan(cpl)
    viol = 0
    ratio = 0.0
    if bound is not None:
        viol += int(np.sum(~(np.abs(cpl[has]) <= bound)))
        if bound > 0 and has.any():
            ratio = float(np.max(np.abs(cpl[has])) / bound)
        if isinstance(ctrl, EPSMC):
            p, pd = sig["p"][has], sig["p_dot"][has]
            q, v = d["q_meas"][has], d["qdot_meas"][has]
            with np.errstate(all="ignore"):
                real = ctrl.KP * (p - q) + ctrl.KD * (pd - v)
                scale = ctrl.KP * (np.abs(p) + np.abs(q)) + ctrl.KD * (
                    np.abs(pd) + np.abs(v) + 2 * np.abs(p) / ctrl.T) + ctrl.Gamma
                # + tiny: in the subnormal range rounding is absolute, not relative (found by
                # the thorough profile: q' = 2.2e-313 gave |real - logged| = 1.4e-321)
                viol += int(np.sum(np.abs(real - cpl[has]) > 1e-10 * scale + TINY))
    counts["coupling_violations"] = viol
    counts["bound_checked"] = int(np.sum(has)) if bound is not None else 0
    counts["_coupling_ratio"] = ratio
    # b_hat guard: clamped exactly when the model's b has the wrong sign or is too small
    bmin = ctrl.b_min if ctrl.b_min is not None else model.b_min_default
    ran = sig["invalid"] == 0.0
    bh, bcl = sig["b_hat"][ran], sig["b_clamped"][ran]
    raw = np.array([model.fb(q, v, t)[1] for q, v, t in
                    zip(d["q_meas"][ran], d["qdot_meas"][ran], d["t"][ran], strict=True)])
    want = ~(model.b_sign * raw >= bmin)
    bad = np.sum((bcl == 1.0) != want)
    bad += np.sum(bh[want] != model.b_sign * bmin) + np.sum(bh[~want] != raw[~want])
    counts["b_guard_violations"] = int(bad)
    counts["b_clamped"] = int(np.sum(bcl == 1.0))
    return counts


def check_run(plant, ctrl, data: dict, metrics: dict, fault_table: dict) -> dict[str, float]:
    """Check one simulated run's every sample; returns counts (the VIOLATIONS must be 0)."""
    ok = np.isfinite(data["t"])  # rows after a divergence are NaN
    n = int(ok.sum())
    assert n >= 1 and np.all(ok[:n]), "simulated rows must be a prefix of the trajectory"
    d = {k: v[:n] for k, v in data.items()}
    u, up = d["u"], d["u_plant"]
    counts: dict[str, float] = {}
    # the input the actuator gets and the one the plant sees (behind a valve lag)
    with np.errstate(invalid="ignore"):
        inside = lambda x: (x >= plant.u_min) & (x <= plant.u_max)  # noqa: E731
        plant_bad = int(np.sum(~inside(u)) + np.sum(~inside(up)))
    plant_nonfinite = int(np.sum(~np.isfinite(u)) + np.sum(~np.isfinite(up)))
    # the scalar path on the same measurements: same outputs and signals, policy kept
    rp = replay(ctrl, d, n)
    counts.update(check_signals(ctrl, d, rp, rp["u"]))
    counts["nonfinite_outputs"] += plant_nonfinite
    counts["out_of_range_outputs"] += plant_bad
    for key in ("policy_violations", "state_corruptions", "unflagged_invalid"):
        counts[key] = rp[key]
    rate_on = (d["faults"].astype(np.int64) & FAULT_BITS["rate_limit"]) != 0
    rate_on[0] = False
    applied = np.clip(rp["u"], plant.u_min, plant.u_max)
    mism = int(np.sum(applied[~rate_on] != u[~rate_on]))
    for name in SIGNALS:
        mism += int(np.sum(~((rp[name] == d[name]) | (np.isnan(rp[name]) & np.isnan(d[name])))))
    counts["replay_mismatches"] = mism
    # the refused-sample counter agrees with the flags
    counts["metric_mismatches"] = int(metrics["invalid_samples"] != np.sum(d["invalid"] == 1.0))
    # the fault log: a bit per fault while (and only while) its window is open
    t = d["t"]
    mask = d["faults"].astype(np.int64)
    wrong = 0
    windows = fault_windows(fault_table)
    for name, bit in FAULT_BITS.items():
        on = (mask & bit) != 0
        if name not in windows:
            wrong += int(on.sum())
            continue
        a, dur = windows[name]
        want_on = (t >= a) & (t < a + dur)
        edge = (np.abs(t - a) < 1e-6 * ctrl.T) | (np.abs(t - (a + dur)) < 1e-6 * ctrl.T)
        wrong += int(np.sum((on != want_on) & ~edge))
    counts["fault_log_errors"] = wrong
    # what was exercised
    counts.update(
        runs=1, samples=n, invalid_samples=int(np.sum(d["invalid"] == 1.0)),
        refused_measurements=int(rp["bad_meas"].sum()),
        law_nonfinite=int(np.sum((d["invalid"] == 1.0) & ~rp["bad_meas"])),
        saturated=int(np.sum(d["saturated"] == 1.0)), fault_samples=int(np.sum(mask != 0)),
        diverged=int(metrics["diverged"] == 1.0),
        integrator_failures=int(metrics["integrator_failures"]))
    return counts


VIOLATIONS = ("nonfinite_outputs", "out_of_range_outputs", "coupling_violations",
              "policy_violations", "state_corruptions", "unflagged_invalid",
              "replay_mismatches", "metric_mismatches", "b_guard_violations",
              "fault_log_errors")


def record_and_assert(figures, name: str, counts: dict, what: str = "") -> None:
    """Record ``counts`` under figure ``name``, then assert that every violation is 0."""
    ratio = counts.pop("_coupling_ratio", None)
    figures.add(name, **counts)
    if ratio is not None:
        figures.peak(name, max_coupling_over_bound=ratio)
    bad = {k: counts[k] for k in VIOLATIONS if counts.get(k)}
    assert not bad, f"{what}: {bad}"


def check_run_fast(plant, ctrl, data: dict, metrics: dict) -> dict[str, float]:
    """The guards of one run checked with numpy alone (no scalar replay): finite outputs
    inside the input limits (actuator and plant side), the coupling bound at every sample
    (EPSMC with a massless proxy also recomputed from p, p', q, q'), every invalid
    measurement refused, the refused-sample counter.  For the many runs of the lockstep
    batches; :func:`check_run` adds the replay through ``Controller.step``."""
    ok = np.isfinite(data["t"])
    n = int(ok.sum())
    assert n >= 1 and np.all(ok[:n]), "simulated rows must be a prefix of the trajectory"
    d = {k: v[:n] for k, v in data.items()}
    u, up = d["u"], d["u_plant"]
    with np.errstate(invalid="ignore"):
        inside = lambda x: (x >= plant.u_min) & (x <= plant.u_max)  # noqa: E731
        counts = {"nonfinite_outputs": int(np.sum(~np.isfinite(u)) + np.sum(~np.isfinite(up))),
                  "out_of_range_outputs": int(np.sum(~inside(u)) + np.sum(~inside(up)))}
    bound = coupling_bound(ctrl)
    cpl = d["coupling"]
    has = ~np.isnan(cpl)
    viol = 0
    if bound is not None:
        viol = int(np.sum(~(np.abs(cpl[has]) <= bound)))
        if isinstance(ctrl, EPSMC):
            p, pd = d["p"][has], d["p_dot"][has]
            q, v = d["q_meas"][has], d["qdot_meas"][has]
            with np.errstate(all="ignore"):
                real = ctrl.KP * (p - q) + ctrl.KD * (pd - v)
                scale = ctrl.KP * (np.abs(p) + np.abs(q)) + ctrl.KD * (
                    np.abs(pd) + np.abs(v) + 2 * np.abs(p) / ctrl.T) + ctrl.Gamma
                # + tiny: in the subnormal range rounding is absolute, not relative (found by
                # the thorough profile: q' = 2.2e-313 gave |real - logged| = 1.4e-321)
                viol += int(np.sum(np.abs(real - cpl[has]) > 1e-10 * scale + TINY))
    bad = measurement_invalid(d, ctrl.model)
    refused = d["invalid"] == 1.0
    counts.update(
        coupling_violations=viol, bound_checked=int(np.sum(has)) if bound is not None else 0,
        unflagged_invalid=int(np.sum(bad & ~refused)),
        metric_mismatches=int(metrics["invalid_samples"] != np.sum(refused)),
        runs=1, samples=n, invalid_samples=int(np.sum(refused)),
        refused_measurements=int(bad.sum()),
        fault_samples=int(np.sum(d["faults"].astype(np.int64) != 0)),
        diverged=int(metrics["diverged"] == 1.0),
        integrator_failures=int(metrics["integrator_failures"]))
    return counts
