"""Guards in every controller, scalar and batch paths alike.

Promises (safety issue): the output is always finite and inside ``[u_min, u_max]``; a
non-finite or out-of-range measurement never reaches the output (policy ``hold`` /
``safe``, counted, recovered from, proxy state untouched); ``b_hat`` of the wrong sign or
near zero is clamped and counted; the EPSMC coupling ``|K_P (p-q) + K_D (p'-q')| <= Gamma``
and the PSMC ``|tau| <= F`` hold at every sample, faults included; no exception escapes.

Three paths: ``Controller.step`` from Python (scalar), ``proxsmc.simulate`` (the compiled
loop) and the batch engine ``proxsmc.batch.kernel.simulate_runs`` (many runs side by
side); the pure-Python loop of user-defined plants as a fourth.  Every run is also
replayed through the scalar path (:func:`safety_cases.replay`), which must give the loop's
outputs bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from reliability import FIGURES, PROFILE, examples, reliability_session  # noqa: F401
from safety_cases import (
    CONTROLLER_KINDS,
    PERIODS,
    PLANT_KINDS,
    PMA_GAINS,
    VELOCITIES,
    Case,
    cases,
    check_run,
    check_run_fast,
    check_signals,
    controllers,
    data_of,
    plants,
    record_and_assert,
    replay,
)

from proxsmc import (
    EPSMC,
    PMA,
    PSMC,
    SMC,
    CallablePlant,
    MassSpringDamper,
    ParameterError,
    Sensor,
    Sine,
    SMCBoundaryLayer,
)
from proxsmc.batch.kernel import simulate_runs
from proxsmc.engine import record as E
from proxsmc.faults import Faults
from proxsmc.simulate import execute, prepare, simulate

pytestmark = pytest.mark.filterwarnings("ignore::proxsmc.RangeWarning")



def _prepared(figure: str, case: Case):
    """The case's prepared run, or None when it is refused before it starts with a clear
    ``ParameterError`` (a setup the engine cannot integrate, e.g. a maglev starting at the
    magnet, where b is infinite): counted as refused, not as a run.  Any other exception
    is an escape."""
    try:
        return prepare(case.plant, case.controller, case.reference, **case.options())
    except ParameterError:
        FIGURES.add(figure, refused_setups=1)
        return None
    except Exception:
        FIGURES.add(figure, escaped_exceptions=1)
        raise


def _simulate_checked(figure: str, case: Case):
    if _prepared(figure, case) is None:
        return None
    try:
        res = simulate(case.plant, case.controller, case.reference, **case.options())
    except Exception:
        FIGURES.add(figure, escaped_exceptions=1)
        raise
    counts = check_run(case.plant, case.controller, res.data, res.metrics, case.fault_table)
    record_and_assert(FIGURES, figure, counts, repr(case))
    return res


# -- the compiled loop ------------------------------------------------------------------
@examples(2.0)
@given(case=cases())
def test_random_closed_loops_keep_every_guard(case):
    """Random plant (every type), controller, gains, model error, reference, initial state,
    sensor and fault schedule through ``proxsmc.simulate``: every guard at every sample."""
    _simulate_checked("simulate", case)


@examples(0.4)
@given(data=st.data(), plant_kind=st.sampled_from(PLANT_KINDS),
       ctrl_kind=st.sampled_from(CONTROLLER_KINDS), T=st.sampled_from(PERIODS),
       N=st.integers(20, 200), velocity=st.sampled_from(VELOCITIES), B=st.integers(2, 4))
def test_batch_runs_keep_every_guard(data, plant_kind, ctrl_kind, T, N, velocity, B):
    """Several random runs (shared plant type, law, T, N) through the batch engine
    (``simulate_runs``: the lockstep kernel, runs grouped by their compiled kernel): the
    guards hold in each, and each run equals its single-run simulation bit for bit."""
    drawn = [data.draw(cases(plant_kind, ctrl_kind, T, N, velocity)) for _ in range(B)]
    prepared = [(c, _prepared("batch", c)) for c in drawn]
    batch = [c for c, r in prepared if r is not None]
    runs = [r for _, r in prepared if r is not None]
    if not runs:
        return
    try:
        met, trajs = simulate_runs(runs, record=True)
    except Exception:
        FIGURES.add("batch", escaped_exceptions=1)
        raise
    for i, (case, run) in enumerate(zip(batch, runs, strict=True)):
        metrics = dict(zip(E.METRICS, met[i], strict=True))
        counts = check_run(case.plant, case.controller, data_of(trajs[i]), metrics,
                           case.fault_table)
        single, single_met = execute(run)
        counts["batch_vs_single_mismatches"] = int(
            not np.array_equal(single, trajs[i], equal_nan=True)
            or not np.array_equal(single_met, met[i], equal_nan=True))
        counts["batches"] = int(i == 0)
        record_and_assert(FIGURES, "batch", counts, repr(case))
        assert counts["batch_vs_single_mismatches"] == 0


LOCKSTEP_RUNS = (24, 64)  # runs per batch of the lockstep property


@examples(0.35)
@given(data=st.data(), plant_kind=st.sampled_from(PLANT_KINDS),
       ctrl_kind=st.sampled_from(CONTROLLER_KINDS), T=st.sampled_from(PERIODS),
       N=st.integers(20, 200), velocity=st.sampled_from(("true", "difference")),
       B=st.integers(*LOCKSTEP_RUNS))
def test_lockstep_batches_keep_the_guards(data, plant_kind, ctrl_kind, T, N, velocity, B):
    """Many random runs a batch (random plants of one type, gains, limits, policies, model
    errors, references, initial states, sensors, with and without faults) through the
    lockstep kernel: at every sample of every run the output is finite and inside the
    limits, the coupling bound holds, every invalid measurement is refused, no exception
    escapes; the first run also equals its own ``simulate`` bit for bit."""
    drawn = [data.draw(cases(plant_kind, ctrl_kind, T, N, velocity)) for _ in range(B)]
    prepared = [(c, _prepared("lockstep", c)) for c in drawn]
    batch = [c for c, r in prepared if r is not None]
    runs = [r for _, r in prepared if r is not None]
    if not runs:
        return
    try:
        met, trajs = simulate_runs(runs, record=True)
    except Exception:
        FIGURES.add("lockstep", escaped_exceptions=1)
        raise
    for i, case in enumerate(batch):
        metrics = dict(zip(E.METRICS, met[i], strict=True))
        counts = check_run_fast(case.plant, case.controller, data_of(trajs[i]), metrics)
        counts["batches"] = int(i == 0)
        counts["with_faults"] = int(bool(case.fault_table))
        if i == 0:
            single, single_met = execute(runs[0])
            counts["batch_vs_single_mismatches"] = int(
                not np.array_equal(single, trajs[0], equal_nan=True)
                or not np.array_equal(single_met, met[0], equal_nan=True))
        record_and_assert(FIGURES, "lockstep", counts, repr(case))


@pytest.mark.skipif(PROFILE == "ci", reason="compiles a dozen specialized kernels: the "
                    "thorough profile's job (CI covers the same template through the generic "
                    "kernel and tests/test_kernel_specialize.py holds the two bitwise equal)")
@examples(0.06)
@given(data=st.data(), ctrl_kind=st.sampled_from(("epsmc", "psmc")), N=st.integers(20, 200),
       B=st.integers(*LOCKSTEP_RUNS))
def test_specialized_lockstep_batches_keep_the_guards(data, ctrl_kind, N, B):
    """The same guards through the SPECIALIZED lockstep kernels (compiled per plant, law,
    integrator, noise and faults; what big sweeps use), forced for any batch size: random
    PMA runs under EPSMC or PSMC, T = 1 ms, with and without noise and faults."""
    from proxsmc.engine import specialize

    batch = [data.draw(cases("pma", ctrl_kind, 1e-3, N, "true")) for _ in range(B)]
    prepared = [(c, _prepared("specialized", c)) for c in batch]
    batch = [c for c, r in prepared if r is not None]
    runs = [r for _, r in prepared if r is not None]
    if not runs:
        return
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(specialize, "KERNELS", "specialized")
        try:
            met, trajs = simulate_runs(runs, record=True)
        except Exception:
            FIGURES.add("specialized", escaped_exceptions=1)
            raise
    for i, case in enumerate(batch):
        metrics = dict(zip(E.METRICS, met[i], strict=True))
        counts = check_run_fast(case.plant, case.controller, data_of(trajs[i]), metrics)
        counts["batches"] = int(i == 0)
        counts["with_faults"] = int(bool(case.fault_table))
        if i == 0:  # the generic kernel (what execute uses for one run) gives the same bits
            single, single_met = execute(runs[0])
            counts["batch_vs_single_mismatches"] = int(
                not np.array_equal(single, trajs[0], equal_nan=True)
                or not np.array_equal(single_met, met[0], equal_nan=True))
        record_and_assert(FIGURES, "specialized", counts, repr(case))


# -- the scalar path ----------------------------------------------------------------------
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
NON_FINITE = st.sampled_from((math.nan, math.inf, -math.inf))


def _sample(plant, draw):
    """One measurement + reference: mostly valid, often with one field corrupted (NaN, inf,
    outside the declared range, huge, or any float at all)."""
    lo, hi = plant.q_range
    lo, hi = max(lo, -1e3), min(hi, 1e3)
    w = hi - lo
    x = {"q_meas": draw(st.floats(lo, hi)), "qdot_meas": draw(st.floats(-10 * w, 10 * w)),
         "qd": draw(st.floats(lo, hi)), "qd_dot": draw(st.floats(-10 * w, 10 * w)),
         "qd_ddot": draw(st.floats(-100 * w, 100 * w))}
    field = draw(st.sampled_from((None, None, None) + tuple(x)))
    if field == "q_meas":
        x[field] = draw(st.one_of(NON_FINITE, ANY_FLOAT, st.floats(hi, hi + w),
                                  st.floats(lo - w, lo),
                                  st.sampled_from((np.nextafter(lo, -np.inf),
                                                   np.nextafter(hi, np.inf)))))
    elif field is not None:
        x[field] = draw(st.one_of(NON_FINITE, ANY_FLOAT, st.floats(-1e300, 1e300)))
    return x


@examples(2.0)
@given(data=st.data())
def test_controller_step_with_any_measurement(data):
    """``Controller.step`` from Python with arbitrary measurements and references (NaN,
    inf, out of range, huge): the output is finite and inside the limits, a refused sample
    leaves the state untouched and gives the hold/safe output, the guards hold."""
    plant = data.draw(plants())
    ctrl = data.draw(controllers(plant))
    n = data.draw(st.integers(1, 80))
    rows = [_sample(plant, data.draw) for _ in range(n)]
    d = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    d["t"] = np.arange(n) * ctrl.T
    try:
        rp = replay(ctrl, d, n)
    except Exception:
        FIGURES.add("scalar", escaped_exceptions=1)
        raise
    counts = check_signals(ctrl, d, rp, rp["u"])
    for key in ("policy_violations", "state_corruptions", "unflagged_invalid"):
        counts[key] = rp[key]
    counts.update(sequences=1, samples=n, refused_measurements=int(rp["bad_meas"].sum()),
                  invalid_samples=int(np.sum(rp["invalid"] == 1.0)),
                  law_nonfinite=int(np.sum((rp["invalid"] == 1.0) & ~rp["bad_meas"])))
    record_and_assert(FIGURES, "scalar", counts, f"{ctrl!r} on {plant!r}")


def test_refused_sample_never_reaches_output_or_state():
    """One NaN, inf or out-of-range sample in the middle of a run, each law and policy: the
    output is the last valid one (hold) or u_safe, the state is untouched, and every later
    output is exactly that of a controller that never saw the bad sample."""
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    ref = Sine(amplitude=0.003, frequency=0.5, offset=0.034)
    t = np.arange(40) * 1e-3
    qd, qd1, qd2 = ref.evaluate(t)
    q = qd + 2e-4 * np.cos(30 * t)
    v = np.gradient(q, t)
    n_checked = 0
    for cls, gains in PMA_GAINS.values():
        for policy in ("hold", "safe"):
            for bad in (math.nan, math.inf, -math.inf, 0.07, -0.001):
                faulty = cls(T=1e-3, model=plant, on_invalid=policy, u_safe=250.0, **gains)
                skipping = faulty.replace()
                faulty.reset(q[0], v[0])
                skipping.reset(q[0], v[0])
                u_prev = math.nan
                for k in range(len(t)):
                    if k == 20:  # the bad sample: only the faulty copy sees it
                        before = faulty.state
                        u_bad = faulty.step(t[k], bad, v[k], qd[k], qd1[k], qd2[k])
                        assert np.array_equal(faulty.state, before)
                        assert faulty.signals["invalid"] == 1.0
                        assert u_bad == (u_prev if policy == "hold" else 250.0)
                        n_checked += 1
                        continue
                    u_prev = skipping.step(t[k], q[k], v[k], qd[k], qd1[k], qd2[k])
                    assert faulty.step(t[k], q[k], v[k], qd[k], qd1[k], qd2[k]) == u_prev
                    assert faulty.signals["invalid"] == 0.0
                    assert np.array_equal(faulty.state, skipping.state)
    FIGURES.add("policy_unit", bad_samples=n_checked)


# -- b_hat guard ----------------------------------------------------------------------------
def test_pma_b_hat_wrong_sign_is_clamped_and_counted():
    """The PMA's input gain b = (F1 - B1 x' - K1 x)/M changes sign near x = F1/K1 = 45 mm:
    there the model-based laws divide by +b_min instead, flag it, and count it."""
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    x_flip = plant.F1 / plant.K1
    assert 0.044 < x_flip < 0.046
    _, b_below = plant.fb(x_flip - 0.002, 0.0)
    _, b_above = plant.fb(x_flip + 0.002, 0.0)
    assert b_below > 0 > b_above
    clamped = 0
    for cls, gains in ((EPSMC, dict(KP=4e4, KD=400.0, H=5.0, Gamma=20.0)),
                       (PSMC, dict(KP=4e4, KI=2e5, KD=400.0, H=0.05, F=20.0)),
                       (SMC, dict(H=5.0, Gamma=20.0)),
                       (SMCBoundaryLayer, dict(H=5.0, Gamma=20.0, phi=0.01))):
        c = cls(T=1e-3, model=plant, **gains)
        c.reset(x_flip + 0.002, 0.0)
        u = c.step(0.0, x_flip + 0.002, 0.0, 0.05, 0.0, 0.0)
        s = c.signals
        assert s["b_clamped"] == 1.0 and s["b_hat"] == plant.b_min_default
        assert s["invalid"] == 0.0 and plant.u_min <= u <= plant.u_max
        clamped += 1
        # in a run that climbs past 45 mm, the metric counts the clamped samples
        res = simulate(plant, c, Sine(amplitude=0.006, frequency=1.0, offset=0.047),
                       duration=1.0, q0=0.047)
        flags = res["b_clamped"]
        frac = np.mean(flags == 1.0)
        assert frac > 0
        assert res.metrics["b_clamped_fraction"] == frac
        assert np.all(res["b_hat"][flags == 1.0] == plant.b_min_default)
        assert np.all((res["u"] >= plant.u_min) & (res["u"] <= plant.u_max))
        clamped += int(np.sum(flags == 1.0))
    FIGURES.add("b_guard_unit", clamped_samples=clamped)


# -- recovery ---------------------------------------------------------------------------


@pytest.mark.parametrize("velocity", ["true", "difference"])
@pytest.mark.parametrize("policy", ["hold", "safe"])
@pytest.mark.parametrize("kind", list(PMA_GAINS))
def test_recovery_after_nan_burst(kind, policy, velocity):
    """A 50 ms burst of NaN samples (dropout, probability 1) on PMA tracking: every sample
    of it is refused and counted, the output is the hold/safe value, the proxy state after
    the burst is the state before it, and the run converges back onto the fault-free one."""
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    model = plant.replace(mass=8.0)
    cls, gains = PMA_GAINS[kind]
    ctrl = cls(T=1e-3, model=model, on_invalid=policy, **gains)
    ref = Sine(amplitude=0.003, frequency=0.5, offset=0.034)
    opts = dict(duration=3.0, q0=0.034, sensor=Sensor(velocity=velocity))
    clean = simulate(plant, ctrl, ref, **opts)
    table = {"dropout": {"start": 0.8, "duration": 0.05}}
    res = simulate(plant, ctrl, ref, faults=Faults.from_table(table, plant), **opts)
    counts = check_run(plant, ctrl, res.data, res.metrics, table)
    t = res["t"]
    burst = (res["faults"].astype(int) & 4) != 0
    assert burst.any() and np.all(np.isnan(res["q_meas"][burst]))
    refused = res["invalid"] == 1.0
    # every NaN sample refused, and nothing else (difference velocity: one sample more,
    # the first velocity after the burst is a difference with a NaN)
    extra = np.zeros_like(burst)
    if velocity == "difference":
        extra[np.flatnonzero(burst)[-1] + 1] = True
    assert np.array_equal(refused, burst | extra)
    assert res.metrics["invalid_samples"] == np.sum(burst | extra)
    # during the burst: hold the last valid output, or vent to u_safe = the model's u_min
    k0 = np.flatnonzero(burst)[0]
    if policy == "hold":
        assert np.all(res["u"][refused] == res["u"][k0 - 1])
    else:
        assert np.all(res["u"][refused] == model.u_min)
    # the state is untouched by the burst: replay the scalar path around it
    c = ctrl.replace()
    c.reset(res["q_meas"][0], res["qdot_meas"][0])
    k_end = np.flatnonzero(refused)[-1]
    for k in range(k_end + 1):
        if k == k0:
            before = c.state
        c.step(t[k], res["q_meas"][k], res["qdot_meas"][k], res["qd"][k], res["qd_dot"][k],
               res["qd_ddot"][k])
    assert np.array_equal(c.state, before)
    # recovery: the run converges back onto the fault-free one
    gap = np.abs(res["q"] - clean["q"])
    peak = gap[(t >= 0.8) & (t < 1.2)].max()
    late = gap[t >= 2.5].max()
    e_late, e_clean = np.abs(res["e"][t >= 2.5]).max(), np.abs(clean["e"][t >= 2.5]).max()
    FIGURES.add("recovery", runs=1, burst_samples=int(burst.sum()),
                refused_samples=int(refused.sum()), **{k: counts[k] for k in (
                    "nonfinite_outputs", "out_of_range_outputs", "policy_violations",
                    "state_corruptions")})
    FIGURES.peak("recovery", late_gap_over_peak_gap=float(late / peak) if peak > 0 else 0.0,
                 late_error_over_fault_free=float(e_late / e_clean))
    assert late <= 0.1 * peak or late < 1e-7
    assert e_late <= 1.2 * e_clean + 1e-7
    record_and_assert(FIGURES, "recovery_checks", counts, f"{kind} {policy} {velocity}")


# -- the pure-Python loop (user-defined plants) -------------------------------------------
def _user_plant(nan_above=None):
    """A user plant (mass-spring-damper written by the user); f is NaN above ``nan_above``."""
    def f(q, v, t):
        if nan_above is not None and q > nan_above:
            return math.nan
        return -20.0 * q - 2.0 * v

    return CallablePlant(f_func=f, b_func=lambda q, v, t: 1.0, u_min=-50.0, u_max=50.0)


@examples(0.2)
@given(data=st.data())
def test_user_plant_python_path_keeps_every_guard(data):
    """User-defined plant and model (pure-Python loop), with a model whose f turns NaN in a
    region (the law's output is then non-finite): the same guards, faults included."""
    plant = _user_plant()
    model = _user_plant(nan_above=data.draw(st.floats(0.0, 0.3)))
    twin = MassSpringDamper(u_min=plant.u_min, u_max=plant.u_max)  # to draw gains for
    ctrl = data.draw(controllers(twin, T=2e-3)).replace(model=model)
    base = data.draw(cases("msd", None, 2e-3, data.draw(st.integers(10, 40))))
    case = Case(plant=plant, controller=ctrl, reference=base.reference, duration=base.duration,
                q0=base.q0, qdot0=base.qdot0, sensor=base.sensor,
                fault_table={k: v for k, v in base.fault_table.items() if k != "load_change"})
    _simulate_checked("python_path", case)


# -- bugs found here and since fixed (regression tests) -------------------------------------
def test_singular_initial_state_does_not_escape():
    """A maglev run starting at the magnet (q0 = 0, where b = -k/(m q^2) is infinite) must
    run (and report ``diverged``) or be refused with a ParameterError, not raise
    numpy's LinAlgError from the automatic substep choice."""
    from proxsmc import Constant, MagLev

    try:
        res = simulate(MagLev(), EPSMC(T=1e-3, KP=1e4, KD=200.0, H=10.0, Gamma=20.0),
                       Constant(value=0.01), duration=0.01, q0=0.0)
    except ParameterError:
        return
    assert np.all(np.isfinite(res["u"][np.isfinite(res["t"])]))


def test_refused_law_output_leaves_fresh_state_untouched():
    """No valid sample yet (proxy unset), then a valid position whose law output overflows
    (velocity 1e308): the sample is refused, so the state must stay as it was (the proxy
    still unset), as ``controller_step`` documents ("its state restored")."""
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    c = EPSMC(T=1e-3, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, model=plant)
    c.reset(math.nan, 0.0)
    before = c.state
    u = c.step(0.0, 0.03, 1e308, 0.03, 0.0, 0.0)
    assert c.signals["invalid"] == 1.0 and u == plant.u_min
    assert np.array_equal(c.state, before, equal_nan=True)
