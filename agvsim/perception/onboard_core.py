"""The on-board computer's state for N envs, as arrays with an env axis, and its compiled kernels.

One implementation for one env and for N: :class:`agvsim.onboard.OnboardComputer` (and its EKF,
:class:`agvsim.perception.pose_filter.PoseFilter`) is a row of an :class:`OnboardCore`; a
single run holds a core of one row, a batch (:mod:`agvsim.envs.batched`) one core of N rows
that its envs' computers are moved onto. The kernels (numba, ``@njit(cache=True)``, never
``fastmath``) take a row, or a list of rows and loop over them: env i's numbers never depend on
the other rows or on N, and they are the plain-float numbers of the Python they replace (the
same operations in the same order; ``math``'s functions are libm's in both).

What a row holds:

- the EKF (:data:`EKF_WIDTH` floats): the state (x, y, yaw as held), the covariance row-major,
  and the filter's parameters;
- the serial link: the results in flight, in order, in a ring of slots (delivery time, exposure
  time, pose (3), beacons measured, whether it holds a vision fix), and the last one delivered;
- the odometry ring: the encoder readings (time read, left, right) kept for dead reckoning;
- the periods, the delivery delay, the localisation timeout and the odometry gauge;
- perception's state between frames (:class:`agvsim.perception.pipeline.Perception` reads it):
  the last vision fix (pose, covariance, beacons, exposure time: without fusion the estimate),
  whether the estimate is trusted, the frames in a row without a fix that showed a full group,
  the group being tracked, the relocalisations and whether the stack fuses odometry.

The rings grow (:meth:`OnboardCore.grow`) when a row fills one: a link fault's extra delay, or a
run without fusion that delivers nothing for a while, keeps more in them.

Compiled on first use and cached next to this module (numba's ``__pycache__``; ``NUMBA_CACHE_DIR``
moves it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from agvsim.control.path import wrap

__all__ = [
    "CURRENT",
    "EKF_WIDTH",
    "FUSION",
    "RELOCALISATIONS",
    "TRUSTED",
    "UNCONFIRMED",
    "OnboardCore",
]

# A row of OnboardCore.ekf: the state, the covariance (row-major), the parameters.
_X, _P = 0, 3
_GAUGE, _SPEED, _YAW_RATE, _SLIP, _WALK_M, _WALK_RAD = 12, 13, 14, 15, 16, 17
# 2.0, read at run time: ``x ** e[_TWO]`` calls libm's pow, as Python's ``x ** 2`` does (a literal
# 2 compiles to x * x, which differs from glibc's pow in the last place for about 1 in 1,000 x).
_TWO = 18
EKF_WIDTH = 19
# A row of OnboardCore.f: the link's and dead reckoning's numbers, the last delivery.
_PERIOD, _CAMERA_PERIOD, _DELAY, _TIMEOUT, _ODO_GAUGE = 0, 1, 2, 3, 4
_LAST_FIX, _DELIVERED_EXPOSED, _DELIVERED_POSE, _LAST_ODO = 5, 6, 7, 10
_F_WIDTH = 12
# A row of OnboardCore.s: the rings' heads and counts, beacons of the last delivery (-1: none
# delivered) and a version that each change of the EKF's state bumps (PoseFilter's cache).
_LINK_HEAD, _LINK_COUNT, _ODO_HEAD, _ODO_COUNT, _DELIVERED_N, _VERSION = 0, 1, 2, 3, 4, 5
_S_WIDTH = 6
# A link slot: delivery time, exposure time, pose (3), beacons, fix (1.0) or not (0.0).
_AT, _EXPOSED, _POSE, _N, _FIX = 0, 1, 2, 5, 6
_SLOT = 7
# A row of OnboardCore.pf: the last fix's pose (3), covariance (row-major), exposure time, 2.0.
LAST_POSE, LAST_COV, LAST_T, PF_TWO = 0, 3, 12, 13
_PF_WIDTH = 14
# A row of OnboardCore.ps: trusted (1/0), frames unconfirmed, the current group (-1: none),
# relocalisations, the last fix's beacons, fusion (1/0).
TRUSTED, UNCONFIRMED, CURRENT, RELOCALISATIONS, LAST_N, FUSION = 0, 1, 2, 3, 4, 5
_PS_WIDTH = 6
_R_FLOOR = 1e-10  # on the diagonal: keeps a perfect fix's covariance invertible


@njit(cache=True)
def propagate(
    x: float, y: float, yaw: float, v_left: float, v_right: float, dt: float, gauge_m: float
) -> tuple[float, float, float]:
    """Differential-drive dead reckoning over ``dt`` (midpoint yaw): (x, y, yaw) → (x, y, yaw)."""
    v = 0.5 * (v_left + v_right)
    w = (v_right - v_left) / gauge_m
    mid = yaw + 0.5 * w * dt
    return x + v * math.cos(mid) * dt, y + v * math.sin(mid) * dt, wrap(yaw + w * dt)


@njit(cache=True)
def ekf_predict(ekf: np.ndarray, s: np.ndarray, i: int, v_left: float, v_right: float, dt: float):
    """Row ``i``'s EKF propagated with the track speeds measured over ``dt`` (its predict)."""
    e = ekf[i]
    gauge = e[_GAUGE]
    v = 0.5 * (v_left + v_right)
    w = (v_right - v_left) / gauge
    x, y, yaw = e[0], e[1], e[2]
    mid = yaw + 0.5 * w * dt
    e[0], e[1], e[2] = propagate(x, y, yaw, v_left, v_right, dt, gauge)
    cm, sm = math.cos(mid), math.sin(mid)
    sv = (e[_SPEED] * abs(v) + e[_SLIP] * abs(v_right - v_left)) * dt + 1e-4
    sw = e[_YAW_RATE] * dt + 0.5 * abs(w) * dt
    two = e[_TWO]
    walk_xy = e[_WALK_M] ** two * dt
    # P ← F P Fᵀ + Q with F = I + (a, b, 0) in the yaw column, Q diagonal.
    a, b = -v * sm * dt, v * cm * dt
    p00, p01, p02, p10, p11, p12, p20, p21, p22 = (
        e[3], e[4], e[5], e[6], e[7], e[8], e[9], e[10], e[11]
    )  # fmt: skip
    r00, r01, r02 = p00 + a * p20, p01 + a * p21, p02 + a * p22  # rows of F P
    r10, r11, r12 = p10 + b * p20, p11 + b * p21, p12 + b * p22
    e[3] = r00 + a * r02 + ((sv * cm) ** two + walk_xy + 1e-8)
    e[4] = r01 + b * r02
    e[5] = r02
    e[6] = r10 + a * r12
    e[7] = r11 + b * r12 + ((sv * sm) ** two + walk_xy + 1e-8)
    e[8] = r12
    e[9] = p20 + a * p22
    e[10] = p21 + b * p22
    e[11] = p22 + (sw**two + e[_WALK_RAD] ** two * dt)
    s[i, _VERSION] += 1


