"""Physics benchmark: the AGV corridor scene, raw and through ``Simulation.step``, per profile.

Prints, measured in one run with the variants interleaved over a few rounds:
  - raw ``mj_step`` calls per second of the scene (tracks driven, no Python drive model),
  - per physics profile (agvsim.timing): the time of one control tick of ``Simulation.step``
    (drive model, surface-velocity writes, MuJoCo's steps, the camera refresh), the
    real-time factor of the physics alone, and the tick time over the reference's
    (min / median over the rounds);
  - per profile, a whole tick of the plant and the loop's glue (``Loop.tick`` in manual mode,
    no sensor: state, path errors, ranges, faults, encoders, contacts, the ``Tick``) against
    the MuJoCo calls of the same tick alone, and the Python left over (tick - MuJoCo).

Usage: python benchmarks/bench_physics.py [--seconds 10] [--rounds 5]
       [--scenario scenarios/manual_demo.yaml]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import mujoco
import numpy as np

from agvsim.loop import Loop
from agvsim.scenario import load_scenario
from agvsim.sim import Simulation

REPO = Path(__file__).resolve().parent.parent
PROFILES = ("reference", "fast")


def tick_time(path: str, profile: str, seconds: float) -> float:
    """Wall time of one ``Simulation.step`` (one control tick), s."""
    scenario = load_scenario(path, [f"timing.profile={profile}"])
    sim = Simulation(scenario, np.random.default_rng(0))
    n_ticks = round(seconds / scenario.timing.control_period_s)
    t0 = time.perf_counter()
    for k in range(n_ticks):
        sim.step(0.6, 0.6 if k % 100 < 50 else 0.5)
    return (time.perf_counter() - t0) / n_ticks


def plant_tick_split(path: str, profile: str, seconds: float) -> tuple[float, float]:
    """(whole manual ``Loop.tick``, its MuJoCo calls alone), s per tick."""
    scenario = load_scenario(path, [f"timing.profile={profile}", "mode=manual"])
    loop = Loop(scenario, None, np.random.default_rng(0))
    n_ticks = round(seconds / scenario.timing.control_period_s)
    t0 = time.perf_counter()
    for _ in range(n_ticks):
        loop.tick()
    tick = (time.perf_counter() - t0) / n_ticks
    sim = loop.plant.sim
    m, d, n = sim.model, sim.data, sim.steps_per_control
    steps = (n - 1, 1) if sim.profile.per_tick else (1,) * n
    t0 = time.perf_counter()
    for _ in range(n_ticks):
        for k in steps:
            mujoco.mj_step(m, d, k)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
    return tick, (time.perf_counter() - t0) / n_ticks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per figure")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds")
    parser.add_argument("--scenario", default=str(REPO / "scenarios" / "manual_demo.yaml"))
    args = parser.parse_args()

    scenario = load_scenario(args.scenario, ["timing.profile=reference"])
    sim = Simulation(scenario, np.random.default_rng(0))
    m, d = sim.model, sim.data
    n_steps = round(args.seconds / m.opt.timestep)
    left, right = m.geom("track_left").id, m.geom("track_right").id
    m.geom_surfacevel[left, 0] = m.geom_surfacevel[right, 0] = -0.6
    t0 = time.perf_counter()
    for _ in range(n_steps):
        mujoco.mj_step(m, d)
    raw = n_steps / (time.perf_counter() - t0)

    times: dict[str, list[float]] = {p: [] for p in PROFILES}
    for _ in range(args.rounds):
        for profile in PROFILES:
            times[profile].append(tick_time(args.scenario, profile, args.seconds))
    period = scenario.timing.control_period_s
    print(f"scene: {m.nbody} bodies, {m.ngeom} geoms")
    print(f"raw mj_step at 2 ms: {raw:10,.0f} steps/s")
    for profile in PROFILES:
        ratios = [t / r for t, r in zip(times[profile], times["reference"], strict=True)]
        best = min(times[profile])
        print(
            f"{profile:9s} tick {best * 1e6:7.0f} µs  physics real-time factor "
            f"{period / best:6.1f}x  tick / reference: min {min(ratios):.2f} "
            f"median {statistics.median(ratios):.2f}"
        )

    split: dict[str, list[tuple[float, float]]] = {p: [] for p in PROFILES}
    for _ in range(args.rounds):
        for profile in PROFILES:
            split[profile].append(plant_tick_split(args.scenario, profile, args.seconds))
    for profile in PROFILES:
        ticks, physics = zip(*split[profile], strict=True)
        rest = [t - c for t, c in split[profile]]
        print(
            f"{profile:9s} plant + glue tick {min(ticks) * 1e6:6.0f} µs (median "
            f"{statistics.median(ticks) * 1e6:.0f}): MuJoCo {min(physics) * 1e6:6.0f} µs, "
            f"Python {min(rest) * 1e6:5.0f} µs (median {statistics.median(rest) * 1e6:.0f})"
        )


if __name__ == "__main__":
    main()
