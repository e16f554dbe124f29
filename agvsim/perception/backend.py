"""Perception's tracking back end, compiled (numba): one implementation for one env and for N.

Per frame, while the estimate is trusted (:class:`agvsim.perception.pipeline.Perception`'s
steps 2 and 4, its module docstring):

- :func:`select`: every beacon in the predicted camera frame (level or tilted mount), the
  landmark groups to track (keep the current group while it is in the valid zone, else the next
  along the way), the wanted beacons' predicted pixels and their association gates;
- :func:`associate`: the analytic sensor's detections matched to the wanted beacons (the
  candidate of the beacon's colour nearest its pixel within its gate, the last of equals); the
  rendered sensor's particle filters do this step instead, in Python;
- :func:`fix`: the measured beacons' ceiling-plane points, the consistency check against the
  map, the localisation (eq. 6 for two beacons, the rigid fit for more, with the covariance to
  first order) and the plausibility test against the prediction.

The numbers are those of the plain-float Python these kernels replaced, bit for bit (the same
IEEE operations in the same order; :func:`hypot` is CPython's ``math.hypot``, which is not
libm's, and ``x ** 2`` and ``x ** 3`` call libm's pow as Python's do), except the plausibility
test's 3×3 solve (LAPACK's before; the EKF update's inverse now), which only decides a bound.
Arrays for the map, the mount and the lens come from :class:`BackEnd`, made once per perception
stack.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
from numba import njit

from agvsim.control.path import wrap
from agvsim.perception.geometry import CAMERA_YAW_OFFSET_RAD, CameraMount, LandmarkMap
from agvsim.perception.lens import (
    _KIND,
    _NEWTON_MAX_ITER,
    _NEWTON_TOL,
    LENS_MODELS,
    Lens,
    unit_radius,
    unit_slope,
    unit_theta,
)
from agvsim.perception.onboard_core import inverse3
from agvsim.perception.pose_filter import PoseEstimate

__all__ = [
    "DISTANCE_TOL_M",
    "DISTANCE_TOL_SHARE",
    "NOISE_SIGMAS",
    "BackEnd",
    "distance_tolerance",
    "eq6",
    "kabsch",
    "lens_array",
    "level_plane_points",
    "locate",
    "plane_points",
]

# A distance between two beacons measured on the ceiling agrees with the map within this much,
# plus a share of the distance (scale errors of the lens), plus 4 σ of the measurement noise (the
# consistency check here, and the relocalisation's group search).
DISTANCE_TOL_M = 0.05
DISTANCE_TOL_SHARE = 0.05
NOISE_SIGMAS = 4.0


@njit(cache=True)
def distance_tolerance(d_map: np.ndarray, sigma_a: np.ndarray, sigma_b: np.ndarray) -> np.ndarray:
    """How far a measured distance may be from the mapped ``d_map`` (m), given point errors.

    Arrays or floats (compiled for each), for the kernels and for Python alike.
    """
    return DISTANCE_TOL_M + DISTANCE_TOL_SHARE * d_map + NOISE_SIGMAS * np.hypot(sigma_a, sigma_b)


# The lens array: kind (the model's place in LENS_MODELS: 0 equidistant ... 4 Kannala-Brandt),
# cx, cy, f, θ's edge, r's edge, r(fov/2), Kannala-Brandt's k1..k4, and 3.0 (read at run time:
# ``r ** lens[_THREE]`` calls libm's pow, as Python's ``r**3`` does). The places of kind and k
# are agvsim.perception.lens's (its formulas read them), and kernels elsewhere (numba caches a
# caller with the constants it read) compiled these: the places stay.
_CX, _CY, _F, _T_EDGE, _R_EDGE, _R_MAX, _HALF_FOV, _THREE = 1, 2, 3, 4, 5, 6, 7, 12
# The config array: mount height, lens offset (x, y), valid zone, gate px per m, pixel σ and σ²
# (Python's **), whether the mount is tilted (1.0) and its tilt T (row-major).
_H, _OX, _OY, _ZONE, _PX_PER_M, _STD, _VAR, _TILTED, _T = 0, 1, 2, 3, 4, 5, 6, 7, 8
_CFG_WIDTH = 17
_CLOSE_M = 0.05  # a fix this close to the prediction is plausible ...
_CLOSE_RAD = math.radians(2.0)  # ... if its yaw is this close too
_CHI2_3_999 = 16.27  # else its Mahalanobis distance² within χ²(3) at 99.9 %
_DBL_MIN = 2.2250738585072014e-308


# --- plain floats as Python has them -------------------------------------------------------------


@njit(cache=True)
def _mul(x: float, y: float) -> tuple[float, float]:
    """x·y as a double-length (hi, lo) (Dekker's mul12, Veltkamp's split)."""
    t = x * 134217729.0
    xh = t - (t - x)
    xl = x - xh
    t = y * 134217729.0
    yh = t - (t - y)
    yl = y - yh
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@njit(cache=True)
def hypot(x: float, y: float) -> float:
    """CPython 3.11's ``math.hypot(x, y)``, which differs from libm's in the last place at times.

    Its ``vector_norm``: exact scaling, double-length squares and one correction step.
    """
    if math.isinf(x) or math.isinf(y):
        return math.inf
    if math.isnan(x) or math.isnan(y):
        return math.nan
    top = max(abs(x), abs(y))
    if top == 0.0:
        return top
    factor = 1.0
    e = math.frexp(top)[1]
    if e < -1023:  # subnormal: scaled into the normals first
        x, y, factor = x / _DBL_MIN, y / _DBL_MIN, _DBL_MIN
        e = math.frexp(top / _DBL_MIN)[1]
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (x * scale, y * scale):
        hi, lo = _mul(v, v)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _mul(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return factor * (h / scale)


# --- the lens's radial map (agvsim.perception.lens's formulas, one float at a time) ---------------


_unit_radius = njit(cache=True)(unit_radius)
_unit_slope = njit(cache=True)(unit_slope)
_closed_theta = njit(cache=True)(unit_theta)


@njit(cache=True)
def _unit_theta(lens: np.ndarray, rho: float) -> float:
    if lens[_KIND] != 4.0:
        return _closed_theta(lens, rho)
    # Newton in a bisection bracket (Lens._unit_theta's, one float at a time).
    lo, hi = 0.0, lens[_HALF_FOV]
    t = min(max(rho, lo), hi)
    for _ in range(_NEWTON_MAX_ITER):
        err = _unit_radius(lens, t) - rho
        if err < 0.0:
            lo = t
        elif err > 0.0:
            hi = t
        t_new = t - err / _unit_slope(lens, t)
        if not (lo <= t_new <= hi):
            t_new = 0.5 * (lo + hi)
        done = abs(t_new - t) <= _NEWTON_TOL
        t = t_new
        if done:
            break
    return t


@njit(cache=True)
def _radius(lens: np.ndarray, t: float) -> float:
    """r(θ), NaN outside [0, fov/2] (Lens.theta_to_radius)."""
    if not 0.0 <= t <= lens[_T_EDGE]:
        return math.nan
    return lens[_F] * _unit_radius(lens, t)


@njit(cache=True)
def _theta(lens: np.ndarray, r: float) -> float:
    """θ(r), NaN outside the image circle (Lens.radius_to_theta)."""
    if not 0.0 <= r <= lens[_R_EDGE]:
        return math.nan
    return _unit_theta(lens, min(r, lens[_R_MAX]) / lens[_F])


# --- step 2: the groups, the wanted beacons, their pixels and gates -------------------------------


@njit(cache=True)
def _choose(
    pose: np.ndarray,
    cfg: np.ndarray,
    theta: np.ndarray,
    near: np.ndarray,
    current: int,
    track_groups: int,
    gptr: np.ndarray,
    gmem: np.ndarray,
    centres: np.ndarray,
) -> tuple[int, list[int]]:
    """The groups to track: (the current group, -1 for none in the zone; the groups tracked).

    A group is in the zone when its worst beacon is. Keep the current group while it is, else
    switch to the next along the way (ahead of the AGV and nearest the axis); then the others
    nearest the axis, up to ``track_groups`` in all.
    """
    ng, zone = len(gptr) - 1, cfg[_ZONE]
    worst = np.full(ng, math.inf)
    in_zone = np.zeros(ng, np.bool_)
    for g in range(ng):
        if not near[g]:
            continue
        w = -math.inf
        for k in range(gptr[g], gptr[g + 1]):
            w = max(w, theta[gmem[k]])
        if w <= zone:
            worst[g], in_zone[g] = w, True
    groups = [0 for _ in range(0)]
    if not in_zone.any():
        return -1, groups
    if current < 0 or not in_zone[current]:
        fx, fy = math.cos(pose[2]), math.sin(pose[2])
        ox, oy = cfg[_OX], cfg[_OY]
        lx, ly = pose[0] + fx * ox - fy * oy, pose[1] + fy * ox + fx * oy  # the lens
        ahead = np.zeros(ng, np.bool_)
        for g in range(ng):
            ahead[g] = in_zone[g] and (centres[g, 0] - lx) * fx + (centres[g, 1] - ly) * fy > -0.5
        pool = ahead if ahead.any() else in_zone
        current, best = -1, math.inf
        for g in range(ng):
            if pool[g] and (current < 0 or worst[g] < best):
                current, best = g, worst[g]
    groups.append(current)
    left = in_zone.copy()
    left[current] = False
    while len(groups) < track_groups:  # the first of equals first: a stable order
        pick, best = -1, math.inf
        for g in range(ng):
            if left[g] and (pick < 0 or worst[g] < best):
                pick, best = g, worst[g]
        if pick < 0:
            break
        left[pick] = False
        groups.append(pick)
    return current, groups


@njit(cache=True)
def select(
    pose: np.ndarray,
    cov: np.ndarray,
    current: int,
    track_groups: int,
    lens: np.ndarray,
    cfg: np.ndarray,
    xyz: np.ndarray,
    reach2: np.ndarray,
    gptr: np.ndarray,
    gmem: np.ndarray,
    bptr: np.ndarray,
    bgrp: np.ndarray,
    centres: np.ndarray,
):
    """The groups to track from the predicted pose, and their beacons' pixels and gates.

    Args:
        pose: (3,) the predicted pose.
        cov: (3, 3) its covariance.
        current: the group being tracked (-1: none).
        track_groups: how many groups at most.
        lens: :func:`lens_array`.
        cfg: :attr:`BackEnd.cfg`.
        xyz: (B, 3) the map.
        reach2: (B,) each beacon's zone radius², horizontally from the lens (inf: unknown).
        gptr: (G + 1,) pointers into gmem, each group's beacon ids.
        gmem: the groups' beacon ids.
        bptr: (B + 1,) pointers into bgrp, each beacon's groups.
        bgrp: the beacons' groups.
        centres: (G, 2) the groups' centres.

    Returns:
        (current group after the choice (-1: none in the zone), (T,) groups tracked, (W,) the
        wanted beacons in order, (W, 2) their predicted pixels, (W,) their gates (px)).
    """
    # Every beacon in the camera frame: its (a, b), its off-axis angle θ, and whether a group
    # may be in the zone (one of its beacons is, or it is empty). θ is inf where the beacon is
    # not imaged or (a level mount) lies beyond its zone radius ``reach2``: outside the valid
    # zone either way, which is all that the groups' choice asks.
    nb, ng = len(xyz), len(gptr) - 1
    c, s = math.cos(pose[2]), math.sin(pose[2])
    ox, oy, h, zone, edge = cfg[_OX], cfg[_OY], cfg[_H], cfg[_ZONE], lens[_HALF_FOV]
    x0, y0 = pose[0] + c * ox - s * oy, pose[1] + s * ox + c * oy
    tilted, t = cfg[_TILTED] != 0.0, cfg[_T:]
    cam = np.zeros((nb, 2))
    theta = np.full(nb, math.inf)
    near = np.zeros(ng, np.bool_)
    for g in range(ng):
        near[g] = gptr[g + 1] == gptr[g]  # an empty group is always a candidate
    for i in range(nb):
        dx, dy = xyz[i, 0] - x0, xyz[i, 1] - y0
        if not tilted and dx * dx + dy * dy > reach2[i]:
            continue
        a, b, z = c * dy - s * dx, -c * dx - s * dy, xyz[i, 2] - h
        if tilted:  # into the tilted camera frame: Tᵀ q
            a, b, z = (
                t[0] * a + t[3] * b + t[6] * z,
                t[1] * a + t[4] * b + t[7] * z,
                t[2] * a + t[5] * b + t[8] * z,
            )
        cam[i, 0], cam[i, 1] = a, b
        th = math.atan2(hypot(a, b), z)
        if th > edge:
            th = math.inf
        elif th <= zone:
            for k in range(bptr[i], bptr[i + 1]):
                near[bgrp[k]] = True
        theta[i] = th
    current, groups = _choose(pose, cfg, theta, near, current, track_groups, gptr, gmem, centres)
    n_wanted = 0
    for g in groups:
        n_wanted += gptr[g + 1] - gptr[g]
    wanted = np.zeros(n_wanted, np.int64)
    pix = np.zeros((n_wanted, 2))
    gates = np.zeros(n_wanted)
    # The gates: 3 (a + b r) + 4 px, at least 6, r px from the centre; a the position's
    # uncertainty in pixels (~f/d px per metre), b the heading's (rad) turning a beacon about
    # the centre.
    sxy = math.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)) * cfg[_PX_PER_M]
    syaw = math.sqrt(max(cov[2, 2], 0.0))
    cx, cy, k = lens[_CX], lens[_CY], 0
    for g in groups:
        for m in range(gptr[g], gptr[g + 1]):
            i = gmem[m]
            # The lens' r(θ), then u = cx + r cos φ, v = cy + r sin φ (docs/architecture.md#frames).
            r = _radius(lens, theta[i])
            phi = math.atan2(cam[i, 1], cam[i, 0])
            u, v = cx + r * math.cos(phi), cy + r * math.sin(phi)
            wanted[k], pix[k, 0], pix[k, 1] = i, u, v
            gates[k] = max(6.0, 3.0 * (sxy + syaw * hypot(u - cx, v - cy)) + 4.0)
            k += 1
    return current, np.array(groups, np.int64), wanted, pix, gates


@njit(cache=True)
def associate(
    colours: np.ndarray,
    uv: np.ndarray,
    wanted_colours: np.ndarray,
    pix: np.ndarray,
    gates: np.ndarray,
) -> np.ndarray:
    """Each wanted beacon's detection (-1: none).

    The one of its colour nearest its pixel within its gate, the last of equals.

    Args:
        colours: (K,) the detections' colours.
        uv: (K, 2) their pixels.
        wanted_colours: (W,) the wanted beacons' colours.
        pix: (W, 2) their predicted pixels (:func:`select`).
        gates: (W,) their gates (px).
    """
    out = np.full(len(pix), -1, np.int64)
    for w in range(len(pix)):
        u, v, best_d = pix[w, 0], pix[w, 1], gates[w]
        for k in range(len(uv)):
            if colours[k] != wanted_colours[w]:
                continue
            d = hypot(uv[k, 0] - u, uv[k, 1] - v)
            if d <= best_d:
                out[w], best_d = k, d
    return out


# --- step 4: plane points, consistency, the fix, plausibility -------------------------------------


@njit(cache=True)
def plane_points(
    lens: np.ndarray, uv: np.ndarray, heights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels onto their ceiling planes, with d(plane)/d(pixel).

    Returns:
        (K, 2) plane points and (K, 4) Jacobians (∂X/∂u, ∂X/∂v, ∂Y/∂u, ∂Y/∂v), NaN where the
        ray misses the plane or the pixel lies outside the image circle.
    """
    n = len(uv)
    plane, jac = np.full((n, 2), math.nan), np.full((n, 4), math.nan)
    cx, cy = lens[_CX], lens[_CY]
    for k in range(n):
        x, y = uv[k, 0] - cx, uv[k, 1] - cy
        rk = hypot(x, y)
        t = _theta(lens, rk)
        cos = math.cos(t)
        if not cos > 1e-9:  # the ray misses the plane, or the pixel is outside the circle
            continue
        dtheta_dr = 1.0 / (lens[_F] * _unit_slope(lens, t))  # t is in [0, fov/2]: θ(r)'s
        h = heights[k]
        if rk == 0.0:  # on the axis: tan θ / r → θ′(0)
            g, gp_r = h * dtheta_dr, 0.0
        else:
            tan = math.tan(t)
            g = h * tan / rk
            gp_r = h * (rk * dtheta_dr / (cos * cos) - tan) / rk ** lens[_THREE]  # g′/r
        cross = gp_r * x * y
        plane[k, 0], plane[k, 1] = g * x, g * y
        jac[k, 0], jac[k, 1], jac[k, 2], jac[k, 3] = (
            g + gp_r * x * x,
            cross,
            cross,
            g + gp_r * y * y,
        )
    return plane, jac


