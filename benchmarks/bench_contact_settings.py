"""Contact and solver settings of the ``fast`` profile: fidelity against ``reference``, and cost.

Each candidate is the fast profile (agvsim.timing.FAST) with a few fields changed: MuJoCo options
(the cone, ``impratio``, the solver's iterations and tolerance, ``ls_iterations``, disable
flags), the step, the fine-step rule of sharp turns, or three pads a track instead of five. For
each it prints, measured in one process:
  - the open-loop yaw rates of ``bench_profiles.py``'s eleven manoeuvres against the
    reference profile's (the largest relative error, the spot turn's and the gentle arc's);
  - the spot turn's ICR expansion factor χ = ((v_r - v_l) / 0.48 m) / ω;
  - the body's largest tilt in the two spot turns (degrees, at the ends of the ticks after 2 s;
    the reference's for scale);
  - the identified effective gauge (``agvsim identify``'s fit; the reference's 0.9141 m);
  - whether MuJoCo warned;
  - the cost of a straight tick (0.6 / 0.6 m/s) and of a turning tick (the spot turn
    -0.25 / 0.25, at the fine step where the rule takes it) of ``Simulation.step`` on the paper
    corridor's compiled model: µs of this thread's CPU time (which other processes on the
    cores do not inflate as they do wall time), the minimum over the rounds, and the ratio to
    today's setting measured in the same round (min / median over the rounds). The candidates
    are interleaved round by round, so the machine's load falls on all of them alike.

Then the collision filter: the paper corridor's model as built (walls and obstacles on bit 2
against the AGV's hull, the pads on bit 1 against the floor, beacons, ceiling, wall objects and
the AGV's visual geoms out of collision: agvsim/plant/world.py and models/agv/agv.xml) against
the same model with the non-colliding geoms deleted, and with the hull out of collision too:
raw ``mj_step`` CPU time of each with the sensors off, as in all but a tick's last step (the
bound on what more filtering could save).

A candidate passes when every manoeuvre is within 3.5 % of the reference's yaw rate, the gauge
within 0.1 % of the reference's, the spot-turn tilt at most 1.1 times today's fast profile's
and MuJoCo silent; the closed-loop check (``bench_profiles.py --seeds 8``) is for the one
adopted.

With ``--rtf-rounds N`` it ends with bench_loop.py's analytic fast real-time factor of
paper_corridor, today's setting against the adopted one (timing.FAST), N rounds interleaved,
and the Ant-v5 gauge of the machine in the same process (``--rtf-only``: that alone).

Usage: python benchmarks/bench_contact_settings.py [--rounds 5] [--ticks 100] [--only "NAME;NAME"]
       [--rtf-rounds 5] [--rtf-only]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from agvsim import constants as names
from agvsim import timing
from agvsim.plant import world
from agvsim.plant.identify import identify
from agvsim.plant.sim import Simulation
from agvsim.plant.world import build_spec
from agvsim.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_profiles import SCENARIOS, TURNS, open_floor, yaw_rate

PYRAMIDAL = int(mujoco.mjtCone.mjCONE_PYRAMIDAL)
ELLIPTIC = int(mujoco.mjtCone.mjCONE_ELLIPTIC)
SENSORS_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
# Today's fast profile, before issue 27 (elliptic cone, Newton, impratio 2, 4 ms above 0.3 m/s).
TODAY = dataclasses.replace(timing.FAST, disable=())
FINE_PYRAMIDAL = (("cone", PYRAMIDAL), ("impratio", 2.9))
GAUGE_B_M = 0.48
SPOT_TURNS = ((-0.25, 0.25), (-0.4, 0.4))
# Off the benchmark (no setting was chosen on them): more spot turns, sharp arcs, a reverse arc.
EXTRA_TURNS = ((-0.2, 0.2), (-0.3, 0.3), (-0.5, 0.5), (0.1, 0.6), (0.7, 0.2), (-0.1, 0.3))
# A floor off the nominal one, for the gauge (the track_slip fault and friction patches).
OTHER_FRICTION = 0.6
# The turning tick measured: the spot turn, which takes the fine step where the rule has one.
STRAIGHT, TURNING = (0.6, 0.6), (-0.25, 0.25)
# The fidelity bars of the fast profile (agvsim/timing.py); the tilt's against today's.
MAX_YAW_ERROR = 0.035
MAX_GAUGE_ERROR = 0.001
MAX_TILT_VS_TODAY = 1.1


def variant(name: str, **changes) -> tuple[str, timing.PhysicsProfile]:
    """Today's fast profile with ``changes`` (PhysicsProfile fields; ``options`` merged)."""
    options = changes.pop("options", ())
    merged = dict(TODAY.options)
    merged.update(options)
    return name, dataclasses.replace(TODAY, options=tuple(merged.items()), **changes)


