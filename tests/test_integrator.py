"""The plant integrator: exact solutions, scipy Radau replays, convergence, stiffness.

Oracles: the exact piecewise-affine flow of the PMA under a held pressure (matrix
exponentials, the inflation/deflation switch located by brentq), and scipy's Radau at
rtol 1e-10 / atol 1e-12 replaying a run interval by interval on the same held inputs.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make_loop
from oracle import affine_coefficients, piecewise_affine_exact, radau_intervals, radau_replay

from proxsmc import EPSMC, PMA, MassSpringDamper, Multisine, Sine, SineDisturbance, simulate
from proxsmc.disturbances import NoDisturbance
from proxsmc.engine import integrate
from proxsmc.params import ParameterError

T = 1e-3
AGREE = 1e-8  # fraction of each signal's range


def _agreement(result, replay, rows=slice(None)):
    """max |ours - oracle| / range, for q and qdot."""
    out = []
    for i, name in enumerate(("q", "qdot")):
        err = np.abs(result[name][rows] - replay[rows, i])
        out.append(float(np.nanmax(err) / np.ptp(result[name])))
    return out


# ---------------------------------------------------------------------------------------
# one held interval against the exact flow

def test_pma_field_is_affine_within_a_mode():
    """Premise of the exact oracle: under a held pressure, q'' is affine in (q, v) within a
    velocity-sign mode (so finite differences give its coefficients exactly)."""
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    rng = np.random.default_rng(0)
    for sign in (1.0, -1.0):
        a0, aq, av = affine_coefficients(plant, 400.0, sign)
        for q, v in zip(rng.uniform(0.0, 0.05, 20), sign * rng.uniform(1e-6, 0.5, 20),
                        strict=True):
            f, b = plant.fb(q, v)
            assert f + b * 400.0 == pytest.approx(a0 + aq * q + av * v, rel=1e-12, abs=1e-11)


# (q0, v0, held pressure): contracting then decelerating through v = 0, and back
SWITCH_CASES = [(0.034, -0.005, 621.0), (0.036, 0.003, 300.0), (0.032, -0.002, 500.0),
                (0.034, 0.05, 207.0)]


@pytest.mark.parametrize("q0,v0,u", SWITCH_CASES)
def test_held_interval_matches_exact_flow_across_the_damping_switch(q0, v0, u):
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    pp, dp = plant.to_array(), NoDisturbance().to_array()
    Ti = 0.01 if abs(v0) > 0.01 else T
    q_ex, v_ex = piecewise_affine_exact(plant, q0, v0, u, Ti)
    assert np.sign(v_ex) == -np.sign(v0)  # the interval does cross the switch
    errs = []
    for nsub in (3, 6, 12) if Ti > T else (3, 6):
        q, v, ok = integrate.hold_interval(plant.ptype, pp, q0, v0, 0.0, Ti, nsub * int(Ti / T),
                                           u, dp)
        assert ok
        errs.append((abs(q - q_ex), abs(v - v_ex)))
    scale_v = max(abs(v0), abs(v_ex))
    assert errs[-1][1] <= 1e-8 * scale_v
    assert errs[-1][0] <= 1e-8 * scale_v * Ti
    # high order across the kink: doubling the substeps divides the error by > 10
    assert errs[-1][1] * 10 < errs[-2][1]


def test_held_interval_matches_exact_flow_of_a_linear_plant():
    plant = MassSpringDamper(m=1.0, c=2.0, k=2e4, u_min=-1e4, u_max=1e4)
    pp, dp = plant.to_array(), NoDisturbance().to_array()
    q_ex, v_ex = piecewise_affine_exact(plant, 0.01, 0.5, 30.0, 0.01)
    errs = []
    for nsub in (5, 10, 20):
        q, v, ok = integrate.hold_interval(plant.ptype, pp, 0.01, 0.5, 0.0, 0.01, nsub, 30.0, dp)
        errs.append(max(abs(q - q_ex) * 141.0, abs(v - v_ex)))  # in velocity units (w = 141/s)
    assert errs[-1] < 1e-9
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 4.0), orders


# ---------------------------------------------------------------------------------------
# whole runs against scipy Radau

def _case(name):
    pma = make_loop("pma")
    if name == "pma-10kg":
        return pma.plant, EPSMC(T=T, **pma.epsmc), pma.refs["sine"], None
    if name == "pma-10kg-saturating":
        return pma.plant, EPSMC(T=T, **pma.epsmc_sat), pma.refs["min_jerk"], None
    if name == "pma-sine-disturbance":
        return (pma.plant, EPSMC(T=T, **pma.epsmc), pma.refs["sine"],
                SineDisturbance(amplitude=0.5, frequency=3.0, phase=0.3))
    loop = make_loop(name)
    return loop.plant, EPSMC(T=T, **loop.epsmc), loop.refs["sine"], None


@pytest.mark.parametrize("name", ["pma-10kg", "pma-10kg-saturating", "pma-sine-disturbance",
                                  "pendulum", "msd"])
def test_simulation_agrees_with_radau_replay(name):
    plant, ctrl, ref, dist = _case(name)
    r = simulate(plant, ctrl, ref, duration=0.3, disturbance=dist)
    rep = radau_replay(plant, r, disturbance=dist)
    err = _agreement(r, rep)
    assert max(err) <= AGREE, err


@pytest.mark.parametrize("name", [
    "pma-10kg", "pma-sine-disturbance", "pendulum", "msd", "maglev", "pma-10kg-saturating"])
def test_integrator_reports_no_failure(name):
    plant, ctrl, ref, dist = _case(name)
    r = simulate(plant, ctrl, ref, duration=0.3, disturbance=dist)
    assert r.metrics["integrator_failures"] == 0


def test_newton_converges_at_rest():
    """Near equilibrium (v ~ 1e-15 m/s, the input holding the static contraction) every
    held interval must report convergence: its result is exact to rounding."""
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    pp, dp = plant.to_array(), NoDisturbance().to_array()
    failed = []
    for P in np.linspace(210.0, 600.0, 14):
        x = plant.static_contraction(P)
        for v in (0.0, 1e-15, -1e-15, 1e-12, -1e-12):
            for nsub in (1, 3):
                q, v1, ok = integrate.hold_interval(plant.ptype, pp, x, v, 0.0, T, nsub, P, dp)
                assert abs(q - x) < 1e-14 and abs(v1) < 1e-11
                if not ok:
                    failed.append((P, v, nsub))
    assert not failed, f"{len(failed)} spurious failures, e.g. {failed[:3]}"


def test_unstable_maglev_agrees_with_radau_interval_by_interval():
    """Open-loop unstable (pole near +44 1/s): compared one interval at a time."""
    plant, ctrl, ref, _ = _case("maglev")
    r = simulate(plant, ctrl, ref, duration=0.3)
    rep = radau_intervals(plant, r)
    err = _agreement(r, rep)
    assert max(err) <= AGREE, err


def test_many_velocity_zero_crossings_agree_with_radau():
    """A fast multisine: the PMA switches between inflation and deflation damping often."""
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    ref = Multisine(amplitudes=[0.0005, 0.0002], frequencies=[11.0, 37.0], offset=0.034)
    r = simulate(plant, EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0), ref, duration=0.2)
    crossings = int(np.sum(np.diff(np.sign(r["qdot"])) != 0))
    assert crossings >= 12
    rep = radau_replay(plant, r)
    err = _agreement(r, rep)
    assert max(err) <= AGREE, err


def test_error_shrinks_at_high_order_with_substeps():
    """Radau's local error against scipy with 1, 2, 4 substeps: each doubling divides it by
    > 16."""
    loop = make_loop("pma")
    errs = []
    for nsub in (1, 2, 4):
        r = simulate(loop.plant, EPSMC(T=T, **loop.epsmc), loop.refs["sine"], duration=0.15,
                     substeps=nsub, integrator="radau")
        errs.append(_agreement(r, radau_intervals(loop.plant, r))[1])
    assert errs[0] > 10 * AGREE  # visible at one substep
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 4.0), (errs, orders)


# ---------------------------------------------------------------------------------------
# the stiff light PMA

def _light_pma_run(substeps=None, duration=0.2):
    plant = PMA.from_preset("reynolds2003", mass=0.2)
    ctrl = EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0)
    ref = Sine(amplitude=0.001, frequency=2.0, offset=0.040)
    return plant, simulate(plant, ctrl, ref, duration=duration, substeps=substeps)


def _rk4_replay(plant, r, h):
    """Explicit RK4 on the logged held inputs, step h (as an explicit simulator would)."""
    x = np.array([r["q"][0], r["qdot"][0]])
    n = int(round(T / h))

    def rhs(y, u):
        f, b = plant.fb(y[0], y[1])
        return np.array([y[1], f + b * u])

    with np.errstate(all="ignore"):
        for u in r["u"][:-1]:
            for _ in range(n):
                k1 = rhs(x, u)
                k2 = rhs(x + 0.5 * h * k1, u)
                k3 = rhs(x + 0.5 * h * k2, u)
                k4 = rhs(x + h * k3, u)
                x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            if not np.all(np.isfinite(x)) or abs(x[0]) > 1.0:
                return False
    return True


def test_light_pma_is_stiff():
    plant = PMA.from_preset("reynolds2003", mass=0.2)
    assert plant.spectral_radius(0.040, 0.0) > 1e4


@pytest.mark.parametrize("substeps", [None, 1], ids=["default", "one-substep"])
def test_light_pma_does_not_diverge(substeps):
    plant, r = _light_pma_run(substeps)
    assert r.metrics["diverged"] == 0.0
    for name in ("q", "qdot", "u"):
        assert np.all(np.isfinite(r[name]))
    lo, hi = plant.reachable_band()
    assert np.all((r["q"] > lo - 5e-3) & (r["q"] < hi + 5e-3))


def test_explicit_rk4_diverges_on_the_light_pma():
    """The same held inputs, integrated by explicit RK4 at the control period: it blows up,
    so the test above is meaningful."""
    plant, r = _light_pma_run()
    assert not _rk4_replay(plant, r, h=T)


def test_light_pma_agrees_with_radau_interval_by_interval():
    plant, r = _light_pma_run(duration=0.2)
    ks = list(range(0, 5)) + list(range(5, 199, 9))
    rep = radau_intervals(plant, r, intervals=ks)
    rows = np.array(ks) + 1
    err = _agreement(r, rep, rows)
    assert max(err) <= AGREE, err


# ---------------------------------------------------------------------------------------
# the explicit method: choice by stiffness, order, the kink, a broken weight

def test_auto_chooses_exact_where_affine_rk4_where_not_stiff_and_radau_where_stiff():
    heavy = PMA.from_preset("reynolds2003", mass=10.0)
    light = PMA.from_preset("reynolds2003", mass=0.2)
    # an affine plant with its input held: the exact step, heavy or stiff
    assert heavy.choose_integrator(T, 0.034) == ("exact", heavy.exact_substeps(T, 0.034))
    assert light.choose_integrator(T, 0.040) == ("exact", light.exact_substeps(T, 0.040))
    assert heavy.choose_integrator(T, 0.034, substeps=3) == ("exact", 3)
    # not allowed by the run (a valve lag): RK4 or Radau by stiffness
    method, n = heavy.choose_integrator(T, 0.034, exact=False)
    rho = heavy.spectral_radius(0.034, 0.0)
    assert method == "rk4" and T * rho / n <= 0.04 < T * rho / (n - 1)
    assert light.choose_integrator(T, 0.040, exact=False) == (
        "radau", light.suggest_substeps(T, 0.040))
    # given substeps: RK4 only where h * rho stays small, else the L-stable method
    assert heavy.choose_integrator(T, 0.034, substeps=1, exact=False)[0] == "radau"
    assert heavy.choose_integrator(T, 0.034, substeps=64, exact=False) == ("rk4", 64)
    assert heavy.choose_integrator(T, 0.034, integrator="radau") == (
        "radau", heavy.suggest_substeps(T, 0.034))
    with pytest.raises(ParameterError, match="unstable"):
        light.choose_integrator(T, 0.040, integrator="rk4", substeps=2)
    with pytest.raises(ParameterError, match="integrator must be one of"):
        heavy.choose_integrator(T, 0.034, integrator="euler")


@pytest.mark.parametrize("name", ["pma-10kg", "pendulum", "msd", "maglev"])
def test_the_run_records_the_integrator_it_ran(name):
    plant, ctrl, ref, dist = _case(name)
    r = simulate(plant, ctrl, ref, duration=0.05, disturbance=dist)
    method, n = plant.choose_integrator(T, r["q"][0])
    assert r.integrator == {"method": method, "substeps": n}
    assert r.scenario["simulation"]["integrator"] == method
    _, light = _light_pma_run(duration=0.01)
    assert light.integrator["method"] == "exact"


@pytest.mark.parametrize("q0,v0,u", SWITCH_CASES)
def test_rk4_interval_matches_exact_flow_across_the_damping_switch(q0, v0, u):
    """The switch located inside an RK4 substep: 1e-8 and fourth order across the kink."""
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    pp, dp = plant.to_array(), NoDisturbance().to_array()
    Ti = 0.01 if abs(v0) > 0.01 else T
    q_ex, v_ex = piecewise_affine_exact(plant, q0, v0, u, Ti)
    errs = []
    for nsub in (8, 16, 32):
        q, v, ok = integrate.hold(integrate.RK4, plant.ptype, -2, pp, q0, v0, 0.0, Ti,
                                  nsub * int(Ti / T), u, u, 0.0, dp)
        errs.append(abs(v - v_ex))
    scale_v = max(abs(v0), abs(v_ex))
    assert errs[-1] <= 1e-8 * scale_v
    assert errs[-1] * 10 < errs[-2] or errs[-1] <= 1e-13, errs


def test_rk4_is_fourth_order_on_a_linear_plant():
    plant = MassSpringDamper(m=1.0, c=2.0, k=2e4, u_min=-1e4, u_max=1e4)
    pp, dp = plant.to_array(), NoDisturbance().to_array()
    q_ex, v_ex = piecewise_affine_exact(plant, 0.01, 0.5, 30.0, 0.01)
    errs = []
    for nsub in (20, 40, 80):
        q, v, _ = integrate.hold(integrate.RK4, plant.ptype, -2, pp, 0.01, 0.5, 0.0, 0.01, nsub,
                                 30.0, 30.0, 0.0, dp)
        errs.append(max(abs(q - q_ex) * 141.0, abs(v - v_ex)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 3.7) & (orders < 4.4)), orders


def test_rk4_run_converges_at_fourth_order_with_substeps():
    loop = make_loop("pma")
    errs = []
    for nsub in (2, 4, 8):
        r = simulate(loop.plant, EPSMC(T=T, **loop.epsmc), loop.refs["sine"], duration=0.15,
                     substeps=nsub, integrator="rk4")
        assert r.integrator == {"method": "rk4", "substeps": nsub}
        errs.append(_agreement(r, radau_intervals(loop.plant, r))[1])
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.5), (errs, orders)


def test_a_broken_rk4_weight_fails_the_accuracy_check():
    """The exact-flow check above can fail: the same step with one weight off by 1e-4
    (pure-Python clone of the laws) misses the exact flow by far more than 1e-8."""
    from proxsmc.engine.pyloop import python_laws

    plant = PMA.from_preset("reynolds2003", mass=10.0)
    pp, dp = plant.to_array(), NoDisturbance().to_array()
    q0, v0, u = SWITCH_CASES[0]
    q_ex, v_ex = piecewise_affine_exact(plant, q0, v0, u, T)
    for w1, ok in ((1.0 / 6.0, True), (1.0 / 6.0 + 1e-4, False)):
        ns = python_laws()
        ns["RK_W1"] = w1
        q, v, _ = ns["hold"](integrate.RK4, plant.ptype, -2, pp, q0, v0, 0.0, T, 16, u, u, 0.0,
                             dp)
        assert bool(abs(v - v_ex) <= 1e-8 * max(abs(v0), abs(v_ex))) is ok


# ---------------------------------------------------------------------------------------
# the exact step of affine plants (PMA, mass-spring-damper)

def _expm_oracle(cq, cv, h):
    from scipy.linalg import expm

    return expm(np.array([[0.0, 1.0], [cq, cv]]) * h)


# (cq, cv, h): over- and underdamped, both sides of the series' reach, stiff, unstable
PROPAGATOR_CASES = [(-2500.0, -660.0, 1e-3), (-3000.0, -20.0, 1e-3), (-3000.0, -20.0, 1e-2),
                    (-1e6, -1.0, 1e-3), (-1e5, -4e4, 1e-3), (-1e8, -1e5, 1e-3),
                    (500.0, 10.0, 1e-3), (-1e3, 1e3, 1e-3), (-4e6, -4e3, 1e-3),
                    (-1e6, -2e3, 1e-3 / 1.0000001)]


@pytest.mark.parametrize("cq,cv,h", PROPAGATOR_CASES)
def test_propagator_matches_the_matrix_exponential(cq, cv, h):
    """exp(A h) of both forms (series, closed) against scipy's expm."""
    ex = _expm_oracle(cq, cv, h)
    got = np.array(integrate.propagator(cq, cv, h)).reshape(2, 2)
    scale = np.abs(ex).max()
    assert np.abs(got - ex).max() <= 1e-13 * scale, (got, ex)
    closed = np.array(integrate.propagator_matrix(*integrate.propagator_closed(cq, cv, h), cq,
                                                  cv)).reshape(2, 2)
    assert np.abs(closed - ex).max() <= 1e-13 * scale
    if integrate.series_ok(cq, cv, h):
        series = np.array(integrate.propagator_matrix(*integrate.propagator_series(cq, cv, h),
                                                      cq, cv)).reshape(2, 2)
        assert np.abs(series - ex).max() <= 1e-14 * scale


