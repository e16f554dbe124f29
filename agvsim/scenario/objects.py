"""A scenario's library objects: lens, path, beacons, gains, navigator, manual schedule.

The schema (the sections and :class:`~agvsim.scenario.schema.Scenario`) holds numbers only; this
module turns them into the on-board libraries' objects (:mod:`agvsim.perception`,
:mod:`agvsim.control`). The perception stack needs the compiled world as well (the camera's
mount): :func:`agvsim.perception_setup.build_perception` builds it from these.
"""

from __future__ import annotations

import importlib
import math
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import ValidationError

from agvsim.control.laws import Lqr, PurePursuit, Stanley, SteeringLaw
from agvsim.control.manual import ManualSchedule
from agvsim.control.navigator import Navigator, NavigatorSettings, OperatorAction
from agvsim.control.path import Polyline
from agvsim.control.pid import IncrementalGains
from agvsim.errors import InputError
from agvsim.perception.lens import Lens, make_lens
from agvsim.records import InstalledBeacon
from agvsim.scenario.base import BEACON_THICKNESS_M
from agvsim.scenario.onboard_sections import BUILTIN_LAWS

if TYPE_CHECKING:
    from agvsim.scenario.onboard_sections import ControlConfig, PidGains
    from agvsim.scenario.schema import Scenario
    from agvsim.scenario.world_sections import CameraConfig


def camera_lens(camera: CameraConfig) -> Lens:
    """The lens model a camera section describes.

    Raises:
        ValueError: on impossible parameters.
    """
    return make_lens(
        camera.lens_model,
        width=camera.width_px,
        height=camera.height_px,
        focal_px=camera.focal_px,
        center_px=None if camera.center_px is None else tuple(camera.center_px),
        fov_deg=camera.fov_deg,
        kb_coeffs=tuple(camera.kb_coeffs),
    )


def true_lens(camera: CameraConfig, kb_coeffs: list[float]) -> Lens:
    """The Kannala-Brandt lens with ``kb_coeffs`` (``reality.lens_kb_coeffs``).

    Its focal length, centre, field of view and image are ``camera``'s.

    Raises:
        ValueError: where r(θ) is not increasing.
    """
    nominal = camera_lens(camera)
    return make_lens(
        "kannala_brandt",
        width=camera.width_px,
        height=camera.height_px,
        focal_px=nominal.focal_px,
        center_px=(nominal.cx, nominal.cy),
        fov_deg=camera.fov_deg,
        kb_coeffs=tuple(kb_coeffs),
    )


def planned_path(scenario: Scenario) -> Polyline:
    """The planned path as a polyline (the corridor's centre line when no waypoints are given)."""
    wp = scenario.corridor.path.waypoints_m
    if wp is None:
        wp = [[0.0, 0.0], [scenario.corridor.length_m - 1.0, 0.0]]
    return Polyline(wp)


def landmark_layout(scenario: Scenario) -> list[InstalledBeacon]:
    """The beacons along the path, as installed (their geom ids are resolved at compile time)."""
    lm = scenario.landmarks
    path = planned_path(scenario)
    height = lm.mounting_height_m
    if height is None:
        height = scenario.corridor.ceiling_height_m - BEACON_THICKNESS_M
    beacons: list[InstalledBeacon] = []
    half = lm.beacon_separation_m / 2.0
    group = 0
    s = lm.first_group_m
    while s + half <= path.length_m + 1e-9:
        for k, offset in enumerate((-half, half)):
            s_b = s + offset
            p = path.point_at(s_b)
            yaw = path.direction_at(s_b)
            left = np.array([-math.sin(yaw), math.cos(yaw)])
            xy = p + lm.lateral_offset_m * left
            colour = lm.colours[k]
            r, g, b = colour.resolved_rgb()
            beacons.append(
                InstalledBeacon(
                    id=len(beacons),
                    group=group,
                    colour=colour.name,
                    colour_index=k,
                    rgb=(float(r), float(g), float(b)),
                    world_xyz=(float(xy[0]), float(xy[1]), float(height)),
                )
            )
        group += 1
        s += lm.group_spacing_m
    return beacons


def incremental_gains(pid: PidGains) -> IncrementalGains:
    """A, B, C of the scenario's PID: given, or from Kp, Ki, Kd by eq. 8."""
    if pid.abc is not None:
        return IncrementalGains(*pid.abc)
    return IncrementalGains.from_pid(pid.kp, pid.ki, pid.kd)


_BUILTIN_CLASSES: dict[str, type] = {
    "pure_pursuit": PurePursuit,
    "stanley": Stanley,
    "lqr": Lqr,
}


