"""The two sensors of the plant.

``rendered``: the MuJoCo fish-eye camera; its measurement is the image.
``analytic``: the ground-truth projection of the beacons (with MuJoCo ray casts for occlusion),
pixel noise, missed detections and false positives, and no rendering — for fast sweeps and RL;
its measurement is the detections.
Both return a :class:`Capture`: the :class:`Measurement` the vehicle gets, and the ground truth
kept apart. Perception runs on the on-board computer (:mod:`agvsim.onboard`), not in the sensor.

Each sensor sees the world as it is (``world``: the drawn lens, the light, the faults); the
perception stack is built from what the AGV believes (``nominal``: :mod:`agvsim.perception_setup`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np

from agvsim import constants as names
from agvsim.perception.frame_rows import DetectionRows
from agvsim.perception.recogniser import _GRID as AREA_GRID_PX
from agvsim.perception.recogniser import Candidate
from agvsim.perception_setup import face_height, recogniser_model
from agvsim.plant.camera import CV_FROM_MJ, Camera
from agvsim.plant.detector import TargetProjector, camera_pose
from agvsim.plant.faults import FrameConditions
from agvsim.plant.reality import image_formation_for
from agvsim.plant.sensor_kernels import Frames, SensorRows, capture_rows
from agvsim.records import Capture, InstalledBeacon, Measurement
from agvsim.scenario import BEACON_THICKNESS_M, Scenario, camera_lens

SENSORS = ("rendered", "analytic")
NO_FAULT = FrameConditions()


def with_full_render(scenario: Scenario) -> Scenario:
    """``scenario`` with ``camera.render: full``.

    For whatever shows the whole image (video, Rerun, image observations).
    """
    if scenario.camera.render == "full":
        return scenario
    camera = scenario.camera.model_copy(update={"render": "full"})
    return scenario.model_copy(update={"camera": camera})


class RenderedSensor:
    """The rendered fish-eye camera.

    ``camera.render: zone`` renders only the cone that perception reads (its valid zone plus the
    camera's margin, :func:`agvsim.plant.camera.zone_layout_args`); ``full`` the whole lens.

    Args:
        scenario, model, beacons: the world.
        rng: generator for the image effects.
    """

    name = "rendered"

    def __init__(
        self,
        scenario: Scenario,
        model: mujoco.MjModel,
        beacons: list[InstalledBeacon],
        rng: np.random.Generator,
    ) -> None:
        zone = None
        if scenario.camera.render == "zone":
            zone = math.radians(scenario.perception.valid_zone_deg)
        self.camera = Camera(
            model, beacons, scenario.camera, rng, zone_rad=zone, appearance=scenario.appearance
        )
        # The PAL camera's image formation (agvsim.plant.image_formation), or None.
        self.formation = image_formation_for(scenario, model, beacons)
        # The ground truth as the analytic sensor works it out (rays only where something can
        # occlude): the same pixels as the camera's beacon_ground_truth, in a tenth of the time.
        c = scenario.corridor
        box = ((0.0, -c.width_m / 2.0, 0.0), (c.length_m, c.width_m / 2.0, c.ceiling_height_m))
        self._projector = TargetProjector(model, camera_lens(scenario.camera), beacons, box)
        self._cam_id = model.camera(names.CAMERA).id

    def capture(self, data: mujoco.MjData, conditions: FrameConditions = NO_FAULT) -> Capture:
        """Captures a frame at the state in ``data``: the image, and the beacons' true pixels."""
        frame = self.camera.capture(data, conditions.extra_noise_std, truth=False)
        image = frame.image if self.formation is None else self.formation.apply(frame.image, data)
        rot, origin = camera_pose(data, self._cam_id)
        uv, imaged = self._projector.project(data, rot, origin)
        truth = [row if ok else None for row, ok in zip(uv.tolist(), imaged.tolist(), strict=True)]
        return Capture(Measurement(frame.t_s, image=image, box=frame.box), truth)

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

    The ground truth, for every beacon in view (scoring and the Rerun view use it), comes from
    :class:`agvsim.plant.detector.TargetProjector` (occlusion rays only where something can
    occlude); the noise and the candidates are worked out only for the beacons that can land in the
    valid zone. :func:`agvsim.plant.detector.reference_detect` is the straightforward version it
    matches.

    It stands in for the camera and the recogniser together, so it has a recogniser of its own
    (:func:`recogniser_model`: the scenario's settings on the true lens) for the value floor, the
    valid zone and the blobs' areas; it reads nothing of the on-board perception.

    Args:
        scenario: the world's scenario (its camera is the true one).
        model, beacons: the world.
        rng: generator for the noise, misses and false positives.
    """

    name = "analytic"

    def __init__(
        self,
        scenario: Scenario,
        model: mujoco.MjModel,
        beacons: list[InstalledBeacon],
        rng: np.random.Generator,
    ) -> None:
        self.config = scenario.perception.analytic
        self.model = model
        self.beacons = beacons
        self.lens = camera_lens(scenario.camera)
        plane_height = face_height(beacons) - scenario.camera.height_m
        self.recogniser = recogniser_model(scenario, plane_height)
        self.noise_std = scenario.camera.effects.noise_std
        self.exposure_gain = scenario.camera.effects.exposure_gain
        self.colours = [b.colour_index for b in beacons]
        self._cam_id = model.camera(names.CAMERA).id
        c = scenario.corridor
        box = ((0.0, -c.width_m / 2.0, 0.0), (c.length_m, c.width_m / 2.0, c.ceiling_height_m))
        self._projector = TargetProjector(model, self.lens, beacons, box)
        self._beacon_geoms = self._projector.geoms
        g = self._beacon_geoms
        # The beacons' colours, read every frame for the brightness key: one slice when their
        # geoms sit side by side (they do: agvsim.plant.world adds them in a row).
        contiguous = len(g) and (g == np.arange(g[0], g[0] + len(g))).all()
        self._beacon_rgba = slice(int(g[0]), int(g[0]) + len(g)) if contiguous else g
        self._light = model.light(names.FISHEYE_LIGHT).id
        d = model.light_dir[self._light]
        self._cos_incidence = abs(float(d[2])) / max(float(np.linalg.norm(d)), 1e-12)
        # Distractors that faults bring: (geom id, colour index).
        self._distractors = [
            (model.geom(names.fault(i, "distractor")).id, self.colours[f.beacon_id])
            for i, f in enumerate(scenario.faults)
            if f.kind == "colour_distractor"
        ]
        self._max_radius_px = self.lens.max_radius_px
        # The valid zone as a radius: θ(r) ≤ zone exactly when r ≤ r(zone) (r(θ) increases);
        # radii within a relative 1e-9 of it are settled by θ itself.
        zone = self.recogniser.valid_zone_rad
        lens = self.lens
        self._zone_rad = zone
        self._zone_px = (
            float(lens.theta_to_radius(zone)) if zone < lens.half_fov_rad else lens.max_radius_px
        )
        self._near_r2 = (self._zone_px * (1.0 + 1e-9)) ** 2 * (1.0 + 1e-9)
        # What the brightness reads, as views into the model (live: a fault or a draw writes
        # them in place); a fancy index would copy, so that one is read again each time.
        self._value_views = (
            model.light_ambient[self._light],
            model.light_diffuse[self._light],
            model.geom_rgba[self._beacon_rgba] if contiguous else None,
        )
        self._values_key = b""
        self._values = np.zeros(0)
        self._visible_key: tuple[bytes, float] | None = None
        self.rng = rng
        self._data_views: mujoco.MjData | None = None
        self._cam_xmat = self._cam_xpos = np.zeros(0)
        self._data: mujoco.MjData | None = None  # the frame's world, for project_with_rays
        self._current: Callable[[], mujoco.MjData] | None = None
        self._corridor = np.array(box, float).reshape(6)
        # The rare worlds projected in Python every frame, with occlusion rays (the kernel's
        # test covers the static geoms of a corridor that holds the camera and the beacons).
        projector = self._projector
        self._projected = bool(
            self._distractors
            or projector._moving.size
            or projector._always_ray
            or not projector._beacons_inside
            or any(f.kind == "beacon_missing" for f in scenario.faults)
        )
        # The light changes between frames only under a lighting fault (FaultInjector.frame);
        # the colours and the light otherwise only with a new draw of the world (reuse).
        self._light_live = any(
            f.kind in ("lighting_dim", "lighting_flicker") for f in scenario.faults
        )
        self._beacon_values()
        self.rows = SensorRows(1, len(beacons))
        self.row = 0
        self._idx = np.zeros(1, np.int64)
        self.move_to(self.rows, 0)

    def _brightness(self, geoms: np.ndarray) -> np.ndarray:
        """Grey level (0-255) of each geom's face under the ceiling light."""
        m = self.model
        light = m.light_ambient[self._light] + m.light_diffuse[self._light] * self._cos_incidence
        rgb = m.geom_rgba[geoms, :3] * light
        # np.minimum/maximum: np.clip's Python wrapper costs more than the clipping here.
        return 255.0 * np.minimum(np.maximum(rgb * self.exposure_gain, 0.0), 1.0).max(axis=1)

    def _distractors_in_force(self, data: mujoco.MjData) -> tuple[np.ndarray, list, list]:
        """(E, 3) face centres, geom ids and colours of the distractors in force."""
        xyz, geoms, colours = [], [], []
        for geom, colour in self._distractors:
            x, y, z = data.geom_xpos[geom].tolist()
            if z < 0.0:
                continue  # parked below the floor: not in force
            xyz.append((x, y, z - BEACON_THICKNESS_M / 2.0))
            geoms.append(geom)
            colours.append(colour)
        return np.array(xyz, float).reshape(-1, 3), geoms, colours

    def _beacon_values(self) -> np.ndarray:
        """:meth:`_brightness` of the beacons, again only when the light or a colour changes."""
        ambient, diffuse, rgba = self._value_views
        if rgba is None:
            rgba = self.model.geom_rgba[self._beacon_rgba]
        key = ambient.tobytes() + diffuse.tobytes() + rgba.tobytes()
        if key != self._values_key:
            self._values_key = key
            self._values = self._brightness(self._beacon_geoms)
        return self._values

    def reuse(self, rng: np.random.Generator) -> None:
        """Goes on in the next run of the same world, drawing from ``rng``.

        The world's light and colours may have been drawn again (randomisation).
        """
        self.rng = rng
        self._beacon_values()

    def move_to(self, rows: SensorRows, row: int) -> None:
        """Goes on as row ``row`` of ``rows`` (this sensor's constants written there): a batch's."""
        lens, rec, cfg = self.lens, self.recogniser, self.config
        numbers = (
            self._zone_rad,
            self._zone_px,
            self._near_r2,
            cfg.pixel_noise_std_px,
            cfg.miss_probability,
        )
        rows.set_row(
            row,
            self,
            lens,
            numbers,
            self._projector.points,
            self.colours,
            self._corridor,
            self._projector.static_boxes,
            rec._area_grid,
            rec._grid_origin,
            float(AREA_GRID_PX),
            self._projected,
        )
        self.rows, self.row = rows, row
        self._idx = np.array([row], np.int64)
        self._z, self._kept = rows.z[row], rows.kept[row]  # the draws' buffers (views)
        self._visible_key = None

    def prepare(
        self,
        cam_xmat: np.ndarray,
        cam_xpos: np.ndarray,
        data: mujoco.MjData,
        current: Callable[[], mujoco.MjData] | None,
        conditions: FrameConditions,
    ) -> None:
        """This sensor's part of a frame, in its row: draws, brightness, rays where needed.

        The draws from its generator, the brightness test and, where the world needs it
        (:mod:`agvsim.plant.sensor_kernels`), the projection with occlusion rays.

        Every random number is drawn every frame, in the same order and shapes, so that the
        streams do not depend on what is seen (the centroid noise of a noisy image excepted: one
        draw per point in view, :func:`agvsim.plant.sensor_kernels.capture_rows`).

        Args:
            cam_xmat: (9,) the camera's orientation (MuJoCo's ``cam_xmat``).
            cam_xpos: (3,) its position.
            data: the world (beacons, fault bodies, obstacles).
            current: the state now, for the occlusion rays (None: ``data`` is;
                :meth:`TargetProjector.project`).
            conditions: the frame's faults.
        """
        cfg, rng, rows, i = self.config, self.rng, self.rows, self.row
        # normal(0, σ, (n, 2)) as the generator draws it is 0 + σ z (the kernel's sum), and
        # random(n), each into the row's buffer: the same draws.
        rng.standard_normal(out=self._z)
        rng.random(out=self._kept)  # not missed: >= miss_probability (never NaN)
        rate = cfg.false_positives_per_frame
        n_false = int(rng.poisson(rate)) if rate else 0  # poisson(0) draws nothing: 0
        if n_false:  # an empty draw leaves the stream where it is
            radius = rng.random(n_false) * self._max_radius_px * 0.9
            angle = rng.random(n_false) * 2.0 * math.pi
            rows.set_false(i, radius, angle, rng.integers(0, 2, n_false))
        else:
            rows.n_false[i] = 0
        image_noise = math.hypot(self.noise_std, conditions.extra_noise_std)
        rows.noise[i] = image_noise
        value = self._beacon_values() if self._light_live else self._values
        self._data, self._current = data, current
        if not self._projected:
            key = (self._values_key, image_noise)
            if key != self._visible_key:
                self._visible_key = key
                n = len(value)
                rows.visible[i, :n] = (value >= self.recogniser.value_min) & (
                    image_noise <= value / 3.0
                )
                # σ of the centroid noise: float32, as the brightness is (the model's colours).
                rows.sigma[i, :n] = 0.5 * image_noise / np.maximum(value, 1.0)
            return
        rot, origin = cam_xmat.reshape(3, 3) @ CV_FROM_MJ, cam_xpos  # camera_pose's numbers
        n = len(self.beacons)
        colours: list[int] = []
        if self._distractors:
            xyz, geoms, colours = self._distractors_in_force(data)
            uv, imaged = self._projector.project(data, rot, origin, xyz, geoms, current)
            shown = np.flatnonzero(imaged[n:])
            keep = np.concatenate([np.arange(n), n + shown])
            uv, imaged = uv[keep], imaged[keep]
            colours = [colours[j] for j in shown.tolist()]
            if len(shown):
                value = np.concatenate([value, self._brightness(np.array(geoms)[shown])])
        else:
            uv, imaged = self._projector.project(data, rot, origin, current=current)
        visible = (value >= self.recogniser.value_min) & (image_noise <= value / 3.0)
        sigma = 0.5 * image_noise / np.maximum(value, 1.0)
        rows.visible[i, :n] = visible[:n]
        rows.sigma[i, :n] = sigma[:n]
        rows.set_targets(i, uv, imaged, colours, visible[n:], sigma[n:])

    def project_with_rays(self, rot: np.ndarray, origin: np.ndarray) -> None:
        """The frame's projection again, with the occlusion rays its lines of sight need.

        For a row whose line of sight the kernel found may be blocked (a panel by the wall):
        :meth:`TargetProjector.project` on the state :meth:`prepare` was given.
        """
        uv, imaged = self._projector.project(self._data, rot, origin, current=self._current)
        self.rows.set_targets(self.row, uv, imaged, [], uv[:0, 0], uv[:0, 0])

    @property
    def zone_radius_px(self) -> float:
        """The valid zone's radius in the image (px from the principal point)."""
        return self._zone_px

    def visible_beacons(self) -> np.ndarray:
        """(B,) bool: whether each beacon is bright enough to be detected, without faults."""
        value = self._beacon_values()
        return (value >= self.recogniser.value_min) & (self.noise_std <= value / 3.0)

    def detect(
        self, data: mujoco.MjData, conditions: FrameConditions = NO_FAULT
    ) -> tuple[list[Candidate], list[list[float] | None]]:
        """The beacon candidates at the state in ``data``, and the ground truth to score them.

        The N = 1 case of a batch's frame: :meth:`prepare`, then
        :func:`agvsim.plant.sensor_kernels.capture_rows` of this sensor's row.

        Returns:
            The candidates, in the order perception gets them (beacons by id, distractors, false
            positives), and per beacon id its ground-truth pixel ``[u, v]`` or None (not imaged).
        """
        frames = self.frames(data, conditions)
        return candidates_of(frames, 0), truth_of(frames, 0)

    def frames(self, data: mujoco.MjData, conditions: FrameConditions = NO_FAULT) -> Frames:
        """The frame at the state in ``data`` as the one row of a batch's :class:`Frames`.

        :meth:`prepare`, then :func:`agvsim.plant.sensor_kernels.capture_rows` of this
        sensor's row (what :meth:`detect` and a single run's tick take the frame from).
        """
        if data is not self._data_views:  # the camera's pose, as views into the state (live)
            self._data_views = data
            self._cam_xmat = data.cam_xmat[self._cam_id : self._cam_id + 1]
            self._cam_xpos = data.cam_xpos[self._cam_id : self._cam_id + 1]
        self.prepare(self._cam_xmat[0], self._cam_xpos[0], data, None, conditions)
        return capture_rows(self.rows, self._idx, self._cam_xmat, self._cam_xpos)

    def capture(self, data: mujoco.MjData, conditions: FrameConditions = NO_FAULT) -> Capture:
        """The frame at the state in ``data``: the detections, and the beacons' true pixels."""
        detections, truth = self.detect(data, conditions)
        return Capture(Measurement(float(data.time), detections=detections), truth)

    def close(self) -> None:
        """Nothing to free."""


def candidates_of(frames: Frames, m: int) -> list[Candidate]:
    """Row ``m``'s detections of ``frames`` as perception's candidates (uv: views, (2,))."""
    rows = DetectionRows(frames.offsets, frames.colour, frames.uv, frames.area)
    return rows.candidates(m)


def truth_of(frames: Frames, m: int) -> list[list[float] | None]:
    """Row ``m``'s ground truth: per beacon id its pixel ``[u, v]``, or None (not imaged)."""
    rows, imaged = frames.truth_uv[m].tolist(), frames.imaged[m].tolist()
    if all(imaged):
        return rows
    return [row if ok else None for row, ok in zip(rows, imaged, strict=True)]


def make_sensor(
    name: str,
    world: Scenario,
    model: mujoco.MjModel,
    beacons: list[InstalledBeacon],
    rng: np.random.Generator,
) -> RenderedSensor | AnalyticSensor:
    """The named sensor of the ``world``."""
    if name == "rendered":
        return RenderedSensor(world, model, beacons, rng)
    if name == "analytic":
        return AnalyticSensor(world, model, beacons, rng)
    raise ValueError(f"unknown sensor {name!r}; expected one of {SENSORS}")
