"""Ground-truth pixels of ceiling targets, with occlusion rays only where something can occlude.

:class:`TargetProjector` gives the same answer as
:func:`agvsim.plant.ground_truth.beacon_ground_truth` (the reference: one MuJoCo ray per beacon) at
a fraction of its cost. Geom ids are resolved once; the beacons (and a fault's distractor discs) are
projected in one call; and a ray is cast only for a target whose line of sight can meet some geom:

- The corridor is a box (walls, ceiling and floor bound it exactly, :mod:`agvsim.plant.world`). A
  segment between two points inside an open box stays inside it, so a geom that does not enter
  the box's interior (the walls, the ceiling, the floor) cannot block a target from a camera
  inside it. The camera's position is checked every frame.
- The corridor is not convex for everything else: the interference panels stand up to 8 cm
  proud of the walls and up to the ceiling, and hide a beacon mounted above that strip
  (tests/test_detector.py has one). So every other geom is a candidate occluder: boxed once
  where static, again whenever one moves (obstacles, fault bodies; parked ones drop out below
  the floor), tried first against the box holding the camera and all targets, then exactly
  against each line of sight (a slab test).
- Lines of sight stop short of their targets by a hair, since the reference counts anything met
  within 1e-6 of the target's distance as visible: the ceiling discs at the targets' height are
  no occluders.

The rays still needed (an occluder fault's panel under a beacon, an obstacle hanging between
camera and ceiling) go out in one ``mj_multiRay``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from agvsim import constants as names
from agvsim.perception.backend import lens_array
from agvsim.perception.lens import Lens
from agvsim.perception.recogniser import Candidate
from agvsim.plant.camera import CV_FROM_MJ, world_from_camera
from agvsim.plant.ground_truth import beacon_ground_truth, target_pixels
from agvsim.plant.sensor_kernels import (
    FALSE_POSITIVE_AREA_PX,
    project_points,
    rays_needed,
)
from agvsim.records import InstalledBeacon
from agvsim.scenario import BEACON_THICKNESS_M

# Rays see the world's groups only (not the robot's own 2 and 3), as in beacon_ground_truth.
WORLD_GROUPS = np.array([1, 1, 0, 0, 1, 1], np.uint8)
# Slack on the box tests (m): boxes that only touch count as meeting.
_BOX_TOL = 1e-9
# A beacon displaced this far from where the map has it is taken away (a fault).
_REMOVED_DZ_M = 0.5


def _world_boxes(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray) -> np.ndarray:
    """(G, 2, 3) world-frame axis-aligned bounds (low, high) of the geoms at the state in data."""
    aabb = model.geom_aabb[geoms]  # local centre (3) and half sizes (3)
    rot = data.geom_xmat[geoms].reshape(-1, 3, 3)
    centre = data.geom_xpos[geoms] + np.einsum("gij,gj->gi", rot, aabb[:, :3])
    half = np.einsum("gij,gj->gi", np.abs(rot), aabb[:, 3:])
    return np.stack([centre - half, centre + half], axis=1)


class TargetProjector:
    """Projects the beacons (and any extra targets) and decides which are hidden.

    Args:
        model: the compiled world.
        lens: the true lens.
        beacons: the world's beacons (``id`` and ``world_xyz``).
        corridor_box: ((x0, y0, z0), (x1, y1, z1)), the box the walls, floor and ceiling bound.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        lens: Lens,
        beacons: list[InstalledBeacon],
        corridor_box: tuple[tuple[float, float, float], tuple[float, float, float]],
    ) -> None:
        self.model = model
        self.lens = lens
        self.points = np.array([b.world_xyz for b in beacons], float).reshape(-1, 3)
        self.geoms = np.array([b.geom for b in beacons], np.int32)
        self._agv = model.body(names.AGV_BODY).id
        self._box_lo = np.asarray(corridor_box[0], float)
        self._box_hi = np.asarray(corridor_box[1], float)
        self._beacons_inside = self.inside(self.points).all()
        # The geoms a ray can meet: world groups, not the AGV's own body.
        group = model.geom_group
        seen = (group < 6) & (WORLD_GROUPS[np.minimum(group, 5)] == 1)
        seen &= model.geom_bodyid != self._agv
        candidates = np.flatnonzero(seen)
        body = model.geom_bodyid[candidates]
        moving = (model.body_weldid[body] != 0) | (model.body_mocapid[body] >= 0)
        self._moving = candidates[moving].astype(np.int32)
        static = candidates[~moving]
        # Static geoms, boxed once (at the model's own poses: static geoms never move).
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        boxes = _world_boxes(model, data, static)
        planes = model.geom_type[static] == mujoco.mjtGeom.mjGEOM_PLANE
        keep = []
        for g, box, plane in zip(static, boxes, planes, strict=True):
            if plane:
                keep.append(not self._plane_outside(data, g))
            else:
                keep.append(self._meets_interior(box))
        keep = np.array(keep, bool)
        # Static geoms boxed as infinite (a plane that enters the box): every target needs a ray.
        self._always_ray = bool((planes & keep).any())
        self._top = float(self.points[:, 2].max()) if len(self.points) else -np.inf
        # Nor can a geom block the beacons that starts above all of them (the beacons themselves:
        # a ray meets a disc at its target's height at distance 1; the lens is at least 0.1 m
        # below them, so 1e-9 m is within the reference's 1e-6 of the distance).
        keep &= boxes[:, 0, 2] <= self._top - _BOX_TOL
        self.static_boxes = boxes[keep].reshape(-1, 6)  # low, high
        self._static_rows = self.static_boxes
        self._all_rows = self.static_boxes
        self._moving_key = b""
        self._box = (*self._box_lo.tolist(), *self._box_hi.tolist())
        self.lens_row = lens_array(lens)
        self._points_z = self.points[:, 2].copy()
        g = self.geoms
        # The beacons' heights, read every frame to find one a fault took away: one slice when
        # their geoms sit side by side (they do: agvsim.plant.world adds them in a row).
        contiguous = len(g) and (g == np.arange(g[0], g[0] + len(g))).all()
        self._geom_rows = slice(int(g[0]), int(g[0]) + len(g)) if contiguous else g
        self._heights_key = b""
        self._data: mujoco.MjData | None = None
        self._heights_view: np.ndarray | None = None
        self._present = np.ones(len(g), bool)
        self._all_present = True
        self._targets_lo = self.points.min(axis=0, initial=np.inf)
        self._targets_hi = self.points.max(axis=0, initial=-np.inf)
        self._geomid = np.zeros(max(len(beacons), 1), np.int32)
        self._dist = np.zeros(max(len(beacons), 1))

    # --- geometry -------------------------------------------------------------------------------

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Whether each point ((N, 3)) lies in the open interior of the corridor box."""
        p = np.atleast_2d(points)
        lo, hi = self._box_lo + _BOX_TOL, self._box_hi - _BOX_TOL
        return ((p > lo) & (p < hi)).all(axis=1)

    def _point_inside(self, x: float, y: float, z: float) -> bool:
        x0, y0, z0, x1, y1, z1 = self._box
        t = _BOX_TOL
        return x0 + t < x < x1 - t and y0 + t < y < y1 - t and z0 + t < z < z1 - t

    def _meets_interior(self, box: np.ndarray) -> bool:
        return bool(((box[0] < self._box_hi - _BOX_TOL) & (box[1] > self._box_lo + _BOX_TOL)).all())

    def _plane_outside(self, data: mujoco.MjData, g: int) -> bool:
        """Whether the plane's solid side (behind its normal) leaves the box's interior alone."""
        normal = data.geom_xmat[g].reshape(3, 3)[:, 2]
        lo, hi = self._box_lo, self._box_hi
        corners = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
        depth = (corners - data.geom_xpos[g]) @ normal
        return bool(depth.min() >= -_BOX_TOL)

    def occlusion_boxes(self, data: mujoco.MjData) -> np.ndarray:
        """(G, 6) boxes (low, high) of the geoms that may block a line of sight in ``data``.

        The static ones, boxed once; the moving ones (obstacles, fault bodies; parked ones drop
        out below the floor) boxed again only when one has moved.
        """
        if not self._moving.size:
            return self._static_rows
        key = data.geom_xpos[self._moving].tobytes() + data.geom_xmat[self._moving].tobytes()
        if key != self._moving_key:
            self._moving_key = key
            moving = _world_boxes(self.model, data, self._moving).reshape(-1, 6)
            self._all_rows = np.concatenate([self._static_rows, moving])
        return self._all_rows

    # --- projection -----------------------------------------------------------------------------

    def rays_needed(
        self,
        data: mujoco.MjData,
        origin: np.ndarray,
        points: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        inside: bool,
    ) -> np.ndarray:
        """(N,) bool: the targets at ``points`` whose line of sight some geom may block.

        Args:
            data: the state.
            origin: (3,) the lens centre in the world.
            points: (N, 3) the targets in the world.
            lo: (3,) the lower corner of a box holding all of ``points``.
            hi: (3,) its upper corner.
            inside: whether all of ``points`` lie inside the corridor box.
        """
        ray = self._rays(data, origin, points, lo, hi, inside)
        return np.zeros(len(points), bool) if ray is None else ray

    def _rays(
        self,
        data: mujoco.MjData,
        origin: np.ndarray,
        points: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        inside: bool,
    ) -> np.ndarray | None:
        """:meth:`rays_needed`, or None where no target needs a ray (the usual frame)."""
        if self._always_ray or not inside or not self._point_inside(*origin.tolist()):
            return np.ones(len(points), bool)
        boxes = self.occlusion_boxes(data)
        out = np.zeros(len(points), bool)
        if not rays_needed(origin, points, lo, hi, boxes, len(boxes), out):
            return None
        return out

    def hidden(
        self, data: mujoco.MjData, origin: np.ndarray, points: np.ndarray, geoms: np.ndarray
    ) -> np.ndarray:
        """(K,) bool: whether a ray from ``origin`` meets another geom before each target.

        The reference's rule: visible when the ray meets nothing, the target's own geom, or
        anything at (or past) the target's distance less 1e-6.
        """
        k = len(points)
        if len(self._geomid) < k:
            self._geomid = np.zeros(k, np.int32)
            self._dist = np.zeros(k)
        vec = np.ascontiguousarray(points - origin).reshape(-1)
        geomid, dist = self._geomid[:k], self._dist[:k]
        mujoco.mj_multiRay(
            self.model,
            data,
            origin,
            vec,
            WORLD_GROUPS,
            1,
            self._agv,
            geomid,
            dist,
            None,
            k,
            mujoco.mjMAXVAL,
        )
        # mj_multiRay scales by |vec| as mj_ray does: the target's face is met at distance 1.
        return (dist >= 0) & (geomid != geoms) & (dist < 1.0 - 1e-6)

    def project(
        self,
        data: mujoco.MjData,
        rot: np.ndarray,
        origin: np.ndarray,
        extra: np.ndarray | None = None,
        extra_geoms: np.ndarray | None = None,
        current: Callable[[], mujoco.MjData] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pixels of the beacons (and of extra targets) and which of them are imaged.

        Args:
            data: the state (beacon geoms taken away by a fault count as not imaged); only its
                world is read (the beacons, the obstacles, the fault bodies), not the AGV's.
            rot: (3, 3) rotation of the camera frame (OpenCV style) in the world.
            origin: (3,) lens centre in the world.
            extra: (E, 3) more targets after the beacons (the faces of a fault's distractors).
            extra_geoms: (E,) their geoms.
            current: the state with the AGV's geoms where they are now, for the occlusion rays
                (None: ``data`` is; an env of a physics batch fetches it only when a ray is cast).

        Returns:
            (N + E, 2) float64 pixels (NaN outside the field of view) and (N + E,) bool, imaged.
        """
        pts, geoms, n = self.points, self.geoms, len(self.points)
        lo, hi, inside = self._targets_lo, self._targets_hi, self._beacons_inside
        if extra is not None and len(extra):
            pts = np.concatenate([pts, extra])
            geoms = np.concatenate([geoms, np.asarray(extra_geoms, np.int32)])
            lo, hi = np.minimum(lo, extra.min(axis=0)), np.maximum(hi, extra.max(axis=0))
            # Above the beacons, geoms left out of the static boxes could block them: rays then.
            inside = inside and bool(self.inside(extra).all()) and extra[:, 2].max() <= self._top
        b = (pts - origin) @ rot  # rows: R^T (p - t)
        uv = np.empty((len(pts), 2))
        ok = np.empty(len(pts), bool)  # not NaN
        project_points(b, self.lens_row, uv, ok)
        # A beacon is taken away (a fault) by moving its geom: worked out again when one moves.
        if data is not self._data:  # the beacons' heights as a view into the state (live)
            self._data = data
            rows = self._geom_rows
            self._heights_view = data.geom_xpos[rows, 2] if isinstance(rows, slice) else None
        heights = self._heights_view
        if heights is None:
            heights = data.geom_xpos[self._geom_rows, 2]
        key = heights.tobytes()
        if key != self._heights_key:
            self._heights_key = key
            self._present = np.abs(heights - self._points_z) <= _REMOVED_DZ_M
            self._all_present = bool(self._present.all())
        if not self._all_present:
            ok[:n] &= self._present
        ray = self._rays(data, origin, pts, lo, hi, inside)
        if ray is not None and ray.any():
            ray &= ok
            idx = np.flatnonzero(ray)
            if len(idx):
                now = data if current is None else current()
                ok[idx[self.hidden(now, origin, pts[idx], geoms[idx])]] = False
        return uv, ok


