"""Physics benchmark: the AGV corridor scene, raw and through ``Simulation.step``, per profile.

Prints, measured in one run with the variants interleaved over a few rounds:
  - raw ``mj_step`` calls per second of the scene (tracks driven, no Python drive model),
  - per physics profile (agvsim.timing): the time of one control tick of ``Simulation.step``
    (drive model, surface-velocity writes, MuJoCo's steps, the camera refresh), the
    real-time factor of the physics alone, and the tick time over the reference's
    (min / median over the rounds);
  - per profile, a whole tick of the plant and the loop's glue (``Loop.tick`` in manual mode,
    no sensor: state, path errors, ranges, faults, encoders, contacts, the ``Tick``) against
    the MuJoCo calls of the same tick alone, and the Python left over (tick - MuJoCo);
  - a control tick per env, straight and turning (fast profile): a single run's
    ``Simulation.step`` on its own MjData against ``PhysicsBatch`` (``mujoco.batch``) of 1 and
    of 128 envs on one thread and on all (min / median over the rounds);
  - the tracks' construction against the one it replaced (one box per track on the floor, its
    four corners the contacts, MuJoCo's default contact softness; rebuilt here with MjSpec):
    contacts per step and the time of a tick's MuJoCo steps at each step size, pads over
    boxes (min / median over the rounds).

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

from agvsim import constants as names
from agvsim.loop import Loop
from agvsim.plant.batch import default_threads
from agvsim.plant.physics import PhysicsBatch
from agvsim.plant.sim import Simulation
from agvsim.plant.world import build_spec
from agvsim.scenario import load_scenario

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


def batch_tick(path: str, n: int, threads: int | None, command: tuple[float, float]) -> float:
    """Wall time of one control tick per env, s: ``PhysicsBatch`` of ``n`` envs (fast profile).

    ``threads`` None: ``Simulation.step`` of one env on its own MjData (the single run's way).
    """
    scenario = load_scenario(path, ["timing.profile=fast"])
    sims = [Simulation(scenario, np.random.default_rng(i)) for i in range(n)]
    ticks = max(10, 2560 // n)
    if threads is None:
        sim = sims[0]
        for _ in range(10):
            sim.step(*command)
        t0 = time.perf_counter()
        for _ in range(ticks):
            sim.step(*command)
        return (time.perf_counter() - t0) / ticks
    batch = PhysicsBatch(sims, threads)
    rows, commands = np.arange(n), np.tile(command, (n, 1))
    for _ in range(10):
        batch.step(rows, commands)
    t0 = time.perf_counter()
    for _ in range(ticks):
        batch.step(rows, commands)
        batch.odometry(rows)
    wall = (time.perf_counter() - t0) / ticks / n
    batch.close()
    return wall


def compare_batches(path: str, rounds: int) -> None:
    """µs per env-tick: a single run's ``Simulation.step`` against the physics batch."""
    variants = {
        "Simulation.step (own MjData)": (1, None),
        "PhysicsBatch N = 1": (1, 1),
        "PhysicsBatch N = 128, 1 thread": (128, 1),
        f"PhysicsBatch N = 128, {default_threads()} threads": (128, default_threads()),
    }
    for label, command in (("straight", (0.6, 0.6)), ("turning (fine step)", (0.3, -0.3))):
        times: dict[str, list[float]] = {v: [] for v in variants}
        for _ in range(rounds):
            for v, (n, threads) in variants.items():
                times[v].append(batch_tick(path, n, threads, command))
        print(f"{label} tick, µs per env (min / median of {rounds}):")
        for v, t in times.items():
            print(f"  {v:<36}{min(t) * 1e6:7.1f} {statistics.median(t) * 1e6:7.1f}")


def box_tracks_model(scenario) -> mujoco.MjModel:
    """The scenario's world with the old tracks: each box on the floor, no pads."""
    spec, _ = build_spec(scenario)
    for pad in (*names.TRACK_LEFT_PADS, *names.TRACK_RIGHT_PADS):
        spec.delete(spec.geom(pad))
    for side in (names.TRACK_LEFT_GEOM, names.TRACK_RIGHT_GEOM):
        g = spec.geom(side)
        g.contype = g.conaffinity = 3
        g.surfacevel = [1e-6, 0.0, 0.0, 0.0, 0.0, 0.0]
    floor = spec.geom(names.FLOOR_GEOM)
    floor.solref, floor.solimp = [0.02, 1.0], [0.9, 0.95, 0.001, 0.5, 2.0]
    return spec.compile()


def construction_tick(model: mujoco.MjModel, geoms: list[int], step_s: float, seconds: float):
    """(MuJoCo time of one 40 ms tick at ``step_s``, mean contacts) on a slalom, s."""
    model.opt.timestep = step_s
    d = mujoco.MjData(model)
    n = round(0.04 / step_s)
    n_ticks = round(seconds / 0.04)
    left, right = geoms[: len(geoms) // 2], geoms[len(geoms) // 2 :]
    ncon = 0
    t0 = time.perf_counter()
    for k in range(n_ticks):
        model.geom_surfacevel[left, 0] = -0.6
        model.geom_surfacevel[right, 0] = -(0.6 if k % 100 < 50 else 0.5)
        mujoco.mj_step(model, d, n)
        ncon += d.ncon
    return (time.perf_counter() - t0) / n_ticks, ncon / n_ticks


def compare_constructions(path: str, seconds: float, rounds: int) -> None:
    """Pads against the old box tracks: contacts and MuJoCo time per tick at 2, 4 and 8 ms."""
    scenario = load_scenario(path, ["timing.profile=reference"])
    pads = Simulation(scenario, np.random.default_rng(0)).model
    boxes = box_tracks_model(scenario)
    pad_ids = [pads.geom(g).id for g in (*names.TRACK_LEFT_PADS, *names.TRACK_RIGHT_PADS)]
    box_ids = [boxes.geom(g).id for g in (names.TRACK_LEFT_GEOM, names.TRACK_RIGHT_GEOM)]
    print("tracks: pads (now) against boxes (before), MuJoCo steps of one tick")
    for step in (0.002, 0.004, 0.008):
        ratios, best, contacts = [], {"pads": np.inf, "boxes": np.inf}, {}
        for _ in range(rounds):
            tp, contacts["pads"] = construction_tick(pads, pad_ids, step, seconds)
            tb, contacts["boxes"] = construction_tick(boxes, box_ids, step, seconds)
            ratios.append(tp / tb)
            best = {"pads": min(best["pads"], tp), "boxes": min(best["boxes"], tb)}
        print(
            f"  {step * 1e3:.0f} ms: pads {best['pads'] * 1e6:6.0f} µs ({contacts['pads']:.1f} "
            f"contacts)  boxes {best['boxes'] * 1e6:6.0f} µs ({contacts['boxes']:.1f})  "
            f"pads / boxes: min {min(ratios):.2f} median {statistics.median(ratios):.2f}"
        )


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
    pads = [m.geom(g).id for g in (*names.TRACK_LEFT_PADS, *names.TRACK_RIGHT_PADS)]
    m.geom_surfacevel[pads, 0] = -0.6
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
    compare_batches(args.scenario, args.rounds)
    compare_constructions(args.scenario, args.seconds, args.rounds)


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("physics", main, ("raw mj_step", "reference", "fast"))
