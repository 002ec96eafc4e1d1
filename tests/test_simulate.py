"""``simulate``: what the result holds, the metrics as defined, the held input, and the
pure-Python path for user-defined plants."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from conftest import make_loop
from oracle import radau_replay
from scipy.integrate import solve_ivp

import proxsmc
from proxsmc import (
    EPSMC,
    PID,
    PMA,
    PSMC,
    CallablePlant,
    MassSpringDamper,
    MinJerk,
    Sensor,
    Sine,
    Step,
    UserPlant,
    simulate,
)
from proxsmc.params import param

T = 1e-3


def _runs():
    msd = MassSpringDamper()
    pma = make_loop("pma")
    pen = make_loop("pendulum")
    mag = make_loop("maglev")
    return {
        # an underdamped step: overshoot and a finite settling time
        "msd-step-pid": dict(plant=msd, controller=PID(T=T, KP=900.0, KI=3000.0, KD=12.0),
                             reference=Step(initial=0.0, final=0.2, time=0.0), duration=1.0,
                             q0=0.0),
        "msd-step-epsmc": dict(plant=msd, controller=EPSMC(T=T, **make_loop("msd").epsmc),
                               reference=Step(initial=0.0, final=0.2, time=0.0), duration=0.6,
                               q0=0.0),
        "pma-sine": dict(plant=pma.plant, controller=EPSMC(T=T, **pma.epsmc),
                         reference=pma.refs["sine"], duration=0.4),
        "pendulum-saturating": dict(plant=pen.plant, controller=PSMC(T=T, **pen.psmc_sat),
                                    reference=pen.refs["constant_far"], q0=pen.q0_far,
                                    duration=0.5),
        "maglev-step-rise": dict(plant=mag.plant, controller=EPSMC(T=T, **mag.epsmc),
                                 reference=Step(initial=0.010, final=0.012, time=0.05,
                                                rise_time=0.1), duration=0.4),
    }


RUNS = sorted(_runs())


@pytest.fixture(scope="module")
def results():
    out = {}
    for name, kw in _runs().items():
        kw = dict(kw)
        out[name] = simulate(kw.pop("plant"), kw.pop("controller"), kw.pop("reference"), **kw)
    return out


# ---------------------------------------------------------------------------------------
# what the result holds

@pytest.mark.parametrize("name", RUNS)
def test_result_has_every_sample_and_column(results, name):
    r = results[name]
    spec = _runs()[name]
    n = int(round(spec["duration"] / T)) + 1
    for col in ("t", "q", "qdot", "u", "qd", "qd_dot", "e"):
        assert col in r.columns and r[col].shape == (n,), col
    assert set(proxsmc.COLUMNS) == set(r.columns)
    np.testing.assert_allclose(r["t"], np.arange(n) * T, rtol=1e-15, atol=0)
    qd, qd_dot, qd_ddot = spec["reference"].evaluate(r["t"])
    np.testing.assert_array_equal(r["qd"], qd)
    np.testing.assert_array_equal(r["qd_dot"], qd_dot)
    np.testing.assert_array_equal(r["e"], r["qd"] - r["q"])
    q0 = spec.get("q0", qd[0])
    assert r["q"][0] == q0 and r["qdot"][0] == 0.0
    df = r.to_pandas()
    assert list(df.columns) == list(r.columns) and len(df) == n


@pytest.mark.parametrize("name", RUNS)
def test_applied_input_is_the_saturated_command(results, name):
    r = results[name]
    plant = _runs()[name]["plant"]
    np.testing.assert_array_equal(r["u"], np.clip(r["u_cmd"], plant.u_min, plant.u_max))


# ---------------------------------------------------------------------------------------
# metrics, recomputed from the trajectory

def expected_metrics(r, spec, band=0.02):
    e, u, t = r["e"], r["u"], r["t"]
    plant = spec["plant"]
    duration = spec["duration"]
    out = {
        "rmse": math.sqrt(np.mean(e**2)),
        "max_abs_error": np.max(np.abs(e)),
        "iae": np.sum(np.abs(e)) * T,
        "tv_u_per_s": np.sum(np.abs(np.diff(u))) / duration,
        "saturated_fraction": np.mean((u <= plant.u_min) | (u >= plant.u_max)),
    }
    target = spec["reference"].setpoint()
    if target is None:
        out["overshoot"] = out["settling_time"] = math.nan
        return out
    step = target - r["q"][0]
    out["overshoot"] = max(0.0, np.max(np.sign(step) * (r["q"] - target))) / abs(step)
    inside = np.abs(r["q"] - target) <= band * abs(step)
    if not inside[-1]:
        out["settling_time"] = math.nan
    else:
        # the first sample from which the response stays inside the band
        outside = np.nonzero(~inside)[0]
        out["settling_time"] = t[outside[-1] + 1] if len(outside) else t[0]
    return out


@pytest.mark.parametrize("name", RUNS)
def test_metrics_are_as_defined(results, name):
    r = results[name]
    want = expected_metrics(r, _runs()[name])
    for key, value in want.items():
        got = r.metrics[key]
        if math.isnan(value):
            assert math.isnan(got), key
        else:
            assert got == pytest.approx(value, rel=1e-12, abs=1e-15), key
    assert r.metrics["diverged"] == 0.0


def test_metric_cases_are_not_trivial(results):
    """The runs above exercise overshoot, settling, saturation and a non-step reference."""
    m = results["msd-step-pid"].metrics
    assert m["overshoot"] > 0.05 and 0.05 < m["settling_time"] < 0.9
    assert results["pendulum-saturating"].metrics["saturated_fraction"] > 0.0
    assert math.isnan(results["pma-sine"].metrics["overshoot"])
    assert results["maglev-step-rise"].metrics["settling_time"] > 0.1


def test_settling_time_is_nan_when_not_settled():
    plant = MassSpringDamper()
    r = simulate(plant, PID(T=T, KP=900.0, KD=12.0), Step(initial=0.0, final=0.2), duration=0.1,
                 q0=0.0)
    assert abs(r["e"][-1]) > 0.02 * 0.2
    assert math.isnan(r.metrics["settling_time"])


# ---------------------------------------------------------------------------------------
# the input is held between samples (zero-order hold)

def _replay_interpolated(plant, r):
    """Replay with u interpolated linearly between samples (not what the simulator does)."""
    t, u = r["t"], r["u"]

    def rhs(s, y):
        f, b = plant.fb(y[0], y[1], s)
        return [y[1], f + b * np.interp(s, t, u)]

    sol = solve_ivp(rhs, (t[0], t[-1]), [r["q"][0], r["qdot"][0]], method="Radau",
                    t_eval=t, rtol=1e-9, atol=1e-11)
    return sol.y.T


def test_input_is_held_between_samples():
    loop = make_loop("msd")
    r = simulate(loop.plant, EPSMC(T=T, **loop.epsmc), loop.refs["sine"], duration=0.1)
    held = radau_replay(loop.plant, r)
    interp = _replay_interpolated(loop.plant, r)
    rng = np.ptp(r["q"])
    assert np.max(np.abs(held[:, 0] - r["q"])) <= 1e-8 * rng
    assert np.max(np.abs(interp[:, 0] - r["q"])) > 1e-6 * rng


# ---------------------------------------------------------------------------------------
# user-defined plants: the pure-Python path

def _callable_pma(pma, switching=False):
    if not switching:
        return CallablePlant(f_func=lambda q, v, t: pma.fb(q, v, t)[0],
                             b_func=lambda q, v, t: pma.fb(q, v, t)[1], u_min=pma.u_min,
                             u_max=pma.u_max, b_min=pma.b_min_default, q_unit="m",
                             u_unit="kPa")
    from proxsmc.engine.plants import PMA as PMA_TYPE
    from proxsmc.engine.plants import plant_fb

    pp = pma.to_array()
    return CallablePlant(f_func=lambda q, v, t, m: plant_fb(PMA_TYPE, q, v, t, m, pp)[0],
                         b_func=lambda q, v, t, m: plant_fb(PMA_TYPE, q, v, t, m, pp)[1],
                         switch_func=lambda q, v: v, u_min=pma.u_min, u_max=pma.u_max,
                         b_min=pma.b_min_default, q_unit="m", u_unit="kPa")


@pytest.mark.parametrize("ref,switching", [
    (MinJerk(start=0.032, end=0.036, duration=0.3), False),
    (Sine(amplitude=0.002, frequency=1.0, offset=0.034, phase=-0.5 * math.pi), False),
    (Sine(amplitude=0.002, frequency=1.0, offset=0.034), True),
], ids=["min-jerk", "half-sine", "sine-crossing-v0"])
def test_callable_plant_reproduces_the_builtin_pma(ref, switching):
    """A user plant with the PMA's equations (and, where v crosses 0, its switching
    function) follows the compiled built-in PMA to rounding."""
    pma = PMA.from_preset("reynolds2003", mass=10.0)
    user = _callable_pma(pma, switching)
    assert not user.compiled
    ctrl = EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0)
    # the user plant cannot take the exact step: the built-in one runs RK4 as the user's does
    a = simulate(pma, ctrl, ref, duration=0.3, integrator="rk4")
    b = simulate(user, ctrl, ref, duration=0.3, substeps=a.scenario["simulation"]["substeps"])
    assert b.integrator == a.integrator
    for name in ("q", "qdot", "u", "p", "coupling"):
        np.testing.assert_allclose(b[name], a[name], rtol=1e-12,
                                   atol=1e-12 * np.ptp(a[name]), err_msg=name)
    for key in ("rmse", "max_abs_error", "iae", "tv_u_per_s"):
        assert b.metrics[key] == pytest.approx(a.metrics[key], rel=1e-12)


@dataclass(frozen=True, kw_only=True)
class MSDWrapper(UserPlant):
    """A user plant that evaluates the built-in mass-spring-damper's equations."""

    inner: MassSpringDamper = MassSpringDamper()
    u_min: float = param("N", "lowest force", -100.0)
    u_max: float = param("N", "highest force", 100.0)

    def f(self, q, v, t):
        return self.inner.fb(q, v, t)[0]

    def b(self, q, v, t):
        return self.inner.fb(q, v, t)[1]


