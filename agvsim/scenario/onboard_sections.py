"""The on-board computer's sections of a scenario: perception, control, mode."""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import (
    Discriminator,
    Field,
    Tag,
    field_validator,
)

from agvsim.scenario.base import Section
from agvsim.scenario.world_sections import CameraConfig

# --- perception ---------------------------------------------------------------------------------


class AnalyticSensorConfig(Section):
    """``--sensor analytic``: beacon pixels from the ground-truth projection, no rendering."""

    pixel_noise_std_px: float = Field(0.25, ge=0.0, le=20.0, description="Noise on each pixel.")
    miss_probability: float = Field(
        0.0, ge=0.0, le=1.0, description="Chance that a visible beacon is not detected."
    )
    false_positives_per_frame: float = Field(
        0.0, ge=0.0, le=50.0, description="Mean number of spurious detections (Poisson)."
    )


def _mount_kind(value: Any) -> str:
    """``perception.camera_mount``'s member: a mapping is a calibrated mount, else a name."""
    return "calibrated" if isinstance(value, dict | CalibratedMount) else "name"


class CalibratedMount(Section):
    """The camera mount as calibrated: what perception believes of the tilt and lens offset.

    The same fields as the camera's true mount, which agvsim.plant.reality builds.
    """

    mount_roll_deg: float = Field(
        0.0, ge=-10.0, le=10.0, description="Believed tilt of the optical axis about body x (deg)."
    )
    mount_pitch_deg: float = Field(
        0.0, ge=-10.0, le=10.0, description="Believed tilt of the optical axis about body y (deg)."
    )
    lens_offset_error_m: Annotated[
        list[Annotated[float, Field(ge=-0.1, le=0.1)]], Field(min_length=2, max_length=2)
    ] = Field(
        default_factory=lambda: [0.0, 0.0],
        description="Believed lens centre minus the nominal one, body (x, y), m.",
    )


class PerceptionConfig(Section):
    """Recogniser, particle-filter tracker, landmark groups and localisation (paper §4-5.1)."""

    particles: int = Field(200, ge=10, le=5000, description="Particles per tracked beacon.")
    valid_zone_deg: float = Field(
        60.0, gt=5.0, le=92.5, description="Beacons farther off-axis than this are not used."
    )
    track_groups: int = Field(
        2, ge=1, le=4, description="Landmark groups tracked at once (2 beacons each)."
    )
    likelihood_lambda: float = Field(20.0, gt=0.0, le=200.0, description="λ in exp(-λ d²).")
    position_noise_px: float = Field(1.5, ge=0.0, le=50.0, description="PF diffusion per frame.")
    velocity_noise_px: float = Field(0.5, ge=0.0, le=20.0, description="PF velocity diffusion.")
    hue_tolerance_deg: float = Field(
        24.0, gt=0.0, le=90.0, description="Recogniser: accepted hue difference."
    )
    saturation_min: int = Field(90, ge=0, le=255, description="Recogniser: saturation floor.")
    pixel_std_px: float = Field(
        0.4, gt=0.0, le=20.0, description="Assumed beacon pixel noise for the pose covariance."
    )
    fusion: Literal["ekf", "none"] = Field(
        "ekf", description="Fuse track odometry with the vision fixes (an EKF), or not."
    )
    effective_gauge_m: Annotated[float, Field(gt=0.1, le=10.0)] | Literal["auto"] = Field(
        "auto",
        description="Odometry yaw rate = (v_right - v_left) / this; skid steering slips, so it is "
        "larger than the 0.48 m track gauge. 'auto': the gauge that 'agvsim identify' fits on "
        "this AGV, floor friction and physics profile (about 0.9 m on the nominal floor).",
    )
    start_uncertainty_m: float = Field(
        0.3, gt=0.0, le=5.0, description="How well the AGV knows its start station (1 σ)."
    )
    start_uncertainty_deg: float = Field(5.0, gt=0.0, le=90.0, description="Same, for its yaw.")
    relocalise_after_frames: int = Field(
        5,
        ge=1,
        le=250,
        description="Relocalise from vision alone (a search over the landmark groups near the "
        "estimate) after this many frames in a row show a full group but give no accepted fix.",
    )
    analytic: AnalyticSensorConfig = Field(
        default_factory=AnalyticSensorConfig, description="The analytic sensor."
    )
    camera_mount: Annotated[
        Annotated[Literal["nominal", "exact"], Tag("name")]
        | Annotated[CalibratedMount, Tag("calibrated")],
        Discriminator(_mount_kind),
    ] = Field(
        "nominal",
        description="The camera mount perception projects with: 'nominal' (optical axis along "
        "body z, lens where agv.xml puts it, whatever camera.mount_* say), 'exact' (told the "
        "true mount: camera.mount_roll_deg, mount_pitch_deg, lens_offset_error_m), or a "
        "calibrated one {mount_roll_deg, mount_pitch_deg, lens_offset_error_m}.",
    )

    def believed_mount(self, camera: CameraConfig) -> CalibratedMount:
        """The mount perception believes, given the camera's true one."""
        if self.camera_mount == "nominal":
            return CalibratedMount()
        if self.camera_mount == "exact":
            return CalibratedMount(
                mount_roll_deg=camera.mount_roll_deg,
                mount_pitch_deg=camera.mount_pitch_deg,
                lens_offset_error_m=list(camera.lens_offset_error_m),
            )
        return self.camera_mount