def test_propagator_series_reaches_its_bounds():
    """The series is used up to |z| = Z_SERIES and |mu h| = MUH_SERIES, and stays exact
    there (the worst corner of its domain)."""
    h = 1e-3
    for z in (integrate.Z_SERIES, -integrate.Z_SERIES):
        for muh in (integrate.MUH_SERIES, -integrate.MUH_SERIES):
            cv = 2.0 * muh / h
            cq = z / (h * h) - (0.5 * cv) ** 2
            assert integrate.series_ok(cq, cv, h)
            ex = _expm_oracle(cq, cv, h)
            series = np.array(integrate.propagator_matrix(
                *integrate.propagator_series(cq, cv, h), cq, cv)).reshape(2, 2)
            assert np.abs(series - ex).max() <= 2e-15 * np.abs(ex).max()


@pytest.mark.parametrize("q0,v0,u", SWITCH_CASES)
def test_exact_interval_matches_exact_flow_across_the_damping_switch(q0, v0, u):
    """One held interval by the exact step (one substep: the switch located inside it)
    against the oracle's expm + brentq flow."""
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    pp, dp = plant.to_array(), NoDisturbance().to_array()
    Ti = 0.01 if abs(v0) > 0.01 else T
    q_ex, v_ex = piecewise_affine_exact(plant, q0, v0, u, Ti)
    assert np.sign(v_ex) == -np.sign(v0)
    for nsub in (1, 3):
        q, v, ok = integrate.hold(integrate.EXACT, plant.ptype, integrate.DYNAMIC, pp, q0, v0,
                                  0.0, Ti, nsub, u, u, 0.0, dp)
        assert ok
        scale_v = max(abs(v0), abs(v_ex))
        assert abs(v - v_ex) <= 1e-11 * scale_v
        assert abs(q - q_ex) <= 1e-11 * scale_v * Ti


