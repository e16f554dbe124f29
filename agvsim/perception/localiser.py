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

import math
from collections.abc import Sequence

import numpy as np

from agvsim.control.path import wrap_angle
from agvsim.perception.geometry import CAMERA_YAW_OFFSET_RAD, CameraMount
from agvsim.perception.lens import EquidistantLens, Lens
from agvsim.perception.pose_filter import PoseEstimate

# A 2-D point: two floats, or a (2,) array.
_Point2 = Sequence[float] | np.ndarray


def eq6_two_beacons(
    world1: _Point2, world2: _Point2, cam1: _Point2, cam2: _Point2
) -> tuple[float, float, float]:
    """The paper's eq. 6, as written.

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
    theta = math.atan2(y2 - y1, x2 - x1) - math.atan2(v2 - v1, u2 - u1)
    c, s = math.cos(theta), math.sin(theta)
    x0 = x1 - u1 * c + v1 * s  # eq. 6
    y0 = y1 - u1 * s - v1 * c  # eq. 6
    return x0, y0, wrap_angle(theta)


def _kabsch(
    wx: list[float], wy: list[float], cx: list[float], cy: list[float]
) -> tuple[float, float, float, list[tuple[float, float, float, float, float, float]] | None]:
    """The rigid fit on plain floats, with its derivative with respect to the plane points.

    Returns:
        (tx, ty, θ unwrapped, grads): grads[k] = (∂tx/∂cx_k, ∂tx/∂cy_k, ∂ty/∂cx_k, ∂ty/∂cy_k,
        ∂θ/∂cx_k, ∂θ/∂cy_k), or None where θ is undefined (all points coincide).
    """
    n = len(wx)
    mwx = mwy = mcx = mcy = 0.0
    for k in range(n):
        mwx += wx[k]
        mwy += wy[k]
        mcx += cx[k]
        mcy += cy[k]
    mwx, mwy, mcx, mcy = mwx / n, mwy / n, mcx / n, mcy / n
    dwx = [w - mwx for w in wx]
    dwy = [w - mwy for w in wy]
    # maximise Σ dw · R dc: θ = atan2(Σ dc × dw, Σ dc · dw)
    sn = cs = 0.0
    for k in range(n):
        dcx, dcy = cx[k] - mcx, cy[k] - mcy
        sn += dcx * dwy[k] - dcy * dwx[k]
        cs += dcx * dwx[k] + dcy * dwy[k]
    theta = math.atan2(sn, cs)
    c, s = math.cos(theta), math.sin(theta)
    tx, ty = mwx - (c * mcx - s * mcy), mwy - (s * mcx + c * mcy)
    q = sn * sn + cs * cs
    if q == 0.0:
        return tx, ty, theta, None
    # dθ = (C dS − S dC)/(S² + C²), ∂S/∂c_k = (dwy_k, −dwx_k), ∂C/∂c_k = (dwx_k, dwy_k) (Σ dw = 0);
    # t = m_w − R(θ) m_c: ∂t/∂c_k = −R/n − (J R m_c) ∂θ/∂c_k, J the +90° turn.
    ax, ay = -(s * mcx + c * mcy), c * mcx - s * mcy  # J R m_c
    grads = []
    for k in range(n):
        hx = (cs * dwy[k] - sn * dwx[k]) / q
        hy = (-cs * dwx[k] - sn * dwy[k]) / q
        grads.append(
            (-c / n - ax * hx, s / n - ax * hy, -s / n - ay * hx, -c / n - ay * hy, hx, hy)
        )
    return tx, ty, theta, grads


def _eq6_grads(
    cx: list[float], cy: list[float], theta: float
) -> list[tuple[float, float, float, float, float, float]] | None:
    """Derivative of eq. 6 (camera position and θ) with respect to the two plane points."""
    du, dv = cx[1] - cx[0], cy[1] - cy[0]
    q = du * du + dv * dv
    if q == 0.0:
        return None
    # θ = const − atan2(dv, du); p0 = p1 − R(θ) c1: ∂p0/∂c1 = −R − (J R c1) ∂θ/∂c1.
    hx, hy = dv / q, -du / q  # ∂θ/∂c2 = −∂θ/∂c1
    c, s = math.cos(theta), math.sin(theta)
    ax, ay = -(s * cx[0] + c * cy[0]), c * cx[0] - s * cy[0]  # J R c1
    return [
        (-c + ax * hx, s + ax * hy, -s + ay * hx, -c + ay * hy, -hx, -hy),
        (-ax * hx, -ax * hy, -ay * hx, -ay * hy, hx, hy),
    ]


def rigid_fit(world: np.ndarray, cam: np.ndarray) -> tuple[float, float, float]:
    """Least-squares 2-D rigid transform world ≈ R(θ) cam + t (Kabsch, no scale).

    Args:
        world: (N, 2) world (x, y), N ≥ 2.
        cam: (N, 2) camera-frame plane coordinates.

    Returns:
        (tx, ty, θ).
    """
    world, cam = np.asarray(world, dtype=np.float64), np.asarray(cam, dtype=np.float64)
    tx, ty, theta, _ = _kabsch(
        world[:, 0].tolist(), world[:, 1].tolist(), cam[:, 0].tolist(), cam[:, 1].tolist()
    )
    return tx, ty, wrap_angle(theta)


Plane = list[tuple[float, float]]
PlaneJacobian = list[tuple[float, float, float, float]]


def plane_with_jacobian(
    lens: Lens, uv: np.ndarray, heights_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels onto their ceiling planes, with d(plane)/d(pixel).

    The plane point is :func:`agvsim.perception.rectify.pixels_to_plane`'s. A pixel at
    (du, dv) from the principal point, radius r, sees its plane at (X, Y) = g(r)·(du, dv) with
    g = h·tan θ(r)/r, so ∂(X, Y)/∂(u, v) = g·I + (g′/r)·(du, dv)ᵀ(du, dv), where
    g′ = h·(r θ′ sec²θ − tan θ)/r² and θ′ = 1/(dr/dθ) from the lens.

    Args:
        lens: the lens model.
        uv: (N, 2) pixels.
        heights_m: (N,) height of each point's plane above the lens centre, or one for all.

    Returns:
        (N, 2) plane coordinates (metres, camera frame) and (N, 2, 2) their Jacobian,
        ``jac[k, a, b] = ∂plane_a / ∂pixel_b``; NaN rows where the ray misses the plane (θ ≥ 90°)
        or the pixel is outside the image circle.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    n = len(uv)
    heights = np.asarray(heights_m, dtype=np.float64).tolist()
    if not isinstance(heights, list):  # one height for all
        heights = [heights] * n
    plane, jac = plane_points(lens, uv.tolist(), heights)
    return np.array(plane).reshape(n, 2), np.array(jac).reshape(n, 2, 2)


def plane_points(
    lens: Lens, uv: list[list[float]], heights_m: list[float]
) -> tuple[Plane, PlaneJacobian]:
    """:func:`plane_with_jacobian` on plain floats (the per-frame form).

    Args:
        lens: the lens model.
        uv: N pixels (u, v).
        heights_m: N plane heights above the lens centre.

    Returns:
        N plane points (X, Y) and N Jacobians (∂X/∂u, ∂X/∂v, ∂Y/∂u, ∂Y/∂v), NaN where the ray
        misses the plane or the pixel is outside the image circle.
    """
    cx, cy = lens.cx, lens.cy
    nan = math.nan
    plane: Plane = []
    jac: PlaneJacobian = []
    # The equidistant lens (the default) inline: θ(r) = min(r, r_max)/f in [0, r_edge], NaN
    # outside, dθ/dr = 1/f: the same numbers as radius_to_theta and radius_slope give.
    equidistant = type(lens) is EquidistantLens
    if equidistant:
        f, r_max, r_edge = lens.focal_px, lens.max_radius_px, lens._radius_edge
        inv_slope = 1.0 / f
    for (pu, pv), h in zip(uv, heights_m, strict=True):
        x, y = pu - cx, pv - cy
        rk = math.hypot(x, y)
        if equidistant:
            t = min(rk, r_max) / f if 0.0 <= rk <= r_edge else nan
        else:
            t = float(lens.radius_to_theta(rk))
        cos = math.cos(t)
        if not cos > 1e-9:  # the ray misses the plane, or the pixel is outside the circle
            plane.append((nan, nan))
            jac.append((nan, nan, nan, nan))
            continue
        dtheta_dr = inv_slope if equidistant else 1.0 / float(lens.radius_slope(t))
        if rk == 0.0:  # on the axis: tan θ / r → θ′(0)
            g, gp_r = h * dtheta_dr, 0.0
        else:
            tan = math.tan(t)
            g, gp_r = h * tan / rk, h * (rk * dtheta_dr / (cos * cos) - tan) / rk**3  # g, g′/r
        cross = gp_r * x * y
        plane.append((g * x, g * y))
        jac.append((g + gp_r * x * x, cross, cross, g + gp_r * y * y))
    return plane, jac


def tilted_plane_points(
    mount: CameraMount, uv: list[list[float]], heights_m: list[float]
) -> tuple[Plane, PlaneJacobian]:
    """:func:`plane_points` for a tilted mount.

    The pixels are moved to where a level camera would see them
    (:meth:`~agvsim.perception.geometry.CameraMount.level_pixels`), then onto the plane, and the
    Jacobians chained: ∂plane/∂pixel = ∂plane/∂level · ∂level/∂pixel.

    Args:
        mount: the camera mounting, with a tilt.
        uv: N pixels (u, v) of the camera as mounted.
        heights_m: N plane heights above the lens centre.
    """
    level, dl = mount.level_pixels(uv)
    plane, jac = plane_points(mount.lens, level, heights_m)
    chained: PlaneJacobian = []
    for (a, b, c, d), (e, f, g, h) in zip(jac, dl, strict=True):
        chained.append((a * e + b * g, a * f + b * h, c * e + d * g, c * f + d * h))
    return plane, chained


class Localiser:
    """Pose of the AGV from beacons measured in the fish-eye image.

    Two beacons use eq. 6 as written; more use the least-squares rigid fit. The covariance
    propagates an isotropic pixel noise through the whole computation to first order,
    J Σ Jᵀ with J = ∂pose/∂pixel, analytic: the lens' pixel-to-plane Jacobian
    (:func:`plane_with_jacobian`, shared with the consistency check) times the derivative of
    eq. 6 or of the rigid fit at the solution.

    Args:
        mount: the camera's mounting (its lens is the calibrated one).
        pixel_std_px: assumed standard deviation of a beacon's measured pixel position.
    """

    def __init__(self, mount: CameraMount, pixel_std_px: float = 0.5) -> None:
        self.mount = mount
        self.pixel_std_px = pixel_std_px

    def plane(self, world_xyz: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The beacons' plane coordinates and d(plane)/d(pixel) (:func:`plane_with_jacobian`).

        Args:
            world_xyz: (N, 3) map positions of the measured beacons (their heights matter).
            uv: (N, 2) their measured pixels.
        """
        heights = np.asarray(world_xyz, dtype=np.float64)[:, 2] - self.mount.height_m
        if self.mount.tilt is None:
            return plane_with_jacobian(self.mount.lens, uv, heights)
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        plane, jac = tilted_plane_points(self.mount, uv.tolist(), heights.tolist())
        return np.array(plane).reshape(-1, 2), np.array(jac).reshape(-1, 2, 2)

    def plane_points(
        self, heights_m: list[float], uv: list[list[float]]
    ) -> tuple[Plane, PlaneJacobian]:
        """:meth:`plane` on plain floats: the beacons' map heights (m) and their pixels."""
        h0 = self.mount.height_m
        if self.mount.tilt is None:
            return plane_points(self.mount.lens, uv, [z - h0 for z in heights_m])
        return tilted_plane_points(self.mount, uv, [z - h0 for z in heights_m])

    def locate(self, world_xyz: np.ndarray, uv: np.ndarray) -> PoseEstimate | None:
        """The AGV pose from N ≥ 2 beacons.

        Args:
            world_xyz: (N, 3) map positions of the measured beacons.
            uv: (N, 2) their measured pixels.

        Returns:
            The estimate, or None with fewer than two beacons or a degenerate geometry.
        """
        world_xyz = np.asarray(world_xyz, dtype=np.float64)
        if len(world_xyz) < 2:
            return None
        world = world_xyz.tolist()
        plane, jac = self.plane_points([w[2] for w in world], np.asarray(uv).tolist())
        return self.locate_on_plane(world, plane, jac)

    def locate_on_plane(
        self, world_xyz: list[list[float]], plane: Plane, jac: PlaneJacobian
    ) -> PoseEstimate | None:
        """:meth:`locate` from plane coordinates already worked out by :meth:`plane_points`.

        Args:
            world_xyz: N map positions (x, y, z) of the measured beacons.
            plane: their N plane coordinates.
            jac: their N d(plane)/d(pixel) (:func:`plane_points`).
        """
        n = len(plane)
        # NaN and inf fail the comparison: a ray off the plane makes no fix.
        # One sum is finite only if every term is (NaN and inf propagate; no overflow at these
        # magnitudes).
        if n < 2 or not math.isfinite(sum(map(sum, plane)) + sum(map(sum, jac))):
            return None
        wx, wy = [w[0] for w in world_xyz], [w[1] for w in world_xyz]
        cx, cy = [p[0] for p in plane], [p[1] for p in plane]
        if n == 2:
            x0, y0, theta = eq6_two_beacons(
                (wx[0], wy[0]), (wx[1], wy[1]), (cx[0], cy[0]), (cx[1], cy[1])
            )
            grads = _eq6_grads(cx, cy, theta)
        else:
            x0, y0, theta, grads = _kabsch(wx, wy, cx, cy)
            theta = wrap_angle(theta)
        if grads is None:
            return None
        # Body pose (CameraMount.body_from_camera_xy): p = p0 − R(yaw) o, yaw = θ − 90°.
        yaw = theta - CAMERA_YAW_OFFSET_RAD
        c, s = math.cos(yaw), math.sin(yaw)
        ox, oy = self.mount.offset_xy_m
        pose = np.array([x0 - (c * ox - s * oy), y0 - (s * ox + c * oy), wrap_angle(yaw)])
        e0, e1 = s * ox + c * oy, -(c * ox - s * oy)  # ∂p/∂yaw
        # Σ_k J_k J_kᵀ, J_k = ∂pose/∂plane_k (3×2) · ∂plane_k/∂pixel_k (2×2).
        c00 = c01 = c02 = c11 = c12 = c22 = 0.0
        for (gxx, gxy, gyx, gyy, hx, hy), (pxu, pxv, pyu, pyv) in zip(grads, jac, strict=True):
            rxx, rxy, ryx, ryy = gxx + e0 * hx, gxy + e0 * hy, gyx + e1 * hx, gyy + e1 * hy
            ju0, jv0 = rxx * pxu + rxy * pyu, rxx * pxv + rxy * pyv
            ju1, jv1 = ryx * pxu + ryy * pyu, ryx * pxv + ryy * pyv
            ju2, jv2 = hx * pxu + hy * pyu, hx * pxv + hy * pyv
            c00 += ju0 * ju0 + jv0 * jv0
            c01 += ju0 * ju1 + jv0 * jv1
            c02 += ju0 * ju2 + jv0 * jv2
            c11 += ju1 * ju1 + jv1 * jv1
            c12 += ju1 * ju2 + jv1 * jv2
            c22 += ju2 * ju2 + jv2 * jv2
        var = self.pixel_std_px**2
        c00, c01, c02 = var * c00, var * c01, var * c02
        c11, c12, c22 = var * c11, var * c12, var * c22
        cov = np.array([[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]])
        return PoseEstimate(pose=pose, cov=cov, n_beacons=n)
