"""Gymnasium environments (optional extra ``proxsmc[gym]``).

Importing this module registers three environments::

    import gymnasium as gym
    import proxsmc.interop.gym  # noqa: F401  (registers the ids below)

    env = gym.make("proxsmc/PMATracking-v0")                  # shipped 'pma-tracking'
    env = gym.make("proxsmc/PendulumTracking-v0", action="residual")
    env = gym.make("proxsmc/Arm2Tracking-v0")                 # the two-link arm: vectors

(an n-joint robot's scenario is a :class:`JointTrackingEnv`, with Box spaces of n torques
and 5 n observations; the rest of this text is :class:`TrackingEnv`'s.)

(``gym.make("proxsmc.interop.gym:proxsmc/PMATracking-v0")`` imports it for you.)  Any
scenario becomes an environment with ``TrackingEnv(scenario, error_scale=...)``.

One step is one sample period ``T`` of the scenario: the action sets the input ``u_k``,
the actuator saturates it to the plant's ``[u_min, u_max]`` and holds it while the plant
integrates over ``[t_k, t_k+1]`` with the simulator's own integrator
(:func:`proxsmc.engine.integrate.hold`, with the run's integrator).  The episode is the scenario's
``simulation.duration`` (``N = duration / T`` steps, then ``truncated``).

Action (``action=``)
    ``"input"``: ``u_k`` itself, a Box ``[u_min, u_max]`` of the plant's input unit.
    ``"residual"``: a correction added to the scenario's own controller (a PSMC: the
    baseline ``u_k`` of :meth:`proxsmc.Controller.step`), a Box ``[-residual_limit,
    residual_limit]`` (default half the input range); action 0 is the scenario's closed loop.
    The action is in physical units; ``gymnasium.wrappers.RescaleAction(env, -1.0, 1.0)``
    gives a normalized one.

Observation (float64, 5, unbounded)
    ``[qd - q_m, qd' - q'_m, qd, qd', qd'']`` at ``t_k``: the measured tracking error and
    its rate, and the reference with its derivatives (``q_m, q'_m``: the scenario's sensor;
    ``q'_m`` through the simulator's own velocity estimator when ``[sensor] velocity`` is
    ``"difference"``, ``"filtered"`` or ``"levant"``).
    Non-finite entries (a diverged state) are reported as 0 on the terminal step.

Reward of step k (after the interval)
    ``-min((e_{k+1} / error_scale)^2, 1) - effort_weight ((u_k - u_{k-1}) / (u_max - u_min))^2``
    with the true error ``e = qd - q`` at ``t_{k+1}`` (no effort term at k = 0): in
    ``[-1 - effort_weight, 0]``.  When the episode terminates early (the position leaves the
    plant's declared range ``q_range``, or the state is no longer finite) the reward also
    counts ``-1`` for every step left, so leaving early never pays.

Randomness (seeded by ``reset(seed=...)``): the initial position ``q0 + q0_spread * U(-1,
1)`` and the sensor noise of the scenario.  With ``q0_spread = 0`` and a noiseless sensor
an episode is deterministic and reproduces :func:`proxsmc.simulate` exactly (see
``docs/examples/gym_psmc_policy.py``).  ``info`` holds ``t``, the true ``q, qdot``, the
measured ``q_meas, qdot_meas``, the applied ``u`` and, in residual mode, ``u_baseline``;
:meth:`TrackingEnv.trajectory` returns the episode so far as columns named like
``simulate``'s.

Scenarios with a ``[faults]`` table are refused (the fault chain lives in the simulator's
loop and is not part of the environment).
"""

from __future__ import annotations

import dataclasses
import math

import gymnasium
import numpy as np
from gymnasium import spaces

from ..engine import integrate as I
from ..engine import sensors as S
from ..engine.disturbance import DYNAMIC
from ..params import ParameterError
from ..scenario import Scenario, load_scenario

__all__ = ["TrackingEnv", "JointTrackingEnv", "ENV_IDS", "JOINT_ENV_IDS", "register_envs",
           "TRAJECTORY_COLUMNS"]

