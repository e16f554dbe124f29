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
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from agvsim import constants as names
from agvsim.perception.recogniser import Candidate
from agvsim.perception_setup import face_height, recogniser_model
from agvsim.plant.camera import CV_FROM_MJ, Camera
from agvsim.plant.detector import FALSE_POSITIVE_AREA_PX, TargetProjector, camera_pose
from agvsim.plant.faults import FrameConditions
from agvsim.plant.reality import image_formation_for
from agvsim.records import Capture, InstalledBeacon, Measurement
from agvsim.scenario import BEACON_THICKNESS_M, Scenario, camera_lens

if TYPE_CHECKING:
    from agvsim.plant.sim import Simulation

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
        self._visible = np.zeros(0, bool)
        self._visible_n: list[bool] = []
        self.rng = rng
        self._z = np.empty((len(beacons), 2))  # the draws of each frame
        self._u = np.empty(len(beacons))
        self._data: mujoco.MjData | None = None
        self._cam_xmat = self._cam_xpos = np.zeros(0)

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

    def _in_zone(self, r: float) -> bool:
        """Whether a detection ``r`` px from the principal point lies in the valid zone."""
        edge = self._zone_px
        if r < edge * (1.0 - 1e-9):
            return True
        if not r <= edge * (1.0 + 1e-9):
            return False  # NaN (outside the image circle) too
        return bool(self.lens.radius_to_theta(r) <= self._zone_rad)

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

    def _points_in_zone(
        self,
        rows: list[list[float]],
        imaged: list[bool],
        noise: list[list[float]],
        kept: list[float],
        extra: list[tuple],
        visible: np.ndarray,
        visible_n: list[bool],
    ) -> tuple[list[tuple[int, list[float], int]], list[bool]]:
        """The points detected in the valid zone, and per beacon whether it is seen.

        Points: the beacons imaged, not missed (``kept``: the miss draws) and bright enough
        (``visible_n``; ``visible``: the beacons' then the distractors'): ``seen``, moved by their
        pixel noise (``noise``: its standard normal draws, 0 + σ z as ``normal`` makes them), then
        the distractors; (colour, [u, v], index), index n + j for distractor j. Only points that
        can land in the zone go on to the zone test: r² within the zone's, with a margin. Plain
        floats: the same element-wise sums as on the arrays.
        """
        n, (cx, cy) = len(rows), (self.lens.cx, self.lens.cy)
        miss, near_r2, colours = self.config.miss_probability, self._near_r2, self.colours
        seen = [False] * n
        points = []
        sd = self.config.pixel_noise_std_px
        for i, ((u, v), (zu, zv)) in enumerate(zip(rows, noise, strict=True)):
            if imaged[i] and kept[i] >= miss and visible_n[i]:
                seen[i] = True
                u += 0.0 + sd * zu
                v += 0.0 + sd * zv
                x, y = u - cx, v - cy
                if x * x + y * y <= near_r2:
                    points.append((colours[i], [u, v], i))
        if extra:
            points += [
                (c, p.tolist(), n + j) for j, (c, p, _) in enumerate(extra) if visible[n + j]
            ]
        # _in_zone, its first test inline (most points are well inside)
        in_zone, within = self._in_zone, self._zone_px * (1.0 - 1e-9)
        inside = []
        for q in points:
            r = math.hypot(q[1][0] - cx, q[1][1] - cy)
            if r < within or in_zone(r):
                inside.append(q)
        return inside, seen

    def _beacon_candidates(
        self,
        inside: list[tuple[int, list[float], int]],
        seen: list[bool],
        visible: np.ndarray,
        value: np.ndarray,
        image_noise: float,
    ) -> list[Candidate]:
        """The candidates of the points in the zone (:meth:`_points_in_zone`).

        Noise on the blob's rim moves its centroid (drawn only when there is noise), one draw
        per point in view: the beacons seen by id, then the visible distractors. Plain floats
        past σ: the same products and sums as on the arrays (sqrt is exact either way).
        """
        n = len(seen)
        n_points = k0 = 0
        if image_noise > 0:
            k0 = seen.count(True)
            visible_extra = visible[n:].tolist()
            n_points = k0 + visible_extra.count(True)
        if not inside:
            if n_points:
                self.rng.normal(0.0, 1.0, (n_points, 2))  # the draw the points in view take
            return []
        area_at = self.recogniser.expected_area_at
        area_rows = [area_at(u, v) for _, (u, v), _ in inside]
        if not n_points:
            return [
                Candidate(colour, np.array(uv), area, area)
                for (colour, uv, _), area in zip(inside, area_rows, strict=True)
            ]
        rim = self.rng.normal(0.0, 1.0, (n_points, 2)).tolist()
        # σ as an array: the brightness is float32 (the model's colours), and so is σ.
        sigma = 0.5 * image_noise / np.maximum(value[[q[2] for q in inside]], 1.0)
        detections = []
        for (colour, (u, v), i), area, s in zip(inside, area_rows, sigma.tolist(), strict=True):
            w = seen[:i].count(True) if i < n else k0 + visible_extra[: i - n].count(True)
            f = s * math.sqrt(area / math.pi)
            ru, rv = rim[w]
            detections.append(Candidate(colour, np.array([u + ru * f, v + rv * f]), area, area))
        return detections

    def detect(
        self, data: mujoco.MjData, conditions: FrameConditions = NO_FAULT
    ) -> tuple[list[Candidate], list[list[float] | None]]:
        """The beacon candidates at the state in ``data``, and the ground truth to score them.

        Every random number is drawn every frame, in the same order and shapes, so that the
        streams do not depend on what is seen (the centroid noise of a noisy image excepted: one
        draw per beacon in view).

        Returns:
            The candidates, in the order perception gets them (beacons by id, distractors, false
            positives), and per beacon id its ground-truth pixel ``[u, v]`` or None (not imaged).
        """
        if data is not self._data:  # the camera's pose, as views into the state (live)
            self._data = data
            self._cam_xmat = data.cam_xmat[self._cam_id].reshape(3, 3)
            self._cam_xpos = data.cam_xpos[self._cam_id]
        return self._detect(self._cam_xmat, self._cam_xpos, data, None, conditions)

    def _detect(
        self,
        cam_xmat: np.ndarray,
        cam_xpos: np.ndarray,
        data: mujoco.MjData,
        current: Callable[[], mujoco.MjData] | None,
        conditions: FrameConditions,
    ) -> tuple[list[Candidate], list[list[float] | None]]:
        """:meth:`detect` with the camera at ``cam_xmat`` ((3, 3), MuJoCo's frame), ``cam_xpos``.

        ``data`` gives the world (beacons, fault bodies, obstacles), ``current`` the state now
        for the occlusion rays (None: ``data`` is; :meth:`TargetProjector.project`).
        """
        cfg, rng, rec, lens = self.config, self.rng, self.recogniser, self.lens
        rot, origin = cam_xmat @ CV_FROM_MJ, cam_xpos  # camera_pose's numbers
        n = len(self.beacons)
        extra = []
        if self._distractors:
            xyz, geoms, colours = self._distractors_in_force(data)
            uv, imaged = self._projector.project(data, rot, origin, xyz, geoms, current)
            extra = [
                (c, uv[n + j], g)
                for j, (c, g) in enumerate(zip(colours, geoms, strict=True))
                if imaged[n + j]
            ]
            uv, imaged = uv[:n], imaged[:n]
        else:
            uv, imaged = self._projector.project(data, rot, origin, current=current)
        rows, imaged_rows = uv.tolist(), imaged.tolist()
        if all(imaged_rows):
            truth: list[list[float] | None] = list(rows)
        else:
            truth = [row if ok else None for row, ok in zip(rows, imaged_rows, strict=True)]
        # normal(0, σ, (n, 2)) as the generator draws it, 0 + σ z (on plain floats, for the
        # beacons that need it), and random(n), each into its buffer: the same draws.
        noise = rng.standard_normal(out=self._z).tolist()
        kept = rng.random(out=self._u).tolist()  # not missed: >= miss_probability (never NaN)
        rate = cfg.false_positives_per_frame
        n_false = int(rng.poisson(rate)) if rate else 0  # poisson(0) draws nothing: 0
        false_positives = []
        if n_false:  # an empty draw leaves the stream where it is
            radius = rng.random(n_false) * self._max_radius_px * 0.9
            angle = rng.random(n_false) * 2.0 * math.pi
            false_colour = rng.integers(0, 2, n_false)
            false_positives = list(
                zip(radius.tolist(), angle.tolist(), false_colour.tolist(), strict=True)
            )
        image_noise = math.hypot(self.noise_std, conditions.extra_noise_std)
        value = self._beacon_values()
        if extra:
            value = np.concatenate([value, self._brightness(np.array([g for *_, g in extra]))])
        if extra or (self._values_key, image_noise) != self._visible_key:
            visible = (value >= rec.value_min) & (image_noise <= value / 3.0)
            self._visible_key = (self._values_key, image_noise) if not extra else None
            self._visible = visible
            self._visible_n = visible[:n].tolist()
        visible, visible_n = self._visible, self._visible_n
        inside, seen = self._points_in_zone(
            rows, imaged_rows, noise, kept, extra, visible, visible_n
        )
        detections = self._beacon_candidates(inside, seen, visible, value, image_noise)
        cx, cy = lens.cx, lens.cy
        for r, a, c in false_positives:
            p = np.array([cx + r * math.cos(a), cy + r * math.sin(a)])
            detections.append(Candidate(c, p, FALSE_POSITIVE_AREA_PX, FALSE_POSITIVE_AREA_PX))
        return detections, truth

    @property
    def zone_radius_px(self) -> float:
        """The valid zone's radius in the image (px from the principal point)."""
        return self._zone_px

    def visible_beacons(self) -> np.ndarray:
        """(B,) bool: whether each beacon is bright enough to be detected, without faults."""
        value = self._beacon_values()
        return (value >= self.recogniser.value_min) & (self.noise_std <= value / 3.0)

    def capture(self, data: mujoco.MjData, conditions: FrameConditions = NO_FAULT) -> Capture:
        """The frame at the state in ``data``: the detections, and the beacons' true pixels."""
        detections, truth = self.detect(data, conditions)
        return Capture(Measurement(float(data.time), detections=detections), truth)

    def capture_at(
        self,
        sim: Simulation,
        cam_xmat: np.ndarray,
        cam_xpos: np.ndarray,
        conditions: FrameConditions = NO_FAULT,
    ) -> Capture:
        """:meth:`capture` of ``sim``'s state, with its camera's pose given (an env of a batch).

        The pose, (9,) ``cam_xmat`` and (3,) ``cam_xpos``, is the row of
        :meth:`agvsim.plant.physics.PhysicsBatch.camera_poses` (MuJoCo's, bit for bit), so the
        env's MjData is fetched from the batch only when an occlusion ray is cast: the same
        detections and draws as :meth:`capture` on the fetched state.
        """
        data, rot = sim.held_data, cam_xmat.reshape(3, 3)
        detections, truth = self._detect(rot, cam_xpos, data, lambda: sim.data, conditions)
        return Capture(Measurement(sim.time_s, detections=detections), truth)

    def close(self) -> None:
        """Nothing to free."""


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