def _ivp_interval(plant, q0, v0, u, t0, h, dist):
    from scipy.integrate import solve_ivp

    mode = plant.mode(q0, v0)
    pp = plant.to_array()

    def rhs(t, x):
        return [x[1], integrate.accel(plant.ptype, pp, x[0], x[1], t, mode, u, dist.to_array())]

    sol = solve_ivp(rhs, (t0, t0 + h), [q0, v0], method="DOP853", rtol=1e-13, atol=1e-16)
    return sol.y[0, -1], sol.y[1, -1]


@pytest.mark.parametrize("dist", [
    NoDisturbance(), SineDisturbance(amplitude=2.0, frequency=3.0, phase=0.3, offset=0.1),
    SineDisturbance(amplitude=50.0, frequency=400.0),
], ids=["none", "sine", "fast-sine"])
@pytest.mark.parametrize("mass", [10.0, 0.2])
def test_exact_step_matches_a_tight_integration(dist, mass):
    """The forced response (constant and sine parts) in one mode, light and heavy loads."""
    plant = PMA.from_preset("reynolds2003", mass=mass)
    pp, dp = plant.to_array(), dist.to_array()
    q0, v0, u, t0, h = 0.036, 0.004, 450.0, 0.137, 5e-4
    q1, v1, ok = integrate.exact_step(plant.ptype, integrate.DYNAMIC, pp, q0, v0, t0, h, 1,
                                      (u, 0.0, t0, 0.0), dp)
    assert ok
    q_ex, v_ex = _ivp_interval(plant, q0, v0, u, t0, h, dist)
    assert abs(q1 - q_ex) <= 1e-13 + 1e-11 * abs(q_ex - q0)
    assert abs(v1 - v_ex) <= 1e-11 * max(abs(v0), abs(v_ex))


