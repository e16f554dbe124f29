"""Physics benchmark: steps per second of the AGV corridor scene.

Prints three figures measured in one run:
  - raw ``mj_step`` calls per second of the scene (tracks driven, no Python drive model),
  - physics steps per second through ``Simulation.step`` (drive model + surfacevel writes),
  - the real-time factor of the physics alone (simulated seconds per wall-clock second),
and the ratio of the last to what real time needs (1.0 = just real time).

Usage: python benchmarks/bench_physics.py [--seconds 20] [--scenario scenarios/manual_demo.yaml]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import mujoco
import numpy as np

from agvsim.scenario import load_scenario
from agvsim.sim import Simulation

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per figure")
    parser.add_argument("--scenario", default=str(REPO / "scenarios" / "manual_demo.yaml"))
    args = parser.parse_args()

    scenario = load_scenario(args.scenario)
    sim = Simulation(scenario, np.random.default_rng(0))
    m, d = sim.model, sim.data
    n_steps = round(args.seconds / m.opt.timestep)

    left, right = m.geom("track_left").id, m.geom("track_right").id
    m.geom_surfacevel[left, 0] = m.geom_surfacevel[right, 0] = -0.6
    t0 = time.perf_counter()
    for _ in range(n_steps):
        mujoco.mj_step(m, d)
    raw = n_steps / (time.perf_counter() - t0)

    sim = Simulation(scenario, np.random.default_rng(0))
    n_ticks = round(args.seconds / scenario.timing.control_period_s)
    t0 = time.perf_counter()
    for k in range(n_ticks):
        sim.step(0.6, 0.6 if k % 100 < 50 else 0.5)
    wall = time.perf_counter() - t0
    stepped = n_ticks * sim.steps_per_control / wall

    print(f"scene: {m.nbody} bodies, {m.ngeom} geoms, timestep {m.opt.timestep * 1e3:g} ms")
    print(f"raw mj_step:              {raw:12,.0f} steps/s")
    print(f"Simulation.step (drive):  {stepped:12,.0f} steps/s  ({stepped / raw:.2f} of raw)")
    print(f"physics real-time factor: {args.seconds / wall:12,.1f}x  (1.0 = real time)")


if __name__ == "__main__":
    main()
