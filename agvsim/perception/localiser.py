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

import numpy as np

from agvsim.perception.backend import lens_array, level_plane_points, locate, mount_config
from agvsim.perception.geometry import CameraMount
from agvsim.perception.pose_filter import PoseEstimate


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