@njit(cache=True)
def _consistent(
    ids: np.ndarray,
    plane: np.ndarray,
    jac: np.ndarray,
    d_map: np.ndarray,
    plain_tol: np.ndarray,
    pixel_std: float,
) -> list[int]:
    """The indices of the beacons whose distances to each other agree with the map (in order).

    A wrong association shows as pairs whose distance differs from the mapped one; the beacon
    in most such pairs goes first (the widened tolerance of the pixel noise where the plain
    one fails).
    """
    n = len(ids)
    # Symmetric (negation is exact): each pair once. The diagonal too: NaN disagrees with itself.
    off = np.zeros((n, n))
    agree = True
    for i in range(n):
        for j in range(i + 1):
            dx, dy = plane[i, 0] - plane[j, 0], plane[i, 1] - plane[j, 1]
            o = abs(hypot(dx, dy) - d_map[ids[i], ids[j]])
            off[i, j] = off[j, i] = o
            agree = agree and o <= plain_tol[ids[i], ids[j]]
    keep = list(range(n))
    if agree:
        return keep
    # The noise term only widens the tolerance: from the Jacobians' spectral norms (NumPy's
    # hypot: libm's).
    sigma = np.zeros(n)
    for i in range(n):
        a, b, c, d = jac[i, 0], jac[i, 1], jac[i, 2], jac[i, 3]
        sigma[i] = pixel_std * (0.5 * (math.hypot(a + d, c - b) + math.hypot(a - d, b + c)))
    widened = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            widened[i, j] = distance_tolerance(d_map[ids[i], ids[j]], sigma[i], sigma[j])
    while len(keep) >= 2:
        for pass_ in range(2):
            worst, most = -1, 0
            for kk in range(len(keep)):
                i, bad = keep[kk], 0
                for j in keep:
                    tol = plain_tol[ids[i], ids[j]] if pass_ == 0 else widened[i, j]
                    if not off[i, j] <= tol:
                        bad += 1
                if bad > most:
                    worst, most = kk, bad
            if worst < 0:
                return keep
        keep.pop(worst)
    return keep


