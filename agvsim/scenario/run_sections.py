"""A run's sections of a scenario: timing, faults, randomisation, obstacles."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    Field,
)

from agvsim.scenario.base import (
    ESTIMATE_JUMP_YAW_DEG,
    FAULT_KINDS,
    FAULT_SPECS,
    MIN_SIZE_M,
    Section,
    Span,
    Xy,
)

# --- timing, faults, obstacles --------------------------------------------------------------------


class TimingConfig(Section):
    """Rates and delays (docs/architecture.md#timing).

    The camera period is 1 / camera.frame_rate_hz.
    """

    profile: Literal["auto", "reference", "fast"] = Field(
        "auto",
        description="Physics profile (agvsim.timing): reference (2 ms, the ground truth), fast "
        "(8 ms, 4 ms in sharp turns, impratio 2; proven against it) or auto (fast for the "
        "analytic sensor and physics alone, reference for the rendered sensor).",
    )
    physics_step_s: float | None = Field(
        None, ge=1e-4, le=0.02, description="MuJoCo timestep; null: the profile's."
    )
    control_period_s: float = Field(0.04, ge=1e-3, le=1.0, description="Controller period.")
    perception_latency_frames: int = Field(
        1, ge=0, le=10, description="Frames between exposure and the perception result."
    )
    serial_delay_s: float = Field(
        0.0, ge=0.0, le=1.0, description="Serial-link delay from the localiser to the controller."
    )


class Fault(Section):
    """A fault injected at ``onset_s`` for ``duration_s``; ``magnitude`` depends on the kind.

    Each kind's effect, magnitude, default and bounds: :data:`agvsim.scenario.base.FAULT_SPECS`
    (the ``magnitude`` field's description lists them).
    """

    kind: Literal[FAULT_KINDS] = Field(description="What goes wrong.")  # type: ignore[valid-type]
    onset_s: float = Field(ge=0.0, le=7200.0, description="Start time.")
    duration_s: float = Field(gt=0.0, le=3600.0, description="How long it lasts.")
    beacon_id: int | None = Field(
        None, ge=0, le=100000, description="Affected beacon (occluded, missing, distractor)."
    )
    magnitude: float | None = Field(
        None,
        description="Strength, by kind (null: the default): "
        + "; ".join(
            f"{kind}: {spec.meaning}, default {spec.default:g}"
            for kind, spec in FAULT_SPECS.items()
            if spec.default is not None
        )
        + ".",
    )
    yaw_deg: float | None = Field(
        None,
        ge=-180.0,
        le=180.0,
        description="estimate_jump only: yaw added to the estimate, degrees. Null: 10.",
    )

    def strength(self) -> float | None:
        """The magnitude, or the kind's default."""
        return FAULT_SPECS[self.kind].default if self.magnitude is None else self.magnitude

    def jump_yaw_deg(self) -> float:
        """estimate_jump: the yaw jump, degrees."""
        return ESTIMATE_JUMP_YAW_DEG if self.yaw_deg is None else self.yaw_deg

    @property
    def end_s(self) -> float:
        """When it ends."""
        return self.onset_s + self.duration_s


class RandomisationConfig(Section):
    """Domain randomisation: each run (env episode, sweep trial) draws its world from these.

    What the AGV believes (its calibrated lens, the beacon colours it looks for, its start
    station) stays nominal; the world it meets is drawn from the run's generator.
    """

    light_scale: Span | None = Field(
        None, description="[lo, hi] multiplier of the ceiling light (ambient and diffuse)."
    )
    beacon_rgb_tolerance: float = Field(
        0.0, ge=0.0, le=0.3, description="Each beacon's RGB channels move by up to ± this."
    )
    camera_noise_std: Span | None = Field(
        None, description="[lo, hi] image noise, grey levels (replaces camera.effects.noise_std)."
    )
    focal_scale: Span | None = Field(
        None, description="[lo, hi] true focal length relative to the calibrated one."
    )
    center_offset_px: float = Field(
        0.0, ge=0.0, le=50.0, description="True principal point off the calibrated one by ± this."
    )
    start_offset_m: float = Field(
        0.0, ge=0.0, le=2.0, description="Start x and y off the start station by ± this."
    )
    start_yaw_deg: float = Field(0.0, ge=0.0, le=45.0, description="Start yaw off by ± this.")
    appearance: bool = Field(
        False,
        description="Draw the look (textures, colours, light levels, clutter) from the "
        "appearance section's kinds (agvsim.plant.appearance.draw_appearance; docs/appearance.md).",
    )

    @property
    def active(self) -> bool:
        """Whether anything is randomised."""
        return self != RandomisationConfig()


_SPAN_BOUNDS = {
    "light_scale": (0.0, 4.0),
    "camera_noise_std": (0.0, 64.0),
    "focal_scale": (0.8, 1.25),
}


class Obstacle(Section):
    """A box on the floor, present from ``appear_s`` until ``disappear_s``."""

    position_m: Xy = Field(description="Centre (x, y) on the floor.")
    size_m: Annotated[
        list[Annotated[float, Field(ge=MIN_SIZE_M, le=10.0)]], Field(min_length=3, max_length=3)
    ] = Field(default_factory=lambda: [0.4, 0.4, 0.5], description="Full extents (x, y, z).")
    yaw_deg: float = Field(0.0, ge=-180.0, le=180.0, description="Rotation about z.")
    elevation_m: float = Field(
        0.0,
        ge=0.0,
        le=10.0,
        description="Height of its underside (0: on the floor; more: hung "
        "from above, e.g. an occluder under a beacon).",
    )
    appear_s: float = Field(0.0, ge=0.0, description="Time it appears.")
    disappear_s: float | None = Field(None, gt=0.0, description="Time it goes. Null: never.")