@njit(cache=True)
def inverse3(s00, s01, s02, s10, s11, s12, s20, s21, s22) -> tuple[float, ...]:
    """A 3×3 matrix's inverse by its adjugate: (det, the inverse row-major); det 0.0: singular."""
    a00, a01, a02 = s11 * s22 - s12 * s21, s02 * s21 - s01 * s22, s01 * s12 - s02 * s11
    a10, a11, a12 = s12 * s20 - s10 * s22, s00 * s22 - s02 * s20, s02 * s10 - s00 * s12
    a20, a21, a22 = s10 * s21 - s11 * s20, s01 * s20 - s00 * s21, s00 * s11 - s01 * s10
    det = s00 * a00 + s01 * a10 + s02 * a20
    if det != 0.0:
        a00, a01, a02 = a00 / det, a01 / det, a02 / det
        a10, a11, a12 = a10 / det, a11 / det, a12 / det
        a20, a21, a22 = a20 / det, a21 / det, a22 / det
    return det, a00, a01, a02, a10, a11, a12, a20, a21, a22


@njit(cache=True)
def ekf_update(ekf: np.ndarray, s: np.ndarray, i: int, pose: np.ndarray, cov: np.ndarray) -> bool:
    """Row ``i``'s EKF corrected with a vision fix (PoseFilter.update); False: S is singular.

    The measurement is the pose itself (H = I); the covariance update is Joseph's form,
    P ← (I − K) P (I − K)ᵀ + K R Kᵀ, as filterpy's ``ExtendedKalmanFilter.update``.
    """
    e = ekf[i]
    p00, p01, p02, p10, p11, p12, p20, p21, p22 = (
        e[3], e[4], e[5], e[6], e[7], e[8], e[9], e[10], e[11]
    )  # fmt: skip
    r00, r01, r02 = cov[0, 0] + _R_FLOOR, cov[0, 1], cov[0, 2]
    r10, r11, r12 = cov[1, 0], cov[1, 1] + _R_FLOOR, cov[1, 2]
    r20, r21, r22 = cov[2, 0], cov[2, 1], cov[2, 2] + _R_FLOOR
    # S = P + R, K = P S⁻¹.
    det, a00, a01, a02, a10, a11, a12, a20, a21, a22 = inverse3(
        p00 + r00, p01 + r01, p02 + r02, p10 + r10, p11 + r11, p12 + r12, p20 + r20, p21 + r21,
        p22 + r22,
    )  # fmt: skip
    if det == 0.0:
        return False
    k00 = p00 * a00 + p01 * a10 + p02 * a20
    k01 = p00 * a01 + p01 * a11 + p02 * a21
    k02 = p00 * a02 + p01 * a12 + p02 * a22
    k10 = p10 * a00 + p11 * a10 + p12 * a20
    k11 = p10 * a01 + p11 * a11 + p12 * a21
    k12 = p10 * a02 + p11 * a12 + p12 * a22
    k20 = p20 * a00 + p21 * a10 + p22 * a20
    k21 = p20 * a01 + p21 * a11 + p22 * a21
    k22 = p20 * a02 + p21 * a12 + p22 * a22
    x0, x1, x2 = e[0], e[1], e[2]
    y0, y1, y2 = pose[0] - x0, pose[1] - x1, wrap(pose[2] - x2)
    e[0] = x0 + k00 * y0 + k01 * y1 + k02 * y2
    e[1] = x1 + k10 * y0 + k11 * y1 + k12 * y2
    e[2] = wrap(x2 + k20 * y0 + k21 * y1 + k22 * y2)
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
    e[3] = q00 * m00 + q01 * m01 + q02 * m02 + w00 * k00 + w01 * k01 + w02 * k02
    e[4] = q00 * m10 + q01 * m11 + q02 * m12 + w00 * k10 + w01 * k11 + w02 * k12
    e[5] = q00 * m20 + q01 * m21 + q02 * m22 + w00 * k20 + w01 * k21 + w02 * k22
    e[6] = q10 * m00 + q11 * m01 + q12 * m02 + w10 * k00 + w11 * k01 + w12 * k02
    e[7] = q10 * m10 + q11 * m11 + q12 * m12 + w10 * k10 + w11 * k11 + w12 * k12
    e[8] = q10 * m20 + q11 * m21 + q12 * m22 + w10 * k20 + w11 * k21 + w12 * k22
    e[9] = q20 * m00 + q21 * m01 + q22 * m02 + w20 * k00 + w21 * k01 + w22 * k02
    e[10] = q20 * m10 + q21 * m11 + q22 * m12 + w20 * k10 + w21 * k11 + w22 * k12
    e[11] = q20 * m20 + q21 * m21 + q22 * m22 + w20 * k20 + w21 * k21 + w22 * k22
    s[i, _VERSION] += 1
    return True


