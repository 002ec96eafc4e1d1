"""Gymnasium environments: the contract (check_env), seeding, and the same closed loop as
``proxsmc.simulate`` when a PSMC drives the environment."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import proxsmc  # noqa: E402
from proxsmc.interop import gym as pg  # noqa: E402

TOL = 1e-12
COMPARED = ("q", "qdot", "u", "qd", "e", "q_meas", "qdot_meas")


def worst_rel(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def compare_with_simulate(env):
    """Largest relative difference of the env's episode from simulate's run."""
    traj = env.unwrapped.trajectory()
    ref = proxsmc.simulate(env.unwrapped.scenario)
    n = len(traj["t"]) - 1  # the last row's input is never applied
    assert n == env.unwrapped.run.N
    return max(worst_rel(traj[c][:n], ref[c][:n]) for c in COMPARED)


def run_episode(env, act, seed=0):
    obs, info = env.reset(seed=seed)
    rewards, done = [], False
    while not done:
        obs, r, terminated, truncated, info = env.step(act(obs, info))
        rewards.append(r)
        done = terminated or truncated
    return np.array(rewards), terminated, truncated


@pytest.mark.parametrize("env_id", pg.ENV_IDS)
@pytest.mark.parametrize("action", ["input", "residual"])
def test_check_env_passes(env_id, action):
    env = gym.make(env_id, action=action, q0_spread=1e-4, duration=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings count as failures, but for
        # two pieces of advice that do not apply: the action is the physical input (wrap with
        # gymnasium.wrappers.RescaleAction for [-1, 1]) and the observation is unbounded
        warnings.filterwarnings("ignore", message=".*symmetric and normalized space")
        warnings.filterwarnings("ignore", message=".*Box observation space (min|max)imum "
                                "value is (-)?infinity")
        check_env(env.unwrapped, skip_render_check=True)


def test_registered_on_import_and_through_the_module_prefix():
    assert set(pg.ENV_IDS) == {"proxsmc/PMATracking-v0", "proxsmc/PendulumTracking-v0"}
    for env_id in pg.ENV_IDS:
        assert env_id in gym.registry
    code = ("import gymnasium as g; e = g.make('proxsmc.interop.gym:proxsmc/PendulumTracking-v0',"
            " duration=0.01); print(e.reset(seed=0)[0].shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "(5,)"


@pytest.mark.parametrize("env_id", pg.ENV_IDS)
def test_psmc_policy_through_the_env_is_the_simulated_closed_loop(env_id):
    env = gym.make(env_id, duration=1.0)
    ctrl = proxsmc.load_scenario(env.unwrapped.scenario.tables).controller
    state = {"first": True}

    def policy(obs, info):
        e, e_dot, qd, qd_dot, qd_ddot = obs
        q, qdot = qd - e, qd_dot - e_dot
        if state["first"]:
            ctrl.reset(q, qdot)
            state["first"] = False
        return np.array([ctrl.step(info["t"], q, qdot, qd, qd_dot, qd_ddot)])

    rewards, terminated, truncated = run_episode(env, policy)
    assert truncated and not terminated and len(rewards) == env.unwrapped.run.N
    assert compare_with_simulate(env) <= TOL


@pytest.mark.parametrize("env_id", pg.ENV_IDS)
def test_zero_residual_is_the_scenarios_own_loop(env_id):
    env = gym.make(env_id, action="residual", duration=0.5)
    run_episode(env, lambda obs, info: np.zeros(1))
    assert compare_with_simulate(env) <= TOL


def test_difference_velocity_sensor_matches_simulate():
    sc = proxsmc.load_scenario("pendulum-tracking").with_values(
        {"sensor.velocity": "difference", "simulation.duration": 0.3})
    env = pg.TrackingEnv(sc, error_scale=0.01, action="residual")
    run_episode(env, lambda obs, info: np.zeros(1))
    assert compare_with_simulate(env) <= TOL


@pytest.mark.parametrize("sensor", [{"sensor.velocity": "filtered", "sensor.cutoff": 30.0},
                                    {"sensor.velocity": "levant", "sensor.L": 5.0}],
                         ids=["filtered", "levant"])
def test_estimated_velocity_sensors_match_simulate(sensor):
    """The env runs the simulator's velocity estimator: the closed loop is simulate's."""
    sc = proxsmc.load_scenario("pendulum-tracking").with_values(
        {**sensor, "simulation.duration": 0.3})
    env = pg.TrackingEnv(sc, error_scale=0.01, action="residual")
    run_episode(env, lambda obs, info: np.zeros(1))
    assert compare_with_simulate(env) <= TOL
    traj = env.trajectory()
    assert not np.allclose(traj["qdot_meas"], traj["qdot"], rtol=1e-6, atol=0.0)


def test_noisy_positions_reach_the_observation_through_the_estimator():
    from proxsmc.engine import sensors as S

    sc = proxsmc.load_scenario("pma-tracking").with_values(
        {"sensor.noise_q": 2e-6, "sensor.velocity": "levant", "sensor.L": 0.03,
         "simulation.duration": 0.2})
    env = pg.TrackingEnv(sc, error_scale=1e-3)
    obs, _ = env.reset(seed=4)
    rates = [obs[3] - obs[1]]
    for _ in range(env.run.N):
        obs = env.step(np.array([400.0]))[0]
        rates.append(obs[3] - obs[1])
    traj = env.trajectory()
    want = S.velocity_series(S.VEL_LEVANT, traj["q_meas"], traj["qdot_meas"][0], env.run.T,
                             env.run.sensor.to_array(env.run.T))
    np.testing.assert_array_equal(traj["qdot_meas"], want)
    np.testing.assert_allclose(rates, want, rtol=0.0, atol=1e-15)


def test_a_wrong_action_is_seen_by_the_comparison():
    env = gym.make("proxsmc/PMATracking-v0", action="residual", duration=0.2)
    run_episode(env, lambda obs, info: np.array([1e-6]))
    assert compare_with_simulate(env) > TOL


def test_seeding_determines_the_episode():
    sc = proxsmc.load_scenario("pendulum-tracking").with_values({"sensor.noise_q": 1e-3})
    env = pg.TrackingEnv(sc, error_scale=0.01, q0_spread=0.05, duration=0.05)

    def episode(seed):
        obs0, _ = env.reset(seed=seed)
        obs = [obs0] + [env.step(np.array([1.0]))[0] for _ in range(20)]
        return np.array(obs), env.trajectory()["q"][0]

    a, q0a = episode(1)
    b, q0b = episode(1)
    c, q0c = episode(2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and q0a != q0c
    assert abs(q0a - env.run.q0) <= 0.05 and abs(q0c - env.run.q0) <= 0.05


def test_observation_reward_and_info():
    env = pg.TrackingEnv("pma-tracking", error_scale=1e-3, effort_weight=0.5, duration=0.01)
    obs, info = env.reset(seed=0)
    qd, qd_d, qd_dd = env.run.ref_array()[:, 0]
    np.testing.assert_array_equal(obs, [qd - info["q_meas"], qd_d - info["qdot_meas"], qd,
                                        qd_d, qd_dd])
    span = env.run.plant.u_max - env.run.plant.u_min
    u_prev = None
    for u in (400.0, 420.0, 380.0):
        obs, r, *_, info = env.step(np.array([u]))
        assert info["u"] == u
        e = obs[2] - info["q"]  # the true error at t_{k+1}
        expected = -min((e / 1e-3) ** 2, 1.0)
        if u_prev is not None:
            expected -= 0.5 * ((u - u_prev) / span) ** 2
        assert r == pytest.approx(expected, rel=1e-12, abs=1e-15)
        u_prev = u
    # the actuator saturates an input beyond the limits
    _, _, *_, info = env.step(np.array([1e4]))
    assert info["u"] == env.run.plant.u_max


def test_leaving_the_operating_range_terminates_with_the_remaining_penalty():
    env = gym.make("proxsmc/PendulumTracking-v0", duration=3.0)
    rewards, terminated, truncated = run_episode(env, lambda obs, info: np.array([20.0]))
    n_left = env.unwrapped.run.N - len(rewards)
    assert terminated and not truncated and n_left > 0
    assert rewards[-1] <= -n_left
    assert np.all(rewards[:-1] >= -1.0)
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(np.array([0.0]))


def test_bad_arguments_are_refused():
    with pytest.raises(proxsmc.ParameterError, match="action"):
        pg.TrackingEnv("pma-tracking", error_scale=1e-3, action="torque")
    with pytest.raises(proxsmc.ParameterError, match="error_scale"):
        pg.TrackingEnv("pma-tracking", error_scale=0.0)
    sc = proxsmc.load_scenario("pma-tracking").with_values(
        {"faults.stuck": {"start": 1.0, "duration": 0.1}})
    with pytest.raises(proxsmc.ParameterError, match="faults"):
        pg.TrackingEnv(sc, error_scale=1e-3)
    env = pg.TrackingEnv("pma-tracking", error_scale=1e-3, duration=0.01)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([400.0]))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan]))


def test_example_psmc_policy_gets_the_metrics_of_simulate():
    """docs/examples/gym_psmc_policy.py: a PSMC policy through the env reproduces
    simulate's trajectory and, through the simulator's metric code, its metrics (exit 0)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs" / "examples" / "gym_psmc_policy.py"
    spec = importlib.util.spec_from_file_location("gym_psmc_policy", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--duration", "0.5"]) == 0
    assert mod.main(["--env", "proxsmc/PendulumTracking-v0", "--duration", "0.5"]) == 0
