"""GainTuning-v0 benchmark: N = 32 as one batch of single runs against the single env, one process.

Simulated seconds per wall second of ``gym.make("AgvSim/GainTuning-v0")`` (one env, episodes
run back to back) and of ``gym.make_vec(..., num_envs=N, vectorization_mode="vector_entry_point")``
(:class:`agvsim.envs.gain_tuning.GainTuningVectorEnv`, every env over one whole episode, its
autoreset included), the same random gains, and their ratio (issue 27's bar at N = 32: at least
4), with the load and Ant-v5's env-steps/s as a gauge of the machine in the same process.
``--profile`` also prints where the batch's time goes (cProfile, the top functions).

Usage: python benchmarks/bench_gain_tuning.py [--envs 32] [--duration 30] [--profile]
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np
from bench_loop import ant_steps_per_s

import agvsim  # noqa: F401  (registers the ids)

ID = "AgvSim/GainTuning-v0"


def single_rate(overrides: list[str], episodes: int) -> float:
    """Simulated s per wall s of the single env over ``episodes`` whole episodes."""
    env = gym.make(ID, overrides=overrides)
    rng = np.random.default_rng(0)
    sim, t0 = 0.0, time.perf_counter()
    for k in range(episodes):
        _, info = env.reset(seed=k)
        done = False
        while not done:
            _, _, term, trunc, info = env.step(rng.uniform([0, 0], [20, 40]))
            done = term or trunc
        sim += info["t_s"]  # the episode's last tick (it started at 0)
    wall = time.perf_counter() - t0
    env.close()
    return sim / wall


def batch_rate(overrides: list[str], n: int) -> float:
    """Simulated s per wall s of N envs as one batch, each over one whole episode."""
    vec = gym.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point", overrides=overrides)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    vec.reset(seed=0)
    ended = np.zeros(n, bool)
    sim = np.zeros(n)
    while not ended.all():
        _, _, term, trunc, info = vec.step(rng.uniform([0, 0], [20, 40], (n, 2)))
        now = (term | trunc) & ~ended
        sim[now] = info["t_s"][now]
        ended |= term | trunc
    wall = time.perf_counter() - t0
    vec.close()
    return float(sim.sum()) / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=32, help="N of the batch")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated s of an episode")
    parser.add_argument("--episodes", type=int, default=3, help="episodes of the single env")
    parser.add_argument("--profile", action="store_true", help="where the batch's time goes")
    args = parser.parse_args()
    overrides = [f"duration_s={args.duration:g}"]
    print(f"load before: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    single = single_rate(overrides, args.episodes)
    batched = batch_rate(overrides, args.envs)
    print(f"single env: {single:7.1f} simulated s per wall s")
    print(f"N = {args.envs}: {batched:7.1f} simulated s per wall s")
    print(f"N = {args.envs} / single: {batched / single:.2f}x (bar >= 4)")
    print(f"load after: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"machine gauge: Ant-v5 {ant_steps_per_s():.0f} env-steps/s (random actions)")
    if args.profile:
        import cProfile
        import pstats

        prof = cProfile.Profile()
        prof.runcall(batch_rate, overrides, args.envs)
        pstats.Stats(prof).sort_stats("tottime").print_stats(25)


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("gain_tuning", main, ("single env", "N = ", "machine gauge"))
