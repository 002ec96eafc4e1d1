"""Run a PSMC as a policy through a proxsmc Gymnasium environment (nothing is trained).

The policy is the scenario's own controller (the extended PSMC of ``pma-tracking``) fed from
the observation ``[qd - q, qd' - q', qd, qd', qd'']``; the environment applies its output
as the input.  The episode then is the scenario's closed loop, so its trajectory must equal
``proxsmc.simulate``'s, and the metrics of the rollout (``proxsmc.simulate.metrics_of``, the
simulator's own metric code) must equal ``simulate``'s.  Usage::

    python docs/examples/gym_psmc_policy.py [--env proxsmc/PMATracking-v0] [--duration 2]

Needs the extra ``proxsmc[gym]`` (gymnasium).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import proxsmc
import proxsmc.interop.gym  # noqa: F401  (registers the environments)
from proxsmc.interop.gym import ENV_SPECS
from proxsmc.simulate import metrics_of


def psmc_policy(controller, signals: list):
    """A policy ``(obs, info) -> action`` stepping ``controller`` on the measurement it
    recovers from the observation (the time ``t`` is read from ``info``); the controller's
    signals of every step are appended to ``signals``."""
    started = False

    def policy(obs, info):
        nonlocal started
        e, e_dot, qd, qd_dot, qd_ddot = (float(x) for x in obs)
        q, qdot = qd - e, qd_dot - e_dot  # the measurement (to rounding; exact for q near qd)
        if not started:
            controller.reset(q, qdot)
            started = True
        u = controller.step(info["t"], q, qdot, qd, qd_dot, qd_ddot)
        signals.append(controller.signals)
        return np.array([u])

    return policy


def rollout(env, policy, seed=0):
    """Run an episode; returns (return, the policy's input at the final sample)."""
    obs, info = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        total += reward
        done = terminated or truncated
    u_last = float(policy(obs, info)[0])  # the input at t_N, as simulate logs it
    return total, u_last


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="proxsmc/PMATracking-v0", choices=list(ENV_SPECS))
    ap.add_argument("--duration", type=float, default=None, help="episode length [s]")
    args = ap.parse_args(argv)
    env = gym.make(args.env, duration=args.duration)
    scenario = env.unwrapped.scenario  # the environment's scenario, duration included
    signals: list = []
    policy = psmc_policy(proxsmc.load_scenario(scenario.tables).controller, signals)
    ret, u_last = rollout(env, policy)
    traj = env.unwrapped.trajectory()
    traj["u"][-1] = u_last
    for name in proxsmc.SIGNALS:
        traj[name] = np.array([s[name] for s in signals])
    ref = proxsmc.simulate(scenario)
    n = len(traj["t"])
    print(f"{args.env}: {n - 1} steps, return {ret:.6g}")
    worst = 0.0
    for name in ("q", "qdot", "u", "e", "q_meas"):
        a, b = traj[name], ref[name]
        rel = float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))
        worst = max(worst, rel)
        print(f"  {name:7s} max |env - simulate| / max |simulate| = {rel:.3g}")
    # the metrics of the env's rollout, accumulated by the simulator's own metric code
    mine = metrics_of(scenario.run(), traj)
    print(f"  {'metric':22s} {'env rollout':>14s} {'simulate':>14s}")
    for key, value in ref.metrics.items():
        print(f"  {key:22s} {mine[key]:14.6g} {value:14.6g}")
        same = mine[key] == value or (np.isnan(mine[key]) and np.isnan(value))
        worst = max(worst, 0.0 if same else abs(mine[key] - value) / max(abs(value), 1e-300))
    return 0 if worst <= 1e-12 else 1


if __name__ == "__main__":
    raise SystemExit(main())
