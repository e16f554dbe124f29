"""Building the on-board perception from a scenario and its compiled world.

The camera's mount as the AGV believes it (:func:`camera_mount`), the colour recogniser
(:func:`build_recogniser`; :func:`recogniser_model` keeps one per lens for the analytic sensor),
and the whole stack at the start station (:func:`build_perception`, or :func:`renew_perception`
for a new run that keeps the costly parts).
"""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np

from agvsim.intrinsics import calibrated_lens
from agvsim.perception.geometry import CameraMount, LandmarkMap, mount_tilt
from agvsim.perception.lens import Lens
from agvsim.perception.pipeline import Perception
from agvsim.perception.pose_filter import PoseEstimate
from agvsim.perception.recogniser import Recogniser
from agvsim.perception.records import PerceptionSettings
from agvsim.plant.reality import nominal_lens_xy
from agvsim.records import InstalledBeacon
from agvsim.run_plan import RunPlan
from agvsim.scenario import Scenario, camera_lens


def camera_mount(scenario: Scenario, model: mujoco.MjModel) -> CameraMount:
    """The camera's mounting on the AGV, from the model (lens position) and the scenario."""
    # The nominal mount, whatever the reality gap did to the true one (agvsim.plant.reality), unless
    # perception is told a calibrated one (perception.camera_mount).
    cal = scenario.reality.calibrated_intrinsics
    lens = (
        camera_lens(scenario.camera) if cal is None else calibrated_lens(cal, scenario.camera, cal)
    )
    believed = scenario.perception.believed_mount(scenario.camera)
    x, y = nominal_lens_xy(scenario, model)
    dx, dy = believed.lens_offset_error_m
    return CameraMount(
        lens=lens,
        height_m=scenario.camera.height_m,
        offset_xy_m=(x + dx, y + dy) if (dx or dy) else (x, y),
        tilt=mount_tilt(
            math.radians(believed.mount_roll_deg), math.radians(believed.mount_pitch_deg)
        ),
    )


def build_recogniser(scenario: Scenario, lens: Lens, plane_height_m: float) -> Recogniser:
    """The colour recogniser the scenario's perception section configures.

    For a lens whose centre lies ``plane_height_m`` below the beacons' faces.
    """
    p = scenario.perception
    lm = scenario.landmarks
    return Recogniser(
        [c.resolved_rgb() for c in lm.colours],
        lens,
        plane_height_m=plane_height_m,
        disc_diameter_m=lm.disc_diameter_m,
        valid_zone_rad=math.radians(p.valid_zone_deg),
        hue_tolerance=max(1, round(p.hue_tolerance_deg / 2.0)),
        saturation_min=p.saturation_min,
    )


def face_height(beacons: list[InstalledBeacon]) -> float:
    """The mean height of the beacons' faces, m."""
    return float(np.mean([b.world_xyz[2] for b in beacons]))


def build_perception(
    plan: RunPlan,
    model: mujoco.MjModel,
    beacons: list[InstalledBeacon],
    rng: np.random.Generator,
) -> Perception:
    """The perception stack the run's scenario describes (the AGV knows its map and start).

    Args:
        plan: the run (:func:`agvsim.run_plan.plan_run`: the odometry's gauge concrete).
        model: the compiled world (the lens's place on the AGV).
        beacons: the map: the beacons as the layout has them.
        rng: the particle filters' generator.
    """
    scenario = plan.scenario
    p = scenario.perception
    landmarks = LandmarkMap.from_layout(beacons)
    mount = camera_mount(scenario, model)
    recogniser = build_recogniser(scenario, mount.lens, face_height(beacons) - mount.height_m)
    settings = PerceptionSettings(
        particles=p.particles,
        valid_zone_rad=math.radians(p.valid_zone_deg),
        track_groups=p.track_groups,
        likelihood_lambda=p.likelihood_lambda,
        position_noise_px=p.position_noise_px,
        velocity_noise_px=p.velocity_noise_px,
        pixel_std_px=p.pixel_std_px,
        fusion=p.fusion == "ekf",
        effective_gauge_m=plan.effective_gauge_m,
        relocalise_after_frames=p.relocalise_after_frames,
    )
    st = scenario.agv.start
    start = PoseEstimate(
        pose=np.array([st.x_m, st.y_m, math.radians(st.yaw_deg)]),
        cov=np.diag([p.start_uncertainty_m**2] * 2 + [math.radians(p.start_uncertainty_deg) ** 2]),
        n_beacons=0,
    )
    return Perception(landmarks, mount, recogniser, settings, start, rng)


def recogniser_model(scenario: Scenario, plane_height_m: float) -> Recogniser:
    """The analytic sensor's recogniser: :func:`build_recogniser` on the scenario's true lens.

    Its area tables take ~25 ms to build, so one is kept per lens and settings (the sensor reads
    only its geometry, which nothing changes: a reset or a batch of envs shares it).
    """
    p, lm = scenario.perception, scenario.landmarks
    key = json.dumps(
        [
            camera_lens(scenario.camera).to_dict(),
            plane_height_m,
            [c.resolved_rgb() for c in lm.colours],
            lm.disc_diameter_m,
            p.valid_zone_deg,
            p.hue_tolerance_deg,
            p.saturation_min,
        ],
        sort_keys=True,
    )
    model = _RECOGNISER_MODELS.get(key)
    if model is None:
        if len(_RECOGNISER_MODELS) >= 8:
            _RECOGNISER_MODELS.pop(next(iter(_RECOGNISER_MODELS)))
        model = build_recogniser(scenario, camera_lens(scenario.camera), plane_height_m)
        _RECOGNISER_MODELS[key] = model
    return model


_RECOGNISER_MODELS: dict[str, Recogniser] = {}


def renew_perception(
    perception: Perception, scenario: Scenario, rng: np.random.Generator
) -> Perception:
    """A new perception stack for a new run: what :func:`build_perception` gives with ``rng``.

    The same map, mount, recogniser (costly to build: its area tables) and settings as
    ``perception``, which :func:`build_perception` built for ``scenario``; a fresh state at the
    start station, and ``rng`` for the particle filters.
    """
    p = scenario.perception
    st = scenario.agv.start
    start = PoseEstimate(
        pose=np.array([st.x_m, st.y_m, math.radians(st.yaw_deg)]),
        cov=np.diag([p.start_uncertainty_m**2] * 2 + [math.radians(p.start_uncertainty_deg) ** 2]),
        n_beacons=0,
    )
    return Perception(
        perception.map, perception.mount, perception.recogniser, perception.settings, start, rng
    )
