"""The landmark map and the camera's mounting on the AGV: world points to pixels and back.

Frames (docs/architecture.md#frames): world x along the corridor, y left, z up; body x forward,
y left. The camera frame (OpenCV style, z up out of the lens) has x along body +y and y along
body −x, so its xy axes are the body's turned by +90° about z: a proper rotation, with no
mirror, even though the image seen from below looks like a mirrored map.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from agvsim.control.path import wrap_angle
from agvsim.perception.lens import Lens

# Yaw of the camera frame's xy axes relative to the body's.
CAMERA_YAW_OFFSET_RAD = math.pi / 2.0


class SurveyedBeacon(Protocol):
    """A beacon as the survey gives it to the map (the simulator's installed beacons are these)."""

    @property
    def id(self) -> int:
        """The beacon's map id: its index along the path, from 0."""
        ...

    @property
    def group(self) -> int:
        """The index of its two-colour group (pair) along the path."""
        ...

    @property
    def colour_index(self) -> int:
        """Its colour's place in ``landmarks.colours`` (the recogniser's colour order)."""
        ...

    @property
    def world_xyz(self) -> Sequence[float]:
        """(x, y, z) of the centre of its lower (visible) face in the world frame, m."""
        ...


@dataclass(frozen=True)
class Beacon:
    """One ceiling beacon of the map.

    Attributes:
        id: index in the map.
        group: index of its two-colour group along the path.
        colour: 0 or 1, its colour class within the group (path order).
        xyz: (3,) float64 centre of its visible face in the world frame.
    """

    id: int
    group: int
    colour: int
    xyz: np.ndarray


@dataclass(frozen=True)
class LandmarkMap:
    """The beacons the AGV knows, grouped in two-colour pairs along the path.

    Attributes:
        beacons: all beacons, by id.
    """

    beacons: tuple[Beacon, ...]

    @classmethod
    def from_layout(cls, layout: Iterable[SurveyedBeacon]) -> LandmarkMap:
        """From a survey (e.g. :func:`agvsim.scenario.landmark_layout`)."""
        beacons = tuple(
            Beacon(
                id=b.id,
                group=b.group,
                colour=b.colour_index,
                xyz=np.asarray(b.world_xyz, dtype=np.float64),
            )
            for b in layout
        )
        return cls(beacons=beacons)

    @property
    def n_groups(self) -> int:
        """Number of groups."""
        return 1 + max(b.group for b in self.beacons) if self.beacons else 0

    def group(self, g: int) -> tuple[Beacon, ...]:
        """The beacons of group ``g`` in colour order."""
        return tuple(b for b in self.beacons if b.group == g)

    def xyz(self) -> np.ndarray:
        """(N, 3) float64 positions of all beacons."""
        return np.array([b.xyz for b in self.beacons]).reshape(-1, 3)


Rotation = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


def mount_tilt(roll_rad: float, pitch_rad: float) -> Rotation | None:
    """The level camera frame from the tilted one; None when both tilts are zero.

    The mount is tilted in the body frame by ``roll_rad`` about body x, then ``pitch_rad`` about
    body y.

    The tilt R = R_y(pitch) R_x(roll) turns the camera's axes in the body frame; the level
    camera's axes in the body frame are the columns of C (camera x = body +y, camera y = body −x,
    z up), so a point p in the tilted camera frame is T p = Cᵀ R C p in the level one.

    Returns:
        T as three rows.
    """
    if roll_rad == 0.0 and pitch_rad == 0.0:
        return None
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    r = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]]) @ np.array(
        [[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]]
    )
    c = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    t = c.T @ r @ c
    return tuple(tuple(float(v) for v in row) for row in t)  # type: ignore[return-value]


@dataclass(frozen=True)
class CameraMount:
    """Where the lens sits on the AGV.

    Attributes:
        lens: the (calibrated) lens model.
        height_m: lens centre above the floor.
        offset_xy_m: lens centre in the body frame (x forward, y left).
        tilt: the level camera frame from the camera's (:func:`mount_tilt`: a calibrated tilt of
            the optical axis), or None: the optical axis along body z (the nominal mount).
    """

    lens: Lens
    height_m: float
    offset_xy_m: tuple[float, float]
    tilt: Rotation | None = None

    def camera_pose(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World pose of the camera frame for an AGV pose.

        Args:
            pose: (3,) (x, y, yaw) of the body frame.

        Returns:
            rotation (3, 3) world_from_camera and origin (3,).
        """
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        ox, oy = self.offset_xy_m
        origin = np.array([x + c * ox - s * oy, y + s * ox + c * oy, self.height_m])
        # columns: camera x = body +y, camera y = body -x, camera z = up
        rot = np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 1.0]])
        if self.tilt is not None:
            rot = rot @ np.array(self.tilt)
        return rot, origin

    def level_pixels(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pixels a level camera at the lens would see where the tilted one sees ``uv``.

        Each pixel's ray turned into the level frame (T · unproject) and projected again, with
        the derivative d(level pixel)/d(pixel) by central differences (±0.01 px).

        Args:
            uv: (N, 2) pixels (u, v) of the camera as mounted (``tilt`` must not be None).

        Returns:
            (N, 2) level pixels and (N, 4) Jacobians (∂u'/∂u, ∂u'/∂v, ∂v'/∂u, ∂v'/∂v); NaN where
            a ray leaves the image circle.
        """
        eps = 0.01
        p = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        steps = np.array([[0.0, 0.0], [eps, 0.0], [-eps, 0.0], [0.0, eps], [0.0, -eps]])
        shifted = (p[None, :, :] + steps[:, None, :]).reshape(-1, 2)
        rays = self.lens.unproject(shifted) @ np.array(self.tilt).T
        level = self.lens.project(rays).reshape(5, len(p), 2)
        du = (level[1] - level[2]) / (2.0 * eps)
        dv = (level[3] - level[4]) / (2.0 * eps)
        return level[0], np.stack([du[:, 0], dv[:, 0], du[:, 1], dv[:, 1]], axis=1)

    def project(self, pose: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) to pixels (N, 2) and off-axis angles θ (N,) in radians."""
        rot, origin = self.camera_pose(pose)
        p = (np.asarray(points, dtype=np.float64).reshape(-1, 3) - origin) @ rot  # Rᵀ (x − o)
        theta = np.arctan2(np.hypot(p[:, 0], p[:, 1]), p[:, 2])
        return self.lens.project(p), theta

    def body_from_camera_xy(self, cam_xy: np.ndarray, cam_yaw: float) -> np.ndarray:
        """AGV body pose (x, y, yaw) from the camera's world position (2,) and camera-frame yaw."""
        yaw = cam_yaw - CAMERA_YAW_OFFSET_RAD
        c, s = math.cos(yaw), math.sin(yaw)
        ox, oy = self.offset_xy_m
        return np.array(
            [cam_xy[0] - (c * ox - s * oy), cam_xy[1] - (s * ox + c * oy), wrap_angle(yaw)]
        )
