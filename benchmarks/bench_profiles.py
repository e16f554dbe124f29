"""Physics profiles benchmark: is ``fast`` faithful to ``reference``, and how much faster is it?

Prints, measured in one run (analytic sensor throughout):
  - open-loop yaw rates (spot turn and arcs) of both profiles and their difference,
  - for paper_corridor, l_turn, obstacle_stop and semi_automatic, the key summary metrics at
    ``reference`` over a few seeds (their spread, min..max) and at ``fast`` over the same seeds;
    ``fast`` is faithful on a metric when its mean over the seeds lies within the reference spread
    (widened by one control tick for ``sim_time_s``, which counts whole ticks),
  - the Fig. 13 pair's verdicts in both profiles (angle-only keeps >= 0.15 m of the 0.3 m start
    offset, angle + position ends within 0.03 m; as tests/test_closed_loop.py),
  - the real-time factor of paper_corridor in both profiles (``summary["real_time_factor"]``),
    and the ratio of their physics tick times (``Simulation.step`` alone, rounds interleaved;
    min / median),
  - any MuJoCo warning.

Usage: python benchmarks/bench_profiles.py [--seeds 5] [--fast-step-s 0.008] [--rounds 5]
(``--fast-step-s`` tries the fast profile at another step: ``timing.physics_step_s``.)
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from agvsim.plant.sim import Simulation
from agvsim.scenario import load_scenario
from agvsim.tools.runner import run_scenario

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"
CLOSED_LOOP = ("paper_corridor", "l_turn", "obstacle_stop", "semi_automatic")
METRICS = (
    "cross_track_rms_after_5s_m",
    "cross_track_max_after_5s_m",
    "heading_rms_deg",
    "localisation_rms_m",
    "sim_time_s",
)
# A metric's resolution: a run's simulated time is a whole number of control ticks.
RESOLUTION = {"sim_time_s": 0.04}
# Open-loop commands (left, right) m/s: spot turns, arcs of the path-following kind (gentle to
# sharp, either way), a pivot on one track.
TURNS = (
    (-0.25, 0.25),
    (-0.4, 0.4),
    (0.55, 0.65),
    (0.6, 0.55),
    (0.45, 0.6),
    (0.5, 0.7),
    (0.4, 0.6),
    (0.2, 0.4),
    (0.6, 0.3),
    (0.0, 0.3),
    (0.6, 0.0),
)


def profile_overrides(profile: str, fast_step_s: float | None) -> list[str]:
    """``--set`` overrides that select a profile (and, for fast, maybe its step)."""
    out = [f"timing.profile={profile}"]
    if profile == "fast" and fast_step_s is not None:
        out.append(f"timing.physics_step_s={fast_step_s}")
    return out


def open_floor(overrides: list[str]):
    """The manual demo's AGV on a 100 m x 40 m floor with nothing on it (and ``overrides``)."""
    return load_scenario(
        SCENARIOS / "manual_demo.yaml",
        [
            *overrides,
            "corridor.length_m=100",
            "corridor.width_m=40",
            "agv.start.x_m=50",
            "agv.start.y_m=0",
            "corridor.interference=[]",
            "obstacles=[]",
            "faults=[]",
        ],
    )


def yaw_rate(overrides: list[str], command: tuple[float, float], seconds: float = 26.0) -> float:
    """Mean yaw rate (rad/s) from 2 s to ``seconds`` on an open floor under a fixed command."""
    scenario = open_floor(overrides)
    sim = Simulation(scenario, np.random.default_rng(0))
    period = scenario.timing.control_period_s
    yaws = []
    for _ in range(round(seconds / period)):
        sim.step(*command)
        yaws.append(sim.state().yaw_rad)
    yaws = np.unwrap(yaws)
    k0 = round(2.0 / period) - 1
    return float((yaws[-1] - yaws[k0]) / ((len(yaws) - 1 - k0) * period))


def summary(name: str, overrides: list[str], seed: int | None = None) -> dict:
    """summary.json of an analytic run of a shipped scenario."""
    extra = [] if seed is None else [f"seed={seed}"]
    return run_scenario(
        load_scenario(SCENARIOS / f"{name}.yaml", [*overrides, *extra]), sensor="analytic"
    ).summary