@dataclass(frozen=True, kw_only=True)
class Duffing(UserPlant):
    """A hardening spring: q'' = -k q - k3 q^3 - c q' + u."""

    k: float = param("1/s^2", "linear stiffness", 20.0)
    k3: float = param("1/(m^2 s^2)", "cubic stiffness", 2000.0)
    c: float = param("1/s", "damping", 1.0)
    u_min: float = param("N/kg", "lowest input", -50.0)
    u_max: float = param("N/kg", "highest input", 50.0)

    def f(self, q, v, t):
        return -self.k * q - self.k3 * q**3 - self.c * v

    def b(self, q, v, t):
        return 1.0


def test_user_plant_subclass_equals_the_builtin_plant():
    loop = make_loop("msd")
    ctrl = PSMC(T=T, **loop.psmc)
    a = simulate(loop.plant, ctrl, loop.refs["multisine"], duration=0.3, integrator="rk4")
    b = simulate(MSDWrapper(), ctrl, loop.refs["multisine"], duration=0.3,
                 substeps=a.scenario["simulation"]["substeps"])
    assert b.integrator == a.integrator
    for name in ("q", "qdot", "u", "coupling"):
        np.testing.assert_allclose(b[name], a[name], rtol=1e-12, atol=1e-12 * np.ptp(a[name]))