@njit(cache=True)
def ekf_displace(ekf: np.ndarray, s: np.ndarray, i: int, dx: float, dy: float, dyaw: float):
    """Row ``i``'s estimate moved by (dx, dy, dyaw), its covariance kept (PoseFilter.displace)."""
    e = ekf[i]
    e[0], e[1], e[2] = e[0] + dx, e[1] + dy, wrap(e[2] + dyaw)
    s[i, _VERSION] += 1


@njit(cache=True)
def send(
    f: np.ndarray,
    s: np.ndarray,
    link: np.ndarray,
    i: int,
    t: float,
    extra_delay: float,
    x: float,
    y: float,
    yaw: float,
    n_beacons: int,
    has_fix: bool,
) -> bool:
    """A result of row ``i``'s frame exposed at ``t`` onto its serial link; False: the ring is full.

    The link keeps the order of what it carries: a delayed result holds up the ones behind it.
    """
    size, head, count = link.shape[1], s[i, _LINK_HEAD], s[i, _LINK_COUNT]
    if count == size:
        return False
    at = t + f[i, _DELAY] + extra_delay
    if count:
        at = max(at, link[i, (head + count - 1) % size, _AT])
    slot = link[i, (head + count) % size]
    slot[_AT], slot[_EXPOSED], slot[_POSE], slot[_POSE + 1], slot[_POSE + 2] = at, t, x, y, yaw
    slot[_N], slot[_FIX] = n_beacons, 1.0 if has_fix else 0.0
    s[i, _LINK_COUNT] = count + 1
    return True