def steering_law(control: ControlConfig, source: str = "scenario") -> SteeringLaw | None:
    """The steering law ``control.law`` names, built with ``control.law_params``.

    Args:
        control: the scenario's control section.
        source: the scenario's file name, for error messages.

    Returns:
        The law; None for ``incremental_pid`` (the navigator builds it from K1, K2 and pid).

    Raises:
        InputError: naming ``control.law`` (a user law that cannot be imported, a missing class,
            not a law) or the parameter (``control.law_params.<name>``) the law refuses.
    """
    name, params = control.law, dict(control.law_params)
    if name in BUILTIN_LAWS:
        section = BUILTIN_LAWS[name]
        if section is None:
            if params:
                raise InputError(
                    source,
                    f"control.law_params.{next(iter(params))}",
                    "unknown key: incremental_pid takes its gains from control.K1, control.K2 "
                    "and control.pid",
                )
            return None
        try:
            values = section.model_validate(params)
        except ValidationError as e:
            raise _refused(source, name, e) from None
        return _BUILTIN_CLASSES[name](**values.model_dump())
    return _user_law(name, params, source)


def _refused(source: str, law: str, error: ValidationError) -> InputError:
    """The first of ``error``'s complaints, naming its ``control.law_params`` field."""
    err = error.errors()[0]
    loc = ".".join(str(p) for p in err["loc"])
    field = "control.law_params" + (f".{loc}" if loc else "")
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = f"unknown key: {law} does not take it"
    return InputError(source, field, msg)


def _user_law(spec: str, params: dict[str, Any], source: str) -> SteeringLaw:
    """``package.module:Class`` from the Python path, constructed with ``params``."""
    module_name, _, class_name = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as e:  # ImportError, or whatever the user's module raises on import
        raise InputError(
            source, "control.law", f"cannot import {module_name!r}: {type(e).__name__}: {e}"
        ) from None
    cls = getattr(module, class_name, None)
    if not isinstance(cls, type):
        raise InputError(
            source, "control.law", f"module {module_name!r} has no class {class_name!r}"
        )
    if not (callable(getattr(cls, "steer", None)) and callable(getattr(cls, "reset", None))):
        raise InputError(
            source, "control.law", f"{spec} is not a steering law: it needs reset() and steer(x)"
        )
    try:
        law = cls(params)
    except ValidationError as e:
        raise _refused(source, spec, e) from None
    except (ValueError, TypeError, KeyError) as e:
        raise InputError(source, "control.law_params", f"{spec} refuses them: {e}") from None
    return law


def make_navigator(scenario: Scenario) -> Navigator:
    """The navigator the scenario's control section describes (operator actions when semi)."""
    if scenario.perception.effective_gauge_m == "auto":
        raise ValueError(
            "perception.effective_gauge_m is auto: resolve it first (agvsim.plant.identify)"
        )
    c = scenario.control
    rate = None if c.max_turn_rate_dps is None else math.radians(c.max_turn_rate_dps)
    settings = NavigatorSettings(
        base_speed_mps=c.base_speed_mps,
        k1=c.K1,
        k2=c.K2,
        gains=incremental_gains(c.pid),
        track_speed_limit_mps=c.track_speed_limit_mps,
        stop_distance_m=c.protective_stop_distance_m,
        resume_clearance_m=c.resume_clearance_m,
        turn_speed_mps=c.turn_speed_mps,
        approach_decel_mps2=c.approach_decel_mps2,
        control_period_s=scenario.timing.control_period_s,
        max_turn_rate_rps=rate,
        gauge_m=scenario.perception.effective_gauge_m,
        delay_s=delivery_delay_s(scenario),
    )
    operator = []
    if scenario.mode == "semi_automatic":
        operator = [
            OperatorAction(op.t_s, op.action, op.speed_mps)
            for op in scenario.semi_automatic.commands
        ]
    law = steering_law(c)
    return Navigator(planned_path(scenario), settings, operator, law)


def delivery_delay_s(scenario: Scenario) -> float:
    """How long after its exposure a frame's result reaches the controller (s).

    The perception latency plus the serial delay: :attr:`agvsim.run_plan.RunPlan.delivery_delay_s`
    for a run without link faults.
    """
    t = scenario.timing
    return t.perception_latency_frames * scenario.camera_period_s + t.serial_delay_s


def manual_schedule(scenario: Scenario) -> ManualSchedule:
    """The scenario's manual track-speed schedule."""
    return ManualSchedule(
        [c.t_s for c in scenario.manual.schedule],
        [(c.left_mps, c.right_mps) for c in scenario.manual.schedule],
    )
