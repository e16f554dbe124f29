"""The analytic detector against the straightforward one, interleaved in one process.

Prints:
  detector  - per camera frame, ``AnalyticSensor.detect`` (culled, rays only where a geom can
              occlude) and ``agvsim.plant.detector.reference_detect`` (every beacon, a ray each), on
              the states of one closed-loop run; min and median over the rounds, and new/old
  run       - the scenario's analytic ``run_scenario`` with each detector in the sensor: real-time
              factor per round, the ratio new/old (min and median), and whether the two runs'
              trajectory and frame rows are identical

Usage: MUJOCO_GL=egl python benchmarks/bench_detector.py [SCENARIO] [--set K=V ...]
           [--rounds 3] [--frames 300] [--runs 3]
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import time
from contextlib import contextmanager

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from agvsim.constants import SCENARIOS_DIR
from agvsim.loop import Loop
from agvsim.plant.detector import reference_detect
from agvsim.plant.faults import FrameConditions
from agvsim.plant.sensing import AnalyticSensor
from agvsim.scenario import load_scenario
from agvsim.tools.runner import run_scenario

NO_FAULT = FrameConditions()


@contextmanager
def reference_sensor():
    """AnalyticSensor.detect swapped for the reference while the block runs."""
    fast = AnalyticSensor.detect

    def detect(self, data, conditions=NO_FAULT):
        return reference_detect(self, data, conditions, self.rng)

    AnalyticSensor.detect = detect
    try:
        yield
    finally:
        AnalyticSensor.detect = fast


def _states(scenario, frames: int) -> tuple[Loop, list[tuple]]:
    """A loop and up to ``frames`` states of its run, taken at camera frames."""
    loop = Loop(scenario, "analytic", np.random.default_rng(scenario.seed))
    d = loop.plant.sim.data
    states = []
    n_ticks = round(scenario.duration_s / loop.period)
    every = max(1, n_ticks // frames)
    for k in range(n_ticks):
        loop.tick()
        if k % every == 0:
            states.append((d.qpos.copy(), d.mocap_pos.copy(), d.mocap_quat.copy(), d.time))
    return loop, states[:frames]


def _time_detector(loop: Loop, states: list[tuple], fast: bool) -> float:
    sensor, m, d = loop.plant.sensor, loop.plant.sim.model, loop.plant.sim.data
    rng = copy.deepcopy(sensor.rng)
    total = 0.0
    for qpos, mocap_pos, mocap_quat, t in states:
        d.qpos[:], d.mocap_pos[:], d.mocap_quat[:], d.time = qpos, mocap_pos, mocap_quat, t
        mujoco.mj_forward(m, d)
        t0 = time.perf_counter()
        if fast:
            sensor.detect(d)
        else:
            reference_detect(sensor, d, NO_FAULT, rng)
        total += time.perf_counter() - t0
    return total / len(states)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(SCENARIOS_DIR / "paper_corridor.yaml"))
    parser.add_argument("--set", action="append", default=[], metavar="K=V")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--runs", type=int, default=3, help="rounds of full runs (0: none)")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario, args.set)

    loop, states = _states(scenario, args.frames)
    new, old = [], []
    for _ in range(args.rounds):
        new.append(_time_detector(loop, states, fast=True))
        old.append(_time_detector(loop, states, fast=False))
    ratios = [a / b for a, b in zip(new, old, strict=True)]
    print(f"detector ({len(states)} frames, {args.rounds} rounds, µs/frame, min/median)")
    print(f"  new  {min(new) * 1e6:8.1f} {statistics.median(new) * 1e6:8.1f}")
    print(f"  old  {min(old) * 1e6:8.1f} {statistics.median(old) * 1e6:8.1f}")
    print(f"  new/old {min(ratios):.3f} {statistics.median(ratios):.3f}")

    if args.runs:
        rtf_new, rtf_old, same = [], [], True
        for _ in range(args.runs):
            a = run_scenario(scenario, sensor="analytic")
            with reference_sensor():
                b = run_scenario(scenario, sensor="analytic")
            rtf_new.append(a.summary["real_time_factor"])
            rtf_old.append(b.summary["real_time_factor"])
            same &= a.trajectory == b.trajectory and a.frames == b.frames
        ratios = [b / a for a, b in zip(rtf_new, rtf_old, strict=True)]  # wall time new/old
        print(f"run {scenario.name} ({args.runs} rounds, real-time factor per round)")
        print("  new  " + " ".join(f"{r:6.1f}" for r in rtf_new))
        print("  old  " + " ".join(f"{r:6.1f}" for r in rtf_old))
        print(f"  wall time new/old {min(ratios):.3f} {statistics.median(ratios):.3f}")
        print(f"  trajectory and frame rows identical: {same}")


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("detector", main, ("new/old", "wall time new/old"))