@njit(cache=True)
def eq6(
    x1: float, y1: float, x2: float, y2: float, u1: float, v1: float, u2: float, v2: float
) -> tuple[float, float, float]:
    """The paper's eq. 6 as written (§5.1).

    The camera's (x0, y0, θ) from two beacons' world (x, y) and camera-frame plane coordinates
    k·(x″, y″), metres. Eq. 6 gives the camera's world position (x0, y0) and the angle θ between
    the world and camera frames from two beacons with world coordinates (x1, y1), (x2, y2) and
    rectified camera coordinates (x1″, y1″), (x2″, y2″) at scale k (metres per rectified pixel):

        θ  = atan((y2 − y1)/(x2 − x1)) − atan((y2″ − y1″)/(x2″ − x1″))
        x0 = x1 − k x1″ cos θ + k y1″ sin θ
        y0 = y1 − k x1″ sin θ − k y1″ cos θ

    i.e. p0 = p1 − R(θ) k p1″. The paper's matrix [[−cos θ, sin θ], [−sin θ, −cos θ]] is
    R(θ + π). We take k·(x″, y″) to be the beacon's position (X, Y) on the ceiling plane in the
    camera frame (:func:`agvsim.perception.rectify.pixels_to_plane`) and use atan2 for the full
    circle; :func:`locate` converts the camera pose to the body pose with the known mounting
    (:class:`CameraMount`): the camera's xy axes are the body's turned by +90°, a proper
    rotation, so no mirror enters.
    """
    theta = math.atan2(y2 - y1, x2 - x1) - math.atan2(v2 - v1, u2 - u1)
    c, s = math.cos(theta), math.sin(theta)
    x0 = x1 - u1 * c + v1 * s  # eq. 6
    y0 = y1 - u1 * s - v1 * c  # eq. 6
    return x0, y0, wrap(theta)


