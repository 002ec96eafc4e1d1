"""Run a PSMC as a policy through a proxsmc Gymnasium environment (nothing is trained).

The policy is the scenario's own controller (the extended PSMC of ``pma-tracking``) fed from
the observation ``[qd - q, qd' - q', qd, qd', qd'']``; the environment applies its output
as the input.  The episode then is the scenario's closed loop, so its trajectory must equal
``proxsmc.simulate``'s, and with it every metric.  Usage::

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


def psmc_policy(controller):
    """A policy ``(obs, info) -> action`` stepping ``controller`` on the measurement it
    recovers from the observation (the time ``t`` is read from ``info``)."""
    started = False

    def policy(obs, info):
        nonlocal started
        e, e_dot, qd, qd_dot, qd_ddot = (float(x) for x in obs)
        q, qdot = qd - e, qd_dot - e_dot  # the measurement (to rounding; exact for q near qd)
        if not started:
            controller.reset(q, qdot)
            started = True
        return np.array([controller.step(info["t"], q, qdot, qd, qd_dot, qd_ddot)])

    return policy


def rollout(env, policy, seed=0):
    obs, info = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        total += reward
        done = terminated or truncated
    return total


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="proxsmc/PMATracking-v0", choices=list(ENV_SPECS))
    ap.add_argument("--duration", type=float, default=None, help="episode length [s]")
    args = ap.parse_args(argv)
    env = gym.make(args.env, duration=args.duration)
    scenario = env.unwrapped.scenario  # the environment's scenario, duration included
    policy = psmc_policy(proxsmc.load_scenario(scenario.tables).controller)
    ret = rollout(env, policy)
    traj = env.unwrapped.trajectory()
    ref = proxsmc.simulate(scenario)
    n = len(traj["t"])
    print(f"{args.env}: {n - 1} steps, return {ret:.6g}")
    worst = 0.0
    for name in ("q", "qdot", "u", "e", "q_meas"):
        a, b = traj[name][: n - 1], ref[name][: n - 1]  # the last input is not applied
        rel = float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))
        worst = max(worst, rel)
        print(f"  {name:7s} max |env - simulate| / max |simulate| = {rel:.3g}")
    print("metrics of the run (proxsmc.simulate, same trajectory):")
    for key, value in ref.metrics.items():
        print(f"  {key:22s} {value:.6g}")
    return 0 if worst <= 1e-12 else 1


if __name__ == "__main__":
    raise SystemExit(main())