# --- control --------------------------------------------------------------------------------------


class PidGains(Section):
    """Incremental PID gains (paper eq. 8): A = Kp+Ki+Kd, B = -(Kp+2Kd), C = Kd."""

    kp: float = Field(0.5, ge=0.0, le=100.0, description="Proportional gain (m/s per unit e).")
    ki: float = Field(0.002, ge=0.0, le=100.0, description="Integral gain (per control tick).")
    kd: float = Field(0.0, ge=0.0, le=100.0, description="Derivative gain (per control tick).")
    # Kp, Ki, Kd within [0, 100] give |A|, |B| <= 300; unbounded, Δu overflows to inf and NaN.
    abc: list[Annotated[float, Field(ge=-1000.0, le=1000.0)]] | None = Field(
        None,
        min_length=3,
        max_length=3,
        description="Give A, B, C directly instead of Kp, Ki, Kd (they are then ignored); "
        "each in [-1000, 1000].",
    )


class PurePursuitParams(Section):
    """``control.law: pure_pursuit`` (Coulter 1992): steer along the arc through a goal point."""

    lookahead_m: float = Field(
        1.0, gt=0.0, le=20.0, description="Look-ahead distance L at standstill (m)."
    )
    lookahead_gain_s: float = Field(
        0.0,
        ge=0.0,
        le=20.0,
        description="Speed scaling of the look-ahead: L = lookahead_m + "
        "this·V (s); 0: a fixed look-ahead.",
    )


class StanleyParams(Section):
    """``control.law: stanley`` (Hoffmann et al. 2007): δ = −(θ + atan(k·r / (V + ε)))."""

    k_per_s: float = Field(1.0, gt=0.0, le=100.0, description="k, the cross-track gain (1/s).")
    softening_mps: float = Field(
        0.1, gt=0.0, le=5.0, description="ε, keeps the cross-track term finite at low speed."
    )
    heading_gain: float = Field(
        1.0, gt=0.0, le=20.0, description="Weight of the heading term (1 in the paper)."
    )
    wheelbase_m: float = Field(
        1.0, gt=0.05, le=20.0, description="Virtual wheelbase: yaw rate = V·tan δ / this (m)."
    )
    max_steer_deg: float = Field(
        60.0, gt=0.0, le=85.0, description="Bound of the steering angle δ (deg)."
    )


class LqrParams(Section):
    """``control.law: lqr``: discrete LQR on ṙ = V·θ, θ̇ = 2u/gauge, the frame delay as states."""

    q_cross: float = Field(10.0, gt=0.0, le=1e6, description="Q's weight on r² (1/m²).")
    q_heading: float = Field(1.0, ge=0.0, le=1e6, description="Q's weight on θ² (1/rad²).")
    r_steer: float = Field(1.0, gt=0.0, le=1e6, description="R, the weight on u² (s²/m²).")
    delay_ticks: int | None = Field(
        None,
        ge=0,
        le=50,
        description="Delay states d (control ticks); null: the run's frame delay (perception "
        "latency plus serial delay) in ticks.",
    )


# The built-in laws and the sections that validate their control.law_params (None: none taken).
BUILTIN_LAWS: dict[str, type[Section] | None] = {
    "incremental_pid": None,
    "pure_pursuit": PurePursuitParams,
    "stanley": StanleyParams,
    "lqr": LqrParams,
}
# Each built-in law's two tunable parameters and their search ranges (``agvsim benchmark-laws``
# tunes them, ``GainTuning-v0(law=...)`` acts on them): (field, low, high), the field under
# ``control`` for the PID and under ``control.law_params`` for the others.
TUNABLE: dict[str, list[tuple[str, float, float]]] = {
    "incremental_pid": [("K1", 0.0, 20.0), ("K2", 0.0, 40.0)],
    "pure_pursuit": [("lookahead_m", 0.2, 3.0), ("lookahead_gain_s", 0.0, 3.0)],
    "stanley": [("k_per_s", 0.1, 10.0), ("wheelbase_m", 0.2, 3.0)],
    "lqr": [("q_cross", 0.5, 500.0), ("q_heading", 0.0, 50.0)],
}
USER_LAW_PATTERN = r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*$"


