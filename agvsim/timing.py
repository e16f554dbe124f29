"""Physics profiles: how finely MuJoCo integrates the world (docs/architecture.md#timing).

Two profiles, chosen by ``timing.profile`` in the scenario:

========= ======= ====================================================================
profile   step    what MuJoCo is given
========= ======= ====================================================================
reference 2 ms    today's physics exactly: the track speeds written into the tracks'
                  surface velocity before every step, the scene's contact options
                  (elliptic cones, impratio 10; the pads' solref and solimp,
                  models/agv/agv.xml); the pipeline stages no world uses skipped
                  (:data:`UNUSED_STAGES`: no result changes). The ground truth the
                  fast profile is proven against; the default of rendered runs.
fast      8 ms    the mean of the exact track speeds over the tick written once, then
                  ``mj_step(m, d, n)``; ``impratio`` 2 instead of the scene's 10; a tick in
                  which the track speeds differ by more than 0.3 m/s (a spot turn, a sharp
                  arc) takes 4 ms steps; the pipeline stages no world uses are skipped
                  (:data:`UNUSED_STAGES`: no result changes). The default of the analytic
                  sensor and of physics alone (sweeps, tuning, the Gym envs).
========= ======= ====================================================================

Why these settings (measured with ``benchmarks/bench_profiles.py`` and the commands of
models/README.md, on the tracks' sphere pads): at 8 ms with the scene's contact options the
gentle arc 0.55 / 0.65 m/s (the path-following regime) turned 8.9 % slower than the reference;
with ``impratio`` 2 and the sharp turns' 4 ms below, every manoeuvre of the benchmark (two spot
turns, seven arcs from 0.55 / 0.65 to 0.6 / 0.3 m/s either way, two pivots on one track) agrees
within 3.5 % (spot turn +1.5 %, gentle arc -1.8 %, 0.45 / 0.6 m/s -3.5 %), and
the identified gauge of the fast physics is 0.9136 m against the reference's 0.9141 m. In spot
turns alone the 8 ms step rocks the body (tilt up to 0.25 degrees, the pads hopping off the
floor, against 0.05 in the reference), which the camera on its mast turns into localisation
error (l_turn: 2.9 mm RMS against 2.45): ticks that turn that sharply take 4 ms steps, which
bring the tilt most of the way back to the reference's (the largest tilt at the ends of the
ticks of the two spot turns, ``bench_contact_settings.py``: 0.18 degrees, against 0.33 at 8 ms
throughout and 0.06 in the reference). Over 8 seeds of paper_corridor, l_turn, obstacle_stop
and semi_automatic every closed-loop metric of ``fast`` lies within the reference's spread across
seeds but one: l_turn's maximum cross-track after 5 s, 38.1 mm against 38.8 to 41.6 mm (2 %
lower). The Fig. 13 pair keeps its verdicts. The physics of a tick takes about a quarter of the
reference's time (0.47 to 0.49 at the 4 ms this profile used before). The closed-loop figures
are on docs/performance.md (Accuracy of the fast paths).

Cheaper settings were measured against these bars (``benchmarks/bench_contact_settings.py``, on
the paper corridor's model; cost as CPU time of a tick over the setting above, interleaved):
none that changes the physics passes them all, so ``fast`` keeps the physics above and only
skips the pipeline stages no world uses (:data:`UNUSED_STAGES`): the same runs bit for bit, a
straight tick 0.81 to 0.92 of the cost (68 against 75 µs at best), a turning one 0.90 to 0.98
(the smallest and the median ratios of three runs of 6 to 15 rounds); no change to be seen in
a whole analytic run of paper_corridor (its tick is mostly sensor and on-board computer). What
the others did:

- the pyramidal cone: a turning tick 0.65 to 0.74, but the spot turn +5.6 % and the gauge
  -3.5 % (``impratio`` 1: +11 %, -8 %; 3: the gentle arc -4.4 %, 0.45 / 0.6 m/s -7.3 %);
- the pyramidal cone in the 4 ms ticks only, ``impratio`` 2.9 there: every manoeuvre within
  3.5 % and the gauge +0.09 %, a turning tick 0.65 to 0.75; but only at that value (2.8: the
  spot turn +4.7 %; 3: the gauge +0.25 %), and off the benchmark it is worse than the above (a
  0.7 / 0.2 m/s arc +4.5 % against +2.1 %, the gauge on a floor of friction 0.6 +6.2 % against
  +3.0 %), and in the closed loop over 8 seeds (its own identified gauge) paper_corridor's
  heading RMS, 3.374 degrees on average, leaves the reference's 3.311 to 3.364;
- no fine step, or one only above 0.6 m/s: a turning tick 0.47 to 0.52, but the spot turns'
  tilt 0.33 degrees against 0.18 (the reference: 0.06; the largest at the ends of the ticks)
  and the gauge -0.22 % (-0.13 %); fine steps above 0.4 m/s, or of 5 ms: the gauge -0.41 %;
- a 10 ms step (5 ms fine): 0.73 to 0.83 a straight tick, but a manoeuvre off by 9.3 %;
- the solver: ``tolerance`` 1e-6 or 1e-7, 4 iterations, the Euler integrator: the gauge off by
  0.19 to 0.65 % (Euler: the gentle arc -5.2 %) for no clear gain; Newton takes about one
  iteration a step straight and 3 to 4 turning (7 at most), so caps above that (10) change
  nothing;
- three pads a track instead of five (in the fast world only, at the midpoints of three equal
  lengths): a tick 0.79 to 0.84, but the yaw rates up to +11 % and the gauge -8.5 %: the pads
  are the vehicle's contact model, which the two profiles must share;
- collision filtering: already as tight as it goes (only pads and floor on bit 1, the hull
  against walls and obstacles on bit 2; beacons, ceiling, wall objects and visual geoms in
  neither: :mod:`agvsim.plant.world`, models/agv/agv.xml): deleting every geom that collides
  with nothing saves 3 to 8 % of a step at best (0 to 4 % by the median).

Either way the drive model (lag and acceleration limit, :func:`agvsim.plant.agv.lag_blocks`: on
floats for one run, over N for a :class:`agvsim.plant.physics.PhysicsBatch`) runs at
:data:`DRIVE_STEP_S` or finer, so the track speeds in the ground truth are the exact lag values
and the same in both profiles, and MuJoCo computes the sensors only on the last physics step of a
tick (a batch computes them on every step of its one call: they change nothing else, and one call
costs less than two).

``timing.profile: auto`` (the default) becomes ``fast`` for the analytic sensor and for physics
alone, ``reference`` for the rendered sensor, and ``reference`` whenever the fast step does not
divide the camera and control periods or the scenario gives ``timing.physics_step_s`` (an
explicit step pins the physics; an explicit ``fast`` with a step other than 8 ms keeps that step
in every tick, sharp turns too). An explicit ``fast`` whose step does not divide them is bad
input (:func:`agvsim.scenario.check_consistency`). ``timing.physics_step_s: null`` (the
default) means the profile's step; a number overrides it in either profile.
:func:`resolve_profile` makes both concrete; the resolved scenario is the one to write next to
the results.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar


class TimingConfig(Protocol):
    """What this module reads of a scenario's ``timing`` section.

    (:mod:`agvsim.scenario`, which imports this module, defines it.)
    """

    profile: str
    physics_step_s: float | None
    control_period_s: float

    def model_copy(self, *, update: dict[str, Any]) -> Any:
        """A copy with ``update``'s fields replaced (pydantic's)."""
        ...


class _Scenario(Protocol):
    timing: Any
    camera_period_s: float

    def model_copy(self, *, update: dict[str, Any]) -> Any: ...


ScenarioT = TypeVar("ScenarioT", bound=_Scenario)


@dataclass(frozen=True)
class PhysicsProfile:
    """What a profile gives MuJoCo.

    Attributes:
        name: ``reference`` or ``fast``.
        step_s: the physics step when ``timing.physics_step_s`` is null.
        per_tick: write the track speeds once per control tick (their mean over it) and step
            MuJoCo ``n`` times in one call; otherwise before every physics step, as the
            reference always did.
        impratio: the contacts' ratio of frictional to normal impedance (MuJoCo's
            ``opt.impratio``); None keeps the scene's (models/corridor/scene.xml).
        fine_step_s: the step of a tick in which the tracks' speeds differ by more than
            ``fine_above_mps`` (a spot turn or a sharp arc: the stiff part of skid steering);
            None: always ``step_s``. Only with ``per_tick``, and only where the scenario gives
            no step of its own.
        fine_above_mps: the track-speed difference (m/s, the tick's mean speeds) above which a
            tick takes ``fine_step_s``.
        options: further MuJoCo options, (name, value) pairs set on the world's ``mjOption``
            by name (``cone``, ``iterations``, ``tolerance``, ...; enum values as their ints);
            empty keeps the scene's. (``benchmarks/bench_contact_settings.py`` tries them.)
        fine_options: MuJoCo options as ``options`` that the ticks at ``fine_step_s`` take
            instead (the other ticks take back the world's).
        disable: ``mujoco.mjtDisableBit`` names of pipeline stages to switch off, for stages
            the world never uses (they then change no result, bit for bit).
    """

    name: str
    step_s: float
    per_tick: bool
    impratio: float | None = None
    fine_step_s: float | None = None
    fine_above_mps: float = math.inf
    options: tuple[tuple[str, float], ...] = ()
    fine_options: tuple[tuple[str, float], ...] = ()
    disable: tuple[str, ...] = ()


# Stages no world of agvsim uses: equality constraints, joint limits, friction loss, actuators
# (the tracks are surface velocities), islands (one tree: the AGV) and the midphase (its pruning
# finds the same pairs here). Skipping them changes no result (tests/test_profiles.py).
UNUSED_STAGES = (
    "mjDSBL_EQUALITY",
    "mjDSBL_LIMIT",
    "mjDSBL_FRICTIONLOSS",
    "mjDSBL_ACTUATION",
    "mjDSBL_ISLAND",
    "mjDSBL_MIDPHASE",
)
REFERENCE = PhysicsProfile("reference", 0.002, per_tick=False, disable=UNUSED_STAGES)
FAST = PhysicsProfile(
    "fast",
    0.008,
    per_tick=True,
    impratio=2.0,
    fine_step_s=0.004,
    fine_above_mps=0.3,
    disable=UNUSED_STAGES,
)
PROFILES = {p.name: p for p in (REFERENCE, FAST)}

# The drive model runs at this step or finer whatever the physics step (a few µs a tick).
DRIVE_STEP_S = REFERENCE.step_s


def profile_of(timing: TimingConfig) -> PhysicsProfile:
    """The profile a timing section names; an unresolved ``auto`` counts as ``reference``.

    (Tools that build the world without running the loop, such as ``agvsim render``, see the
    rendered default.)
    """
    return PROFILES.get(timing.profile, REFERENCE)


def physics_step_s(timing: TimingConfig) -> float:
    """The physics step of a timing section: its own, else its profile's."""
    if timing.physics_step_s is not None:
        return timing.physics_step_s
    return profile_of(timing).step_s


def divides(period_s: float, step_s: float) -> bool:
    """Whether ``period_s`` is a whole number (≥ 1) of ``step_s``."""
    n = period_s / step_s
    return round(n) >= 1 and abs(n - round(n)) < 1e-6


def resolve_profile(scenario: ScenarioT, sensor: str | None) -> ScenarioT:
    """The scenario with a concrete ``timing.profile`` and ``timing.physics_step_s``.

    Args:
        scenario: a validated scenario (``profile`` may be ``auto``).
        sensor: ``"rendered"``, ``"analytic"`` or None (physics alone).

    Returns:
        ``scenario`` itself when already concrete, else a copy: ``auto`` becomes ``fast`` for the
        analytic sensor or none, when the fast step divides the camera and control periods and
        the scenario gives no step of its own; ``reference`` otherwise.
    """
    t = scenario.timing
    name = t.profile
    if name == "auto":
        fits = all(
            divides(period, FAST.step_s)
            for period in (scenario.camera_period_s, t.control_period_s)
        )
        fast = sensor != "rendered" and t.physics_step_s is None and fits
        name = FAST.name if fast else REFERENCE.name
    step = t.physics_step_s if t.physics_step_s is not None else PROFILES[name].step_s
    if name == t.profile and step == t.physics_step_s:
        return scenario
    timing = t.model_copy(update={"profile": name, "physics_step_s": step})
    return scenario.model_copy(update={"timing": timing})
