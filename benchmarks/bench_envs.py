"""Env benchmark: analytic ``AgvSim/Corridor-v0`` steps/s against Gymnasium's ``Ant-v5``, one run.

Both are stepped for the same wall time with fixed actions (Corridor: a steering law on its
observation; Ant: random actions), resetting when an episode ends. Prints steps/s of each and
the ratio (the issue's target: Corridor-v0 at least 3x Ant-v5).

Usage: python benchmarks/bench_envs.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import agvsim  # noqa: F401  (registers AgvSim/Corridor-v0)


def steps_per_second(env: gym.Env, seconds: float, policy) -> float:
    obs, _ = env.reset(seed=0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        n += 1
        if terminated or truncated:
            obs, _ = env.reset()
    return n / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    corridor = gym.make("AgvSim/Corridor-v0")
    steer = lambda o: np.clip([-1.5 * o[0] - 3.0 * o[1]], -1, 1).astype(np.float32)  # noqa: E731
    ours = steps_per_second(corridor, args.seconds, steer)
    corridor.close()
    print(f"AgvSim/Corridor-v0 (analytic): {ours:8.0f} steps/s (40 ms simulated each)")
    try:
        ant = gym.make("Ant-v5")
    except Exception as e:  # gymnasium[mujoco] missing: say so, still report ours
        print(f"Ant-v5 unavailable ({type(e).__name__}: {e}); pip install 'gymnasium[mujoco]'")
        return
    ant.action_space.seed(0)
    theirs = steps_per_second(ant, args.seconds, lambda _o: ant.action_space.sample())
    ant.close()
    print(f"Ant-v5:                        {theirs:8.0f} steps/s")
    print(f"ratio: {ours / theirs:.2f}x (target >= 3x)")


if __name__ == "__main__":
    main()
