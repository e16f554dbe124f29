"""Closed-loop benchmark: real-time factor of scenarios/paper_corridor.yaml for both sensors.

Runs the paper scenario once with each sensor in one process and prints simulated time, wall
time and the real-time factor (simulated ÷ wall), with its ratio to the targets on these 2-core
machines (rendered ≥ 2.0, analytic ≥ 100), plus where the wall time of one control tick goes.

Usage: MUJOCO_GL=egl python benchmarks/bench_loop.py [--scenario scenarios/paper_corridor.yaml]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from agvsim.loop import Loop
from agvsim.runner import run_scenario
from agvsim.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent
TARGETS = {"rendered": 2.0, "analytic": 100.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(REPO / "scenarios" / "paper_corridor.yaml"))
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    for sensor in ("analytic", "rendered"):
        s = run_scenario(scenario, sensor=sensor).summary
        rtf = s["real_time_factor"]
        print(
            f"{sensor:9s} sim {s['sim_time_s']:6.2f} s  wall {s['wall_time_s']:6.2f} s  "
            f"real-time factor {rtf:7.2f}  "
            f"(target {TARGETS[sensor]:g}: ratio {rtf / TARGETS[sensor]:.2f})"
        )
    # Where a tick goes: physics alone, then with each sensor.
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
        print(f"tick with sensor {sensor!s:9s}: {dt * 1e3:6.2f} ms per 40 ms simulated")


if __name__ == "__main__":
    main()