@njit(cache=True)
def kabsch(world: np.ndarray, plane: np.ndarray) -> tuple[float, ...]:
    """The least-squares rigid fit world ≈ R(θ) plane + t (no scale).

    Returns:
        (tx, ty, θ unwrapped, Σ dc × dw, Σ dc · dw, and the means: world's x, y, plane's x, y).
    """
    n = len(plane)
    mwx = mwy = mcx = mcy = 0.0
    for k in range(n):
        mwx += world[k, 0]
        mwy += world[k, 1]
        mcx += plane[k, 0]
        mcy += plane[k, 1]
    mwx, mwy, mcx, mcy = mwx / n, mwy / n, mcx / n, mcy / n
    # maximise Σ dw · R dc: θ = atan2(Σ dc × dw, Σ dc · dw)
    sn = cs = 0.0
    for k in range(n):
        dcx, dcy = plane[k, 0] - mcx, plane[k, 1] - mcy
        dwx, dwy = world[k, 0] - mwx, world[k, 1] - mwy
        sn += dcx * dwy - dcy * dwx
        cs += dcx * dwx + dcy * dwy
    theta = math.atan2(sn, cs)
    c, s = math.cos(theta), math.sin(theta)
    return mwx - (c * mcx - s * mcy), mwy - (s * mcx + c * mcy), theta, sn, cs, mwx, mwy, mcx, mcy