def test_exact_step_crosses_a_disturbance_step_inside():
    from proxsmc.disturbances import StepDisturbance

    plant = MassSpringDamper(m=1.0, c=2.0, k=2e4, u_min=-1e4, u_max=1e4)
    dist = StepDisturbance(time=0.0104, before=0.0, after=30.0)
    pp, dp = plant.to_array(), dist.to_array()
    q1, v1, ok = integrate.exact_step(plant.ptype, integrate.DYNAMIC, pp, 0.01, 0.5, 0.01,
                                      1e-3, 1, (3.0, 0.0, 0.01, 0.0), dp)
    assert ok
    qa, va = _ivp_interval(plant, 0.01, 0.5, 3.0, 0.01, 4e-4, NoDisturbance())
    qb, vb = _ivp_interval(plant, qa, va, 3.0 + 30.0, 0.0104, 6e-4, NoDisturbance())
    assert abs(q1 - qb) <= 1e-14 and abs(v1 - vb) <= 1e-12


def test_exact_step_refuses_what_it_cannot_do():
    """Forcing 'exact' on a plant without an equilibrium over its input range (k = 0), a
    plant that is not affine, or a disturbance that is not built in is refused (the step
    itself has closed forms without an equilibrium: the tests below)."""
    free = MassSpringDamper(m=1.0, c=2.0, k=0.0, u_min=-1e4, u_max=1e4)
    pma = PMA.from_preset("reynolds2003", mass=10.0)
    with pytest.raises(ParameterError, match="no equilibrium"):
        free.choose_integrator(T, 0.0, integrator="exact")
    with pytest.raises(ParameterError, match="not affine"):
        make_loop("pendulum").plant.choose_integrator(T, 0.0, integrator="exact")
    with pytest.raises(ParameterError, match="not built in"):
        pma.choose_integrator(T, 0.035, integrator="exact", exact=False)
    assert free.choose_integrator(T, 0.0)[0] == "rk4"