CANDIDATES = [
    ("today", TODAY),
    ("adopted: timing.FAST", timing.FAST),
    variant("pyramidal", options={"cone": PYRAMIDAL}),
    variant("pyramidal, impratio 1", impratio=1.0, options={"cone": PYRAMIDAL}),
    variant("pyramidal, impratio 3", impratio=3.0, options={"cone": PYRAMIDAL}),
    variant("pyramidal, no fine step", fine_step_s=None, options={"cone": PYRAMIDAL}),
    variant("tolerance 1e-6", options={"tolerance": 1e-6}),
    variant("tolerance 1e-7", options={"tolerance": 1e-7}),
    variant("Euler integrator", options={"integrator": int(mujoco.mjtIntegrator.mjINT_EULER)}),
    variant("iterations 10, ls 10", options={"iterations": 10, "ls_iterations": 10}),
    variant("iterations 4, ls 4", options={"iterations": 4, "ls_iterations": 4}),
    variant("unused stages off", disable=timing.UNUSED_STAGES[:4]),
    variant("island off", disable=("mjDSBL_ISLAND",)),
    variant("midphase off", disable=("mjDSBL_MIDPHASE",)),
    variant("fine step 5 ms", fine_step_s=0.005),
    variant("fine ticks pyramidal", fine_options=(("cone", PYRAMIDAL),)),
    variant(
        "fine ticks pyramidal, impratio 3", fine_options=(("cone", PYRAMIDAL), ("impratio", 3.0))
    ),
    variant("fine ticks pyramidal, impratio 2.9", fine_options=FINE_PYRAMIDAL),
    variant(
        "fine ticks pyramidal 2.9, stages off",
        fine_options=FINE_PYRAMIDAL,
        disable=timing.UNUSED_STAGES,
    ),
    variant("fine step above 0.4 m/s", fine_above_mps=0.4),
    variant("fine step above 0.6 m/s", fine_above_mps=0.6),
    variant("no fine step", fine_step_s=None),
    variant("10 ms, 5 ms fine", step_s=0.01, fine_step_s=0.005),
    ("3 pads a track (fast only)", TODAY),
    variant("pyramidal, tolerance 1e-6", options={"cone": PYRAMIDAL, "tolerance": 1e-6}),
    variant(
        "pyramidal, no fine step, tolerance 1e-6",
        fine_step_s=None,
        options={"cone": PYRAMIDAL, "tolerance": 1e-6},
    ),
]


def with_fast(profile: timing.PhysicsProfile, name: str = "") -> None:
    """Installs ``profile`` as the fast profile (what Simulation and the world builder read).

    And the pad count of the candidate ``name`` (:data:`PADS`; agv.xml's five otherwise).
    """
    timing.PROFILES["fast"] = profile
    count = PADS.get(name, names.TRACK_PADS_PER_SIDE)
    world.build_spec = _BUILD_SPEC if count == names.TRACK_PADS_PER_SIDE else _three_pads
    kept = _PAD_NAMES if count == names.TRACK_PADS_PER_SIDE else _KEPT_PADS
    names.TRACK_LEFT_PADS, names.TRACK_RIGHT_PADS = kept


