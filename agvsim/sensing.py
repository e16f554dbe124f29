"""The two sensors of the plant, and building perception (the on-board side) from a scenario.

``rendered``: the MuJoCo fish-eye camera; its measurement is the image.
``analytic``: the ground-truth projection of the beacons (with MuJoCo ray casts for occlusion),
pixel noise, missed detections and false positives, and no rendering — for fast sweeps and RL;
its measurement is the detections.
Both return a :class:`Capture`: the :class:`Measurement` the vehicle gets, and the ground truth
kept apart. Perception runs on the on-board computer (:mod:`agvsim.onboard`), not in the sensor.

Each sensor sees the world as it is (``world``: the drawn lens, the light, the faults); the
perception stack is built from what the AGV believes (``nominal``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from agvsim import constants as names
from agvsim.camera import Camera, beacon_ground_truth, world_from_camera
from agvsim.faults import FrameConditions
from agvsim.perception.geometry import CameraMount, LandmarkMap
from agvsim.perception.localiser import PoseEstimate
from agvsim.perception.pipeline import Perception, PerceptionOutput, TrackerSettings
from agvsim.perception.recogniser import Candidate, Recogniser
from agvsim.scenario import BEACON_THICKNESS_M, Scenario

SENSORS = ("rendered", "analytic")
NO_FAULT = FrameConditions()


@dataclass(frozen=True)
class Measurement:
    """What the camera hands the on-board computer for one frame.

    Attributes:
        t_s: exposure time.
        image: (H, W, 3) uint8 RGB fish-eye image (rendered sensor), or None.
        detections: the beacon detections (analytic sensor), or None.
    """

    t_s: float
    image: np.ndarray | None = None
    detections: list[Candidate] | None = None


@dataclass(frozen=True)
class Capture:
    """One frame from the plant: the measurement, and the ground truth kept apart.

    Attributes:
        measurement: what the vehicle gets.
        truth_uv: per beacon id, the ground-truth pixel or None (not imaged); for scoring only.
    """

    measurement: Measurement
    truth_uv: list[list[float] | None]


@dataclass(frozen=True)
class SensedFrame:
    """One frame through the sensor and perception, with the ground truth to score it.

    Attributes:
        output: what perception reported.
        truth_uv: per beacon id, the ground-truth pixel or None (not imaged).
        image: the fish-eye image (rendered sensor only).
    """

    output: PerceptionOutput
    truth_uv: list[list[float] | None]
    image: np.ndarray | None = None


def camera_mount(scenario: Scenario, model: mujoco.MjModel) -> CameraMount:
    """The camera's mounting on the AGV, from the model (lens position) and the scenario."""
    pos = model.cam_pos[model.camera(names.CAMERA).id]
    return CameraMount(
        lens=scenario.camera.lens(), height_m=scenario.camera.height_m,
        offset_xy_m=(float(pos[0]), float(pos[1])),
    )  # fmt: skip


def build_perception(
    scenario: Scenario, model: mujoco.MjModel, beacons: list[dict], rng: np.random.Generator
) -> Perception:
    """The perception stack the scenario describes (the AGV knows its map and start station)."""
    p = scenario.perception
    lm = scenario.landmarks
    colours = tuple(c.name for c in lm.colours)
    landmarks = LandmarkMap.from_layout(beacons, colours)
    mount = camera_mount(scenario, model)
    face = float(np.mean([b["world_xyz"][2] for b in beacons]))
    recogniser = Recogniser(
        [c.resolved_rgb() for c in lm.colours], mount.lens,
        plane_height_m=face - mount.height_m, disc_diameter_m=lm.disc_diameter_m,
        separation_m=lm.beacon_separation_m, valid_zone_rad=math.radians(p.valid_zone_deg),
        hue_tolerance=max(1, round(p.hue_tolerance_deg / 2.0)), saturation_min=p.saturation_min,
    )  # fmt: skip
    settings = TrackerSettings(
        particles=p.particles, valid_zone_rad=math.radians(p.valid_zone_deg),
        track_groups=p.track_groups, likelihood_lambda=p.likelihood_lambda,
        position_noise_px=p.position_noise_px, velocity_noise_px=p.velocity_noise_px,
        pixel_std_px=p.pixel_std_px, fusion=p.fusion == "ekf",
        effective_gauge_m=p.effective_gauge_m, relocalise_after_frames=p.relocalise_after_frames,
    )  # fmt: skip
    st = scenario.agv.start
    start = PoseEstimate(
        pose=np.array([st.x_m, st.y_m, math.radians(st.yaw_deg)]),
        cov=np.diag([p.start_uncertainty_m**2] * 2 + [math.radians(p.start_uncertainty_deg) ** 2]),
        n_beacons=0,
    )
    return Perception(landmarks, mount, recogniser, settings, start, rng)