@njit(cache=True)
def locate(
    world: np.ndarray, plane: np.ndarray, jac: np.ndarray, cfg: np.ndarray
) -> tuple[bool, np.ndarray, np.ndarray]:
    """The AGV pose and covariance from N ≥ 2 beacons on their planes.

    Two beacons use eq. 6 as written, more the rigid fit; the covariance propagates the
    isotropic pixel noise to first order, J Σ Jᵀ with J = ∂pose/∂pixel: the plane points'
    Jacobians times the derivative of eq. 6 or of the fit at the solution.

    Args:
        world: (N, 2) the beacons' map (x, y).
        plane: (N, 2) their plane points (:func:`plane_points`).
        jac: (N, 4) their Jacobians.
        cfg: :attr:`BackEnd.cfg`.

    Returns:
        (located, (3,) pose, (3, 3) covariance); False for a degenerate geometry.
    """
    n = len(plane)
    pose, cov = np.zeros(3), np.zeros((3, 3))
    if n < 2 or not (np.isfinite(plane).all() and np.isfinite(jac).all()):
        return False, pose, cov
    grads = np.zeros((n, 6))
    if n == 2:  # eq. 6, and its derivative with respect to the two plane points
        u1, v1, u2, v2 = plane[0, 0], plane[0, 1], plane[1, 0], plane[1, 1]
        x0, y0, theta = eq6(world[0, 0], world[0, 1], world[1, 0], world[1, 1], u1, v1, u2, v2)
        # θ = const − atan2(dv, du); p0 = p1 − R(θ) c1: ∂p0/∂c1 = −R − (J R c1) ∂θ/∂c1.
        du, dv = u2 - u1, v2 - v1
        q = du * du + dv * dv
        if q == 0.0:
            return False, pose, cov
        hx, hy = dv / q, -du / q  # ∂θ/∂c2 = −∂θ/∂c1
        c, s = math.cos(theta), math.sin(theta)
        ax, ay = -(s * u1 + c * v1), c * u1 - s * v1  # J R c1
        grads[0, 0], grads[0, 1], grads[0, 2] = -c + ax * hx, s + ax * hy, -s + ay * hx
        grads[0, 3], grads[0, 4], grads[0, 5] = -c + ay * hy, -hx, -hy
        grads[1, 0], grads[1, 1], grads[1, 2] = -ax * hx, -ax * hy, -ay * hx
        grads[1, 3], grads[1, 4], grads[1, 5] = -ay * hy, hx, hy
    else:  # the rigid fit, and its derivative
        x0, y0, theta, sn, cs, mwx, mwy, mcx, mcy = kabsch(world, plane)
        q = sn * sn + cs * cs
        if q == 0.0:  # θ undefined: all points coincide
            return False, pose, cov
        c, s = math.cos(theta), math.sin(theta)
        # dθ = (C dS − S dC)/(S² + C²), ∂S/∂c_k = (dwy_k, −dwx_k), ∂C/∂c_k = (dwx_k, dwy_k);
        # t = m_w − R(θ) m_c: ∂t/∂c_k = −R/n − (J R m_c) ∂θ/∂c_k, J the +90° turn.
        ax, ay = -(s * mcx + c * mcy), c * mcx - s * mcy  # J R m_c
        for k in range(n):
            dwx, dwy = world[k, 0] - mwx, world[k, 1] - mwy
            hx = (cs * dwy - sn * dwx) / q
            hy = (-cs * dwx - sn * dwy) / q
            grads[k, 0], grads[k, 1] = -c / n - ax * hx, s / n - ax * hy
            grads[k, 2], grads[k, 3] = -s / n - ay * hx, -c / n - ay * hy
            grads[k, 4], grads[k, 5] = hx, hy
        theta = wrap(theta)
    # Body pose (CameraMount.body_from_camera_xy): p = p0 − R(yaw) o, yaw = θ − 90°.
    yaw = theta - CAMERA_YAW_OFFSET_RAD
    c, s = math.cos(yaw), math.sin(yaw)
    ox, oy = cfg[_OX], cfg[_OY]
    pose[0], pose[1], pose[2] = x0 - (c * ox - s * oy), y0 - (s * ox + c * oy), wrap(yaw)
    e0, e1 = s * ox + c * oy, -(c * ox - s * oy)  # ∂p/∂yaw
    # Σ_k J_k J_kᵀ, J_k = ∂pose/∂plane_k (3×2) · ∂plane_k/∂pixel_k (2×2).
    c00 = c01 = c02 = c11 = c12 = c22 = 0.0
    for k in range(n):
        gxx, gxy, gyx, gyy, hx, hy = (
            grads[k, 0], grads[k, 1], grads[k, 2], grads[k, 3], grads[k, 4], grads[k, 5]
        )  # fmt: skip
        pxu, pxv, pyu, pyv = jac[k, 0], jac[k, 1], jac[k, 2], jac[k, 3]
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
    var = cfg[_VAR]
    c00, c01, c02 = var * c00, var * c01, var * c02
    c11, c12, c22 = var * c11, var * c12, var * c22
    cov[0, 0], cov[0, 1], cov[0, 2] = c00, c01, c02
    cov[1, 0], cov[1, 1], cov[1, 2] = c01, c11, c12
    cov[2, 0], cov[2, 1], cov[2, 2] = c02, c12, c22
    return True, pose, cov


