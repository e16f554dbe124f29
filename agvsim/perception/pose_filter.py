"""The pose the on-board computer believes, carried between vision fixes.

:class:`PoseEstimate` is a pose with its covariance, and :class:`PoseFilter` the EKF over
(x, y, yaw) in which the odometry predicts (the differential drive with the effective gauge of
skid steering) and each vision fix (:meth:`agvsim.perception.backend.BackEnd.locate`) corrects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agvsim.control.path import wrap_angle
from agvsim.perception.onboard_core import (
    OnboardCore,
    ekf_displace,
    ekf_predict,
    ekf_update,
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


class PoseFilter:
    """EKF over (x, y, yaw): track odometry predicts, vision fixes correct.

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
        self.gauge = effective_gauge_m
        self.speed_noise = speed_noise
        self.yaw_rate_noise = yaw_rate_noise_rps
        self.slip_noise = slip_noise
        self.random_walk_m = random_walk_m
        self.random_walk_rad = random_walk_rad
        # The state lives in a row of an on-board core (one of its own until moved onto a
        # batch's); the estimate's arrays are made from it when it changed (its version).
        self.core, self.row = OnboardCore(1), 0
        self._estimate: tuple[int, PoseEstimate] | None = None
        self.reset(initial)

    def move_to(self, core: OnboardCore, row: int) -> None:
        """Goes on in ``core``'s row ``row`` (its state copied there): a batch's row."""
        core.ekf[row] = self.core.ekf[self.row]
        self.core, self.row, self._estimate = core, row, None

    @property
    def estimate(self) -> PoseEstimate:
        """The current fused estimate.

        Its arrays are made for it from the filter's state: the same object until the next
        prediction, correction or reset.
        """
        version = self.core.version(self.row)
        if self._estimate is None or self._estimate[0] != version:
            e = self.core.ekf[self.row]
            x = e[0:3].copy()
            x[2] = wrap_angle(float(x[2]))
            self._estimate = (
                version,
                PoseEstimate(pose=x, cov=e[3:12].reshape(3, 3).copy(), n_beacons=0),
            )
        return self._estimate[1]

    def reset(self, estimate: PoseEstimate) -> None:
        """Re-seeds the filter: forgets everything but ``estimate`` (a relocalisation)."""
        params = (
            self.gauge,
            self.speed_noise,
            self.yaw_rate_noise,
            self.slip_noise,
            self.random_walk_m,
            self.random_walk_rad,
        )
        self.core.set_filter(self.row, estimate.pose, estimate.cov, params)

    def displace(self, delta: np.ndarray) -> None:
        """Moves the estimate by ``delta`` (x, y, yaw) and keeps its covariance (a fault)."""
        dx, dy, dyaw = np.asarray(delta, dtype=np.float64).reshape(3).tolist()
        ekf_displace(self.core.ekf, self.core.s, self.row, dx, dy, dyaw)

    def predict(self, v_left: float, v_right: float, dt: float) -> None:
        """Propagates with the measured track speeds over ``dt`` seconds."""
        ekf_predict(self.core.ekf, self.core.s, self.row, float(v_left), float(v_right), float(dt))

    def update(self, fix: PoseEstimate) -> None:
        """Corrects with a vision fix (its covariance as the measurement noise).

        The measurement is the pose itself (H = I); the covariance update is Joseph's form,
        P ← (I − K) P (I − K)ᵀ + K R Kᵀ, as filterpy's ``ExtendedKalmanFilter.update``
        (:func:`agvsim.perception.onboard_core.ekf_update`).

        Raises:
            numpy.linalg.LinAlgError: a singular innovation covariance.
        """
        pose = np.ascontiguousarray(fix.pose, dtype=np.float64)
        cov = np.ascontiguousarray(fix.cov, dtype=np.float64)
        if not ekf_update(self.core.ekf, self.core.s, self.row, pose, cov):
            raise np.linalg.LinAlgError("singular innovation covariance")
