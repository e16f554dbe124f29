"""Sweep benchmark: throughput of 1 and 2 local workers on analytic runs, in one run.

Runs the same 12-point K1 x K2 grid of scenarios/paper_corridor.yaml (analytic sensor) with one
worker and with two, and prints runs per minute and the speed-up (target on these 2-core
machines: at least 1.6x with two workers).

Usage: python benchmarks/bench_sweep.py [--points 12]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from agvsim.tools.sweep import run_sweep

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=12, help="grid points (K1 values x 2)")
    args = parser.parse_args()
    grid = [f"control.K1=3:9:{max(args.points // 2, 1)}", "control.K2=6,10"]
    scenario = str(REPO / "scenarios" / "paper_corridor.yaml")
    rate = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            rows = run_sweep(scenario, grid, Path(tmp), workers=workers, progress=False)
            wall = time.perf_counter() - t0
        rate[workers] = len(rows) / wall * 60
        print(f"{workers} worker(s): {len(rows)} runs in {wall:6.1f} s = {rate[workers]:5.1f} /min")
    print(f"speed-up with 2 workers: {rate[2] / rate[1]:.2f}x (target >= 1.6x)")


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("sweep", main, ("1 worker", "2 worker", "speed-up"))