@pytest.mark.parametrize("c", [2.0, 0.0, 3e4], ids=["damped", "free", "stiff-damping"])
@pytest.mark.parametrize("dist", [
    NoDisturbance(), SineDisturbance(amplitude=2.0, frequency=3.0, phase=0.3, offset=0.1),
    SineDisturbance(amplitude=2.0, frequency=0.0, phase=0.7, offset=-0.4),
], ids=["none", "sine", "zero-frequency"])
def test_exact_step_without_an_equilibrium_is_closed_form(c, dist):
    """k = 0 (cq = 0: no equilibrium), with and without damping and with a sine: the ramp or
    parabola particular solution, against DOP853 at rtol 1e-13 (and the undamped, undisturbed
    case against the parabola itself)."""
    plant = MassSpringDamper(m=2.0, c=c, k=0.0, u_min=-1e4, u_max=1e4)
    pp, dp = plant.to_array(), dist.to_array()
    q0, v0, u, t0, h = 0.01, 1.0, 3.0, 0.2, 1e-3
    _, cq, _ = integrate.linear_coeffs(plant.ptype, pp, t0, 1, u)
    assert cq == 0.0
    q1, v1, ok = integrate.exact_step(plant.ptype, integrate.DYNAMIC, pp, q0, v0, t0, h, 1,
                                      (u, 0.0, t0, 0.0), dp)
    assert ok
    q_ex, v_ex = _ivp_interval(plant, q0, v0, u, t0, h, dist)
    assert abs(q1 - q_ex) <= 1e-15 + 1e-12 * abs(q_ex - q0)
    assert abs(v1 - v_ex) <= 1e-15 + 1e-12 * max(abs(v0), abs(v_ex))
    if c == 0.0 and isinstance(dist, NoDisturbance):
        a = u / plant.m
        assert abs(q1 - (q0 + v0 * h + 0.5 * a * h * h)) <= 1e-17
        assert abs(v1 - (v0 + a * h)) <= 1e-15