ENTRY_POINT = "proxsmc.interop.gym:TrackingEnv"
ENV_SPECS = {
    "proxsmc/PMATracking-v0": {"scenario": "pma-tracking", "error_scale": 1e-3},
    "proxsmc/PendulumTracking-v0": {"scenario": "pendulum-tracking", "error_scale": 1e-2},
}
# n-joint robots (JointTrackingEnv)
JOINT_ENTRY_POINT = "proxsmc.interop.gym:JointTrackingEnv"
JOINT_ENV_SPECS = {
    "proxsmc/Arm2Tracking-v0": {"scenario": "arm2-tracking", "error_scale": 1e-2},
}
ENV_IDS = tuple(ENV_SPECS)
JOINT_ENV_IDS = tuple(JOINT_ENV_SPECS)
TRAJECTORY_COLUMNS = ("t", "q", "qdot", "u", "qd", "qd_dot", "qd_ddot", "e", "q_meas",
                      "qdot_meas")
_T, _Q, _V, _U, _QD, _QDD, _QDDD, _E, _QM, _VM = range(len(TRAJECTORY_COLUMNS))


def _number(name, value, lo=None, lo_open=False):
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ParameterError(f"{name} must be a finite number, got {value!r}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise ParameterError(f"{name} must be {'>' if lo_open else '>='} {lo}, got {value!r}")
    return float(value)


def _episode_settings(env, sc, action, error_scale, effort_weight, q0_spread) -> None:
    """The settings both environments check and keep: the action's meaning, the reward's
    scales, the spread of the initial position, the scenario."""
    if action not in ("input", "residual"):
        raise ParameterError(f"action must be 'input' or 'residual', got {action!r}")
    env.error_scale = _number("error_scale", error_scale, 0.0, True)
    env.effort_weight = _number("effort_weight", effort_weight, 0.0)
    env.q0_spread = _number("q0_spread", q0_spread, 0.0)
    env.action_mode = action
    env.scenario = sc


class TrackingEnv(gymnasium.Env):
    """A proxsmc scenario as a Gymnasium environment (see the module docstring).

    Parameters
    ----------
    scenario : scenario path, shipped example name, Scenario or dict of tables
        Plant, reference, sample period, initial state, sensor and (residual mode) the
        baseline controller.
    error_scale : float
        Tracking error [q-unit] at which the per-step reward reaches its floor -1.
    action : {"input", "residual"}
        What the action is (default ``"input"``).
    effort_weight : float
        Weight of the input-change penalty (default 0).
    residual_limit : float, optional
        Bound of the residual action [u-unit] (default ``(u_max - u_min) / 2``).
    q0_spread : float
        Half-width of the uniform draw around the scenario's ``q0`` [q-unit] (default 0).
    duration : float, optional
        Episode length [s] instead of the scenario's ``simulation.duration``.
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario, *, error_scale: float, action: str = "input",
                 effort_weight: float = 0.0, residual_limit: float | None = None,
                 q0_spread: float = 0.0, duration: float | None = None):
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if duration is not None:
            sc = sc.with_values({"simulation.duration": _number("duration", duration, 0.0,
                                                                True)})
        run = sc.run()
        if sc.joints:
            raise ParameterError("an n-joint robot's environment is JointTrackingEnv "
                                 "(vector spaces)")
        if run.faults.items or run.faults.load_change:
            raise ParameterError("scenarios with a [faults] table cannot be run as a Gym "
                                 "environment (the fault chain is the simulator's)")
        if not run.compiled:
            raise ParameterError("the Gym environment needs built-in plant, model and "
                                 "disturbance")
        _episode_settings(self, sc, action, error_scale, effort_weight, q0_spread)
        self.run = run
        plant = run.plant
        self._pp = plant.to_array()
        self._dp = run.disturbance.to_array()
        self._ref = run.ref_array()
        self._vel_mode = run.sensor.mode
        self._sp = run.sensor.to_array(run.T)
        self._ss = np.zeros(S.N_SSTATE)
        self._u_lo, self._u_hi = float(plant.u_min), float(plant.u_max)
        self._q_lo, self._q_hi = plant.q_range
        if action == "input":
            lo, hi = self._u_lo, self._u_hi
        else:
            lim = (0.5 * (self._u_hi - self._u_lo) if residual_limit is None
                   else _number("residual_limit", residual_limit, 0.0, True))
            lo, hi = -lim, lim
        self.action_space = spaces.Box(low=lo, high=hi, shape=(1,), dtype=np.float64)
        self.observation_space = spaces.Box(low=-np.inf, high=np.inf, shape=(5,),
                                            dtype=np.float64)
        self._traj = np.full((run.N + 1, len(TRAJECTORY_COLUMNS)), np.nan)
        self._k = -1
        self._done = True

    # -- the loop ----------------------------------------------------------------------
    def _measure(self, k):
        """Measurement at t_k: the state plus the sensor's noise, then the simulator's own
        velocity estimator (:func:`proxsmc.engine.sensors.velocity_measure`)."""
        q, v = self._q, self._v
        qm, vm = q, v
        if self._noise.shape[1] == self.run.N + 1:
            qm += self._noise[0, k]
            vm += self._noise[1, k]
        vm = float(S.velocity_measure(k, self._vel_mode, qm, vm, self.run.T, self._sp,
                                      self._ss))
        qd, qd_d, qd_dd = self._ref[:, k]
        row = self._traj[k]
        row[[_T, _Q, _V, _QD, _QDD, _QDDD, _E, _QM, _VM]] = (
            k * self.run.T, q, v, qd, qd_d, qd_dd, qd - q, qm, vm)
        obs = np.array([qd - qm, qd_d - vm, qd, qd_d, qd_dd], dtype=np.float64)
        return np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)

    def _baseline(self, k):
        row = self._traj[k]
        ctrl = self.run.controller
        if k == 0:
            ctrl.reset(row[_QM], row[_VM])
        return ctrl.step(row[_T], row[_QM], row[_VM], row[_QD], row[_QDD], row[_QDDD])

    def _info(self, k):
        row = self._traj[k]
        info = {"t": float(row[_T]), "q": float(row[_Q]), "qdot": float(row[_V]),
                "q_meas": float(row[_QM]), "qdot_meas": float(row[_VM])}
        if k > 0:
            info["u"] = float(self._traj[k - 1, _U])
        if self.action_mode == "residual" and self._ub is not None:
            info["u_baseline"] = float(self._ub)
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        run = self.run
        self._q = run.q0
        if self.q0_spread > 0.0:
            self._q += self.q0_spread * float(self.np_random.uniform(-1.0, 1.0))
        self._v = run.qdot0
        sensor = run.sensor
        if sensor.noise_q > 0.0 or sensor.noise_qdot > 0.0:
            sensor = dataclasses.replace(sensor, seed=int(self.np_random.integers(2**62)))
        self._noise = sensor.noise(run.N + 1)
        self._traj[:] = np.nan
        self._k = 0
        self._done = False
        self._ub = None
        obs = self._measure(0)
        if self.action_mode == "residual":
            self._ub = self._baseline(0)
        return obs, self._info(0)

    def step(self, action):
        if self._k < 0:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode is over: call reset()")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (1,) or not math.isfinite(a[0]):
            raise ValueError(f"the action must be one finite number, got {action!r}")
        k = self._k
        run = self.run
        u = float(a[0]) if self.action_mode == "input" else self._ub + float(a[0])
        u = min(max(u, self._u_lo), self._u_hi)  # actuator saturation, as in the simulator
        self._traj[k, _U] = u
        t = k * run.T
        self._q, self._v, _ = I.hold(I.METHODS[run.integrator], run.plant.ptype, DYNAMIC,
                                     self._pp, self._q, self._v, t, run.T, run.substeps, u, u,
                                     0.0, self._dp)
        self._k = k = k + 1
        obs = self._measure(k)
        e = self._traj[k, _E]
        reward = -min((e / self.error_scale) ** 2, 1.0) if math.isfinite(e) else -1.0
        if k > 1:
            du = (u - self._traj[k - 2, _U]) / (self._u_hi - self._u_lo)
            reward -= self.effort_weight * du * du
        finite = math.isfinite(self._q) and math.isfinite(self._v)
        terminated = not (finite and self._q_lo <= self._q <= self._q_hi)
        truncated = not terminated and k == run.N
        self._done = terminated or truncated
        if terminated:
            reward -= run.N - k
        elif not truncated and self.action_mode == "residual":
            self._ub = self._baseline(k)
        return obs, float(reward), terminated, truncated, self._info(k)

    def trajectory(self) -> dict[str, np.ndarray]:
        """The episode so far: columns :data:`TRAJECTORY_COLUMNS` (``u`` NaN on the last row,
        whose input is not applied yet)."""
        n = max(self._k, 0) + 1
        return {name: self._traj[:n, i].copy() for i, name in enumerate(TRAJECTORY_COLUMNS)}


def register_envs() -> None:
    """Register :data:`ENV_IDS` and :data:`JOINT_ENV_IDS` with Gymnasium (done on import;
    repeated calls are no-ops)."""
    for specs, entry in ((ENV_SPECS, ENTRY_POINT), (JOINT_ENV_SPECS, JOINT_ENTRY_POINT)):
        for env_id, kwargs in specs.items():
            if env_id not in gymnasium.registry:
                gymnasium.register(id=env_id, entry_point=entry, kwargs=dict(kwargs))


register_envs()


class JointTrackingEnv(gymnasium.Env):
    """An n-joint robot's scenario as a Gymnasium environment, with vector spaces.

    One step is one sample period: the action sets the joints' torques ``u_k`` (a Box of n
    within the torque limits, ``action="input"``) or corrects the scenario's own controller
    (``"residual"``: each joint's law through the model term, as
    :func:`proxsmc.engine.joints.joint_loop` runs it, plus the action, a Box of n in
    ``[-residual_limit, residual_limit]``, default half each joint's range); the torques are
    limited and held while the robot steps RK4 (the loop's own integrator).  Observation
    (5 n): ``[qd - q_m, qd' - q'_m, qd, qd', qd'']``, joint by joint in each block
    (``q_m, q'_m``: each joint's measurement through the scenario's ``[sensor]``, its noise
    drawn afresh each episode, as :class:`TrackingEnv`'s; ``[faults]`` is refused).  Reward:
    ``-min(||e_{k+1}||^2 / error_scale^2, 1) - effort_weight ||(u_k - u_{k-1}) /
    (u_max - u_min)||^2``; a state that is no longer finite terminates the episode with
    ``-1`` for each step left.  Action 0 in residual mode is the scenario's closed loop,
    bit for bit (``tests/test_joints.py``).  ``reset(seed=...)``: ``q0 + q0_spread U(-1, 1)``
    per joint.
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario, *, error_scale: float, action: str = "input",
                 effort_weight: float = 0.0, residual_limit: float | None = None,
                 q0_spread: float = 0.0):
        from ..engine import controllers as L
        from ..engine import joints as LJ

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if not sc.joints:
            raise ParameterError("JointTrackingEnv takes an n-joint robot's scenario "
                                 "(TrackingEnv takes the others)")
        _episode_settings(self, sc, action, error_scale, effort_weight, q0_spread)
        run = self.run = sc.run()
        if run.faults:
            raise ParameterError("scenarios with a [faults] table cannot be run as a Gym "
                                 "environment (the fault chain is the simulator's)")
        n = run.n
        ns = run.laws()  # (compiled, or interpreted for a Python robot, law or disturbance)
        self._sample, self._advance = ns["_sample"], ns["advance_joints"]
        self._measure = ns["measure_joints"]  # (input mode)
        self._a = run.arrays()
        self._jt = run.plant.jtype if run.plant.compiled else LJ.ROBOT
        self._mt = run.model.jtype if run.model.compiled else LJ.ROBOT_MODEL
        self._lo, self._hi = self._a["ulo"], self._a["uhi"]
        self._N_SIG = L.N_SIG
        if action == "input":
            lo, hi = self._lo, self._hi
        else:
            lim = (0.5 * (self._hi - self._lo) if residual_limit is None
                   else np.full(n, _number("residual_limit", residual_limit, 0.0, True)))
            lo, hi = -lim, lim
        self.action_space = spaces.Box(low=lo, high=hi, shape=(n,), dtype=np.float64)
        self.observation_space = spaces.Box(low=-np.inf, high=np.inf, shape=(5 * n,),
                                            dtype=np.float64)
        self._traj = np.full((run.N + 1, LJ.N_JSIG, n), np.nan)
        self._k = -1
        self._done = True

    def _control(self, k):
        """The scenario's controller at sample k (residual mode's baseline, written into the
        trajectory); returns the limited torques."""
        run, a = self.run, self._a
        self._sample(k, 0, k * run.T, self._mt, run.law.ctype, a["mp"], self._C, self._S,
                     a["R"], self._q, self._v, self._cmd, self._u, self._G, self._sig,
                     self._lo, self._hi, run.disturbance_kind, a["DP"], run.through_model,
                     run.proxy == "ball", a["bound_at"], self._sens, self._qm, self._vm,
                     self._traj[k])
        return self._u.copy()

    def _observe(self, k):
        """The measurement at t_k into ``_qm``, ``_vm`` (the residual mode's baseline
        measures it itself) and the observation of it."""
        from ..engine import joints as LJ

        if self.action_mode == "input":
            self._measure(k, 0, self.run.T, self._q, self._v, self._sens, self._qm, self._vm)
            tr = self._traj[k]
            tr[LJ.J_Q], tr[LJ.J_V] = self._q, self._v
            tr[LJ.J_QM], tr[LJ.J_VM] = self._qm, self._vm
            tr[LJ.J_QD], tr[LJ.J_QDD] = self._a["R"][0, :, k], self._a["R"][1, :, k]
        R = self._a["R"][:, :, k]
        obs = np.concatenate([R[0] - self._qm, R[1] - self._vm, R[0], R[1], R[2]])
        return np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        from ..engine import joints as LJ

        super().reset(seed=seed)
        run, n = self.run, self.run.n
        self._q = run.q0.copy()
        if self.q0_spread > 0.0:
            self._q += self.q0_spread * self.np_random.uniform(-1.0, 1.0, size=n)
        self._v = run.qdot0.copy()
        self._C = self._a["C"].copy()
        self._S = np.zeros_like(self._a["S"])  # (each law starts in _sample, at sample 0)
        self._cmd, self._u, self._G = np.zeros(n), np.zeros(n), np.zeros(n)
        self._sig = np.full((n, self._N_SIG), np.nan)
        self._W = np.zeros((10, n))
        a = self._a
        if any(s.noise_q > 0.0 or s.noise_qdot > 0.0 for s in run.sensors):  # each episode
            seed = int(self.np_random.integers(2**62))  # its own noise, as TrackingEnv's
            a = dataclasses.replace(run, sensors=[dataclasses.replace(s, seed=seed)
                                                  for s in run.sensors]).measure_arrays()
        self._sens = LJ.joint_measure(a["vel"], a["SP"], a["NZ"], a["FP"])
        self._qm, self._vm = np.zeros(n), np.zeros(n)
        self._traj[:] = np.nan
        self._k, self._done, self._last = 0, False, None
        self._base = self._control(0) if self.action_mode == "residual" else None
        obs = self._observe(0)
        return obs, {"t": 0.0, "q": self._q.copy(), "qdot": self._v.copy(),
                     "q_meas": self._qm.copy(), "qdot_meas": self._vm.copy()}

    def step(self, action):
        from ..engine import joints as LJ

        if self._k < 0:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("the episode is over: call reset()")
        run, n, k = self.run, self.run.n, self._k
        act = np.asarray(action, dtype=np.float64).reshape(-1)
        if act.shape != (n,) or not np.all(np.isfinite(act)):
            raise ValueError(f"the action must be {n} finite numbers, got {action!r}")
        u = act if self.action_mode == "input" else self._base + act
        u = np.minimum(np.maximum(u, self._lo), self._hi)
        self._traj[k, LJ.J_U] = u
        self._advance(self._jt, run.disturbance_kind, self._a["pp"], self._a["DP"], self._q,
                      self._v, u, k * run.T, run.T / run.substeps, run.substeps, self._W)
        self._k = k = k + 1
        e = self._a["R"][0, :, k] - self._q
        finite = bool(np.all(np.isfinite(self._q)) and np.all(np.isfinite(self._v)))
        reward = -min(float(e @ e) / self.error_scale ** 2, 1.0) if finite else -1.0
        if self._last is not None:
            du = (u - self._last) / (self._hi - self._lo)
            reward -= self.effort_weight * float(du @ du)
        self._last = u
        terminated = not finite
        truncated = not terminated and k == run.N
        self._done = terminated or truncated
        if terminated:
            reward -= run.N - k
        elif self.action_mode == "residual":
            self._base = self._control(k)
        obs = self._observe(k) if not terminated else np.zeros(5 * n)
        info = {"t": k * run.T, "q": self._q.copy(), "qdot": self._v.copy(), "u": u.copy(),
                "q_meas": self._qm.copy(), "qdot_meas": self._vm.copy()}
        return obs, float(reward), terminated, truncated, info

    def trajectory(self) -> dict[str, np.ndarray]:
        """The episode so far: ``q``, ``qdot``, ``u`` (N + 1, n) and, in residual mode, the
        baseline's signals, named as :data:`proxsmc.engine.joints.JOINT_SIGNALS`."""
        from ..engine import joints as LJ

        m = max(self._k, 0) + 1
        return {name: self._traj[:m, j, :].copy() for j, name in enumerate(LJ.JOINT_SIGNALS)}
