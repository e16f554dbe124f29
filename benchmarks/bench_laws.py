"""Steering-law benchmark: what a per-env law costs per env-step in a batch, one process.

A batch (:func:`agvsim.tools.runner.run_batch`) holds one law object per run and calls each with
its own run's input: the interface has no batch axis. For every built-in law and the user law of
``examples/my_controller.py``, this prints the batch's env-steps per wall second (N runs of the
paper corridor, analytic sensor, one physics thread; the best of ``--rounds`` interleaved
batches, after a warm-up) against the incremental PID's, and the law's own call,
``steer(LawInput)``, in microseconds and as a share of an env-step; with Ant-v5's env-steps/s as
a gauge of the machine, measured in the same process.

Usage: python benchmarks/bench_laws.py [--envs 8] [--duration 10] [--calls 20000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from bench_loop import ant_steps_per_s

from agvsim.control.laws import LawInput
from agvsim.control.path import Polyline
from agvsim.control.pid import IncrementalPid
from agvsim.scenario import BUILTIN_LAWS, incremental_gains, load_scenario, steering_law
from agvsim.tools.runner import run_batch

REPO = Path(__file__).resolve().parent.parent
USER_LAW = "my_controller:ProportionalLaw"


def batch_steps_per_s(law: str, n: int, duration: float) -> float:
    """Env-steps (control ticks of all N runs) per wall second of one batch with ``law``."""
    scenarios = [
        load_scenario(
            REPO / "scenarios" / "paper_corridor.yaml",
            [f"control.law={law}", f"duration_s={duration:g}", f"seed={k}"],
        )
        for k in range(n)
    ]
    t0 = time.perf_counter()
    results = run_batch(scenarios, sensor="analytic", threads=1)
    wall = time.perf_counter() - t0
    ticks = 0
    for r in results:
        assert not isinstance(r, Exception), r
        ticks += r.summary["control_ticks"]
    return ticks / wall


def steer_us(law: str, calls: int) -> float:
    """Microseconds per ``steer()`` call of the law built as a run builds it."""
    scenario = load_scenario(REPO / "scenarios" / "paper_corridor.yaml", [f"control.law={law}"])
    built = steering_law(scenario.control)
    if built is None:  # the PID: the navigator builds it from the scenario
        c = scenario.control
        built = IncrementalPid(incremental_gains(c.pid), c.K1, c.K2)
    rng = np.random.default_rng(0)
    inputs = [
        LawInput(
            t_s=0.04 * k,
            pose=np.array([1.0, r, h]),
            covariance=np.eye(3) * 1e-4,
            path=Polyline([[0.0, 0.0], [20.0, 0.0]]),
            segment=0,
            along_m=1.0,
            cross_track_m=float(r),
            heading_err_rad=float(h),
            speed_mps=0.6,
            base_speed_mps=0.6,
            control_period_s=0.04,
            delay_s=0.04,
            gauge_m=0.9,
            steer_room_mps=0.12,
        )
        for k, (r, h) in enumerate(rng.normal(0.0, [0.05, 0.03], (1000, 2)))
    ]
    built.steer(inputs[0])  # the LQR designs its gain on its first call
    t0 = time.perf_counter()
    for k in range(calls):
        built.steer(inputs[k % len(inputs)])
    return (time.perf_counter() - t0) / calls * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=8, help="N of the batch")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s of each run")
    parser.add_argument("--calls", type=int, default=20000, help="steer() calls timed per law")
    parser.add_argument("--rounds", type=int, default=3, help="batches per law (best taken)")
    args = parser.parse_args()
    sys.path.insert(0, str(REPO / "examples"))  # the user law, as PYTHONPATH=examples would
    print(f"load before: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    laws = [*BUILTIN_LAWS, USER_LAW]
    import control  # noqa: F401  (the LQR's first design imports it: not a cost per step)

    for law in laws:  # warm-up: the first runs of a process pay for loading and compiling
        batch_steps_per_s(law, 2, 1.0)
    rates = dict.fromkeys(laws, 0.0)
    for _ in range(args.rounds):  # interleaved, the best of each: load drifts between them
        for law in laws:
            rates[law] = max(rates[law], batch_steps_per_s(law, args.envs, args.duration))
    pid = rates["incremental_pid"]
    for law in laws:
        us = steer_us(law, args.calls)
        share = us * 1e-6 * rates[law]
        print(
            f"law {law}: batch of {args.envs} {rates[law]:7.0f} env-steps/s "
            f"({rates[law] / pid:.2f}x the PID's); steer() {us:6.1f} us per call, "
            f"{100 * share:.1f} % of an env-step"
        )
    print(f"load after: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"machine gauge: Ant-v5 {ant_steps_per_s():.0f} env-steps/s (random actions)")


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("laws", main, ("law ", "machine gauge"))