@pytest.mark.parametrize("phase", [0.3, 2.0])
def test_exact_step_at_an_undamped_resonance_is_closed_form(phase):
    """c = 0 and a sine at the natural frequency exactly (the steady response does not
    exist): the secular particular solution -a t cos(theta) / (2 w), against DOP853."""
    f = 7.0
    w = 2.0 * np.pi * f
    plant = MassSpringDamper(m=1.0, c=0.0, k=w * w, u_min=-1e4, u_max=1e4)
    dist = SineDisturbance(amplitude=5.0, frequency=f, phase=phase, offset=0.2)
    pp, dp = plant.to_array(), dist.to_array()
    q0, v0, t0, h = 0.01, 0.3, 0.05, 0.02
    _, cq, cv = integrate.linear_coeffs(plant.ptype, pp, t0, 1, 0.0)
    assert np.isnan(integrate.sine_response(cq, cv, 5.0, w)[0])  # resonance, exactly
    q1, v1, ok = integrate.exact_step(plant.ptype, integrate.DYNAMIC, pp, q0, v0, t0, h, 1,
                                      (0.0, 0.0, t0, 0.0), dp)
    assert ok
    q_ex, v_ex = _ivp_interval(plant, q0, v0, 0.0, t0, h, dist)
    assert abs(q1 - q_ex) <= 1e-12 * abs(q_ex - q0)
    assert abs(v1 - v_ex) <= 1e-12 * max(abs(v0), abs(v_ex))


