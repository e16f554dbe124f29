"""Physics profiles: how finely MuJoCo integrates the world (docs/architecture.md#timing).

Two profiles, chosen by ``timing.profile`` in the scenario:

========= ======= ====================================================================
profile   step    what MuJoCo is given
========= ======= ====================================================================
reference 2 ms    today's physics exactly: the track speeds written into the tracks'
                  surface velocity before every step, the scene's contact options
                  (elliptic cones, impratio 10; the pads' solref and solimp,
                  models/agv/agv.xml). The ground truth the
                  fast profile is proven against; the default of rendered runs.
fast      8 ms    the mean of the exact track speeds over the tick written once, then
                  ``mj_step(m, d, n)``; ``impratio`` 2 instead of the scene's 10; a tick in
                  which the track speeds differ by more than 0.3 m/s (a spot turn, a sharp
                  arc) takes 4 ms steps. The default of the analytic sensor and of physics
                  alone (sweeps, tuning, the Gym envs).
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
brings the tilt back to the reference's. Over 8 seeds of paper_corridor, l_turn, obstacle_stop
and semi_automatic every closed-loop metric of ``fast`` lies within the reference's spread across
seeds but one: l_turn's maximum cross-track after 5 s, 38.1 mm against 38.8 to 41.6 mm (2 %
lower). The Fig. 13 pair keeps its verdicts. The physics of a tick takes about a quarter of the
reference's time (0.47 to 0.49 at the 4 ms this profile used before). Pyramidal cones changed the
spot-turn rate by -73 % and capsule tracks by +46 % in the prototypes (box tracks): not used.
The closed-loop figures are on docs/performance.md (Accuracy of the fast paths).

Either way the drive model (lag and acceleration limit, :class:`agvsim.plant.agv.TrackDrive`) runs
in plain floats at :data:`DRIVE_STEP_S` or finer, so the track speeds in the ground truth are the
exact lag values and the same in both profiles, and MuJoCo computes the sensors only on the last
physics step of a tick.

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
    """

    name: str
    step_s: float
    per_tick: bool
    impratio: float | None = None
    fine_step_s: float | None = None
    fine_above_mps: float = math.inf


REFERENCE = PhysicsProfile("reference", 0.002, per_tick=False)
FAST = PhysicsProfile(
    "fast", 0.008, per_tick=True, impratio=2.0, fine_step_s=0.004, fine_above_mps=0.3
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
