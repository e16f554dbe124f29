"""The checks of a scenario that involve several fields; each error names its field."""

from __future__ import annotations

import math
from typing import Any

from agvsim.errors import InputError
from agvsim.intrinsics import calibrated_lens
from agvsim.records import InstalledBeacon
from agvsim.scenario.appearance_sections import check_appearance
from agvsim.scenario.base import (
    AGV_HALF_LENGTH_M,
    AGV_HALF_WIDTH_M,
    AGV_HEIGHT_M,
    BEACON_THICKNESS_M,
    FAULT_SPECS,
)
from agvsim.scenario.objects import (
    camera_lens,
    landmark_layout,
    planned_path,
    steering_law,
    true_lens,
)
from agvsim.scenario.reality_sections import MAST_INERTIA_KGM2
from agvsim.scenario.run_sections import _SPAN_BOUNDS
from agvsim.scenario.schema import Scenario
from agvsim.scenario.world_sections import CorridorConfig
from agvsim.timing import FAST, divides, physics_step_s

# --- consistency checks ---------------------------------------------------------------------------


def _rectangles_overlap(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """Whether two rectangles ``(x, y, yaw_rad, half_length, half_width)`` overlap.

    Separating axes: convex shapes are apart exactly when their projections onto one of the edge
    normals are; touching is not overlapping.
    """

    def corners_and_axes(x: float, y: float, yaw: float, hl: float, hw: float) -> tuple:
        c, s = math.cos(yaw), math.sin(yaw)
        corners = [
            (x + c * dx - s * dy, y + s * dx + c * dy) for dx in (-hl, hl) for dy in (-hw, hw)
        ]
        return corners, [(c, s), (-s, c)]

    corners_a, axes_a = corners_and_axes(*a)
    corners_b, axes_b = corners_and_axes(*b)
    for ux, uy in axes_a + axes_b:
        pa = [ux * px + uy * py for px, py in corners_a]
        pb = [ux * px + uy * py for px, py in corners_b]
        if max(pa) <= min(pb) or max(pb) <= min(pa):
            return False
    return True


def _overlapping_discs(
    beacons: list[InstalledBeacon], diameter: float
) -> tuple[int, int, float] | None:
    """The first two beacons whose discs overlap (list indices, centre distance), or None."""
    xy = sorted((b.world_xyz[0], b.world_xyz[1], k) for k, b in enumerate(beacons))
    for a, (x, y, i) in enumerate(xy):
        for x2, y2, j in xy[a + 1 :]:
            if x2 - x >= diameter - 1e-9:
                break
            gap = math.hypot(x2 - x, y2 - y)
            if gap < diameter - 1e-9:
                return min(i, j), max(i, j), gap
    return None


def check_consistency(scenario: Scenario, source: str) -> None:
    """Checks that involve several fields. Raises :class:`InputError` naming the field.

    The checks run in this order, each section's own (the first failure is reported).
    """
    sc = scenario
    step = _check_timing(sc, source)
    _check_path(sc, source)
    beacons = _check_landmarks(sc, source)
    _check_interference(sc, source)
    _check_start(sc, source)
    _check_obstacles(sc, source)
    _check_people(sc, source)
    _check_schedules(sc, source)
    _check_faults(sc, source, beacons)
    _check_randomisation(sc, source)
    _check_true_lens(sc, source)
    check_appearance(sc.appearance, source)
    _check_reality(sc, source, step)
    _check_camera(sc, source)
    steering_law(sc.control, source)  # a law that cannot be built is bad input


def _inside(c: CorridorConfig, x: float, y: float, margin: float = 0.0) -> bool:
    """Whether (x, y) lies in the corridor's floor plan, ``margin`` in from its walls."""
    return margin <= x <= c.length_m - margin and abs(y) <= c.width_m / 2.0 - margin


def _footprint_inside(c: CorridorConfig, x: float, y: float, yaw: float) -> bool:
    """Whether the AGV's footprint at (x, y, yaw) lies in the corridor's floor plan."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    return all(
        _inside(c, x + cy * dx - sy * dy, y + sy * dx + cy * dy)
        for dx in (-AGV_HALF_LENGTH_M, AGV_HALF_LENGTH_M)
        for dy in (-AGV_HALF_WIDTH_M, AGV_HALF_WIDTH_M)
    )


def _check_timing(sc: Scenario, source: str) -> float:
    """The physics step against the camera and control periods; returns the step."""
    step = physics_step_s(sc.timing)
    # An unresolved auto is checked at the reference step: it falls back to it where fast's fails.
    if sc.timing.profile == "fast" and sc.timing.physics_step_s is None:
        periods = {"camera": sc.camera_period_s, "control": sc.timing.control_period_s}
        for what, period in periods.items():
            if not divides(period, step):
                raise InputError(
                    source,
                    "timing.profile",
                    f"fast's {step * 1e3:g} ms step does not divide the {what} period "
                    f"{period:g} s; use reference or auto, or set timing.physics_step_s",
                )
    if not divides(sc.camera_period_s, step):
        raise InputError(
            source,
            "camera.frame_rate_hz",
            f"camera period {sc.camera_period_s:g} s is not an integer multiple of "
            f"timing.physics_step_s = {step:g} s",
        )
    if not divides(sc.timing.control_period_s, step):
        raise InputError(
            source,
            "timing.control_period_s",
            f"{sc.timing.control_period_s:g} s is not an integer multiple of "
            f"timing.physics_step_s = {step:g} s",
        )

    return step


def _check_path(sc: Scenario, source: str) -> None:
    """The path's waypoints lie in the corridor and make a path."""
    c = sc.corridor
    half_w = c.width_m / 2.0
    wp = c.path.waypoints_m
    if wp is not None:
        for i, (x, y) in enumerate(wp):
            if not _inside(c, x, y):
                raise InputError(
                    source,
                    f"corridor.path.waypoints_m[{i}]",
                    f"({x:g}, {y:g}) is outside the corridor "
                    f"(x in [0, {c.length_m:g}], |y| <= {half_w:g})",
                )
        try:
            planned_path(sc)
        except ValueError as e:
            raise InputError(source, "corridor.path.waypoints_m", str(e)) from None


def _check_landmarks(sc: Scenario, source: str) -> list:
    """The beacons fit under the ceiling, above the camera, on the ceiling and apart.

    Returns:
        The beacons' layout (:func:`landmark_layout`).
    """
    c = sc.corridor
    lm = sc.landmarks
    height = lm.mounting_height_m
    if height is not None and height + BEACON_THICKNESS_M > c.ceiling_height_m + 1e-9:
        raise InputError(
            source,
            "landmarks.mounting_height_m",
            f"{height:g} m leaves no room for the {BEACON_THICKNESS_M * 100:g} cm disc below the "
            f"ceiling ({c.ceiling_height_m:g} m)",
        )
    face = c.ceiling_height_m - BEACON_THICKNESS_M if height is None else height
    if face <= sc.camera.height_m + 0.1:
        raise InputError(
            source,
            "camera.height_m",
            f"{sc.camera.height_m:g} m leaves no room below the beacons at {face:g} m",
        )
    beacons = landmark_layout(sc)
    if not beacons:
        raise InputError(source, "landmarks.first_group_m", "no landmark group fits on the path")
    r = lm.disc_diameter_m / 2.0
    for b in beacons:
        x, y, _ = b.world_xyz
        if not _inside(c, x, y, r):
            raise InputError(
                source,
                "landmarks",
                f"beacon {b.id} (group {b.group}) at ({x:.3g}, {y:.3g}) is outside the "
                "corridor ceiling",
            )
    # Two solid discs cannot share the ceiling: the camera would see one where the map has two.
    overlap = _overlapping_discs(beacons, lm.disc_diameter_m)
    if overlap is not None:
        i, j, gap = overlap
        raise InputError(
            source,
            "landmarks.beacon_separation_m",
            f"beacons {beacons[i].id} and {beacons[j].id} (groups {beacons[i].group} and "
            f"{beacons[j].group}) are "
            f"{gap:.3g} m apart, less than the {lm.disc_diameter_m:g} m disc diameter: the discs "
            "overlap (keep the separation a disc diameter away from every multiple of the group "
            "spacing)",
        )

    return beacons


def _check_interference(sc: Scenario, source: str) -> None:
    """The wall objects stay in the corridor and below its ceiling."""
    c = sc.corridor
    for i, obj in enumerate(c.interference):
        if obj.x_m - obj.width_m / 2 < 0 or obj.x_m + obj.width_m / 2 > c.length_m:
            raise InputError(
                source, f"corridor.interference[{i}].x_m", "the object extends past the corridor"
            )
        if obj.bottom_m + obj.height_m > c.ceiling_height_m:
            raise InputError(
                source, f"corridor.interference[{i}].height_m", "the object reaches the ceiling"
            )


def _check_start(sc: Scenario, source: str) -> None:
    """The AGV's footprint at the start (and at any randomised start) lies in the corridor."""
    c = sc.corridor
    st = sc.agv.start
    yaw = math.radians(st.yaw_deg)
    if not _footprint_inside(c, st.x_m, st.y_m, yaw):
        raise InputError(source, "agv.start", "the AGV's footprint is not inside the corridor")
    # A randomised start: the corners are linear in the offset, so the offset range's corners
    # are its extremes; the yaw range is sampled (at most 45° in 8 steps: within 0.1 mm).
    d, a = sc.randomisation.start_offset_m, sc.randomisation.start_yaw_deg
    if (d > 0 or a > 0) and not all(
        _footprint_inside(c, st.x_m + ox, st.y_m + oy, math.radians(st.yaw_deg + a * (k / 4 - 1)))
        for ox in (-d, d)
        for oy in (-d, d)
        for k in range(9)
    ):
        raise InputError(
            source,
            "randomisation.start_offset_m",
            f"a start drawn up to {d:g} m and {a:g}° off agv.start can put the AGV's footprint "
            "outside the corridor",
        )


def _check_obstacles(sc: Scenario, source: str) -> None:
    """Each obstacle lies in the corridor, below the beacons, in time order, not on the start."""
    c, st = sc.corridor, sc.agv.start
    yaw = math.radians(st.yaw_deg)
    dr = sc.randomisation
    # How far a randomised start can move a corner of the AGV's footprint.
    reach = math.sqrt(2.0) * dr.start_offset_m + math.hypot(
        AGV_HALF_LENGTH_M, AGV_HALF_WIDTH_M
    ) * math.radians(dr.start_yaw_deg)
    for i, ob in enumerate(sc.obstacles):
        x, y = ob.position_m
        if not _inside(c, x, y):
            raise InputError(
                source, f"obstacles[{i}].position_m", "the obstacle is outside the corridor"
            )
        if ob.elevation_m + ob.size_m[2] > c.ceiling_height_m - 0.011:
            raise InputError(
                source, f"obstacles[{i}].size_m", "the obstacle reaches the ceiling or its beacons"
            )
        if ob.disappear_s is not None and ob.disappear_s <= ob.appear_s:
            raise InputError(source, f"obstacles[{i}].disappear_s", "must be later than appear_s")
        footprint = (x, y, math.radians(ob.yaw_deg), ob.size_m[0] / 2.0, ob.size_m[1] / 2.0)
        if (
            # Obstacles appear at control-period boundaries: by the first the AGV has not moved.
            ob.appear_s <= sc.timing.control_period_s + 1e-9
            and ob.elevation_m < AGV_HEIGHT_M
            and _rectangles_overlap(
                # A randomised start may be anywhere within its offset: the footprint grows.
                footprint,
                (st.x_m, st.y_m, yaw, AGV_HALF_LENGTH_M + reach, AGV_HALF_WIDTH_M + reach),
            )
        ):
            raise InputError(
                source,
                f"obstacles[{i}].position_m",
                "the obstacle is where the AGV starts (agv.start)",
            )


def _check_people(sc: Scenario, source: str) -> None:
    """No pedestrian walks from where the AGV starts (a collision before its first tick)."""
    st, period = sc.agv.start, sc.timing.control_period_s
    dr = sc.randomisation
    reach = math.sqrt(2.0) * dr.start_offset_m + math.hypot(
        AGV_HALF_LENGTH_M, AGV_HALF_WIDTH_M
    ) * math.radians(dr.start_yaw_deg)
    agv = (
        st.x_m,
        st.y_m,
        math.radians(st.yaw_deg),
        AGV_HALF_LENGTH_M + reach,
        AGV_HALF_WIDTH_M + reach,
    )
    for i, person in enumerate(sc.appearance.people):
        path = person.path_m
        if person.start_s > period + 1e-9 or all(p == path[0] for p in path):
            continue  # the AGV has moved off before they set out; no walk (the section's check)
        x, y = person.path_m[0]
        half = person.radius_m + person.speed_mps * period  # where they are by the first tick
        if _rectangles_overlap((x, y, 0.0, half, half), agv):
            raise InputError(
                source,
                f"appearance.people.{i}.path_m",
                "the person sets out from where the AGV starts (agv.start)",
            )


def _check_schedules(sc: Scenario, source: str) -> None:
    """The manual schedule and the operator's commands: times increasing, speeds in range."""
    for name, items in (
        ("manual.schedule", sc.manual.schedule),
        ("semi_automatic.commands", sc.semi_automatic.commands),
    ):
        times = [item.t_s for item in items]
        for i in range(1, len(times)):
            if times[i] <= times[i - 1]:
                raise InputError(source, f"{name}[{i}].t_s", "times must increase strictly")
    limit = sc.control.track_speed_limit_mps
    for i, cmd in enumerate(sc.manual.schedule):
        for side in ("left_mps", "right_mps"):
            if abs(getattr(cmd, side)) > limit + 1e-12:
                raise InputError(
                    source,
                    f"manual.schedule[{i}].{side}",
                    f"|{getattr(cmd, side):g}| exceeds control.track_speed_limit_mps = {limit:g}",
                )
    for i, op in enumerate(sc.semi_automatic.commands):
        if (op.action == "set_speed") != (op.speed_mps is not None):
            raise InputError(
                source,
                f"semi_automatic.commands[{i}].speed_mps",
                "give speed_mps with set_speed, and only then",
            )


def _check_true_lens(sc: Scenario, source: str) -> None:
    """``reality.lens_kb_coeffs``: a deviation of an equidistant camera, increasing."""
    if sc.reality.lens_kb_coeffs is not None:
        if sc.camera.lens_model != "equidistant":
            raise InputError(
                source,
                "reality.lens_kb_coeffs",
                f"is the true lens's deviation from an equidistant camera, not from "
                f"camera.lens_model {sc.camera.lens_model!r}",
            )
        try:
            true_lens(sc.camera, sc.reality.lens_kb_coeffs)
        except ValueError as e:
            raise InputError(source, "reality.lens_kb_coeffs", str(e)) from None


def _check_reality(sc: Scenario, source: str, step: float) -> None:
    """The calibration file, the mast's stiffness for the step, the floor's grid size."""
    c = sc.corridor
    if sc.reality.calibrated_intrinsics is not None:  # the file must be a calibration
        calibrated_lens(sc.reality.calibrated_intrinsics, sc.camera, source)
    mast = sc.reality.mast
    if mast.stiffness_nm_per_rad is not None:
        # Explicit in the integrator: ω · step ≤ 1 keeps it stable (auto may resolve to fast).
        worst = step if sc.timing.physics_step_s is not None else max(step, FAST.step_s)
        limit = MAST_INERTIA_KGM2 / worst**2
        if mast.stiffness_nm_per_rad > limit:
            raise InputError(
                source,
                "reality.mast.stiffness_nm_per_rad",
                f"{mast.stiffness_nm_per_rad:g} N·m/rad is too stiff for the {worst * 1e3:g} ms "
                f"physics step (at most {limit:.0f}: ω · step ≤ 1); give timing.physics_step_s",
            )
    floor = sc.reality.floor
    if floor.active:
        cells = (c.length_m + 2.0) * (c.width_m + 2.0) / floor.grid_m**2
        if cells > 4e6:
            raise InputError(
                source,
                "reality.floor.grid_m",
                f"{cells:.3g} height-field samples for the corridor's floor (at most 4e6): "
                "a coarser grid",
            )


def _check_camera(sc: Scenario, source: str) -> None:
    """The principal point in the image, the field of view for the lens model, the lens."""
    cam = sc.camera
    if cam.center_px is not None:
        u0, v0 = cam.center_px
        if not (0.0 <= u0 <= cam.width_px and 0.0 <= v0 <= cam.height_px):
            raise InputError(
                source,
                "camera.center_px",
                f"({u0:g}, {v0:g}) is outside the {cam.width_px}×{cam.height_px} image",
            )
    if sc.camera.lens_model == "orthographic" and sc.camera.fov_deg > 180.0:
        raise InputError(source, "camera.fov_deg", "an orthographic lens sees at most 180°")
    try:
        camera_lens(sc.camera)
    except ValueError as e:
        raise InputError(source, "camera", str(e)) from None


def _check_faults(sc: Scenario, source: str, beacons: list[dict[str, Any]]) -> None:
    half_w = sc.corridor.width_m / 2.0
    for i, fault in enumerate(sc.faults):
        spec = FAULT_SPECS[fault.kind]
        needs_beacon, meaning, lo, hi = spec.needs_beacon, spec.meaning, spec.low, spec.high
        where = f"faults[{i}]"
        if needs_beacon:
            if fault.beacon_id is None:
                raise InputError(source, f"{where}.beacon_id", f"{fault.kind} needs a beacon_id")
            if fault.beacon_id >= len(beacons):
                raise InputError(
                    source,
                    f"{where}.beacon_id",
                    f"no beacon {fault.beacon_id} (the corridor has {len(beacons)})",
                )
        elif fault.beacon_id is not None:
            raise InputError(source, f"{where}.beacon_id", f"{fault.kind} takes no beacon_id")
        if fault.yaw_deg is not None and fault.kind != "estimate_jump":
            raise InputError(source, f"{where}.yaw_deg", f"{fault.kind} takes no yaw_deg")
        if meaning == "unused":
            if fault.magnitude is not None:
                raise InputError(source, f"{where}.magnitude", f"{fault.kind} takes no magnitude")
            continue
        m = fault.strength()
        if not (lo <= m <= hi and math.isfinite(m)):
            raise InputError(
                source, f"{where}.magnitude", f"{m:g} is outside [{lo:g}, {hi:g}] ({meaning})"
            )
        if fault.kind == "colour_distractor":
            y = beacons[fault.beacon_id].world_xyz[1] + m
            r = sc.landmarks.disc_diameter_m / 2.0
            if abs(y) > half_w - r:
                raise InputError(
                    source, f"{where}.magnitude", "the distractor would be outside the corridor"
                )


def _check_randomisation(sc: Scenario, source: str) -> None:
    dr = sc.randomisation
    for name, (lo, hi) in _SPAN_BOUNDS.items():
        span = getattr(dr, name)
        if span is None:
            continue
        a, b = span
        if not (lo <= a <= b <= hi):
            raise InputError(
                source,
                f"randomisation.{name}",
                f"[{a:g}, {b:g}] must satisfy {lo:g} <= lo <= hi <= {hi:g}",
            )