class ControlConfig(Section):
    """Navigation control (paper §5.2, eq. 7-9): e = K1·θ + K2·r, left/right = V ∓ u."""

    law: str = Field(
        "incremental_pid",
        description="The steering law: incremental_pid (the paper's, on K1, K2 and pid), "
        "pure_pursuit, stanley, lqr, or a user law 'package.module:Class' found on the Python "
        "path (docs/controllers.md).",
    )
    law_params: dict[str, Any] = Field(
        default_factory=dict,
        description="The law's parameters: pure_pursuit {lookahead_m, lookahead_gain_s}; "
        "stanley {k_per_s, softening_mps, heading_gain, wheelbase_m, max_steer_deg}; lqr "
        "{q_cross, q_heading, r_steer, delay_ticks}; a user law gets the mapping as it is. "
        "incremental_pid takes none (its gains are K1, K2 and pid).",
    )
    base_speed_mps: float = Field(0.6, ge=0.0, le=3.0, description="V, the straight-line speed.")
    K1: float = Field(6.0, ge=0.0, le=100.0, description="Weight of the angle error θ (per rad).")
    K2: float = Field(10.0, ge=0.0, le=100.0, description="Weight of the position error r (per m).")
    pid: PidGains = Field(default_factory=PidGains, description="Incremental PID gains.")
    track_speed_limit_mps: float = Field(
        1.0, gt=0.0, le=5.0, description="Saturation of each commanded track speed."
    )
    protective_stop_distance_m: float = Field(
        0.5, gt=0.0, le=5.0, description="Stop when a front range sensor reads less than this."
    )
    resume_clearance_m: float = Field(
        0.15, ge=0.0, le=5.0, description="Resume once all read stop distance + this (for 0.5 s)."
    )
    turn_speed_mps: float = Field(
        0.25, gt=0.0, le=2.0, description="Track speed of the spot turn at a sharp corner."
    )
    approach_decel_mps2: float = Field(
        0.6, gt=0.0, le=10.0, description="Planned deceleration towards corners and the goal."
    )
    max_turn_rate_dps: float | None = Field(
        15.0,
        gt=0.0,
        le=360.0,
        description="While following, the commanded yaw rate ((right - left) / "
        "perception.effective_gauge_m) stays within this: a large error turns the AGV at a "
        "bounded rate instead of saturating the PID into a spot turn that can carry the "
        "landmarks out of view. Null: the paper's controller (track-speed limit only).",
    )
    localisation_timeout_s: float = Field(
        1.0,
        gt=0.0,
        le=600.0,
        description="Protective stop when no vision fix has reached the controller for this "
        "long (odometry alone drifts); it resumes with the next fix.",
    )

    @field_validator("law")
    @classmethod
    def _law_named(cls, value: str) -> str:
        if value in BUILTIN_LAWS or re.match(USER_LAW_PATTERN, value):
            return value
        raise ValueError(
            "expected one of: " + ", ".join(BUILTIN_LAWS) + ", or a user law 'package.module:Class'"
        )


# --- mode -----------------------------------------------------------------------------------------


class ManualCommand(Section):
    """From ``t_s`` on (until the next entry), command these track speeds."""

    t_s: float = Field(ge=0.0, description="Time the command takes effect.")
    left_mps: float = Field(ge=-5.0, le=5.0, description="Left track speed command.")
    right_mps: float = Field(ge=-5.0, le=5.0, description="Right track speed command.")


class ManualConfig(Section):
    """Manual mode: a remote-control track-speed schedule, held piecewise constant."""

    schedule: list[ManualCommand] = Field(
        default_factory=list, description="Commands in time order; before the first: stopped."
    )


class OperatorCommand(Section):
    """A button press on the AGV at ``t_s``."""

    t_s: float = Field(ge=0.0, description="Time of the command.")
    action: Literal["stop", "resume", "set_speed"] = Field(description="What the operator does.")
    speed_mps: float | None = Field(None, ge=0.0, le=3.0, description="New V (set_speed only).")


class SemiAutomaticConfig(Section):
    """Semi-automatic mode: automatic navigation with scheduled operator commands."""

    commands: list[OperatorCommand] = Field(default_factory=list, description="In time order.")
