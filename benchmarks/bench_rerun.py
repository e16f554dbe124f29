"""Rerun benchmark: what ``--rerun save`` adds to the wall time of a rendered run.

Runs scenarios/paper_corridor.yaml with the rendered camera twice in one process, without and
with a Rerun recording saved to a temporary run.rrd, and prints both wall times and the overhead
(target on these 2-core machines: at most 30 %).

Usage: MUJOCO_GL=egl python benchmarks/bench_rerun.py [--duration 20]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from agvsim.scenario import load_scenario
from agvsim.tools.runner import run_scenario
from agvsim.viz.rerun import RerunRecorder

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    args = parser.parse_args()
    path = REPO / "scenarios" / "paper_corridor.yaml"
    scenario = load_scenario(path, [f"duration_s={args.duration}"])
    walls = {}
    # Warm-up: the look-up tables and caches are built once per process.
    run_scenario(load_scenario(REPO / "scenarios" / "paper_corridor.yaml", ["duration_s=1"]))
    with tempfile.TemporaryDirectory() as tmp:
        rrd = Path(tmp) / "run.rrd"
        for label, observers in (
            ("without", []),
            ("with --rerun save", [lambda i: RerunRecorder(scenario, i, mode="save", path=rrd)]),
        ):
            t0 = time.perf_counter()
            run_scenario(scenario, sensor="rendered", observers=observers)
            walls[label] = time.perf_counter() - t0
            print(f"{label:18s} wall {walls[label]:6.2f} s for {args.duration:g} s simulated")
        size = rrd.stat().st_size / 1e6
    overhead = walls["with --rerun save"] / walls["without"] - 1.0
    print(f"recording: {size:.1f} MB; overhead {overhead * 100:+.1f} % (target <= +30 %)")


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("rerun", main, ("recording:",))
