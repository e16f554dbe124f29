"""The world's sections of a scenario: corridor, landmarks, AGV, camera."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    Field,
    field_validator,
)

from agvsim.perception.lens import LENS_MODELS
from agvsim.scenario.base import MIN_SIZE_M, Rgb, Section, Xy

# --- corridor -----------------------------------------------------------------------------------


class PathConfig(Section):
    """The planned path, a polyline in the world frame (x along the corridor, y left)."""

    waypoints_m: list[Xy] | None = Field(
        None,
        min_length=2,
        description="Path vertices [[x, y], ...] in metres. Null: the straight centreline from "
        "x = 0 to 1 m before the end wall (room to stop at the goal).",
    )


class _Interference(Section):
    x_m: float = Field(ge=0.0, description="Position of the object's centre along the corridor.")
    side: Literal["left", "right"] = Field("left", description="Wall the object is on.")


class Window(_Interference):
    """A bright window in a side wall (light source interference)."""

    kind: Literal["window"] = Field("window", description="What the wall object is.")
    width_m: float = Field(1.2, ge=MIN_SIZE_M, le=10.0, description="Extent along the wall.")
    height_m: float = Field(1.2, ge=MIN_SIZE_M, le=5.0, description="Vertical extent.")
    bottom_m: float = Field(0.9, ge=0.0, le=5.0, description="Height of the lower edge.")


class Radiator(_Interference):
    """A radiator panel on a side wall."""

    kind: Literal["radiator"] = Field("radiator", description="What the wall object is.")
    width_m: float = Field(1.0, ge=MIN_SIZE_M, le=5.0, description="Extent along the wall.")
    height_m: float = Field(0.6, ge=MIN_SIZE_M, le=2.0, description="Vertical extent.")
    bottom_m: float = Field(0.15, ge=0.0, le=3.0, description="Height of the lower edge.")


class FireHydrant(_Interference):
    """A red fire-hydrant cabinet on a side wall (a colour distractor for red beacons)."""

    kind: Literal["fire_hydrant"] = Field("fire_hydrant", description="What the wall object is.")
    width_m: float = Field(0.7, ge=MIN_SIZE_M, le=3.0, description="Extent along the wall.")
    height_m: float = Field(0.8, ge=MIN_SIZE_M, le=3.0, description="Vertical extent.")
    bottom_m: float = Field(0.8, ge=0.0, le=3.0, description="Height of the lower edge.")


Interference = Annotated[Window | Radiator | FireHydrant, Field(discriminator="kind")]


class CorridorConfig(Section):
    """The corridor: a straight box x ∈ [0, length], y ∈ [-width/2, width/2], with a ceiling."""

    length_m: float = Field(24.0, ge=2.0, le=500.0, description="Length along x.")
    width_m: float = Field(2.4, ge=1.0, le=50.0, description="Clear width between the walls.")
    ceiling_height_m: float = Field(2.8, ge=1.5, le=10.0, description="Ceiling above the floor.")
    path: PathConfig = Field(default_factory=PathConfig, description="The planned path.")
    interference: list[Interference] = Field(
        default_factory=list,
        description="Windows, radiators and fire hydrants on the walls (the paper's distractors).",
    )


# --- landmarks ----------------------------------------------------------------------------------

COLOUR_NAMES: dict[str, tuple[float, float, float]] = {
    "red": (0.85, 0.08, 0.08),
    "green": (0.10, 0.70, 0.15),
    "blue": (0.10, 0.25, 0.85),
    "yellow": (0.95, 0.85, 0.10),
    "magenta": (0.85, 0.10, 0.75),
    "cyan": (0.10, 0.80, 0.85),
}


class BeaconColour(Section):
    """One beacon colour: a name for reports and its linear RGB in [0, 1]."""

    name: str = Field(min_length=1, max_length=32, description="Colour class name.")
    rgb: Rgb | None = Field(
        None, validate_default=True, description="RGB in [0, 1]. Null: the named colour's preset."
    )

    @field_validator("rgb")
    @classmethod
    def _rgb_or_preset(cls, rgb: list[float] | None, info: Any) -> list[float] | None:
        if rgb is None and info.data.get("name") not in COLOUR_NAMES:
            raise ValueError(f"give rgb, or use a preset name: {', '.join(COLOUR_NAMES)}")
        return rgb

    def resolved_rgb(self) -> tuple[float, float, float]:
        """The colour as (r, g, b)."""
        return tuple(self.rgb) if self.rgb is not None else COLOUR_NAMES[self.name]  # type: ignore[return-value]


def _default_colours() -> list[BeaconColour]:
    return [BeaconColour(name="red"), BeaconColour(name="blue")]


class LandmarkConfig(Section):
    """Two-colour beacon groups on the ceiling, equidistant along the path (paper §2.4, Fig. 5).

    Group i is centred at arc length ``first_group_m + i * group_spacing_m``; its first beacon
    (colour 0) lies half the separation before the centre along the path, its second half after.
    """

    group_spacing_m: float = Field(2.0, gt=0.2, le=50.0, description="Arc length between groups.")
    first_group_m: float = Field(1.0, ge=0.0, description="Arc length of the first group centre.")
    beacon_separation_m: float = Field(
        0.4, gt=0.02, le=5.0, description="Distance between the two beacons of a group."
    )
    lateral_offset_m: float = Field(
        0.0, ge=-10.0, le=10.0, description="Offset of the beacons to the left of the path."
    )
    disc_diameter_m: float = Field(0.12, gt=0.01, le=1.0, description="Beacon disc diameter.")
    colours: list[BeaconColour] = Field(
        default_factory=_default_colours,
        min_length=2,
        max_length=2,
        description="The two colours of a group, in path order.",
    )
    mounting_height_m: float | None = Field(
        None,
        ge=0.5,
        le=10.0,
        description="Height of the beacons' visible (lower) face above the floor. Null: the "
        "discs are mounted on the ceiling, their face 1 cm below it.",
    )


# --- AGV ------------------------------------------------------------------------------------------


class StartPose(Section):
    """Initial pose of the AGV's body frame on the floor."""

    x_m: float = Field(1.0, description="Start x (along the corridor).")
    y_m: float = Field(0.0, description="Start y (to the left).")
    yaw_deg: float = Field(0.0, ge=-180.0, le=180.0, description="Start yaw, CCW from +x.")


