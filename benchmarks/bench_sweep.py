"""Sweep benchmark: 64 analytic runs on 2 local workers, batched against one run at a time.

Runs the same 64-point K1 x K2 grid of scenarios/paper_corridor.yaml (analytic sensor, 2 workers)
as ``agvsim sweep`` does (each worker's share as batches of single runs, :mod:`agvsim.run_batch`)
and one run per task (the way every sweep ran before), alternately, and prints runs per minute of
each and their ratio (issue 27's bar: at least 3x), with the load and Ant-v5's env-steps/s as a
gauge of the machine, in the same process. The rows of both are the same runs (checked).

Usage: python benchmarks/bench_sweep.py [--points 64] [--repeats 1] [--duration 30]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from bench_loop import ant_steps_per_s

from agvsim.tools.sweep import TIMING_METRICS, run_sweep

REPO = Path(__file__).resolve().parent.parent


def _sweep(scenario: str, grid: list[str], overrides: list[str], batch: bool) -> tuple[list, float]:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        rows = run_sweep(
            scenario, grid, Path(tmp), overrides=overrides, workers=2, progress=False, batch=batch
        )
        return rows, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=64, help="grid points (K1 x 8 K2 values)")
    parser.add_argument("--repeats", type=int, default=1, help="sweeps of each kind, alternated")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated s of each run")
    args = parser.parse_args()
    grid = [f"control.K1=3:9:{max(args.points // 8, 1)}", "control.K2=6:12:8"]
    overrides = [f"duration_s={args.duration:g}"]
    scenario = str(REPO / "scenarios" / "paper_corridor.yaml")
    print(f"load before: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    walls: dict[bool, list[float]] = {True: [], False: []}
    rows: dict[bool, list] = {}
    for _ in range(args.repeats):
        for batch in (False, True):
            rows[batch], wall = _sweep(scenario, grid, overrides, batch)
            walls[batch].append(wall)
    n = len(rows[True])
    same = all(
        {k: v for k, v in a.items() if k not in TIMING_METRICS}
        == {k: v for k, v in b.items() if k not in TIMING_METRICS}
        for a, b in zip(rows[True], rows[False], strict=True)
    )
    rate = {b: n / min(w) * 60 for b, w in walls.items()}
    print(f"one run at a time: {n} runs in {min(walls[False]):6.1f} s = {rate[False]:6.1f} /min")
    print(f"batched: {n} runs in {min(walls[True]):6.1f} s = {rate[True]:6.1f} /min")
    print(f"batched / one at a time: {rate[True] / rate[False]:.2f}x (bar >= 3), same rows: {same}")
    print(f"load after: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"machine gauge: Ant-v5 {ant_steps_per_s():.0f} env-steps/s (random actions)")


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("sweep", main, ("one run at a time", "batched", "machine gauge"))