def test_a_held_input_exact_step_compiles_no_radau(tmp_path):
    """The exact method with the input held (every kernel without faults) is closed form
    throughout: compiling it (a fresh cache, a process of its own) compiles no Radau
    iteration; only behind a moving input (EXACT_LAG, the valve lag) does it."""
    import os
    import subprocess
    import sys

    code = """if True:
        import numpy as np
        from proxsmc._jit import jit
        from proxsmc.engine import integrate as I
        from proxsmc.engine.disturbance import NONE
        from proxsmc.engine.integrate import EXACT, NO_JAC, advance
        from proxsmc.engine.plants import PMA
        from proxsmc.plants import PMA as Plant

        @jit
        def held(pp, dp):  # the constants are globals: literals, as a kernel passes them
            return advance(EXACT, PMA, NONE, pp, 0.03, 0.1, 0.0, 1e-3, (450.0, 0.0, 0.0, 0.0),
                           dp, NO_JAC)

        pp = Plant.from_preset("reynolds2003", mass=10.0).to_array()
        q, v, ok, _ = held(pp, np.zeros(5))
        assert ok and np.isfinite(q)
        print(len(I._radau.overloads), len(I.radau_by_radius.overloads))
    """
    probe = tmp_path / "probe.py"
    probe.write_text(code)
    env = dict(os.environ, PROXSMC_CACHE_DIR=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, str(probe)], capture_output=True, text=True, env=env,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.split() == ["0", "0"]


