"""Closed-loop benchmark: real-time factor of scenarios/paper_corridor.yaml per sensor and profile.

Runs the paper scenario in one process, ``--rounds`` times in turn: the analytic sensor on the
``fast`` and the ``reference`` physics profile (agvsim.timing), and once the rendered sensor
(its default, ``reference``) in each camera render mode, ``zone`` (the default) and ``full``.
Prints the real-time factor (simulated ÷ wall) of each, min / median over the rounds, with its
ratio to the issues' targets on these 2-core machines (analytic fast ≥ 100, analytic reference
≥ 40, rendered zone ≥ 4, rendered full ≥ 2), plus where the wall time of one tick goes, and
the analytic ``fast`` median per 1,000 Ant-v5 env-steps/s of the same process (issue 27's bar:
at least 36).

The real-time factors are absolute, and these shared machines differ from day to day by up to
2x: the last line prints Ant-v5's env-steps/s in the same process (random actions), a gauge of
the machine's speed to scale figures of different days by (the prototypes of
../shared/notes/performance.md ran at 3,980-4,280 Ant-v5 steps/s).

Usage: MUJOCO_GL=egl python benchmarks/bench_loop.py [--scenario ...] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from agvsim.loop import Loop
from agvsim.scenario import load_scenario
from agvsim.tools.runner import run_scenario

REPO = Path(__file__).resolve().parent.parent
TARGETS = {
    ("analytic", "fast", "-"): 100.0,
    ("analytic", "reference", "-"): 40.0,
    ("rendered", "reference", "zone"): 4.0,
    ("rendered", "reference", "full"): 2.0,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(REPO / "scenarios" / "paper_corridor.yaml"))
    parser.add_argument("--rounds", type=int, default=3, help="analytic runs per profile")
    args = parser.parse_args()
    rtf: dict[tuple[str, str, str], list[float]] = {key: [] for key in TARGETS}
    for r in range(args.rounds):
        for sensor, profile, render in TARGETS:
            if sensor == "rendered" and r > 0:
                continue  # one rendered run per mode is enough (and 10-20x longer)
            overrides = [f"timing.profile={profile}"]
            if sensor == "rendered":
                overrides.append(f"camera.render={render}")
            scenario = load_scenario(args.scenario, overrides)
            rtf[sensor, profile, render].append(
                run_scenario(scenario, sensor=sensor).summary["real_time_factor"]
            )
    for (sensor, profile, render), values in rtf.items():
        target = TARGETS[sensor, profile, render]
        print(
            f"{sensor:9s} {profile:9s} {render:4s} real-time factor min {min(values):7.2f}  median "
            f"{float(np.median(values)):7.2f}  (target {target:g}: ratio "
            f"{float(np.median(values)) / target:.2f})"
        )
    # Where a tick goes: physics alone, then with each sensor (each on its default profile).
    scenario = load_scenario(args.scenario)
    for sensor in (None, "analytic", "rendered"):
        loop = Loop(scenario, sensor, np.random.default_rng(0))
        for _ in range(25):
            loop.tick()
        t0 = time.perf_counter()
        n = 250
        for _ in range(n):
            loop.tick()
        dt = (time.perf_counter() - t0) / n
        loop.close()
        profile = loop.scenario.timing.profile
        print(f"tick with sensor {sensor!s:9s} ({profile:9s}): {dt * 1e3:6.3f} ms per 40 ms")
    ant = ant_steps_per_s()
    fast = float(np.median(rtf["analytic", "fast", "-"]))
    print(
        f"analytic fast per 1,000 Ant-v5 env-steps/s: median {fast / ant * 1e3:.1f} "
        "(issue 27's bar >= 36)"
    )
    print(f"machine gauge: Ant-v5 {ant:.0f} env-steps/s (random actions)")


def ant_steps_per_s(seconds: float = 3.0) -> float:
    """Ant-v5's env-steps per second here, or NaN without ``gymnasium[mujoco]``."""
    try:
        import gymnasium as gym

        env = gym.make("Ant-v5")
    except Exception:  # a gauge only: its absence is reported as NaN
        return float("nan")
    env.reset(seed=0)
    env.action_space.seed(0)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("loop", main, ("analytic", "rendered", "machine gauge"))