def test_user_plant_subclass_simulates_correctly():
    plant = Duffing()
    g = dict(KP=400.0, KD=40.0, H=5.0, Gamma=20.0)
    ref = Sine(amplitude=0.1, frequency=2.0, offset=0.1, phase=-0.5 * math.pi)  # from rest
    r = simulate(plant, EPSMC(T=T, **g), ref, duration=0.3)
    assert np.all(np.abs(r["coupling"]) <= g["Gamma"])
    assert np.all((r["u"] >= plant.u_min) & (r["u"] <= plant.u_max))
    assert r.metrics["rmse"] < 0.01
    rep = radau_replay(plant, r)
    for i, name in enumerate(("q", "qdot")):
        assert np.max(np.abs(rep[:, i] - r[name])) <= 1e-8 * np.ptp(r[name])


@pytest.mark.parametrize("name", ["pma-tracking", "pma-step", "maglev-regulation"])
def test_metrics_of_a_recorded_trajectory_equal_the_loops(name):
    """metrics_of (the Gym example's path) accumulates exactly what the loop does."""
    from proxsmc import load_scenario
    from proxsmc.simulate import metrics_of

    sc = load_scenario(name).with_values({"simulation.duration": 1.0})
    r = simulate(sc)
    m = metrics_of(sc.run(), r.data)
    for key, value in r.metrics.items():
        assert m[key] == value or (math.isnan(m[key]) and math.isnan(value)), key
    broken = dict(r.data, u=r.data["u"] * (1 + 1e-9))
    assert metrics_of(sc.run(), broken)["tv_u_per_s"] != r.metrics["tv_u_per_s"]


@pytest.mark.parametrize("sensor", [Sensor(noise_q=2e-6, velocity="filtered", cutoff=20.0),
                                    Sensor(noise_q=2e-6, velocity="levant", L=0.05)],
                         ids=["filtered", "levant"])
def test_python_path_runs_the_same_velocity_estimator(sensor):
    """A user plant (pure-Python loop) with an estimated velocity follows the compiled
    built-in PMA with the same sensor to rounding."""
    pma = PMA.from_preset("reynolds2003", mass=10.0)
    ctrl = EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0)
    ref = Sine(amplitude=0.002, frequency=1.0, offset=0.034, phase=-0.5 * math.pi)
    a = simulate(pma, ctrl, ref, duration=0.2, sensor=sensor, integrator="rk4")
    b = simulate(_callable_pma(pma), ctrl, ref, duration=0.2, sensor=sensor,
                 substeps=a.scenario["simulation"]["substeps"])
    for name in ("q", "qdot_meas", "u"):
        np.testing.assert_allclose(b[name], a[name], rtol=1e-12,
                                   atol=1e-12 * np.ptp(a[name]), err_msg=name)
    assert not np.allclose(a["qdot_meas"], a["qdot"], rtol=1e-3)
