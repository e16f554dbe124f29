"""One run, resolved once at the edge: the concrete record the loop, plant and on-board take.

A scenario leaves some of a run open: ``timing.profile: auto`` (which physics profile, which
step) and ``perception.effective_gauge_m: auto`` (the odometry's identified gauge) depend on the
sensor, and the tick count and the corridor's bounds follow from them. :func:`plan_run` settles
all of it in one place, where a run is set up (``agvsim run``, the sweeps' workers, the envs,
``agvsim analyze``), and hands down a :class:`RunPlan`: inside the loop, the plant and the
on-board computer every value is concrete (``effective_gauge_m`` is a float, never ``"auto"``).
``scenario.resolved.yaml`` is :attr:`RunPlan.scenario`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agvsim.plant.identify import resolve_gauge
from agvsim.scenario import Scenario, planned_path
from agvsim.timing import PROFILES, PhysicsProfile, resolve_profile

__all__ = ["RunBounds", "RunPlan", "plan_run"]


@dataclass(frozen=True)
class RunBounds:
    """What a run may not pass (:func:`agvsim.loop.end_of_run`).

    Attributes:
        half_width_m: the corridor's half width.
        length_m: the corridor's length.
        path_length_m: the planned path's length.
        n_ticks: the last tick at or before the scenario's duration.
    """

    half_width_m: float
    length_m: float
    path_length_m: float
    n_ticks: int


@dataclass(frozen=True)
class RunPlan:
    """A run with nothing left to resolve.

    Attributes:
        scenario: the scenario with its timing profile, physics step and odometry gauge
            concrete (what ``scenario.resolved.yaml`` holds).
        sensor: ``rendered``, ``analytic`` or None (no perception).
        profile: the physics profile (:mod:`agvsim.timing`).
        physics_step_s: MuJoCo's step (a sharp turn of the ``fast`` profile takes its
            ``fine_step_s``).
        control_period_s: the control tick.
        camera_period_s: the camera's frame period.
        delivery_delay_s: a frame's result reaches the controller this long after its
            exposure: the perception latency plus the serial delay (link faults add to it).
        effective_gauge_m: the odometry's gauge (m): v_yaw = (v_right − v_left) / gauge.
        bounds: the corridor, the path's length and the last tick.
    """

    scenario: Scenario
    sensor: str | None
    profile: PhysicsProfile
    physics_step_s: float
    control_period_s: float
    camera_period_s: float
    delivery_delay_s: float
    effective_gauge_m: float
    bounds: RunBounds

    @property
    def n_ticks(self) -> int:
        """The last tick at or before the scenario's duration (a run never simulates past it)."""
        return self.bounds.n_ticks


def plan_run(scenario: Scenario | RunPlan, sensor: str | None, source: str = "scenario") -> RunPlan:
    """Resolves a run of ``scenario`` with ``sensor`` (a plan is returned as it is).

    Args:
        scenario: a validated scenario (or a plan already made for ``sensor``).
        sensor: ``"rendered"``, ``"analytic"`` or None (physics alone).
        source: the scenario's file name, for error messages.

    Raises:
        InputError: (naming ``source`` and ``perception.effective_gauge_m``) where ``auto``
            cannot identify a gauge (:func:`agvsim.plant.identify.resolve_gauge`).
        ValueError: a plan made for another sensor.
    """
    if isinstance(scenario, RunPlan):
        if scenario.sensor != sensor:
            raise ValueError(f"a plan for sensor {scenario.sensor!r}, not {sensor!r}")
        return scenario
    resolved = resolve_gauge(resolve_profile(scenario, sensor), source)
    t = resolved.timing
    gauge = float(resolved.perception.effective_gauge_m)  # resolve_gauge leaves a number
    assert t.physics_step_s is not None, "resolve_profile leaves a step"
    period = t.control_period_s
    camera_period = resolved.camera_period_s
    c = resolved.corridor
    bounds = RunBounds(
        half_width_m=c.width_m / 2.0,
        length_m=c.length_m,
        path_length_m=planned_path(resolved).length_m,
        n_ticks=math.floor(resolved.duration_s / period + 1e-9),
    )
    return RunPlan(
        scenario=resolved,
        sensor=sensor,
        profile=PROFILES[t.profile],
        physics_step_s=float(t.physics_step_s),
        control_period_s=period,
        camera_period_s=camera_period,
        delivery_delay_s=t.perception_latency_frames * camera_period + t.serial_delay_s,
        effective_gauge_m=gauge,
        bounds=bounds,
    )