@njit(cache=True)
def odometry(
    ekf: np.ndarray,
    f: np.ndarray,
    s: np.ndarray,
    odo: np.ndarray,
    i: int,
    t_read: float,
    left: float,
    right: float,
    predict: bool,
) -> bool:
    """Row ``i`` takes the encoders' readings of the period ending at ``t_read``; False: ring full.

    Readings are kept while an estimate exposed before them may still need carrying forward;
    ``predict``: the EKF is propagated with them too (a computer with perception).
    """
    size, head, count = odo.shape[1], s[i, _ODO_HEAD], s[i, _ODO_COUNT]
    if count == size:
        return False
    r = f[i]
    r[_LAST_ODO], r[_LAST_ODO + 1] = left, right
    slot = odo[i, (head + count) % size]
    slot[0], slot[1], slot[2] = t_read, left, right
    count += 1
    if s[i, _DELIVERED_N] >= 0:
        horizon = r[_DELIVERED_EXPOSED]
    else:
        horizon = t_read - r[_DELAY] - 2.0 * r[_CAMERA_PERIOD]
    while count and odo[i, head, 0] <= horizon + 1e-9:
        head = (head + 1) % size
        count -= 1
    s[i, _ODO_HEAD], s[i, _ODO_COUNT] = head, count
    if predict:
        ekf_predict(ekf, s, i, left, right, r[_PERIOD])
    return True


@njit(cache=True)
def odometry_rows(
    ekf: np.ndarray,
    f: np.ndarray,
    s: np.ndarray,
    odo: np.ndarray,
    rows: np.ndarray,
    t_read: np.ndarray,
    encoders: np.ndarray,
    predict: bool,
) -> int:
    """:func:`odometry` for each of ``rows`` in turn.

    Returns:
        The index into ``rows`` of the first whose ring is full (nothing done from it on), or -1.
    """
    for k in range(len(rows)):
        i = rows[k]
        if not odometry(ekf, f, s, odo, i, t_read[i], encoders[i, 0], encoders[i, 1], predict):
            return k
    return -1


@njit(cache=True)
def decide(
    f: np.ndarray,
    s: np.ndarray,
    link: np.ndarray,
    odo: np.ndarray,
    i: int,
    t: float,
    out: np.ndarray,
) -> None:
    """Row ``i`` at its tick ``t``: the link's deliveries, the estimate carried forward to ``t``.

    ``out[i]``: the estimate (3), whether one has been delivered (1.0 or 0.0), the beacons of the
    last delivery (0 before one) and the time since the exposure of the last vision fix.
    """
    r, size = f[i], link.shape[1]
    head, count = s[i, _LINK_HEAD], s[i, _LINK_COUNT]
    while count and link[i, head, _AT] <= t + 1e-9:
        slot = link[i, head]
        r[_DELIVERED_EXPOSED] = slot[_EXPOSED]
        r[_DELIVERED_POSE], r[_DELIVERED_POSE + 1] = slot[_POSE], slot[_POSE + 1]
        r[_DELIVERED_POSE + 2] = slot[_POSE + 2]
        s[i, _DELIVERED_N] = int(slot[_N])
        if slot[_FIX] != 0.0:
            r[_LAST_FIX] = slot[_EXPOSED]
        head = (head + 1) % size
        count -= 1
    s[i, _LINK_HEAD], s[i, _LINK_COUNT] = head, count
    o = out[i]
    o[5] = t - r[_LAST_FIX]
    if s[i, _DELIVERED_N] < 0:
        o[3], o[4] = 0.0, 0.0
        return
    exposed = r[_DELIVERED_EXPOSED]
    x, y, yaw = r[_DELIVERED_POSE], r[_DELIVERED_POSE + 1], r[_DELIVERED_POSE + 2]
    m, ohead = odo.shape[1], s[i, _ODO_HEAD]
    period, gauge = r[_PERIOD], r[_ODO_GAUGE]
    for j in range(s[i, _ODO_COUNT]):
        reading = odo[i, (ohead + j) % m]
        if reading[0] > exposed + 1e-9:
            x, y, yaw = propagate(x, y, yaw, reading[1], reading[2], period, gauge)
    o[0], o[1], o[2], o[3], o[4] = x, y, yaw, 1.0, s[i, _DELIVERED_N]