def camera_pose(data: mujoco.MjData, cam_id: int) -> tuple[np.ndarray, np.ndarray]:
    """(3, 3) rotation and (3,) position of the camera's OpenCV-style frame in the world.

    The same numbers as :func:`agvsim.plant.camera.world_from_camera`, without the 4×4.
    """
    return data.cam_xmat[cam_id].reshape(3, 3) @ CV_FROM_MJ, data.cam_xpos[cam_id]


def reference_detect(
    sensor: Any, data: mujoco.MjData, conditions: Any, rng: np.random.Generator
) -> tuple[list[Candidate], list[list[float] | None]]:
    """The straightforward detector, which the fast one must match (for tests and benchmarks).

    What :meth:`agvsim.plant.sensing.AnalyticSensor.detect` did first: every beacon projected, a ray
    per beacon (:func:`agvsim.plant.ground_truth.beacon_ground_truth`), the noise and the valid zone
    worked out for every beacon in view.

    Args:
        sensor: an :class:`agvsim.plant.sensing.AnalyticSensor` (its settings and world).
        data: the state.
        conditions: the frame's :class:`agvsim.plant.faults.FrameConditions`.
        rng: the generator to draw from in place of the sensor's own.
    """
    cfg, rec, lens, model = sensor.config, sensor.recogniser, sensor.lens, sensor.model
    pose = world_from_camera(data, sensor._cam_id)
    truth = beacon_ground_truth(model, data, lens, pose, sensor.beacons)
    extra = []
    for geom, colour in sensor._distractors:
        xyz = data.geom_xpos[geom].copy()
        if xyz[2] < 0.0:
            continue
        xyz[2] -= BEACON_THICKNESS_M / 2.0
        uv = target_pixels(model, data, lens, pose, xyz[None], [geom])[0]
        if uv is not None:
            extra.append((colour, np.array(uv), geom))
    noise = rng.normal(0.0, cfg.pixel_noise_std_px, (len(truth), 2))
    missed = rng.random(len(truth)) < cfg.miss_probability
    n_false = int(rng.poisson(cfg.false_positives_per_frame))
    radius = rng.random(n_false) * lens.max_radius_px * 0.9
    angle = rng.random(n_false) * 2.0 * math.pi
    false_colour = rng.integers(0, 2, n_false)
    image_noise = math.hypot(sensor.noise_std, conditions.extra_noise_std)
    geoms = np.concatenate([sensor._beacon_geoms, [g for _, _, g in extra]]).astype(int)
    value = sensor._brightness(geoms)
    visible = (value >= rec.value_min) & (image_noise <= value / 3.0)
    points = [
        (sensor.colours[i], np.asarray(uv, float) + noise[i], i)
        for i, uv in enumerate(truth)
        if uv is not None and not missed[i]
    ]
    points += [(c, uv, len(truth) + k) for k, (c, uv, _) in enumerate(extra)]
    points = [p for p in points if visible[p[2]]]
    detections = []
    if points:
        p = np.array([q[1] for q in points])
        theta = lens.radius_to_theta(np.hypot(p[:, 0] - lens.cx, p[:, 1] - lens.cy))
        areas = rec.expected_area_px(p)
        if image_noise > 0:
            sigma = 0.5 * image_noise / np.maximum(value[[q[2] for q in points]], 1.0)
            p = p + rng.normal(0.0, 1.0, p.shape) * (sigma * np.sqrt(areas / math.pi))[:, None]
        for (colour, _, _), uv, th, area in zip(points, p, theta, areas, strict=True):
            if th <= rec.valid_zone_rad:
                detections.append(Candidate(colour, uv, float(area), float(area)))
    for r, a, c in zip(radius, angle, false_colour, strict=True):
        p = np.array([lens.cx + r * math.cos(a), lens.cy + r * math.sin(a)])
        detections.append(Candidate(int(c), p, FALSE_POSITIVE_AREA_PX, FALSE_POSITIVE_AREA_PX))
    return detections, truth
