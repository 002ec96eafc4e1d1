"""Closed-loop properties of the controllers.

The coupling bound at every sample of every run, PSMC reducing to a discrete PID when
its bound never bites, the b_hat guard, ``Controller.step`` replaying the simulator's
log, and a wrong nominal model.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make_loop

from proxsmc import (
    EPSMC,
    PID,
    PMA,
    PSMC,
    SMC,
    STSMC,
    Constant,
    MassSpringDamper,
    Sensor,
    Sine,
    SMCBoundaryLayer,
    simulate,
)

T = 1e-3


def _run(loop, ref_name, ctrl, duration=0.4):
    q0 = loop.q0_far if ref_name == "constant_far" else None
    return simulate(loop.plant, ctrl, loop.refs[ref_name], duration=duration, q0=q0)


def _assert_finite_within_limits(r, plant):
    for name in ("q", "qdot", "u"):
        assert np.all(np.isfinite(r[name])), name
    assert np.all(r["u"] >= plant.u_min)
    assert np.all(r["u"] <= plant.u_max)
    assert r.metrics["diverged"] == 0.0


# ---------------------------------------------------------------------------------------
# 3. the coupling bound

@pytest.mark.parametrize("gains", ["nominal", "saturating"])
def test_epsmc_coupling_bounded_by_gamma_at_every_sample(loop, ref_name, gains):
    g = loop.epsmc if gains == "nominal" else loop.epsmc_sat
    r = _run(loop, ref_name, EPSMC(T=T, **g))
    _assert_finite_within_limits(r, loop.plant)
    # the logged coupling is K_P (p - q) + K_D (p' - q') of the logged proxy and measurement
    c = g["KP"] * (r["p"] - r["q_meas"]) + g["KD"] * (r["p_dot"] - r["qdot_meas"])
    scale = g["KP"] * (np.abs(r["p"]) + np.abs(r["q_meas"])) + g["KD"] * (
        np.abs(r["p_dot"]) + np.abs(r["qdot_meas"]) + np.abs(r["p"]) / T)
    assert np.all(np.abs(r["coupling"] - c) <= 1e-13 * scale + 1e-12 * g["Gamma"])
    assert np.all(np.abs(r["coupling"]) <= g["Gamma"])
    assert r.metrics["peak_coupling"] <= g["Gamma"]


@pytest.mark.parametrize("gains", ["nominal", "saturating"])
def test_psmc_tau_bounded_by_f_at_every_sample(loop, ref_name, gains):
    g = loop.psmc if gains == "nominal" else loop.psmc_sat
    r = _run(loop, ref_name, PSMC(T=T, **g))
    _assert_finite_within_limits(r, loop.plant)
    # tau = K_P (p - q) + K_I a + K_D (p' - q'), a_k = sum_{j<=k} T (p_j - q_j)
    e = r["p"] - r["q_meas"]
    tau = g["KP"] * e + g["KI"] * np.cumsum(T * e) + g["KD"] * (r["p_dot"] - r["qdot_meas"])
    np.testing.assert_allclose(r["coupling"], tau, rtol=1e-9, atol=1e-9 * g["F"])
    assert np.all(np.abs(r["coupling"]) <= g["F"])


def test_saturating_gains_reach_the_input_limits(loop):
    """The saturating gain sets do saturate on the far set point (so the bound tests above
    cover saturated runs)."""
    for ctrl in (EPSMC(T=T, **loop.epsmc_sat), PSMC(T=T, **loop.psmc_sat)):
        r = _run(loop, "constant_far", ctrl)
        assert r.metrics["saturated_fraction"] > 0.0
        assert np.any((r["u"] == loop.plant.u_min) | (r["u"] == loop.plant.u_max))


def test_bound_is_active_somewhere(loop):
    """The far set point drives the coupling onto its bound (the bound is not vacuous)."""
    g = dict(loop.epsmc, Gamma=0.2 * loop.epsmc["Gamma"])
    r = _run(loop, "constant_far", EPSMC(T=T, **g))
    assert np.sum(np.abs(r["coupling"]) == g["Gamma"]) >= 5


# ---------------------------------------------------------------------------------------
# 4. PSMC with a bound that never bites is a discrete PID

PID_CASES = {
    "msd": (MassSpringDamper(), dict(KP=400.0, KI=1000.0, KD=40.0), 0.0,
            Sine(amplitude=0.1, frequency=1.0, offset=0.05)),
    "pma": (PMA.from_preset("reynolds2003", mass=10.0), dict(KP=2e5, KI=2e6, KD=1e3), 330.0,
            Sine(amplitude=0.002, frequency=1.0, offset=0.034)),
}


def _pid_replay(case, F):
    plant, gains, u0, ref = PID_CASES[case]
    # measurement samples: a PID closed loop
    r = simulate(plant, PID(T=T, u0=u0, **gains), ref, duration=0.5)
    t = r["t"]
    qd = ref.evaluate(t)[0]
    qd_prev = np.concatenate([ref.evaluate(np.array([-T]))[0], qd[:-1]])
    qd_dot = (qd - qd_prev) / T  # backward difference of the reference samples
    psmc = PSMC(T=T, H=0.05, F=F, output="force", u0=u0, model=plant, **gains)
    pid = PID(T=T, u0=u0, model=plant, **gains)
    psmc.reset(r["q"][0], r["qdot"][0], p0=qd_prev[0])
    pid.reset(r["q"][0], r["qdot"][0])
    u_psmc, u_pid, tau, sat = (np.empty(len(t)) for _ in range(4))
    for k in range(len(t)):
        args = (t[k], r["q"][k], r["qdot"][k], qd[k], qd_dot[k], 0.0)
        u_psmc[k] = psmc.step(*args)
        tau[k] = psmc.signals["coupling"]
        sat[k] = psmc.signals["saturated"]
        u_pid[k] = pid.step(*args)
        sat[k] += pid.signals["saturated"]
    return u_psmc, u_pid, tau, sat


@pytest.mark.parametrize("case", sorted(PID_CASES))
def test_psmc_with_huge_bound_equals_discrete_pid(case):
    u_psmc, u_pid, _, sat = _pid_replay(case, F=1e12)
    assert np.all(sat == 0.0)  # unsaturated: the PID's anti-windup never acts
    scale = np.max(np.abs(u_pid))
    np.testing.assert_allclose(u_psmc, u_pid, rtol=1e-12, atol=1e-12 * scale)
    assert np.ptp(u_pid) > 1e-3 * scale  # a run that moves the input


@pytest.mark.parametrize("case", sorted(PID_CASES))
def test_psmc_with_small_bound_differs_from_pid(case):
    _, u_pid, _, _ = _pid_replay(case, F=1e12)
    u0 = PID_CASES[case][2]
    F = 0.3 * np.max(np.abs(u_pid - u0))
    u_psmc, u_pid, tau, _ = _pid_replay(case, F=F)
    assert np.all(np.abs(tau) <= F)
    assert np.max(np.abs(u_psmc - u_pid)) > 0.1 * F


# ---------------------------------------------------------------------------------------
# 8. the b_hat guard

def _laws():
    return {
        "epsmc": EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0),
        "psmc": PSMC(T=T, KP=4e4, KI=2e5, KD=400.0, H=0.05, F=20.0),
        "smc": SMC(T=T, H=5.0, Gamma=20.0),
        "smc-bl": SMCBoundaryLayer(T=T, H=5.0, Gamma=20.0, phi=0.01),
        "stsmc": STSMC(T=T, H=5.0, k1=5.0, k2=100.0),
        "epsmc-tde": EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, estimator="tde"),
    }


@pytest.mark.parametrize("law", ["epsmc", "psmc", "smc", "smc-bl", "stsmc", "epsmc-tde"])
@pytest.mark.parametrize("x", [0.030, 0.044, 0.0455, 0.050, 0.059])
def test_b_hat_is_clamped_beyond_the_contraction_limit(law, x):
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    _, b_raw = plant.fb(x, 0.0)
    if x >= 0.046:
        assert b_raw <= 0.0  # the physics: beyond ~45 mm more pressure cannot pull further
    ctrl = _laws()[law].with_model(plant)
    ctrl.reset(x, 0.0)
    u = ctrl.step(0.0, x, 0.0, 0.034, 0.0, 0.0)
    sig = ctrl.signals
    clamped = b_raw < plant.b_min_default
    assert sig["b_clamped"] == (1.0 if clamped else 0.0)
    assert sig["b_hat"] == (plant.b_min_default if clamped else b_raw)
    assert np.isfinite(u) and plant.u_min <= u <= plant.u_max


@pytest.mark.parametrize("law", ["epsmc", "psmc", "smc", "smc-bl", "stsmc", "epsmc-tde"])
def test_b_hat_guard_in_closed_loop_from_beyond_the_limit(law):
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    r = simulate(plant, _laws()[law], Constant(value=0.035), duration=0.5, q0=0.05)
    _assert_finite_within_limits(r, plant)
    assert r.metrics["b_clamped_fraction"] > 0.0
    assert r["b_clamped"][0] == 1.0
    assert np.all(r["b_hat"] >= plant.b_min_default)
    assert abs(r["q"][-1] - 0.035) < 2e-3  # and it recovers into the working band


def test_maglev_b_hat_not_clamped_in_normal_operation(ref_name):
    loop = make_loop("maglev")
    r = _run(loop, ref_name, EPSMC(T=T, **loop.epsmc))
    assert np.all(r["b_hat"] < 0.0)
    assert np.all(r["b_clamped"] == 0.0)
    assert r.metrics["b_clamped_fraction"] == 0.0


# ---------------------------------------------------------------------------------------
# 10. Controller.step from Python replays the simulator's log

REPLAY_CONTROLLERS = {
    "epsmc": EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0),
    "epsmc-mp": EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, m_p=0.05),
    "psmc-model": PSMC(T=T, KP=4e4, KI=2e5, KD=400.0, H=0.05, F=20.0),
    "psmc-force": PSMC(T=T, KP=2e5, KI=2e6, KD=1e3, H=0.05, F=150.0, output="force",
                       u0=330.0),
    "smc": SMC(T=T, H=5.0, Gamma=2.0),
    "smc-bl": SMCBoundaryLayer(T=T, H=5.0, Gamma=20.0, phi=0.01),
    "pid": PID(T=T, KP=2e5, KI=2e6, KD=1e3, u0=330.0),
    "stsmc-implicit": STSMC(T=T, H=20.0, k1=20.0, k2=400.0),
    "stsmc-explicit": STSMC(T=T, H=20.0, k1=20.0, k2=400.0, discretization="explicit"),
    "epsmc-tde": EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, estimator="tde",
                       tde_cutoff=80.0),
    "smc-bl-rbf": SMCBoundaryLayer(T=T, H=5.0, Gamma=20.0, phi=0.01, estimator="rbf",
                                   rbf_v_max=0.01, rbf_gain=1e4, rbf_w_max=5.0),
}


@pytest.mark.parametrize("sensor", ["exact", "noisy-difference"])
@pytest.mark.parametrize("name", sorted(REPLAY_CONTROLLERS))
def test_controller_step_replays_the_simulator_log(name, sensor):
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    model = plant.replace(mass=9.0)
    sens = Sensor() if sensor == "exact" else Sensor(noise_q=2e-6, velocity="difference",
                                                     seed=3)
    ctrl = REPLAY_CONTROLLERS[name].with_model(model)
    r = simulate(plant, ctrl, Sine(amplitude=0.002, frequency=1.0, offset=0.034),
                 duration=0.3, q0=0.033, sensor=sens)
    fresh = REPLAY_CONTROLLERS[name].with_model(model)
    fresh.reset(r["q_meas"][0], r["qdot_meas"][0])
    n = len(r["t"])
    u = np.empty(n)
    sig = {k: np.empty(n) for k in ("p", "coupling", "u_cmd", "sigma_q")}
    for k in range(n):
        u[k] = fresh.step(r["t"][k], r["q_meas"][k], r["qdot_meas"][k], r["qd"][k],
                          r["qd_dot"][k], r["qd_ddot"][k])
        s = fresh.signals
        for key in sig:
            sig[key][k] = s[key]
    np.testing.assert_array_equal(u, r["u"])
    for key in sig:
        np.testing.assert_array_equal(sig[key], r[key], err_msg=key)
    assert np.ptp(r["u"]) > 0.0


def test_proxy_starts_at_the_first_measurement():
    """p_{-1} = q_0: with the reference on the measurement and at rest, nothing moves."""
    plant = MassSpringDamper()
    ctrl = EPSMC(T=T, KP=400.0, KD=40.0, H=5.0, Gamma=20.0, model=plant)
    ctrl.reset(0.2, 0.0)
    assert ctrl.state[0] == 0.2
    u = ctrl.step(0.0, 0.2, 0.0, 0.2, 0.0, 0.0)
    assert ctrl.signals["p"] == 0.2
    assert ctrl.signals["coupling"] == 0.0
    f, b = plant.fb(0.2, 0.0)
    assert u == pytest.approx(-f / b, rel=1e-15)  # only the model's static term
    ctrl.reset(0.2, 0.0, p0=0.25)
    assert ctrl.state[0] == 0.25


# ---------------------------------------------------------------------------------------
# 7. a wrong nominal model

@pytest.mark.parametrize("law", ["epsmc", "psmc"])
def test_wrong_nominal_model_differs_but_stays_bounded(law):
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    base = _laws()[law]
    bound = 20.0
    ref = Sine(amplitude=0.002, frequency=1.0, offset=0.034)
    exact = simulate(plant, base, ref, duration=0.5)
    wrong = simulate(plant, base.with_model(plant.replace(mass=8.0)), ref, duration=0.5)
    assert wrong.scenario["model"] == {"mass": 8.0}
    for r in (exact, wrong):
        _assert_finite_within_limits(r, plant)
        assert np.all(np.abs(r["coupling"]) <= bound)
    assert np.max(np.abs(wrong["q"] - exact["q"])) > 1e-6
    assert np.max(np.abs(wrong["u"] - exact["u"])) > 1.0
