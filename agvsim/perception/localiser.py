"""Localisation from tracked beacons (paper §5.1, eq. 6).

Eq. 6 gives the camera's world position (x0, y0) and the angle θ between the world and camera
frames from two beacons with world coordinates (x1, y1), (x2, y2) and rectified camera coordinates
(x1″, y1″), (x2″, y2″) at scale k (metres per rectified pixel):

    θ  = atan((y2 − y1)/(x2 − x1)) − atan((y2″ − y1″)/(x2″ − x1″))
    x0 = x1 − k x1″ cos θ + k y1″ sin θ
    y0 = y1 − k x1″ sin θ − k y1″ cos θ

i.e. p0 = p1 − R(θ) k p1″. The paper's matrix [[−cos θ, sin θ], [−sin θ, −cos θ]] is R(θ + π).
We take k·(x″, y″) to be the beacon's position (X, Y) on the ceiling plane in the camera frame
(:func:`agvsim.perception.rectify.pixels_to_plane`), use atan2 for the full circle, and convert
the camera pose to the body pose with the known mounting (:class:`CameraMount`): the camera's xy
axes are the body's turned by +90°, a proper rotation, so no mirror enters.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agvsim.control.path import wrap_angle
from agvsim.perception.backend import (
    eq6,
    kabsch,
    lens_array,
    level_plane_points,
    locate,
    mount_config,
    plane_points,
)
from agvsim.perception.geometry import CameraMount
from agvsim.perception.lens import Lens
from agvsim.perception.pose_filter import PoseEstimate

# A 2-D point: two floats, or a (2,) array.
_Point2 = Sequence[float] | np.ndarray


def eq6_two_beacons(
    world1: _Point2, world2: _Point2, cam1: _Point2, cam2: _Point2
) -> tuple[float, float, float]:
    """The paper's eq. 6, as written (:func:`agvsim.perception.backend.eq6`).

    Args:
        world1: (2,) world (x, y) of beacon 1.
        world2: (2,) world (x, y) of beacon 2.
        cam1: (2,) beacon 1's camera-frame plane coordinates k·(x″, y″), metres.
        cam2: (2,) beacon 2's.

    Returns:
        (x0, y0, θ): camera position in the world and the world-to-camera angle.
    """
    (x1, y1), (x2, y2) = world1, world2
    (u1, v1), (u2, v2) = cam1, cam2
    return eq6(
        float(x1), float(y1), float(x2), float(y2), float(u1), float(v1), float(u2), float(v2)
    )


def rigid_fit(world: np.ndarray, cam: np.ndarray) -> tuple[float, float, float]:
    """Least-squares 2-D rigid transform world ≈ R(θ) cam + t (Kabsch, no scale).

    Args:
        world: (N, 2) world (x, y), N ≥ 2.
        cam: (N, 2) camera-frame plane coordinates.

    Returns:
        (tx, ty, θ).
    """
    w = np.ascontiguousarray(world, dtype=np.float64).reshape(-1, 2)
    c = np.ascontiguousarray(cam, dtype=np.float64).reshape(-1, 2)
    tx, ty, theta, _, _ = kabsch(w, c)
    return tx, ty, wrap_angle(theta)


def plane_with_jacobian(
    lens: Lens, uv: np.ndarray, heights_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels onto their ceiling planes, with d(plane)/d(pixel).

    The plane point is :func:`agvsim.perception.rectify.pixels_to_plane`'s. A pixel at
    (du, dv) from the principal point, radius r, sees its plane at (X, Y) = g(r)·(du, dv) with
    g = h·tan θ(r)/r, so ∂(X, Y)/∂(u, v) = g·I + (g′/r)·(du, dv)ᵀ(du, dv), where
    g′ = h·(r θ′ sec²θ − tan θ)/r² and θ′ = 1/(dr/dθ) from the lens
    (:func:`agvsim.perception.backend.plane_points`).

    Args:
        lens: the lens model.
        uv: (N, 2) pixels.
        heights_m: (N,) height of each point's plane above the lens centre, or one for all.

    Returns:
        (N, 2) plane coordinates (metres, camera frame) and (N, 2, 2) their Jacobian,
        ``jac[k, a, b] = ∂plane_a / ∂pixel_b``; NaN rows where the ray misses the plane (θ ≥ 90°)
        or the pixel is outside the image circle.
    """
    uv = np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 2)
    heights = np.broadcast_to(np.asarray(heights_m, dtype=np.float64), (len(uv),)).copy()
    plane, jac = plane_points(lens_array(lens), uv, heights)
    return plane, jac.reshape(-1, 2, 2)


class Localiser:
    """Pose of the AGV from beacons measured in the fish-eye image.

    Two beacons use eq. 6 as written; more use the least-squares rigid fit. The covariance
    propagates an isotropic pixel noise through the whole computation to first order,
    J Σ Jᵀ with J = ∂pose/∂pixel, analytic: the lens' pixel-to-plane Jacobian times the
    derivative of eq. 6 or of the rigid fit at the solution
    (:func:`agvsim.perception.backend.locate`).

    Args:
        mount: the camera's mounting (its lens is the calibrated one).
        pixel_std_px: assumed standard deviation of a beacon's measured pixel position.
    """

    def __init__(self, mount: CameraMount, pixel_std_px: float = 0.5) -> None:
        self.mount = mount
        self.pixel_std_px = pixel_std_px
        self._lens = lens_array(mount.lens)
        self._cfg = mount_config(mount, pixel_std_px)

    def plane(self, world_xyz: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The beacons' plane coordinates and d(plane)/d(pixel) (:func:`plane_with_jacobian`).

        Args:
            world_xyz: (N, 3) map positions of the measured beacons (their heights matter).
            uv: (N, 2) their measured pixels.

        Returns:
            (N, 2) plane coordinates and (N, 2, 2) their Jacobian (a tilted mount's chained).
        """
        world = np.ascontiguousarray(world_xyz, dtype=np.float64).reshape(-1, 3)
        uv = np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 2)
        heights = world[:, 2] - self.mount.height_m
        plane, jac = level_plane_points(self.mount, self._lens, uv, heights)
        return plane, jac.reshape(-1, 2, 2)

    def locate(self, world_xyz: np.ndarray, uv: np.ndarray) -> PoseEstimate | None:
        """The AGV pose from N ≥ 2 beacons.

        Args:
            world_xyz: (N, 3) map positions of the measured beacons.
            uv: (N, 2) their measured pixels.

        Returns:
            The estimate, or None with fewer than two beacons or a degenerate geometry.
        """
        world = np.ascontiguousarray(world_xyz, dtype=np.float64).reshape(-1, 3)
        if len(world) < 2:
            return None
        uv = np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 2)
        heights = world[:, 2] - self.mount.height_m
        plane, jac = level_plane_points(self.mount, self._lens, uv, heights)
        located, pose, cov = locate(np.ascontiguousarray(world[:, :2]), plane, jac, self._cfg)
        return PoseEstimate(pose=pose, cov=cov, n_beacons=len(world)) if located else None