# Fewer pads, in the fast world only (the reference keeps agv.xml's five): pads 0, 2 and 4 kept,
# moved to the midpoints of three equal lengths of the 0.70 m track.
PADS = {"3 pads a track (fast only)": 3}
_BUILD_SPEC = world.build_spec
_PAD_NAMES = (names.TRACK_LEFT_PADS, names.TRACK_RIGHT_PADS)
_KEPT_PADS = tuple(tuple(side[i] for i in (0, 2, 4)) for side in _PAD_NAMES)


def _three_pads(scenario):
    spec, info = _BUILD_SPEC(scenario)
    if scenario.timing.profile == "fast":
        for side, kept in zip(_PAD_NAMES, _KEPT_PADS, strict=True):
            for pad in set(side) - set(kept):
                spec.delete(spec.geom(pad))
            for pad, x in zip(kept, (-0.7 / 3.0, 0.0, 0.7 / 3.0), strict=True):
                g = spec.geom(pad)
                g.pos = [x, g.pos[1], g.pos[2]]
    return spec, info


def tilt_deg(overrides: list[str], command: tuple[float, float], seconds: float = 10.0) -> float:
    """The body's largest tilt (degrees) at the ends of the ticks after 2 s, and warnings."""
    sim = Simulation(open_floor(overrides), np.random.default_rng(0))
    worst = 0.0
    for k in range(round(seconds / 0.04)):
        sim.step(*command)
        if k >= 50:
            _, x, y, _ = sim.data.qpos[3:7]
            worst = max(worst, math.degrees(math.acos(min(1.0, 1.0 - 2.0 * (x * x + y * y)))))
    return worst