class RenderedSensor:
    """The rendered fish-eye camera.

    Args:
        scenario, model, beacons: the world.
        rng: generator for the image effects.
    """

    name = "rendered"

    def __init__(self, scenario: Scenario, model: mujoco.MjModel, beacons: list[dict],
                 rng: np.random.Generator) -> None:  # fmt: skip
        self.camera = Camera(model, beacons, scenario.camera, rng)

    def capture(self, data: mujoco.MjData, conditions: FrameConditions = NO_FAULT) -> Capture:
        """Captures a frame at the state in ``data``: the image, and the beacons' true pixels."""
        frame = self.camera.capture(data, conditions.extra_noise_std)
        return Capture(Measurement(frame.t_s, image=frame.image), frame.landmarks_uv)

    def close(self) -> None:
        """Frees the renderer."""
        self.camera.close()


class AnalyticSensor:
    """Beacon detections from the ground-truth projection: noise, misses, false positives.

    A photometric check stands in for the recogniser's value floor: a beacon is detected only
    when its brightness under the ceiling light (albedo × (ambient + diffuse · cos incidence) ×
    exposure gain) reaches it, so dimmed lighting loses beacons as in the rendered image. Image
    noise σ (the camera's and a noise burst's) adds 0.5 σ / V · disc radius of pixel noise and
    loses the beacon when σ exceeds V / 3. Fault distractors on the ceiling are detected like
    beacons of their colour.

    Args:
        scenario: the world's scenario (its camera is the true one).
        model, beacons: the world.
        perception: the perception stack (its recogniser defines the valid zone and sizes).
        rng: generator for the noise, misses and false positives.
    """

    name = "analytic"

    def __init__(self, scenario: Scenario, model: mujoco.MjModel, beacons: list[dict],
                 perception: Perception, rng: np.random.Generator) -> None:  # fmt: skip
        self.config = scenario.perception.analytic
        self.model = model
        self.beacons = beacons
        self.perception = perception
        self.lens = scenario.camera.lens()
        self.noise_std = scenario.camera.effects.noise_std
        self.exposure_gain = scenario.camera.effects.exposure_gain
        self.colours = [perception.map.colour_names.index(b["colour"]) for b in beacons]
        self._cam_id = model.camera(names.CAMERA).id
        self._beacon_geoms = np.array(
            [model.geom(f"{names.BEACON_PREFIX}{b['id']}").id for b in beacons], int
        )
        self._light = model.light(names.FISHEYE_LIGHT).id
        d = model.light_dir[self._light]
        self._cos_incidence = abs(float(d[2])) / max(float(np.linalg.norm(d)), 1e-12)
        # Distractors that faults bring: (geom id, colour index).
        self._distractors = [
            (model.geom(f"{names.FAULT_PREFIX}{i}_distractor").id, self.colours[f.beacon_id])
            for i, f in enumerate(scenario.faults)
            if f.kind == "colour_distractor"
        ]
        self.rng = rng

    def _brightness(self, geoms: np.ndarray) -> np.ndarray:
        """Grey level (0-255) of each geom's face under the ceiling light."""
        m = self.model
        light = m.light_ambient[self._light] + m.light_diffuse[self._light] * self._cos_incidence
        rgb = m.geom_rgba[geoms, :3] * light
        return 255.0 * np.clip(rgb * self.exposure_gain, 0.0, 1.0).max(axis=1)

    def _distractor_detections(
        self, data: mujoco.MjData, pose: np.ndarray
    ) -> list[tuple[int, np.ndarray, int]]:
        """(colour, pixel, geom id) of each distractor in force and in view."""
        out = []
        for geom, colour in self._distractors:
            xyz = data.geom_xpos[geom].copy()
            if xyz[2] < 0.0:
                continue  # parked below the floor: not in force
            xyz[2] -= BEACON_THICKNESS_M / 2.0
            spot = [{"id": 0, "world_xyz": xyz, "geom": geom}]
            uv = beacon_ground_truth(self.model, data, self.lens, pose, spot)[0]
            if uv is not None:
                out.append((colour, np.array(uv), geom))
        return out

    def detect(
        self, data: mujoco.MjData, conditions: FrameConditions = NO_FAULT
    ) -> tuple[list[Candidate], list[list[float] | None]]:
        """Detections at the state in ``data``, and the true pixel of each beacon (or None)."""
        cfg, rng, rec = self.config, self.rng, self.perception.recogniser
        pose = world_from_camera(data, self._cam_id)
        truth = beacon_ground_truth(self.model, data, self.lens, pose, self.beacons)
        extra = self._distractor_detections(data, pose)
        # Draw every random number every frame, so that the streams do not depend on what is seen.
        noise = rng.normal(0.0, cfg.pixel_noise_std_px, (len(truth), 2))
        missed = rng.random(len(truth)) < cfg.miss_probability
        n_false = int(rng.poisson(cfg.false_positives_per_frame))
        radius = rng.random(n_false) * self.lens.max_radius_px * 0.9
        angle = rng.random(n_false) * 2.0 * math.pi
        false_colour = rng.integers(0, 2, n_false)
        image_noise = math.hypot(self.noise_std, conditions.extra_noise_std)
        geoms = np.concatenate([self._beacon_geoms, [g for _, _, g in extra]]).astype(int)
        value = self._brightness(geoms)
        visible = (value >= rec.value_min) & (image_noise <= value / 3.0)
        points = [
            (self.colours[i], np.asarray(uv, float) + noise[i], i)
            for i, uv in enumerate(truth)
            if uv is not None and not missed[i]
        ]
        points += [(c, uv, len(truth) + k) for k, (c, uv, _) in enumerate(extra)]
        points = [p for p in points if visible[p[2]]]
        detections = []
        if points:
            p = np.array([q[1] for q in points])
            lens = self.lens
            theta = lens.radius_to_theta(np.hypot(p[:, 0] - lens.cx, p[:, 1] - lens.cy))
            areas = rec.expected_area_px(p)
            if image_noise > 0:
                # Noise on the blob's rim moves its centroid (drawn only when there is noise).
                sigma = 0.5 * image_noise / np.maximum(value[[q[2] for q in points]], 1.0)
                p = p + rng.normal(0.0, 1.0, p.shape) * (sigma * np.sqrt(areas / math.pi))[:, None]
            for (colour, _, _), uv, th, area in zip(points, p, theta, areas, strict=True):
                if th <= rec.valid_zone_rad:  # NaN (outside the image circle) fails too
                    detections.append(Candidate(colour, uv, float(area), float(area), 1.0))
        for r, a, c in zip(radius, angle, false_colour, strict=True):
            p = np.array([self.lens.cx + r * math.cos(a), self.lens.cy + r * math.sin(a)])
            detections.append(Candidate(int(c), p, 10.0, 10.0, 0.5))
        return detections, truth

    def capture(self, data: mujoco.MjData, conditions: FrameConditions = NO_FAULT) -> Capture:
        """The frame at the state in ``data``: the detections, and the beacons' true pixels."""
        detections, truth = self.detect(data, conditions)
        return Capture(Measurement(float(data.time), detections=detections), truth)

    def close(self) -> None:
        """Nothing to free."""


def make_sensor(
    name: str,
    world: Scenario,
    model: mujoco.MjModel,
    beacons: list[dict],
    perception: Perception,
    rng: np.random.Generator,
) -> RenderedSensor | AnalyticSensor:
    """The named sensor of the ``world``.

    The analytic sensor stands in for the recogniser, so it takes the recogniser's sizes and
    valid zone (and the map's colour order) from ``perception``; the rendered camera ignores it.
    """
    if name == "rendered":
        return RenderedSensor(world, model, beacons, rng)
    if name == "analytic":
        return AnalyticSensor(world, model, beacons, perception, rng)
    raise ValueError(f"unknown sensor {name!r}; expected one of {SENSORS}")
