"""Localisation from tracked beacons (paper §5.1, eq. 6), and odometry fusion.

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

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from agvsim.perception.geometry import CameraMount, wrap
from agvsim.perception.rectify import pixels_to_plane


def eq6_two_beacons(
    world1: np.ndarray, world2: np.ndarray, cam1: np.ndarray, cam2: np.ndarray
) -> tuple[float, float, float]:
    """The paper's eq. 6, as written.

    Args:
        world1, world2: (2,) world (x, y) of beacons 1 and 2.
        cam1, cam2: (2,) their camera-frame plane coordinates k·(x″, y″), metres.

    Returns:
        (x0, y0, θ): camera position in the world and the world-to-camera angle.
    """
    (x1, y1), (x2, y2) = world1, world2
    (u1, v1), (u2, v2) = cam1, cam2
    theta = math.atan2(y2 - y1, x2 - x1) - math.atan2(v2 - v1, u2 - u1)
    c, s = math.cos(theta), math.sin(theta)
    x0 = x1 - u1 * c + v1 * s  # eq. 6
    y0 = y1 - u1 * s - v1 * c  # eq. 6
    return x0, y0, wrap(theta)


def rigid_fit(world: np.ndarray, cam: np.ndarray) -> tuple[float, float, float]:
    """Least-squares 2-D rigid transform world ≈ R(θ) cam + t (Kabsch, no scale).

    Args:
        world: (N, 2) world (x, y), N ≥ 2.
        cam: (N, 2) camera-frame plane coordinates.

    Returns:
        (tx, ty, θ).
    """
    mw, mc = world.mean(axis=0), cam.mean(axis=0)
    dw, dc = world - mw, cam - mc
    # maximise Σ dw · R dc: θ = atan2(Σ dc × dw, Σ dc · dw)
    theta = math.atan2(
        float(np.sum(dc[:, 0] * dw[:, 1] - dc[:, 1] * dw[:, 0])), float(np.sum(dc * dw))
    )
    c, s = math.cos(theta), math.sin(theta)
    t = mw - np.array([c * mc[0] - s * mc[1], s * mc[0] + c * mc[1]])
    return float(t[0]), float(t[1]), wrap(theta)


def propagate_pose(
    pose: np.ndarray, v_left: float, v_right: float, dt: float, gauge_m: float
) -> np.ndarray:
    """Differential-drive dead reckoning over ``dt`` (midpoint yaw): (x, y, yaw) → (x, y, yaw)."""
    v = 0.5 * (v_left + v_right)
    w = (v_right - v_left) / gauge_m
    mid = pose[2] + 0.5 * w * dt
    return np.array(
        [pose[0] + v * math.cos(mid) * dt, pose[1] + v * math.sin(mid) * dt, wrap(pose[2] + w * dt)]
    )


@dataclass(frozen=True)
class PoseEstimate:
    """An AGV pose with its covariance.

    Attributes:
        pose: (3,) (x, y, yaw) of the body frame in the world.
        cov: (3, 3) covariance of (x, y, yaw).
        n_beacons: beacons used.
    """

    pose: np.ndarray
    cov: np.ndarray
    n_beacons: int


class Localiser:
    """Pose of the AGV from beacons measured in the fish-eye image.

    Two beacons use eq. 6 as written; more use the least-squares rigid fit. The covariance comes
    from propagating an isotropic pixel noise through the whole computation (numerically).

    Args:
        mount: the camera's mounting (its lens is the calibrated one).
        pixel_std_px: assumed standard deviation of a beacon's measured pixel position.
    """

    def __init__(self, mount: CameraMount, pixel_std_px: float = 0.5) -> None:
        self.mount = mount
        self.pixel_std_px = pixel_std_px

    def _pose_from_plane(self, world_xy: np.ndarray, cam: np.ndarray) -> np.ndarray:
        if len(cam) == 2:
            x0, y0, theta = eq6_two_beacons(world_xy[0], world_xy[1], cam[0], cam[1])
        else:
            x0, y0, theta = rigid_fit(world_xy, cam)
        return self.mount.body_from_camera_xy(np.array([x0, y0]), theta)

    def locate(self, world_xyz: np.ndarray, uv: np.ndarray) -> PoseEstimate | None:
        """The AGV pose from N ≥ 2 beacons.

        Args:
            world_xyz: (N, 3) map positions of the measured beacons.
            uv: (N, 2) their measured pixels.

        Returns:
            The estimate, or None with fewer than two beacons or a degenerate geometry.
        """
        world_xyz = np.asarray(world_xyz, dtype=np.float64)
        uv = np.asarray(uv, dtype=np.float64)
        n = len(uv)
        if n < 2:
            return None
        lens, heights = self.mount.lens, world_xyz[:, 2] - self.mount.height_m
        # Plane coordinates of the beacons and, by forward differences, d(plane)/d(pixel).
        eps = 0.05
        shifted = np.concatenate([uv, uv + np.array([eps, 0.0]), uv + np.array([0.0, eps])])
        plane = pixels_to_plane(lens, shifted, np.tile(heights, 3))
        cam = plane[:n]
        if not np.all(np.isfinite(plane)):
            return None
        pose = self._pose_from_plane(world_xyz[:, :2], cam)
        d_du = (plane[n : 2 * n] - cam) / eps
        d_dv = (plane[2 * n :] - cam) / eps
        # Pose covariance J Σ Jᵀ: pixel noise → plane noise (per beacon) → pose (numerically).
        cov = np.zeros((3, 3))
        h = 1e-4
        for i in range(n):
            grad = np.empty((3, 2))
            for j in range(2):
                moved = cam.copy()
                moved[i, j] += h
                diff = self._pose_from_plane(world_xyz[:, :2], moved) - pose
                diff[2] = wrap(diff[2])
                grad[:, j] = diff / h
            jac = grad @ np.stack([d_du[i], d_dv[i]], axis=1)  # d pose / d pixel, (3, 2)
            cov += jac @ jac.T
        return PoseEstimate(pose=pose, cov=self.pixel_std_px**2 * cov, n_beacons=n)


class PoseFilter:
    """EKF (filterpy) over (x, y, yaw): track odometry predicts, vision fixes correct.

    Bridges the frames without a fix. The odometry model is the differential drive with an
    *effective* track gauge (skid steering slips: the effective gauge is several times the real
    one). Its process noise has three parts:

    - the encoders' speed error, a share of the speed;
    - track slip, which grows with the track-speed difference: a skid-steered vehicle turning
      hard drags its tracks sideways and its body does not move at the mean track speed (in a
      saturated turn at 0.3 m/s the body was seen to move a twentieth of what the encoders say);
    - a random walk in time, which holds even standing still: what odometry cannot see (a push,
      a slip with the tracks at rest, a wrong fix taken earlier) makes the estimate less certain
      the longer no fix confirms it, so a prediction is never more certain than its age allows.

    Args:
        initial: the starting estimate (e.g. the start station with its uncertainty).
        effective_gauge_m: v_yaw = (v_right − v_left) / gauge.
        speed_noise: standard deviation of the odometry speed error, as a fraction of the speed.
        yaw_rate_noise_rps: standard deviation of the yaw-rate error (rad/s) at full differential.
        slip_noise: standard deviation of the forward-speed error per m/s of track-speed
            difference (skid slip).
        random_walk_m: position random walk, m/√s.
        random_walk_rad: yaw random walk, rad/√s.
    """

    def __init__(
        self,
        initial: PoseEstimate,
        *,
        effective_gauge_m: float,
        speed_noise: float = 0.03,
        yaw_rate_noise_rps: float = 0.05,
        slip_noise: float = 0.5,
        random_walk_m: float = 0.01,
        random_walk_rad: float = math.radians(0.5),
    ) -> None:
        self._ekf = ExtendedKalmanFilter(dim_x=3, dim_z=3)
        self.gauge = effective_gauge_m
        self.speed_noise = speed_noise
        self.yaw_rate_noise = yaw_rate_noise_rps
        self.slip_noise = slip_noise
        self.random_walk_m = random_walk_m
        self.random_walk_rad = random_walk_rad
        self.reset(initial)

    @property
    def estimate(self) -> PoseEstimate:
        """The current fused estimate (copies)."""
        x = self._ekf.x.ravel().copy()
        x[2] = wrap(x[2])
        return PoseEstimate(pose=x, cov=self._ekf.P.copy(), n_beacons=0)

    def reset(self, estimate: PoseEstimate) -> None:
        """Re-seeds the filter: forgets everything but ``estimate`` (a relocalisation)."""
        self._ekf.x = estimate.pose.astype(np.float64).reshape(3, 1).copy()
        self._ekf.P = estimate.cov.astype(np.float64).copy()

    def displace(self, delta: np.ndarray) -> None:
        """Moves the estimate by ``delta`` (x, y, yaw) and keeps its covariance (a fault)."""
        x = self._ekf.x.ravel() + np.asarray(delta, dtype=np.float64)
        x[2] = wrap(float(x[2]))
        self._ekf.x = x.reshape(3, 1)

    def predict(self, v_left: float, v_right: float, dt: float) -> None:
        """Propagates with the measured track speeds over ``dt`` seconds."""
        ekf = self._ekf
        v = 0.5 * (v_left + v_right)
        w = (v_right - v_left) / self.gauge
        mid = float(ekf.x[2, 0]) + 0.5 * w * dt
        ekf.x = propagate_pose(ekf.x.ravel(), v_left, v_right, dt, self.gauge).reshape(3, 1)
        f = np.array(
            [[1.0, 0.0, -v * math.sin(mid) * dt], [0.0, 1.0, v * math.cos(mid) * dt], [0, 0, 1.0]]
        )
        sv = (self.speed_noise * abs(v) + self.slip_noise * abs(v_right - v_left)) * dt + 1e-4
        sw = self.yaw_rate_noise * dt + 0.5 * abs(w) * dt
        walk_xy = self.random_walk_m**2 * dt
        q = np.diag(
            [
                (sv * math.cos(mid)) ** 2 + walk_xy + 1e-8,
                (sv * math.sin(mid)) ** 2 + walk_xy + 1e-8,
                sw**2 + self.random_walk_rad**2 * dt,
            ]
        )
        ekf.P = f @ ekf.P @ f.T + q

    def update(self, fix: PoseEstimate) -> None:
        """Corrects with a vision fix (its covariance as the measurement noise)."""

        def residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            r = a - b
            r[2, 0] = wrap(float(r[2, 0]))
            return r

        self._ekf.update(
            fix.pose.reshape(3, 1),
            HJacobian=lambda _x: np.eye(3),
            Hx=lambda x: x,
            R=fix.cov + np.eye(3) * 1e-10,
            residual=residual,
        )
        self._ekf.x[2, 0] = wrap(float(self._ekf.x[2, 0]))