@njit(cache=True)
def decide_rows(
    f: np.ndarray,
    s: np.ndarray,
    link: np.ndarray,
    odo: np.ndarray,
    rows: np.ndarray,
    t: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`decide` for each of ``rows`` at its time ``t[i]``."""
    for k in range(len(rows)):
        i = rows[k]
        decide(f, s, link, odo, i, t[i], out)


class OnboardCore:
    """N on-board computers' state (module docstring); rows are set up by their users.

    Attributes:
        ekf: (N, :data:`EKF_WIDTH`) each row's EKF.
        f, s: (N, ·) float and int numbers of each row's link, dead reckoning and deliveries.
        link: (N, L, 7) each row's serial link (a ring).
        odo: (N, M, 3) each row's odometry readings (a ring).
        out: (N, 6) what :func:`decide` wrote for each row.
        pf, ps: (N, ·) float and int numbers of each row's perception (module docstring).
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self.ekf = np.zeros((n, EKF_WIDTH))
        self.f = np.zeros((n, _F_WIDTH))
        self.s = np.zeros((n, _S_WIDTH), np.int64)
        self.s[:, _DELIVERED_N] = -1
        self.link = np.zeros((n, 4, _SLOT))
        self.odo = np.zeros((n, 8, 3))
        self.out = np.zeros((n, 6))
        self.pf = np.zeros((n, _PF_WIDTH))
        self.pf[:, PF_TWO] = 2.0
        self.ps = np.zeros((n, _PS_WIDTH), np.int64)
        self.ps[:, CURRENT] = -1

    def set_filter(
        self,
        i: int,
        pose: np.ndarray,
        cov: np.ndarray,
        params: tuple[float, float, float, float, float, float],
    ) -> None:
        """Sets row ``i``'s EKF (:class:`~agvsim.perception.pose_filter.PoseFilter`).

        Args:
            i: the row.
            pose: (3,) the state.
            cov: (3, 3) its covariance.
            params: (gauge, speed, yaw rate, slip, walk m, walk rad): the noise parameters.
        """
        e = self.ekf[i]
        e[_X : _X + 3] = np.asarray(pose, dtype=np.float64).reshape(3)
        e[_P : _P + 9] = np.asarray(cov, dtype=np.float64).reshape(9)
        e[_GAUGE : _GAUGE + 6] = params
        e[_TWO] = 2.0
        self.s[i, _VERSION] += 1

    def set_link(
        self,
        i: int,
        period_s: float,
        camera_period_s: float,
        delivery_delay_s: float,
        timeout_s: float,
        gauge_m: float,
    ) -> None:
        """Row ``i``'s link and dead reckoning, empty: nothing in flight, delivered or read."""
        r = self.f[i]
        r[:] = 0.0
        r[_PERIOD], r[_CAMERA_PERIOD], r[_DELAY] = period_s, camera_period_s, delivery_delay_s
        r[_TIMEOUT], r[_ODO_GAUGE] = timeout_s, gauge_m
        self.s[i, :_VERSION] = 0
        self.s[i, _DELIVERED_N] = -1

    def set_last(self, i: int, pose: np.ndarray, cov: np.ndarray, n: int, t: float) -> None:
        """Row ``i``'s last fix: (3,) pose, (3, 3) covariance, beacons used, exposure time."""
        r = self.pf[i]
        r[LAST_POSE : LAST_POSE + 3] = np.asarray(pose, dtype=np.float64).reshape(3)
        r[LAST_COV : LAST_COV + 9] = np.asarray(cov, dtype=np.float64).reshape(9)
        r[LAST_T] = t
        self.ps[i, LAST_N] = n

    def last(self, i: int) -> tuple[np.ndarray, np.ndarray, int, float]:
        """Row ``i``'s last fix (copies): (3,) pose, (3, 3) covariance, beacons, exposure time."""
        r = self.pf[i]
        pose = r[LAST_POSE : LAST_POSE + 3].copy()
        cov = r[LAST_COV : LAST_COV + 9].reshape(3, 3).copy()
        return pose, cov, int(self.ps[i, LAST_N]), float(r[LAST_T])

    def room_on_links(self, rows: np.ndarray) -> None:
        """Grows the link ring until each of ``rows`` has room for one more result."""
        while (self.s[rows, _LINK_COUNT] >= self.link.shape[1]).any():
            self.grow("link")

    def version(self, i: int) -> int:
        """A number that changes whenever row ``i``'s EKF state does."""
        return int(self.s[i, _VERSION])

    def copy_row(self, i: int, other: OnboardCore, j: int) -> None:
        """Row ``i`` becomes a copy of ``other``'s row ``j`` (its rings in order)."""
        self.ekf[i], self.f[i] = other.ekf[j], other.f[j]
        self.s[i] = other.s[j]
        self.pf[i], self.ps[i] = other.pf[j], other.ps[j]
        self.s[i, _VERSION] += 1
        for ring, h, c in (("link", _LINK_HEAD, _LINK_COUNT), ("odo", _ODO_HEAD, _ODO_COUNT)):
            src = getattr(other, ring)
            count, size = int(other.s[j, c]), src.shape[1]
            while getattr(self, ring).shape[1] < count:
                self.grow(ring)
            order = (int(other.s[j, h]) + np.arange(count)) % size
            getattr(self, ring)[i, :count] = src[j, order]
            self.s[i, h] = 0

    def grow(self, ring: str) -> None:
        """Doubles the ``link`` or ``odo`` ring of every row (in order from slot 0)."""
        h, c = (_LINK_HEAD, _LINK_COUNT) if ring == "link" else (_ODO_HEAD, _ODO_COUNT)
        old = getattr(self, ring)
        n, size, width = old.shape
        new = np.zeros((n, 2 * size, width))
        order = (self.s[:, h, None] + np.arange(size)[None]) % size
        new[:, :size] = np.take_along_axis(old, order[..., None], axis=1)
        self.s[:, h] = 0
        assert (self.s[:, c] <= size).all()
        setattr(self, ring, new)

    # --- per row ------------------------------------------------------------------------------

    def send(
        self, i: int, t: float, extra_delay: float, pose: np.ndarray, n: int, has_fix: bool
    ) -> None:
        """A result onto row ``i``'s serial link (:func:`send`)."""
        x, y, yaw = pose.tolist()
        while not send(self.f, self.s, self.link, i, t, extra_delay, x, y, yaw, n, has_fix):
            self.grow("link")

    def odometry(self, i: int, t_read: float, left: float, right: float, predict: bool) -> None:
        """Row ``i``'s encoder readings (:func:`odometry`)."""
        ekf, f, s = self.ekf, self.f, self.s
        while not odometry(ekf, f, s, self.odo, i, t_read, left, right, predict):
            self.grow("odo")

    def decide(self, i: int, t: float) -> np.ndarray:
        """Row ``i`` at its tick (:func:`decide`): ``out[i]``, a view."""
        decide(self.f, self.s, self.link, self.odo, i, t, self.out)
        return self.out[i]

    # --- over rows ----------------------------------------------------------------------------

    def odometry_rows(
        self, rows: np.ndarray, t_read: np.ndarray, encoders: np.ndarray, predict: bool
    ) -> None:
        """:meth:`odometry` for each of ``rows`` (int64), at ``t_read[i]`` with ``encoders[i]``."""
        while True:
            k = odometry_rows(self.ekf, self.f, self.s, self.odo, rows, t_read, encoders, predict)
            if k < 0:
                return
            self.grow("odo")
            rows = rows[k:]

    def decide_rows(self, rows: np.ndarray, t: np.ndarray) -> np.ndarray:
        """:meth:`decide` for each of ``rows`` (int64) at ``t[i]``: ``out`` (rows written)."""
        decide_rows(self.f, self.s, self.link, self.odo, rows, t, self.out)
        return self.out

    def last_odometry(self, i: int) -> tuple[float, float]:
        """Row ``i``'s last (left, right) encoder reading."""
        left, right = self.f[i, _LAST_ODO : _LAST_ODO + 2].tolist()
        return left, right