@njit(cache=True)
def _plausible(
    fix_pose: np.ndarray, fix_cov: np.ndarray, pred_pose: np.ndarray, pred_cov: np.ndarray
) -> bool:
    """A fix within 5 cm / 2° of the prediction, or within its 99.9 % ellipsoid."""
    x, y = fix_pose[0] - pred_pose[0], fix_pose[1] - pred_pose[1]
    yaw = wrap(fix_pose[2] - pred_pose[2])
    if hypot(x, y) < _CLOSE_M and abs(yaw) < _CLOSE_RAD:
        return True
    # d² = rᵀ S⁻¹ r, S = P + R (S⁻¹ as the EKF's update has it).
    s = pred_cov + fix_cov
    det, i00, i01, i02, i10, i11, i12, i20, i21, i22 = inverse3(
        s[0, 0], s[0, 1], s[0, 2], s[1, 0], s[1, 1], s[1, 2], s[2, 0], s[2, 1], s[2, 2]
    )
    if det == 0.0:
        return False  # singular
    d2 = x * (i00 * x + i01 * y + i02 * yaw) + y * (i10 * x + i11 * y + i12 * yaw)
    d2 += yaw * (i20 * x + i21 * y + i22 * yaw)
    return d2 <= _CHI2_3_999


@njit(cache=True)
def fix(
    ids: np.ndarray,
    plane: np.ndarray,
    jac: np.ndarray,
    pred_pose: np.ndarray,
    pred_cov: np.ndarray,
    cfg: np.ndarray,
    xyz: np.ndarray,
    d_map: np.ndarray,
    plain_tol: np.ndarray,
) -> tuple[int, np.ndarray, np.ndarray]:
    """Step 4: the fix from the measured beacons that agree with the map, if plausible.

    Args:
        ids: (M,) the measured beacons' map ids.
        plane: (M, 2) their plane points (:func:`plane_points`).
        jac: (M, 4) their Jacobians.
        pred_pose: (3,) the prediction.
        pred_cov: (3, 3) its covariance.
        cfg: :attr:`BackEnd.cfg`.
        xyz: (B, 3) the map.
        d_map: (B, B) the mapped distances between beacons.
        plain_tol: (B, B) their tolerances without pixel noise.

    Returns:
        (beacons used, 0 for no fix; (3,) pose; (3, 3) covariance).
    """
    keep = _consistent(ids, plane, jac, d_map, plain_tol, cfg[_STD])
    n = len(keep)
    if n < 2:
        return 0, np.zeros(3), np.zeros((3, 3))
    world, kplane, kjac = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 4))
    for k in range(n):
        world[k] = xyz[ids[keep[k]], :2]
        kplane[k], kjac[k] = plane[keep[k]], jac[keep[k]]
    located, pose, cov = locate(world, kplane, kjac, cfg)
    if not located or not _plausible(pose, cov, pred_pose, pred_cov):
        return 0, pose, cov  # none, or inconsistent with where we are: a wrong association
    return n, pose, cov