def warned(overrides: list[str]) -> bool:
    """Whether MuJoCo warns in a minute of turns and straights on the open floor."""
    sim = Simulation(open_floor(overrides), np.random.default_rng(0))
    for k in range(1500):
        sim.step(*TURNS[(k // 100) % len(TURNS)])
    return bool(sim.warnings())


def fidelity(overrides: list[str]) -> dict:
    """Yaw rates, tilt, gauge and warnings of the installed profile named by ``overrides``."""
    rates = [yaw_rate(overrides, c) for c in TURNS]
    tilt = max(tilt_deg(overrides, c) for c in SPOT_TURNS)
    sc = load_scenario(SCENARIOS / "paper_corridor.yaml", overrides)
    gauge = identify(sc).effective_gauge_m
    other = identify(sc, friction=OTHER_FRICTION).effective_gauge_m
    return {
        "rates": rates,
        "extra": [yaw_rate(overrides, c) for c in EXTRA_TURNS],
        "tilt": tilt,
        "gauge": gauge,
        "gauge_other": other,
        "warned": warned(overrides),
    }


def tick_us(command: tuple[float, float], ticks: int) -> float:
    """µs of one ``Simulation.step`` on the paper corridor (installed fast profile)."""
    sc = load_scenario(SCENARIOS / "paper_corridor.yaml", ["timing.profile=fast"])
    sim = Simulation(sc, np.random.default_rng(0))
    for _ in range(25):  # the drive's lag and the transient
        sim.step(*command)
    t0 = time.thread_time()
    for _ in range(ticks):
        sim.step(*command)
    return (time.thread_time() - t0) / ticks * 1e6


def costs(candidates, rounds: int, ticks: int) -> dict[str, dict[str, list[float]]]:
    """Per candidate: straight and turning tick µs per round, interleaved."""
    out = {name: {"straight": [], "turning": []} for name, _ in candidates}
    for _ in range(rounds):
        for name, profile in candidates:
            with_fast(profile, name)
            out[name]["straight"].append(tick_us(STRAIGHT, ticks))
            out[name]["turning"].append(tick_us(TURNING, ticks))
    with_fast(TODAY)
    return out


def collision_bound(rounds: int, steps: int = 2000) -> None:
    """Raw mj_step µs: the model as built, visual-only geoms deleted, the hull out too."""
    with_fast(TODAY)
    sc = load_scenario(SCENARIOS / "paper_corridor.yaml", ["timing.profile=fast"])

    def model(strip_visual: bool, strip_hull: bool) -> mujoco.MjModel:
        spec, _ = build_spec(sc)
        for g in list(spec.geoms):
            visual = g.contype == 0 and g.conaffinity == 0
            if strip_visual and visual and g.parent == spec.worldbody:
                spec.delete(g)
            elif strip_hull and g.conaffinity == 2:  # walls, obstacles, track boxes, chassis
                g.contype = g.conaffinity = 0
        return spec.compile()

    models = {
        "as built": model(False, False),
        "visual-only geoms deleted": model(True, False),
        "and the hull out of collision": model(True, True),
    }
    times: dict[str, list[float]] = {k: [] for k in models}
    for _ in range(rounds):
        for name, m in models.items():
            d = mujoco.MjData(m)
            pads = [m.geom(g).id for g in (*names.TRACK_LEFT_PADS, *names.TRACK_RIGHT_PADS)]
            m.geom_surfacevel[pads, 0] = -0.6
            m.opt.disableflags |= SENSORS_OFF  # as the steps of a tick but its last
            mujoco.mj_step(m, d, 100)
            t0 = time.thread_time()
            mujoco.mj_step(m, d, steps)
            times[name].append((time.thread_time() - t0) / steps * 1e6)
    base = times["as built"]
    print("\ncollision filter: raw mj_step at 8 ms (sensors off), straight 0.6 m/s, CPU µs")
    for name, ts in times.items():
        ratios = [t / b for t, b in zip(ts, base, strict=True)]
        print(
            f"  {name:32s} {models[name].ngeom:3d} geoms  {min(ts):6.2f} µs  "
            f"ratio min {min(ratios):.2f} median {statistics.median(ratios):.2f}"
        )


def loop_rtf(rounds: int) -> None:
    """paper_corridor's analytic real-time factor (bench_loop.py's figure), today vs adopted."""
    from bench_loop import ant_steps_per_s

    from agvsim.tools.runner import run_scenario

    rtf: dict[str, list[float]] = {"today": [], "adopted": []}
    for _ in range(rounds):
        for name, profile in (("today", TODAY), ("adopted", timing.FAST)):
            with_fast(profile)
            sc = load_scenario(SCENARIOS / "paper_corridor.yaml", ["timing.profile=fast"])
            rtf[name].append(run_scenario(sc, sensor="analytic").summary["real_time_factor"])
    with_fast(timing.FAST)
    ratios = [a / b for a, b in zip(rtf["adopted"], rtf["today"], strict=True)]
    print("\npaper_corridor, analytic, fast: real-time factor min / median")
    for name, values in rtf.items():
        print(f"  {name:8s} {min(values):6.1f} / {statistics.median(values):6.1f}")
    print(f"  adopted / today: min {min(ratios):.2f} median {statistics.median(ratios):.2f}")
    print(f"machine gauge: Ant-v5 {ant_steps_per_s():.0f} env-steps/s (random actions)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds of the costs")
    parser.add_argument("--ticks", type=int, default=100, help="ticks per cost measurement")
    parser.add_argument("--only", default=None, help="candidate names, ';' between")
    parser.add_argument(
        "--rtf-rounds", type=int, default=0, help="also bench_loop's analytic fast RTF, rounds"
    )
    parser.add_argument("--rtf-only", action="store_true", help="only the RTF comparison")
    args = parser.parse_args()
    if args.rtf_only:
        loop_rtf(max(args.rtf_rounds, 1))
        return
    candidates = CANDIDATES
    if args.only:
        wanted = {"today", *args.only.split(";")}
        candidates = [c for c in CANDIDATES if c[0] in wanted]
    ref = ["timing.profile=reference"]
    fast = ["timing.profile=fast"]
    ref_rates = [yaw_rate(ref, c) for c in TURNS]
    ref_tilt = max(tilt_deg(ref, c) for c in SPOT_TURNS)
    ref_sc = load_scenario(SCENARIOS / "paper_corridor.yaml", ref)
    ref_gauge = identify(ref_sc).effective_gauge_m
    ref_other = identify(ref_sc, friction=OTHER_FRICTION).effective_gauge_m
    ref_extra = [yaw_rate(ref, c) for c in EXTRA_TURNS]
    print(
        f"reference: spot-turn tilt {ref_tilt:.3f} deg, gauge {ref_gauge:.4f} m "
        f"({ref_other:.4f} m at friction {OTHER_FRICTION:g})"
    )
    results = {}
    for name, profile in candidates:
        with_fast(profile, name)
        results[name] = fidelity(fast)
    with_fast(TODAY)
    cost = costs(candidates, args.rounds, args.ticks)

    print(
        "\nsetting: the 11 manoeuvres' largest |yaw-rate error| vs reference, the spot turn's and "
        "the gentle arc's; χ of the spot turn; the largest spot-turn tilt (deg); the identified "
        "gauge (m) and its error; off the benchmark: the 6 extra manoeuvres' largest |error| and "
        f"the gauge's error at friction {OTHER_FRICTION:g}; MuJoCo warnings; CPU µs of a straight "
        "and a turning tick (min) and their ratios to today's (min/median); the bars passed"
    )
    head = (
        f"{'setting':42s} {'max':>5s} {'spot':>5s} {'arc':>5s} {'χ':>4s} {'tilt':>4s} "
        f"{'gauge':>6s} {'err':>5s} | {'extra':>5s} {'μ err':>5s} | {'warn':>4s} "
        f"{'str µs':>6s} {'turn µs':>7s} {'str ratio':>9s} {'turn ratio':>10s} pass"
    )
    print(head)

    def pct(x: float) -> str:
        return f"{100 * x:+5.1f}"

    today = cost["today"]
    for name, _ in candidates:
        r = results[name]
        err = [f / g - 1.0 for f, g in zip(r["rates"], ref_rates, strict=True)]
        extra = [f / g - 1.0 for f, g in zip(r["extra"], ref_extra, strict=True)]
        worst = max(abs(e) for e in err)
        chi = (TURNS[0][1] - TURNS[0][0]) / GAUGE_B_M / r["rates"][0]
        gauge_err = r["gauge"] / ref_gauge - 1.0
        c = cost[name]
        rs = [a / b for a, b in zip(c["straight"], today["straight"], strict=True)]
        rt = [a / b for a, b in zip(c["turning"], today["turning"], strict=True)]
        ok = (
            worst <= MAX_YAW_ERROR
            and abs(gauge_err) <= MAX_GAUGE_ERROR
            and r["tilt"] <= MAX_TILT_VS_TODAY * results["today"]["tilt"]
            and not r["warned"]
        )
        print(
            f"{name:42s} {100 * worst:5.1f} {pct(err[0])} {pct(err[2])} {chi:4.2f} "
            f"{r['tilt']:4.2f} {r['gauge']:6.4f} {100 * gauge_err:+5.2f} | "
            f"{100 * max(abs(e) for e in extra):5.1f} {pct(r['gauge_other'] / ref_other - 1.0)} | "
            f"{'yes' if r['warned'] else 'no':>4s} {min(c['straight']):6.0f} "
            f"{min(c['turning']):7.0f} {min(rs):4.2f}/{statistics.median(rs):.2f} "
            f"{min(rt):5.2f}/{statistics.median(rt):.2f} {'yes' if ok else 'no'}"
        )
    collision_bound(args.rounds)
    if args.rtf_rounds:
        loop_rtf(args.rtf_rounds)


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("contact_settings", main, ("today ", "unused stages", "pyramidal ", "machine gauge"))
