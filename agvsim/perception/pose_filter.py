"""The pose the on-board computer believes, carried between vision fixes.

:class:`PoseEstimate` is a pose with its covariance; :func:`propagate` is the differential-drive
dead reckoning on the tracks' odometry (with the effective gauge of skid steering); and
:class:`PoseFilter` is the EKF over (x, y, yaw) in which the odometry predicts and each vision
fix (:class:`agvsim.perception.localiser.Localiser`) corrects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agvsim.control.path import wrap_angle

_R_FLOOR = 1e-10  # on the diagonal: keeps a perfect fix's covariance invertible


def propagate_pose(
    pose: np.ndarray, v_left: float, v_right: float, dt: float, gauge_m: float
) -> np.ndarray:
    """Differential-drive dead reckoning over ``dt`` (midpoint yaw): (x, y, yaw) → (x, y, yaw)."""
    x, y, yaw = pose.tolist()
    return np.array(propagate(x, y, yaw, v_left, v_right, dt, gauge_m))


def propagate(
    x: float, y: float, yaw: float, v_left: float, v_right: float, dt: float, gauge_m: float
) -> tuple[float, float, float]:
    """:func:`propagate_pose` on plain floats."""
    v = 0.5 * (v_left + v_right)
    w = (v_right - v_left) / gauge_m
    mid = yaw + 0.5 * w * dt
    return x + v * math.cos(mid) * dt, y + v * math.sin(mid) * dt, wrap_angle(yaw + w * dt)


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
        # The state in plain floats: x (3), P (3 rows of 3); arrays only for the estimate.
        self._x: tuple[float, float, float]
        self._p: tuple[tuple[float, float, float], ...]
        self._estimate: PoseEstimate | None = None
        self.reset(initial)

    @property
    def estimate(self) -> PoseEstimate:
        """The current fused estimate.

        Its arrays are made for it from the filter's state (kept apart, in plain floats): the
        same object until the next prediction, correction or reset.
        """
        if self._estimate is None:
            x0, x1, x2 = self._x
            x = np.array([x0, x1, wrap_angle(x2)])
            self._estimate = PoseEstimate(pose=x, cov=np.array(self._p), n_beacons=0)
        return self._estimate

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,) state (x, y, yaw; yaw as held, not wrapped) and (3, 3) covariance, copies."""
        return np.array(self._x), np.array(self._p)

    def reset(self, estimate: PoseEstimate) -> None:
        """Re-seeds the filter: forgets everything but ``estimate`` (a relocalisation)."""
        x = np.array(estimate.pose, dtype=np.float64).reshape(3)
        p = np.array(estimate.cov, dtype=np.float64).reshape(3, 3)
        (x0, x1, x2), ((p00, p01, p02), (p10, p11, p12), (p20, p21, p22)) = x.tolist(), p.tolist()
        self._x = (x0, x1, x2)
        self._p = ((p00, p01, p02), (p10, p11, p12), (p20, p21, p22))
        self._estimate = None

    def displace(self, delta: np.ndarray) -> None:
        """Moves the estimate by ``delta`` (x, y, yaw) and keeps its covariance (a fault)."""
        x = (np.array(self._x) + np.asarray(delta, dtype=np.float64)).tolist()
        self._x = (x[0], x[1], wrap_angle(x[2]))
        self._estimate = None

    def predict(self, v_left: float, v_right: float, dt: float) -> None:
        """Propagates with the measured track speeds over ``dt`` seconds."""
        v = 0.5 * (v_left + v_right)
        w = (v_right - v_left) / self.gauge
        x, y, yaw = self._x
        mid = yaw + 0.5 * w * dt
        self._x = propagate(x, y, yaw, v_left, v_right, dt, self.gauge)
        cm, sm = math.cos(mid), math.sin(mid)
        sv = (self.speed_noise * abs(v) + self.slip_noise * abs(v_right - v_left)) * dt + 1e-4
        sw = self.yaw_rate_noise * dt + 0.5 * abs(w) * dt
        walk_xy = self.random_walk_m**2 * dt
        # P ← F P Fᵀ + Q with F = I + (a, b, 0) in the yaw column, Q diagonal.
        a, b = -v * sm * dt, v * cm * dt
        (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = self._p
        r00, r01, r02 = p00 + a * p20, p01 + a * p21, p02 + a * p22  # rows of F P
        r10, r11, r12 = p10 + b * p20, p11 + b * p21, p12 + b * p22
        self._p = (
            (r00 + a * r02 + ((sv * cm) ** 2 + walk_xy + 1e-8), r01 + b * r02, r02),
            (r10 + a * r12, r11 + b * r12 + ((sv * sm) ** 2 + walk_xy + 1e-8), r12),
            (p20 + a * p22, p21 + b * p22, p22 + (sw**2 + self.random_walk_rad**2 * dt)),
        )
        self._estimate = None

    def update(self, fix: PoseEstimate) -> None:
        """Corrects with a vision fix (its covariance as the measurement noise).

        The measurement is the pose itself (H = I); the covariance update is Joseph's form,
        P ← (I − K) P (I − K)ᵀ + K R Kᵀ, as filterpy's ``ExtendedKalmanFilter.update``.
        """
        (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = self._p
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = fix.cov.tolist()
        r00, r11, r22 = r00 + _R_FLOOR, r11 + _R_FLOOR, r22 + _R_FLOOR
        # S = P + R, K = P S⁻¹ (S⁻¹ by its adjugate).
        s00, s01, s02, s10, s11, s12, s20, s21, s22 = (
            p00 + r00,
            p01 + r01,
            p02 + r02,
            p10 + r10,
            p11 + r11,
            p12 + r12,
            p20 + r20,
            p21 + r21,
            p22 + r22,
        )
        a00, a01, a02 = s11 * s22 - s12 * s21, s02 * s21 - s01 * s22, s01 * s12 - s02 * s11
        a10, a11, a12 = s12 * s20 - s10 * s22, s00 * s22 - s02 * s20, s02 * s10 - s00 * s12
        a20, a21, a22 = s10 * s21 - s11 * s20, s01 * s20 - s00 * s21, s00 * s11 - s01 * s10
        det = s00 * a00 + s01 * a10 + s02 * a20
        if det == 0.0:
            raise np.linalg.LinAlgError("singular innovation covariance")
        a00, a01, a02, a10, a11, a12, a20, a21, a22 = (
            a00 / det,
            a01 / det,
            a02 / det,
            a10 / det,
            a11 / det,
            a12 / det,
            a20 / det,
            a21 / det,
            a22 / det,
        )
        k00 = p00 * a00 + p01 * a10 + p02 * a20
        k01 = p00 * a01 + p01 * a11 + p02 * a21
        k02 = p00 * a02 + p01 * a12 + p02 * a22
        k10 = p10 * a00 + p11 * a10 + p12 * a20
        k11 = p10 * a01 + p11 * a11 + p12 * a21
        k12 = p10 * a02 + p11 * a12 + p12 * a22
        k20 = p20 * a00 + p21 * a10 + p22 * a20
        k21 = p20 * a01 + p21 * a11 + p22 * a21
        k22 = p20 * a02 + p21 * a12 + p22 * a22
        x0, x1, x2 = self._x
        f0, f1, f2 = fix.pose.tolist()
        y0, y1, y2 = f0 - x0, f1 - x1, wrap_angle(f2 - x2)
        self._x = (
            x0 + k00 * y0 + k01 * y1 + k02 * y2,
            x1 + k10 * y0 + k11 * y1 + k12 * y2,
            wrap_angle(x2 + k20 * y0 + k21 * y1 + k22 * y2),
        )
        # Joseph's form with M = I − K: P ← M P Mᵀ + K R Kᵀ, written out.
        m00, m01, m02 = 1.0 - k00, -k01, -k02
        m10, m11, m12 = -k10, 1.0 - k11, -k12
        m20, m21, m22 = -k20, -k21, 1.0 - k22
        q00 = m00 * p00 + m01 * p10 + m02 * p20
        q01 = m00 * p01 + m01 * p11 + m02 * p21
        q02 = m00 * p02 + m01 * p12 + m02 * p22
        q10 = m10 * p00 + m11 * p10 + m12 * p20
        q11 = m10 * p01 + m11 * p11 + m12 * p21
        q12 = m10 * p02 + m11 * p12 + m12 * p22
        q20 = m20 * p00 + m21 * p10 + m22 * p20
        q21 = m20 * p01 + m21 * p11 + m22 * p21
        q22 = m20 * p02 + m21 * p12 + m22 * p22
        w00 = k00 * r00 + k01 * r10 + k02 * r20
        w01 = k00 * r01 + k01 * r11 + k02 * r21
        w02 = k00 * r02 + k01 * r12 + k02 * r22
        w10 = k10 * r00 + k11 * r10 + k12 * r20
        w11 = k10 * r01 + k11 * r11 + k12 * r21
        w12 = k10 * r02 + k11 * r12 + k12 * r22
        w20 = k20 * r00 + k21 * r10 + k22 * r20
        w21 = k20 * r01 + k21 * r11 + k22 * r21
        w22 = k20 * r02 + k21 * r12 + k22 * r22
        self._p = (
            (
                q00 * m00 + q01 * m01 + q02 * m02 + w00 * k00 + w01 * k01 + w02 * k02,
                q00 * m10 + q01 * m11 + q02 * m12 + w00 * k10 + w01 * k11 + w02 * k12,
                q00 * m20 + q01 * m21 + q02 * m22 + w00 * k20 + w01 * k21 + w02 * k22,
            ),
            (
                q10 * m00 + q11 * m01 + q12 * m02 + w10 * k00 + w11 * k01 + w12 * k02,
                q10 * m10 + q11 * m11 + q12 * m12 + w10 * k10 + w11 * k11 + w12 * k12,
                q10 * m20 + q11 * m21 + q12 * m22 + w10 * k20 + w11 * k21 + w12 * k22,
            ),
            (
                q20 * m00 + q21 * m01 + q22 * m02 + w20 * k00 + w21 * k01 + w22 * k02,
                q20 * m10 + q21 * m11 + q22 * m12 + w20 * k10 + w21 * k11 + w22 * k12,
                q20 * m20 + q21 * m21 + q22 * m22 + w20 * k20 + w21 * k21 + w22 * k22,
            ),
        )
        self._estimate = None