def test_exact_runs_agree_with_radau_on_the_stiff_light_pma_continuously():
    """The stiff 0.2 kg PMA by the exact step, replayed continuously by scipy Radau (no
    restart at each interval, unlike the Radau-integrator test above)."""
    plant, r = _light_pma_run(duration=0.05)
    assert r.integrator["method"] == "exact"
    rep = radau_replay(plant, r)
    assert max(_agreement(r, rep)) <= AGREE


@pytest.mark.parametrize("name", ["pma-10kg", "pma-sine-disturbance", "msd"])
def test_forced_rk4_still_agrees_with_radau_replay(name):
    """RK4 stays available (and accurate) for the affine plants where exact is the default."""
    plant, ctrl, ref, dist = _case(name)
    r = simulate(plant, ctrl, ref, duration=0.3, disturbance=dist, integrator="rk4")
    assert r.integrator["method"] == "rk4"
    err = _agreement(r, radau_replay(plant, r, disturbance=dist))
    assert max(err) <= AGREE, err


@pytest.mark.parametrize("mass", [10.0, 0.2])
def test_exact_method_behind_a_valve_lag_matches_a_tight_integration(mass):
    """The input moving through a first-order lag within the interval (no closed form):
    Radau substeps by h * rho, against DOP853 on the same lagged input."""
    from scipy.integrate import solve_ivp

    plant = PMA.from_preset("reynolds2003", mass=mass)
    pp, dp = plant.to_array(), NoDisturbance().to_array()
    q0, v0, t0, u_set, u_start, tau = 0.036, 0.004, 0.2, 450.0, 300.0, 0.02
    q1, v1, ok = integrate.hold(integrate.EXACT, plant.ptype, integrate.DYNAMIC, pp, q0, v0,
                                t0, T, 1, u_set, u_start, tau, dp)
    assert ok

    def rhs(t, x):
        u = u_set + (u_start - u_set) * np.exp(-(t - t0) / tau)
        f, b = plant.fb(x[0], x[1])
        return [x[1], f + b * u]

    sol = solve_ivp(rhs, (t0, t0 + T), [q0, v0], method="DOP853", rtol=1e-13, atol=1e-16)
    assert abs(q1 - sol.y[0, -1]) <= 1e-7 * abs(sol.y[0, -1] - q0)
    assert abs(v1 - sol.y[1, -1]) <= 1e-8 * max(abs(v0), abs(sol.y[1, -1]))


@pytest.mark.parametrize("name", ["pma", "maglev"])
def test_the_compiled_jacobians_compile_once_per_plant_type(name, monkeypatch):
    """The integrator choice's Jacobians, compiled (as after a compiled kernel has run), are
    built once per plant type: later calls compile nothing (a sweep calls them for every
    run; numba.literally called from Python would retype and fail at every call)."""
    from numba.core import event

    from proxsmc.engine import tier

    monkeypatch.setattr(tier, "interpreted_ok", lambda: False)
    plant = make_loop(name).plant
    q = float(np.mean(plant.operating_range())) if name == "maglev" else 0.033
    first = plant.spectral_radius(q, 0.0)
    with event.install_recorder("numba:compile") as rec:
        again = [plant.spectral_radius(q, 0.01 * i) for i in range(5)]
    assert rec.buffer == [], [e for e in rec.buffer][:2]
    assert again[0] == first and all(np.isfinite(again))
    # the same numbers as the interpreted Jacobians
    monkeypatch.setattr(tier, "interpreted_ok", lambda: True)
    assert plant.spectral_radius(q, 0.0) == first