class MotorConfig(Section):
    """Track drive: first-order lag with an acceleration limit between command and track speed."""

    time_constant_s: float = Field(0.12, ge=0.0, le=5.0, description="First-order lag constant.")
    max_accel_mps2: float = Field(
        1.5, gt=0.0, le=50.0, description="Track acceleration limit (magnitude)."
    )


class OdometryConfig(Section):
    """Track encoders: each reads its track's speed with a scale error and white noise."""

    noise_std_mps: float = Field(0.005, ge=0.0, le=1.0, description="White noise per reading.")
    scale_error_left: float = Field(0.0, ge=-0.5, le=0.5, description="Left reading = (1+e)·v.")
    scale_error_right: float = Field(0.0, ge=-0.5, le=0.5, description="Right reading = (1+e)·v.")


class RangeSensorConfig(Section):
    """IR/ultrasound range sensors (MuJoCo rangefinder rays) at the front and sides."""

    max_range_m: float = Field(4.0, gt=0.05, le=20.0, description="No return beyond this (inf).")
    noise_std_m: float = Field(0.003, ge=0.0, le=0.5, description="White noise on each reading.")


class AgvConfig(Section):
    """The tracked AGV (mass and geometry are in models/agv/agv.xml)."""

    start: StartPose = Field(default_factory=StartPose, description="Initial pose.")
    motor: MotorConfig = Field(default_factory=MotorConfig, description="Track drive dynamics.")
    odometry: OdometryConfig = Field(default_factory=OdometryConfig, description="Encoders.")
    range_sensors: RangeSensorConfig = Field(
        default_factory=RangeSensorConfig, description="Range sensors."
    )
    track_friction: float = Field(
        1.0, gt=0.05, le=3.0, description="Track-floor friction coefficient (less = more slip)."
    )


# --- camera ---------------------------------------------------------------------------------------