def tick_ratio(fast: list[str], rounds: int, seconds: float = 10.0) -> tuple[float, float]:
    """Physics tick time of fast over reference on paper_corridor's world (min, median)."""
    ratios = []
    for _ in range(rounds):
        times = []
        for overrides in (profile_overrides("reference", None), fast):
            scenario = load_scenario(SCENARIOS / "paper_corridor.yaml", overrides)
            sim = Simulation(scenario, np.random.default_rng(0))
            n = round(seconds / scenario.timing.control_period_s)
            t0 = time.perf_counter()
            for k in range(n):
                sim.step(0.6, 0.6 if k % 50 < 25 else 0.55)
            times.append((time.perf_counter() - t0) / n)
        ratios.append(times[1] / times[0])
    return min(ratios), statistics.median(ratios)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds per scenario and profile")
    parser.add_argument("--fast-step-s", type=float, default=None, help="fast's step (s)")
    parser.add_argument("--rounds", type=int, default=5, help="rounds of the tick-time ratio")
    args = parser.parse_args()
    ref = profile_overrides("reference", None)
    fast = profile_overrides("fast", args.fast_step_s)
    print(f"fast: {' '.join(fast)}")
    warnings: dict[str, dict] = {}

    print("\nopen-loop yaw rate (rad/s), 2..26 s on an open floor")
    for command in TURNS:
        r, f = yaw_rate(ref, command), yaw_rate(fast, command)
        print(f"  {command!s:14s} reference {r:+.4f}  fast {f:+.4f}  ({100 * (f / r - 1):+.1f} %)")

    seeds = list(range(args.seeds))
    print(f"\nclosed loop, analytic sensor, seeds {seeds}: reference min..max | fast min..max mean")
    for name in CLOSED_LOOP:
        runs = {p: [summary(name, o, s) for s in seeds] for p, o in (("ref", ref), ("fast", fast))}
        for p, sums in runs.items():
            for s in sums:
                if s["mujoco_warnings"]:
                    warnings[f"{name} {p} seed {s['seed']}"] = s["mujoco_warnings"]
        done = {p: sum(s["completed"] for s in sums) for p, sums in runs.items()}
        print(f"  {name}: completed {done['ref']}/{len(seeds)} | {done['fast']}/{len(seeds)}")
        for metric in METRICS:
            r = [s[metric] for s in runs["ref"]]
            f = [s[metric] for s in runs["fast"]]
            mean = float(np.mean(f))
            slack = RESOLUTION.get(metric, 0.0)
            inside = min(r) - slack <= mean <= max(r) + slack
            print(
                f"    {metric:28s} {min(r):8.4f} .. {max(r):8.4f} | {min(f):8.4f} .. {max(f):8.4f} "
                f"{mean:8.4f}  {'within' if inside else 'OUTSIDE'}"
            )

    print("\nFig. 13 pair (final cross-track, m; verdict as tests/test_closed_loop.py)")
    for p, o in (("reference", ref), ("fast", fast)):
        angle = summary("paper_fig13_angle_only", o)["final_cross_track_m"]
        both = summary("paper_fig13_angle_position", o)["final_cross_track_m"]
        verdict = "kept" if abs(angle) >= 0.15 and abs(both) <= 0.03 else "LOST"
        print(f"  {p:9s} angle only {angle:+.3f}  angle+position {both:+.3f}  {verdict}")

    rtf = {
        p: summary("paper_corridor", o)["real_time_factor"]
        for p, o in (("ref", ref), ("fast", fast))
    }
    lo, med = tick_ratio(fast, args.rounds)
    print(
        f"\npaper_corridor real-time factor: reference {rtf['ref']:.1f}x  fast {rtf['fast']:.1f}x"
    )
    print(f"physics tick time fast / reference: min {lo:.2f}  median {med:.2f}")
    print(f"MuJoCo warnings: {warnings or 'none'}")


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("profiles", main, ("physics tick time", "MuJoCo warnings"))
