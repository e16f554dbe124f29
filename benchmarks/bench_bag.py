"""What ``--bag`` costs: per frame for each image mode, and a rendered run's real-time factor.

1. A rendered run of ``--frames`` ticks of scenarios/paper_corridor.yaml is kept in memory
   (its ticks, the frames the camera rendered included); the same ticks are then written as a
   bag in each mode (``none``, ``jpeg``, ``png``, ``raw``), ``--rounds`` times in turn, and the
   median wall time per tick from the first tick to the bag's end (one frame a tick at 25 Hz;
   opening the bag, ~0.1 s once a run, apart) is printed with the bag's size.
2. The rendered run (``--seconds`` simulated) without and with ``--bag`` (the default images,
   JPEG), alternating, ``--rounds`` times each: the median real-time factors and their ratio
   (the issue's target: with ≥ 80 % of without), and the process's CPU time per tick (all
   threads), which depends less on what else the machine runs.

Both in one process; the last line is Ant-v5's env-steps/s as a gauge of the machine
(benchmarks/bench_loop.py).

Usage: MUJOCO_GL=egl python benchmarks/bench_bag.py [--frames 100] [--seconds 10] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from agvsim.scenario import load_scenario
from agvsim.tools.runner import run_scenario
from agvsim.viz.rosbag import DEFAULT_IMAGES, IMAGE_MODES, BagWriter

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_loop import ant_steps_per_s

REPO = Path(__file__).resolve().parent.parent


class _Keep:
    def __init__(self, ticks: list) -> None:
        self.ticks = ticks

    def __call__(self, tick) -> None:
        self.ticks.append(tick)

    def close(self) -> None:
        pass


def _size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def _jpeg_difference(scenario_path: str, seconds: float, root: Path) -> None:
    """3. One rendered run written as a PNG and a JPEG bag, both replayed against the run."""
    import numpy as np

    from agvsim.tools.replay import replay_bag

    scenario = load_scenario(scenario_path, [f"duration_s={seconds:g}"])
    result = run_scenario(
        scenario,
        sensor="rendered",
        observers=[
            lambda info: BagWriter(root / "j_png", info, "png"),
            lambda info: BagWriter(root / "j_jpeg", info, "jpeg"),
        ],
    )

    def xy(rows) -> np.ndarray:
        return np.array([[r[9], r[10], r[11]] for r in rows], dtype=float)

    live = xy(result.frames.rows())
    print(f"replayed against the live run ({seconds:g} s rendered, {len(live)} frames):")
    for mode in ("png", "jpeg"):
        replay = replay_bag(root / f"j_{mode}", scenario)
        again = xy(replay.frames.rows())
        gap = np.hypot(*(again[:, :2] - live[:, :2]).T)
        yaw = np.abs(np.angle(np.exp(1j * (again[:, 2] - live[:, 2]))))
        s = replay.summary
        print(
            f"  {mode:4s}: estimate off the live one by RMS {np.sqrt(np.nanmean(gap**2)) * 1e3:.3f}"
            f" mm, max {np.nanmax(gap) * 1e3:.3f} mm, yaw max {np.degrees(np.nanmax(yaw)):.4f} deg;"
            f" bit for bit: {bool(np.array_equal(again, live, equal_nan=True))}; localisation RMS"
            f" {s['localisation_rms_m'] * 1e3:.2f} mm (live"
            f" {result.summary['localisation_rms_m'] * 1e3:.2f}), frames without a fix"
            f" {s['frames_without_fix']} (live {result.summary['frames_without_fix']})"
        )


def main() -> None:
    try:
        import rosbags  # noqa: F401 - only whether the extra is there
    except ImportError:
        print("bench_bag: needs the extra 'ros' (pip install 'agvsim[ros]'): skipped")
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(REPO / "scenarios" / "paper_corridor.yaml"))
    parser.add_argument("--frames", type=int, default=100, help="ticks kept for part 1")
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated, part 2")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument(
        "--jpeg-seconds", type=float, default=20.0, help="simulated, part 3 (0: leave it out)"
    )
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench_bag_"))
    try:
        period = load_scenario(args.scenario).timing.control_period_s
        scenario = load_scenario(args.scenario, [f"duration_s={(args.frames - 1) * period:.6f}"])
        ticks: list = []
        infos: list = []

        def keep(info):
            infos.append(info)
            return _Keep(ticks)

        run_scenario(scenario, sensor="rendered", observers=[keep])
        frames = sum(t.frame is not None and t.frame.image is not None for t in ticks)
        per_tick: dict[str, list[float]] = {m: [] for m in IMAGE_MODES}
        sizes: dict[str, int] = {}
        for r in range(args.rounds):
            for mode in IMAGE_MODES:
                path = root / f"{mode}_{r}"
                writer = BagWriter(path, infos[0], mode)
                t0 = time.perf_counter()  # opening it (~0.1 s, once a run) apart
                for tick in ticks:
                    writer(tick)
                writer.close()
                per_tick[mode].append((time.perf_counter() - t0) / len(ticks))
                sizes[mode] = _size(path)
                shutil.rmtree(path)
        print(
            f"bag cost per tick ({len(ticks)} ticks, {frames} frames of 720x576, median of "
            f"{args.rounds}):"
        )
        for mode in IMAGE_MODES:
            ms = statistics.median(per_tick[mode]) * 1e3
            print(
                f"  --bag-images {mode:5s} {ms:6.2f} ms per tick  "
                f"{sizes[mode] / len(ticks) / 1e3:8.1f} kB per tick"
            )
        # 2. A rendered run with and without the bag.
        run = load_scenario(args.scenario, [f"duration_s={args.seconds:g}"])
        rtf: dict[str, list[float]] = {"without": [], "with": []}
        cpu: dict[str, list[float]] = {"without": [], "with": []}
        for r in range(args.rounds):
            for case in ("without", "with"):
                observers = []
                if case == "with":
                    path = root / f"run_{r}"
                    observers.append(lambda info, p=path: BagWriter(p, info, DEFAULT_IMAGES))
                c0 = time.process_time()
                summary = run_scenario(run, sensor="rendered", observers=observers).summary
                cpu[case].append((time.process_time() - c0) / summary["control_ticks"])
                rtf[case].append(summary["real_time_factor"])
        without, with_bag = statistics.median(rtf["without"]), statistics.median(rtf["with"])
        print(
            f"rendered run, {args.seconds:g} s simulated, median of {args.rounds}: real-time "
            f"factor {without:.2f} without --bag, {with_bag:.2f} with --bag "
            f"(--bag-images {DEFAULT_IMAGES}): {with_bag / without:.1%} of it (target >= 80 %)"
        )
        print(
            "  each: without "
            + ", ".join(f"{v:.2f}" for v in rtf["without"])
            + "; with "
            + ", ".join(f"{v:.2f}" for v in rtf["with"])
        )
        # CPU time (all threads) is less at the mercy of the machine's other load than wall time.
        c_without, c_with = statistics.median(cpu["without"]), statistics.median(cpu["with"])
        print(
            f"  CPU time per tick (process, all threads): {c_without * 1e3:.2f} ms without, "
            f"{c_with * 1e3:.2f} ms with: {c_without / c_with:.1%} (the bag's share "
            f"{(c_with - c_without) * 1e3:.2f} ms)"
        )
        if args.jpeg_seconds > 0:
            _jpeg_difference(args.scenario, args.jpeg_seconds, root)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"machine gauge: Ant-v5 {ant_steps_per_s():.0f} env-steps/s (random actions)")


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("bag", main, ("  ", "rendered run", "machine gauge"))