class CameraEffects(Section):
    """Image effects of the simulated sensor, each off by default; the noise is seeded."""

    noise_std: float = Field(
        0.0, ge=0.0, le=64.0, description="Additive Gaussian sensor noise, grey levels (0-255)."
    )
    vignetting: float = Field(
        0.0, ge=0.0, le=1.0, description="Brightness lost at the image-circle rim (0: none)."
    )
    exposure_gain: float = Field(
        1.0, gt=0.0, le=8.0, description="Brightness multiplier (1: nominal exposure)."
    )
    blur_sigma_px: float = Field(0.0, ge=0.0, le=10.0, description="Gaussian defocus blur.")


class CameraConfig(Section):
    """The upward fish-eye camera (paper §2.2: 185°, 720×576 PAL, 25 fps, lens 0.88 m up)."""

    height_m: float = Field(0.88, ge=0.3, le=3.0, description="Lens centre above the floor.")
    lens_model: Literal[LENS_MODELS] = Field("equidistant", description="Radial lens model.")  # type: ignore[valid-type]
    focal_px: float | None = Field(
        None,
        gt=10.0,
        le=5000.0,
        description="Focal length in px/rad. Null: the field-of-view circle fits the image height.",
    )
    center_px: Xy | None = Field(None, description="Principal point (u0, v0). Null: image centre.")
    fov_deg: float = Field(185.0, gt=10.0, le=220.0, description="Full field of view.")
    width_px: int = Field(720, ge=32, le=4096, description="Image width.")
    height_px: int = Field(576, ge=32, le=4096, description="Image height.")
    frame_rate_hz: float = Field(25.0, gt=0.5, le=500.0, description="Frame rate.")
    # Fitted lenses have |k| well below 1; the bound keeps r(θ) from overflowing.
    kb_coeffs: list[Annotated[float, Field(ge=-10.0, le=10.0)]] = Field(
        default_factory=lambda: [0.0, 0.0, 0.0, 0.0],
        min_length=4,
        max_length=4,
        description="Kannala-Brandt k1..k4, each in [-10, 10] (lens: kannala_brandt only).",
    )
    effects: CameraEffects = Field(default_factory=CameraEffects, description="Image effects.")
    # The reality gap (agvsim.plant.reality): how the camera really sits on the AGV; perception
    # keeps the nominal mount (optical axis along body z, lens where agv.xml puts it).
    mount_roll_deg: float = Field(
        0.0, ge=-10.0, le=10.0, description="True tilt of the optical axis about body x (deg)."
    )
    mount_pitch_deg: float = Field(
        0.0, ge=-10.0, le=10.0, description="True tilt of the optical axis about body y (deg)."
    )
    lens_offset_error_m: Annotated[
        list[Annotated[float, Field(ge=-0.1, le=0.1)]], Field(min_length=2, max_length=2)
    ] = Field(
        default_factory=lambda: [0.0, 0.0],
        description="True lens centre minus the nominal one, body (x, y), m (unknown on board).",
    )
    face_supersample: float = Field(
        1.0,
        ge=0.5,
        le=3.0,
        description="Cube-face focal length relative to the lens focal length. At 1 the faces "
        "sample as densely as the lens does radially; the equidistant lens stretches the rim "
        "tangentially by up to θ/sin θ (1.57x at 90°), which only 1.6 would match.",
    )
    render: Literal["zone", "full"] = Field(
        "zone",
        description="zone: render and remap only the cone that perception reads (its valid zone "
        "plus zone_margin_deg), black around it; full: the whole 185° image. Video, Rerun, "
        "`agvsim render` and image observations always get full.",
    )
    zone_margin_deg: float = Field(
        2.0,
        ge=0.0,
        le=30.0,
        description="zone render: degrees rendered beyond perception.valid_zone_deg (room for "
        "the particle filters' discs around a beacon at the rim).",
    )
    zone_supersample: float = Field(
        0.6,
        ge=0.3,
        le=3.0,
        description="zone render: face focal length relative to the lens focal length (the wide "
        "face oversamples the lens towards its rim, 2.5x radially at 60°: 0.6 moves the paper "
        "corridor's beacon pixel RMS from 0.26 to 0.27 px).",
    )