def lens_array(lens: Lens) -> np.ndarray:
    """The kernels' array of a lens (its model, centre, focal length, edges, coefficients)."""
    return np.array(
        [
            float(LENS_MODELS.index(lens.model)),
            lens.cx,
            lens.cy,
            lens.focal_px,
            lens._theta_edge,
            lens._radius_edge,
            lens.max_radius_px,
            lens.half_fov_rad,
            *lens.k,
            3.0,
        ]
    )


def level_plane_points(
    mount: CameraMount, lens: np.ndarray, uv: np.ndarray, heights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`plane_points` for any mount.

    A tilted one's pixels are first moved to where a level camera would see them
    (:meth:`~agvsim.perception.geometry.CameraMount.level_pixels`) and the Jacobians chained,
    ∂plane/∂pixel = ∂plane/∂level · ∂level/∂pixel.
    """
    if mount.tilt is None:
        return plane_points(lens, uv, heights)
    level, d = mount.level_pixels(uv)
    plane, jac = plane_points(lens, level, heights)
    a, b, c, e = jac[:, 0], jac[:, 1], jac[:, 2], jac[:, 3]
    chained = np.stack(
        [
            a * d[:, 0] + b * d[:, 2],
            a * d[:, 1] + b * d[:, 3],
            c * d[:, 0] + e * d[:, 2],
            c * d[:, 1] + e * d[:, 3],
        ],
        axis=1,
    )
    return plane, chained


class BackEnd:
    """The arrays the kernels read for one perception stack (its map, mount, lens, settings).

    Worked out once from the map seen through the mount: its positions, its groups (members,
    the groups of each beacon, their centres), the mapped distances between beacons with their
    tolerance without pixel noise, each beacon's valid-zone reach on its plane, and the gate's
    pixels per metre on the ceiling.

    Args:
        landmarks: the beacon map.
        mount: the camera's mounting as calibrated.
        valid_zone_rad, pixel_std_px, track_groups: perception's settings.

    Attributes:
        xyz: (B, 3) the beacons' positions.
        colours: (B,) each beacon's colour class.
        select_args: :func:`select`'s arguments after (pose, cov, current): among them each
            beacon's zone reach², the square of the horizontal distance from the lens beyond
            which it lies outside the valid zone (inf where that is not known: a tilted mount,
            a zone of 90° or more, a beacon not above the lens), and each group's centre (x, y)
            (NaN for an empty group).
        fix_args: :func:`fix`'s arguments after (ids, plane, jac, pred_pose, pred_cov).
        tables: the rows' kernel's (:func:`agvsim.perception.frame_rows.track_rows`).
        key: the tables' content (equal keys: the same arrays, so one call of the rows'
            kernel serves stacks of either: :mod:`agvsim.perception.frame_rows`).
        level: whether the mount is level (the rows' kernel takes only level mounts).
        lens: :func:`lens_array`.
        cfg: the kernels' config array (the mount, the pixel noise, the zone, the gates' scale).
    """

    def __init__(
        self,
        landmarks: LandmarkMap,
        mount: CameraMount,
        valid_zone_rad: float,
        pixel_std_px: float,
        track_groups: int,
    ) -> None:
        xyz = self.xyz = np.ascontiguousarray(landmarks.xyz(), dtype=np.float64)
        self.mount, self.track_groups, self.level = mount, track_groups, mount.tilt is None
        self.heights = xyz[:, 2] - mount.height_m
        self.lens = lens_array(mount.lens)
        # The config array: the mount, the pixel noise, the zone and the gates' pixels per metre
        # on the ceiling (the focal length over the mean depth of the beacons above the lens, at
        # least 0.3 m).
        depth = xyz[:, 2].mean() if len(xyz) else 0.0
        px_per_m = mount.lens.focal_px / max(depth - mount.height_m, 0.3)
        cfg = self.cfg = np.zeros(_CFG_WIDTH)
        cfg[_H], (cfg[_OX], cfg[_OY]) = mount.height_m, mount.offset_xy_m
        cfg[_ZONE], cfg[_PX_PER_M] = valid_zone_rad, px_per_m
        cfg[_STD], cfg[_VAR] = pixel_std_px, pixel_std_px**2
        if not self.level:
            cfg[_TILTED], cfg[_T : _T + 9] = 1.0, np.array(mount.tilt).ravel()
        members = [[b.id for b in landmarks.group(g)] for g in range(landmarks.n_groups)]
        groups_of: list[list[int]] = [[] for _ in landmarks.beacons]
        for g, m in enumerate(members):
            for i in m:
                groups_of[i].append(g)
        centres = np.full((len(members), 2), math.nan)
        for g, m in enumerate(members):
            if m:
                centres[g] = xyz[m, :2].mean(axis=0)
        gptr, gmem = _csr(members)
        self.colours = np.array([b.colour for b in landmarks.beacons], dtype=np.int64)
        self.max_group = int(np.diff(gptr).max(initial=0))
        xy = xyz[:, :2]
        d_map = np.linalg.norm(xy[:, None] - xy[None], axis=2)
        no_noise = np.zeros(())
        plain_tol = distance_tolerance(d_map, no_noise, no_noise)
        # A beacon whose horizontal distance from the lens exceeds its plane's zone radius
        # h·tan(zone) (with a relative 1e-6 to spare) lies outside the valid zone. Only for a
        # level mount, a zone short of 90° and beacons above the lens; the others get an
        # infinite radius.
        reach2 = np.full(len(xyz), math.inf)
        if self.level and 0.0 < valid_zone_rad < math.pi / 2:
            up = self.heights > 0.0
            reach2[up] = (self.heights[up] * math.tan(valid_zone_rad) * (1.0 + 1e-6) + 1e-6) ** 2
        self.select_args = (
            track_groups,
            self.lens,
            cfg,
            xyz,
            reach2,
            gptr,
            gmem,
            *_csr(groups_of),
            centres,
        )
        self.fix_args = (cfg, xyz, d_map, plain_tol)
        self.tables = (*self.select_args[1:], d_map, plain_tol, self.colours, self.heights)
        digest = hashlib.blake2b(np.array([track_groups, self.level], np.int64).tobytes())
        for a in self.tables:
            digest.update(np.array(a.shape, np.int64).tobytes())
            digest.update(a.tobytes())
        self.key = digest.hexdigest()

    def locate(self, world_xyz: np.ndarray, uv: np.ndarray) -> PoseEstimate | None:
        """The AGV pose from N ≥ 2 beacons measured in the fish-eye image (paper §5.1, eq. 6).

        Two beacons use eq. 6 as written (:func:`eq6`); more use the least-squares rigid fit.
        The covariance propagates an isotropic pixel noise through the whole computation to
        first order, J Σ Jᵀ with J = ∂pose/∂pixel, analytic: the lens' pixel-to-plane Jacobian
        times the derivative of eq. 6 or of the rigid fit at the solution (:func:`locate`).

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
        plane, jac = level_plane_points(self.mount, self.lens, uv, heights)
        located, pose, cov = locate(np.ascontiguousarray(world[:, :2]), plane, jac, self.cfg)
        return PoseEstimate(pose=pose, cov=cov, n_beacons=len(world)) if located else None


def _csr(rows: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
    """Lists of ints as (pointers (len + 1,), values) int64 arrays."""
    ptr = np.zeros(len(rows) + 1, np.int64)
    ptr[1:] = np.cumsum([len(r) for r in rows])
    flat = np.array([v for r in rows for v in r], dtype=np.int64)
    return ptr, flat
