"""Batched forms of the on-board perception algorithms, for N independent AGVs at once.

The batched Corridor-v0 steps N AGVs in lockstep; these kernels do for all of them at once what
the scalar on-board code does for one, on arrays with a leading N axis (K measured beacons per
AGV, padded, with a validity mask):

- :func:`plane_points_batch`: :func:`agvsim.perception.localiser.plane_points` (level mount);
- :func:`consistent_mask`: :func:`agvsim.perception.consistency.consistent_subset`;
- :func:`locate_batch`: :meth:`agvsim.perception.localiser.Localiser.locate_on_plane`;
- :func:`plausible_batch`: ``Perception._plausible`` (:mod:`agvsim.perception.pipeline`);
- :func:`propagate_batch` and :class:`BatchPoseFilter`: :func:`~agvsim.perception.pose_filter.
  propagate` and :class:`~agvsim.perception.pose_filter.PoseFilter`.

The scalar functions are the reference: the tests (``tests/test_perception_batched.py``) compare
these with them row by row. The results agree to a few units in the last place, not always bit
for bit: NumPy's vectorised ``arctan2``, ``hypot``, ``tan`` and ``**`` are not libm's, and
:func:`locate_batch` sums the covariance in another (algebraically equal) order. No Python loop
runs over N; the few loops are over K or over the drop iterations of the consistency check.
Pure NumPy, never MuJoCo.
"""

from __future__ import annotations

import math

import numpy as np

from agvsim.control.path import wrap_angle
from agvsim.perception.consistency import _spectral_norm
from agvsim.perception.geometry import CAMERA_YAW_OFFSET_RAD
from agvsim.perception.lens import Lens
from agvsim.perception.pose_filter import _R_FLOOR
from agvsim.perception.relocalise import distance_tolerance

_CLOSE_M = 0.05  # Perception._plausible: a fix this close to the prediction is plausible ...
_CLOSE_RAD = math.radians(2.0)  # ... if its yaw is this close too
_CHI2_3_999 = 16.27  # else its Mahalanobis distance² within χ²(3) at 99.9 %


def plane_points_batch(
    lens: Lens, uv: np.ndarray, heights_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels onto their ceiling planes, with d(plane)/d(pixel), for a level mount.

    :func:`agvsim.perception.localiser.plane_points` on arrays (a tilted mount's
    :func:`~agvsim.perception.localiser.tilted_plane_points` is not batched).

    Args:
        lens: the lens model (any of :data:`agvsim.perception.lens.LENS_MODELS`).
        uv: (N, K, 2) pixels; NaN entries (padding) give NaN.
        heights_m: (N, K) height of each point's plane above the lens centre (broadcast).

    Returns:
        (N, K, 2) plane points (X, Y) (m, camera frame) and (N, K, 2, 2) their Jacobians,
        ``jac[..., a, b] = ∂plane_a / ∂pixel_b``; NaN where the scalar gives NaN (the ray misses
        the plane, cos θ ≤ 1e-9, or the pixel lies outside the image circle).
    """
    uv = np.asarray(uv, dtype=np.float64)
    du = uv[..., 0] - lens.cx
    dv = uv[..., 1] - lens.cy
    r = np.hypot(du, dv)
    t = np.asarray(lens.radius_to_theta(r), dtype=np.float64)
    cos = np.cos(t)
    # NaN heights make NaN rows (NaN θ does that by itself; cos ≤ 1e-9 with a finite θ not).
    h = np.where(cos > 1e-9, heights_m, np.nan)
    dtheta_dr = 1.0 / np.asarray(lens.radius_slope(t), dtype=np.float64)
    tan = np.tan(t)
    axis = r == 0.0
    on_axis = bool(axis.any())
    rs = np.where(axis, 1.0, r) if on_axis else r
    g = h * tan / rs
    gp_r = h * (rs * dtheta_dr / (cos * cos) - tan) / rs**3  # g′/r
    if on_axis:  # tan θ / r → θ′(0)
        g = np.where(axis, h * dtheta_dr, g)
        gp_r = np.where(axis, 0.0, gp_r)
    gx, gy = gp_r * du, gp_r * dv
    cross = gx * dv
    plane = np.empty((*g.shape, 2))
    plane[..., 0] = g * du
    plane[..., 1] = g * dv
    jac = np.empty((*g.shape, 2, 2))
    jac[..., 0, 0] = g + gx * du
    jac[..., 0, 1] = jac[..., 1, 0] = cross
    jac[..., 1, 1] = g + gy * dv
    return plane, jac


def consistent_mask(
    ids: np.ndarray,
    valid: np.ndarray,
    plane: np.ndarray,
    jac: np.ndarray,
    d_map: np.ndarray,
    plain_tol: np.ndarray,
    pixel_std_px: float,
) -> np.ndarray:
    """The measured beacons whose distances to each other agree with the map, per AGV.

    For each row, :func:`~agvsim.perception.consistency.consistent_subset` on the row's valid
    entries in order. Every pair of every row is tested at once against the plain tolerance;
    the drop loop (widened tolerance, drop the beacon in most disagreeing pairs) runs, vectorised
    over them, only on the rows where some pair disagrees: at most K − 1 passes.

    Args:
        ids: (N, K) map ids of the measured beacons (anything where not valid).
        valid: (N, K) bool, the measured entries.
        plane: (N, K, 2) their ceiling-plane coordinates (:func:`plane_points_batch`).
        jac: (N, K, 2, 2) their d(plane)/d(pixel).
        d_map: (B, B) mapped distances between beacons (m), by map id.
        plain_tol: (B, B) the tolerance of each mapped distance without pixel noise
            (``distance_tolerance(d_map, 0, 0)``).
        pixel_std_px: the pixel noise, which widens the tolerance where the plain one fails.

    Returns:
        (N, K) bool: the entries kept (a subset of ``valid``).
    """
    valid = np.asarray(valid, dtype=bool)
    k = valid.shape[1]
    d_map = np.asarray(d_map, dtype=np.float64)
    plain_tol = np.asarray(plain_tol, dtype=np.float64)
    nb = d_map.shape[0]
    # Every row's pairs j ≤ i at once (the diagonal too: NaN disagrees with itself), component-
    # major: (pairs, N).
    ii, jj = _pairs(k)
    ids_t = np.where(valid, ids, 0).T.astype(np.intp)
    flat = np.take(ids_t, ii, axis=0) * nb + np.take(ids_t, jj, axis=0)  # d_map[ids_i, ids_j]
    p_t = np.ascontiguousarray(np.asarray(plane, dtype=np.float64).transpose(2, 1, 0))
    dx, dy = np.take(p_t, ii, axis=1) - np.take(p_t, jj, axis=1)
    off = np.abs(np.hypot(dx, dy) - d_map.ravel()[flat])
    valid_t = valid.T
    fails = np.take(valid_t, ii, axis=0) & np.take(valid_t, jj, axis=0)
    fails &= ~(off <= plain_tol.ravel()[flat])
    bad_rows = np.flatnonzero(fails.any(axis=0))
    keep = valid.copy()
    if bad_rows.size:  # only the rows that disagree (rare): the drop loop
        keep[bad_rows] = _drop_loop(
            ids_t[:, bad_rows].T,
            valid[bad_rows],
            plane[bad_rows],
            jac[bad_rows],
            d_map,
            plain_tol,
            pixel_std_px,
        )
    return keep


def _drop_loop(
    ids: np.ndarray,
    valid: np.ndarray,
    plane: np.ndarray,
    jac: np.ndarray,
    d_map: np.ndarray,
    plain_tol: np.ndarray,
    pixel_std_px: float,
) -> np.ndarray:
    """consistent_subset's drop loop, vectorised over rows (:func:`consistent_mask`'s args)."""
    k = valid.shape[1]
    flat = ids[:, :, None] * d_map.shape[0] + ids[:, None, :]  # [i, j]: (ids_i, ids_j)
    dm = d_map.ravel()[flat]
    plain = plain_tol.ravel()[flat]
    diff = plane[:, :, None, :] - plane[:, None, :, :]  # [i, j] = p_i − p_j
    raw = np.abs(np.hypot(diff[..., 0], diff[..., 1]) - dm)
    # off[i][j] = off[j][i] is the j ≤ i one (d_map row ids_i).
    off = np.where(_lower(k), raw, raw.transpose(0, 2, 1))
    sigma = pixel_std_px * _spectral_norm(jac.reshape(-1, 2, 2)).reshape(-1, k)
    widened = distance_tolerance(dm, sigma[:, :, None], sigma[:, None, :])
    fails_plain, fails_wide = ~(off <= plain), ~(off <= widened)
    sub = valid.copy()
    active = sub.sum(axis=1) >= 2
    for _ in range(k - 1):
        if not active.any():
            break
        both = sub[:, :, None] & sub[:, None, :]
        drop = active & (both & fails_plain).any(axis=(1, 2))
        bad = (both & fails_wide).sum(axis=2)  # per kept i, its disagreeing kept pairs
        drop &= bad.any(axis=1)
        worst = np.argmax(bad, axis=1)  # the first of the most (non-kept rows count 0)
        rows = np.flatnonzero(drop)
        sub[rows, worst[rows]] = False
        active = drop & (sub.sum(axis=1) >= 2)
    return sub


_PAIRS: dict[int, tuple[np.ndarray, np.ndarray]] = {}
_DIAG = (np.arange(3), np.arange(3))
_C_ROWS, _C_COLS = np.triu_indices(3)  # locate_batch's C = Σ G Gᵀ: its upper triangle
# Flat (row-major) indices into S for its adjugate (BatchPoseFilter.update): X[i, c+1], Y[i, c+2],
# X[i, c+2], Y[i, c+1] with X[i] = column i+1, Y[i] = column i+2; S[r, c] is flat 3r + c.
_IC = np.indices((3, 3)).reshape(2, 9)
_ADJ = np.stack(
    [
        3 * ((_IC[1] + 1) % 3) + (_IC[0] + 1) % 3,
        3 * ((_IC[1] + 2) % 3) + (_IC[0] + 2) % 3,
        3 * ((_IC[1] + 2) % 3) + (_IC[0] + 1) % 3,
        3 * ((_IC[1] + 1) % 3) + (_IC[0] + 2) % 3,
    ]
)


def _pairs(k: int) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (i, j ≤ i) of K entries, as index arrays (kept once per K)."""
    pairs = _PAIRS.get(k)
    if pairs is None:
        pairs = _PAIRS[k] = np.tril_indices(k)
    return pairs


def _lower(k: int) -> np.ndarray:
    """(K, K) bool, True on and below the diagonal (j ≤ i)."""
    return np.tri(k, dtype=bool)


def locate_batch(
    world_xy: np.ndarray,
    plane: np.ndarray,
    jac: np.ndarray,
    mask: np.ndarray,
    offset_xy_m: tuple[float, float],
    pixel_std_px: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The AGV poses from their measured beacons: ``Localiser.locate_on_plane`` per row.

    Two entries use eq. 6 (the first two masked entries, in order), more the rigid (Kabsch) fit;
    the camera pose goes to the body pose through the mount (``CAMERA_YAW_OFFSET_RAD`` and
    ``offset_xy_m``). The covariance is the scalar's var·Σ_k J_k J_kᵀ, summed in another order:
    each J_k = E·G_k, with E = [[−R(θ), v]] (3×3, v the yaw column) the same for every beacon of
    a row, so Σ_k J_k J_kᵀ = E (Σ_k G_k G_kᵀ) Eᵀ.

    Args:
        world_xy: (N, K, 2) map (x, y) of the measured beacons.
        plane: (N, K, 2) their plane coordinates (:func:`plane_points_batch`).
        jac: (N, K, 2, 2) their d(plane)/d(pixel).
        mask: (N, K) bool, the entries to use.
        offset_xy_m: the lens centre in the body frame (``CameraMount.offset_xy_m``).
        pixel_std_px: the assumed pixel noise (``Localiser.pixel_std_px``).

    Returns:
        pose (N, 3) (x, y, yaw wrapped), cov (N, 3, 3), n_used (N,) int (masked entries) and
        ok (N,) bool. Rows not ok (fewer than two entries, a masked input not finite, all plane
        points coinciding) hold garbage.
    """
    mask = np.asarray(mask, dtype=bool)
    n_rows, k = mask.shape
    # Component-major (8, K, N): wx, wy, cx, cy, ∂X/∂u, ∂X/∂v, ∂Y/∂u, ∂Y/∂v.
    x = np.empty((8, k, n_rows))
    x[:2] = np.asarray(world_xy).transpose(2, 1, 0)
    x[2:4] = np.asarray(plane).transpose(2, 1, 0)
    x[4:] = np.asarray(jac).reshape(n_rows, k, 4).transpose(2, 1, 0)
    m = mask.T
    finite = np.logical_and.reduce(np.isfinite(x), axis=0)
    use = m & finite
    xz = np.where(use, x, 0.0)
    n = m.sum(axis=0)
    ok = (n >= 2) & ~(m & ~finite).any(axis=0)
    nf = np.maximum(n, 1).astype(np.float64)
    # The rigid fit (localiser._kabsch), every row.
    mwx, mwy, mcx, mcy = xz[:4].sum(axis=1) / nf
    dwx, dwy = (xz[0] - mwx) * use, (xz[1] - mwy) * use
    dcx, dcy = (xz[2] - mcx) * use, (xz[3] - mcy) * use
    sn = (dcx * dwy - dcy * dwx).sum(axis=0)
    cs = (dcx * dwx + dcy * dwy).sum(axis=0)
    theta = np.arctan2(sn, cs)
    c, s = np.cos(theta), np.sin(theta)
    x0, y0 = mwx - (c * mcx - s * mcy), mwy - (s * mcx + c * mcy)
    q = sn * sn + cs * cs
    qs = np.where(q == 0.0, 1.0, q)
    hx, hy = (cs * dwy - sn * dwx) / qs, (-cs * dwx - sn * dwy) / qs  # ∂θ/∂c_k
    weight = use / nf  # ∂t/∂c_k = −R/n − ...: each beacon's share of −R
    two = n == 2
    if two.any():  # eq. 6 on the first two entries, where there are two
        fit = (x0, y0, theta, c, s, mcx, mcy, hx, hy, weight, q)
        x0, y0, theta, c, s, mcx, mcy, hx, hy, weight, q = _eq6(xz, m, two, fit)
    ok &= q != 0.0
    theta = wrap_angle(theta)
    # The body pose (CameraMount.body_from_camera_xy): p = p0 − R(yaw) o, yaw = θ − 90°.
    yaw = theta - CAMERA_YAW_OFFSET_RAD
    cy, sy = np.cos(yaw), np.sin(yaw)
    ox, oy = offset_xy_m
    pose = np.empty((n_rows, 3))
    pose[:, 0] = x0 - (cy * ox - sy * oy)
    pose[:, 1] = y0 - (sy * ox + cy * oy)
    pose[:, 2] = wrap_angle(yaw)
    alpha = (sy * ox + cy * oy) + (s * mcx + c * mcy)  # e0 − (J R m)_x
    beta = -(cy * ox - sy * oy) - (c * mcx - s * mcy)  # e1 − (J R m)_y
    cov = _pose_cov(xz[4:], hx, hy, weight, c, s, alpha, beta, pixel_std_px**2)
    return pose, cov, n, ok


def _eq6(
    xz: np.ndarray, m: np.ndarray, two: np.ndarray, fit: tuple[np.ndarray, ...]
) -> tuple[np.ndarray, ...]:
    """Eq. 6 and its derivative (localiser.eq6_two_beacons, _eq6_grads) in the rows ``two``.

    Args:
        xz: (8, K, N) the inputs, zero where not used.
        m: (K, N) the mask.
        two: (N,) the rows with two entries.
        fit: the rigid fit's (x0, y0, θ, cos θ, sin θ, anchor x, anchor y, ∂θ/∂c_k (x, y),
            −R share, q).

    Returns:
        ``fit`` with the rows ``two`` replaced by eq. 6's: the anchor is beacon 1, which takes
        the whole −R share.
    """
    k, n_rows = m.shape
    rows = np.arange(k)[:, None]
    i0 = np.argmax(m, axis=0)
    i1 = np.argmax(m & (rows > i0), axis=0)
    flat = xz[:4].reshape(4, k * n_rows)
    cols = np.arange(n_rows)
    first_pt = np.take(flat, i0 * n_rows + cols, axis=1)
    x1, y1, u1, v1 = first_pt
    dx, dy, du, dv = np.take(flat, i1 * n_rows + cols, axis=1) - first_pt
    th = np.arctan2(dy, dx) - np.arctan2(dv, du)
    c6, s6 = np.cos(th), np.sin(th)
    q6 = du * du + dv * dv
    qs = np.where(q6 == 0.0, 1.0, q6)
    first = rows == i0
    sign = (rows == i1) - first.astype(np.float64)  # ∂θ/∂c2 = −∂θ/∂c1
    x0, y0, theta, c, s, mcx, mcy, hx, hy, weight, q = fit
    return (
        np.where(two, x1 - u1 * c6 + v1 * s6, x0),  # eq. 6
        np.where(two, y1 - u1 * s6 - v1 * c6, y0),  # eq. 6
        np.where(two, th, theta),
        np.where(two, c6, c),
        np.where(two, s6, s),
        np.where(two, u1, mcx),
        np.where(two, v1, mcy),
        np.where(two, sign * (dv / qs), hx),
        np.where(two, sign * (-du / qs), hy),
        np.where(two, first, weight),
        np.where(two, q6, q),
    )


def _pose_cov(
    jac: np.ndarray,
    hx: np.ndarray,
    hy: np.ndarray,
    weight: np.ndarray,
    c: np.ndarray,
    s: np.ndarray,
    alpha: np.ndarray,
    beta: np.ndarray,
    var: float,
) -> np.ndarray:
    """var·Σ_k J_k J_kᵀ, J_k = ∂pose/∂pixel_k, for the fit or eq. 6.

    ∂(x0, y0)/∂c_k = −w_k R − (J R m) h_kᵀ (J the +90° turn, m the anchor, w_k the −R share)
    and ∂θ/∂c_k = h_kᵀ; the body pose adds (e0, e1) h_kᵀ. So J_k = E G_k with
    E = [[−c, s, α], [−s, −c, β], [0, 0, 1]] and G_k = [w_k P_k; h_kᵀ P_k] (3×2), P_k the plane
    Jacobian: Σ_k J_k J_kᵀ = E C Eᵀ with C = Σ_k G_k G_kᵀ.

    Args:
        jac: (4, K, N) the plane Jacobians (∂X/∂u, ∂X/∂v, ∂Y/∂u, ∂Y/∂v), zero where not used.
        hx: (K, N) ∂θ/∂c_k, x.
        hy: (K, N) its y.
        weight: (K, N) w_k.
        c: (N,) cos θ.
        s: (N,) sin θ.
        alpha: (N,) α.
        beta: (N,) β.
        var: the pixel variance.

    Returns:
        (N, 3, 3).
    """
    k, n_rows = weight.shape
    g = np.empty((3, 2, k, n_rows))
    g[:2] = (weight * jac).reshape(2, 2, k, n_rows)  # w_k P_k
    g[2] = hx * jac[0:2] + hy * jac[2:4]  # h_kᵀ P_k
    # C's six entries (00, 01, 02, 11, 12, 22), each summed over the beacons and both pixel axes.
    prod = np.take(g, _C_ROWS, axis=0) * np.take(g, _C_COLS, axis=0)
    c00, c01, c02, c11, c12, c22 = prod.reshape(6, 2 * k, n_rows).sum(axis=1)
    # E C Eᵀ: C's columns times E's rows.
    e00, e01 = -c * c00 + s * c01 + alpha * c02, -c * c01 + s * c11 + alpha * c12
    e10, e11 = -s * c00 - c * c01 + beta * c02, -s * c01 - c * c11 + beta * c12
    v02 = -c * c02 + s * c12 + alpha * c22
    v12 = -s * c02 - c * c12 + beta * c22
    cov = np.empty((len(c), 3, 3))
    cov[:, 0, 0] = var * (-c * e00 + s * e01 + alpha * v02)
    cov[:, 0, 1] = cov[:, 1, 0] = var * (-s * e00 - c * e01 + beta * v02)
    cov[:, 1, 1] = var * (-s * e10 - c * e11 + beta * v12)
    cov[:, 0, 2] = cov[:, 2, 0] = var * v02
    cov[:, 1, 2] = cov[:, 2, 1] = var * v12
    cov[:, 2, 2] = var * c22
    return cov


def plausible_batch(
    fix_pose: np.ndarray, fix_cov: np.ndarray, pred_pose: np.ndarray, pred_cov: np.ndarray
) -> np.ndarray:
    """Whether each fix is plausible given its prediction: ``Perception._plausible`` per row.

    A fix within 5 cm / 2° of the prediction, or within its 99.9 % ellipsoid: r·S⁻¹r ≤ 16.27 with
    S = the two covariances' sum (LAPACK's solve, as the scalar; a singular S is not plausible).

    Args:
        fix_pose: (N, 3) the fixes.
        fix_cov: (N, 3, 3) their covariances.
        pred_pose: (N, 3) the predictions.
        pred_cov: (N, 3, 3) their covariances.

    Returns:
        (N,) bool.
    """
    r = np.asarray(fix_pose, dtype=np.float64) - pred_pose
    r[:, 2] = wrap_angle(r[:, 2])
    out = (np.hypot(r[:, 0], r[:, 1]) < _CLOSE_M) & (np.abs(r[:, 2]) < _CLOSE_RAD)
    far = np.flatnonzero(~out)
    if not far.size:
        return out
    rf, sf = r[far], pred_cov[far] + fix_cov[far]
    try:
        d2 = (rf * np.linalg.solve(sf, rf[..., None])[..., 0]).sum(axis=1)
    except np.linalg.LinAlgError:  # some S singular: row by row (rare)
        d2 = np.empty(len(far))
        for i in range(len(far)):
            try:
                d2[i] = rf[i] @ np.linalg.solve(sf[i], rf[i])
            except np.linalg.LinAlgError:
                d2[i] = np.inf
    out[far] = d2 <= _CHI2_3_999
    return out


def propagate_batch(
    pose: np.ndarray, v_left: np.ndarray, v_right: np.ndarray, dt: float, gauge_m: float
) -> np.ndarray:
    """Differential-drive dead reckoning (midpoint yaw): :func:`~.pose_filter.propagate` per row.

    Args:
        pose: (N, 3) (x, y, yaw).
        v_left: (N,) left track speeds (m/s).
        v_right: (N,) right track speeds.
        dt: the step (s).
        gauge_m: the (effective) track gauge.

    Returns:
        (N, 3) the poses after ``dt``, yaw wrapped.
    """
    v = 0.5 * (v_left + v_right)
    w = (v_right - v_left) / gauge_m
    yaw = pose[:, 2]
    mid = yaw + 0.5 * w * dt
    out = np.empty((len(yaw), 3))
    out[:, 0] = pose[:, 0] + v * np.cos(mid) * dt
    out[:, 1] = pose[:, 1] + v * np.sin(mid) * dt
    out[:, 2] = wrap_angle(yaw + w * dt)
    return out


class BatchPoseFilter:
    """N :class:`~agvsim.perception.pose_filter.PoseFilter` EKFs over (x, y, yaw).

    The same model and the same arithmetic as the scalar filter, row by row.

    Args:
        n: number of filters.
        effective_gauge_m: v_yaw = (v_right − v_left) / gauge.
        speed_noise: standard deviation of the odometry speed error, as a fraction of the speed.
        yaw_rate_noise_rps: standard deviation of the yaw-rate error (rad/s) at full differential.
        slip_noise: standard deviation of the forward-speed error per m/s of track-speed
            difference (skid slip).
        random_walk_m: position random walk, m/√s.
        random_walk_rad: yaw random walk, rad/√s.

    Attributes:
        x: (N, 3) the states (yaw not necessarily wrapped: :meth:`estimate` wraps it).
        p: (N, 3, 3) their covariances.
    """

    def __init__(
        self,
        n: int,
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
        self.x = np.zeros((n, 3))
        self.p = np.zeros((n, 3, 3))

    def reset(self, rows: np.ndarray, pose: np.ndarray, cov: np.ndarray) -> None:
        """Re-seeds some filters (``PoseFilter.reset``).

        Args:
            rows: a bool mask (N,) or int indices (M,) of the filters.
            pose: (M, 3) their poses.
            cov: (M, 3, 3) their covariances.
        """
        self.x[rows] = pose
        self.p[rows] = cov

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """The estimates (copies): pose (N, 3) with the yaw wrapped, cov (N, 3, 3)."""
        x = self.x.copy()
        x[:, 2] = wrap_angle(x[:, 2])
        return x, self.p.copy()

    def predict(self, v_left: np.ndarray, v_right: np.ndarray, dt: float) -> None:
        """Propagates every filter with its measured track speeds (N,) over ``dt`` seconds."""
        v = 0.5 * (v_left + v_right)
        w = (v_right - v_left) / self.gauge
        mid = self.x[:, 2] + 0.5 * w * dt
        self.x = propagate_batch(self.x, v_left, v_right, dt, self.gauge)
        cm, sm = np.cos(mid), np.sin(mid)
        sv = (self.speed_noise * np.abs(v) + self.slip_noise * np.abs(v_right - v_left)) * dt + 1e-4
        sw = self.yaw_rate_noise * dt + 0.5 * np.abs(w) * dt
        walk_xy = self.random_walk_m**2 * dt
        # P ← F P Fᵀ + Q with F = I + (a, b, 0) in the yaw column, Q diagonal (as the scalar).
        a, b = -v * sm * dt, v * cm * dt
        p00, p01, p02, p10, p11, p12, p20, p21, p22 = self.p.reshape(-1, 9).T
        r00, r01, r02 = p00 + a * p20, p01 + a * p21, p02 + a * p22  # rows of F P
        r10, r11, r12 = p10 + b * p20, p11 + b * p21, p12 + b * p22
        new = np.empty_like(self.p)
        new[:, 0, 0] = r00 + a * r02 + ((sv * cm) ** 2 + walk_xy + 1e-8)
        new[:, 0, 1] = r01 + b * r02
        new[:, 0, 2] = r02
        new[:, 1, 0] = r10 + a * r12
        new[:, 1, 1] = r11 + b * r12 + ((sv * sm) ** 2 + walk_xy + 1e-8)
        new[:, 1, 2] = r12
        new[:, 2, 0] = p20 + a * p22
        new[:, 2, 1] = p21 + b * p22
        new[:, 2, 2] = p22 + (sw**2 + self.random_walk_rad**2 * dt)
        self.p = new

    def update(self, rows: np.ndarray, fix_pose: np.ndarray, fix_cov: np.ndarray) -> np.ndarray:
        """Corrects the filters ``rows`` with their vision fixes (``PoseFilter.update``).

        The scalar's arithmetic, written out on arrays of the rows updated.

        Args:
            rows: (N,) bool, the filters with a fix.
            fix_pose: (N, 3) the fixes (read only where ``rows``).
            fix_cov: (N, 3, 3) their covariances (the measurement noise).

        Returns:
            (N,) bool, the filters updated: ``rows`` less those whose innovation covariance is
            singular (left unchanged, where the scalar filter raises).
        """
        idx = np.flatnonzero(rows)
        done = np.zeros(len(self.x), dtype=bool)
        if not idx.size:
            return done
        p = np.ascontiguousarray(self.p[idx].transpose(1, 2, 0))  # (3, 3, M)
        r = np.array(np.asarray(fix_cov)[idx].transpose(1, 2, 0), dtype=np.float64)
        r[_DIAG] += _R_FLOOR
        x, p_new, det = _ekf_update(
            p, r, self.x[idx].T, np.asarray(fix_pose, dtype=np.float64)[idx].T
        )
        good = det != 0.0
        idx = idx[good]
        done[idx] = True
        self.x[idx] = x.T[good]
        self.p[idx] = p_new.transpose(2, 0, 1)[good]
        return done


def _ekf_update(
    p: np.ndarray, r: np.ndarray, x: np.ndarray, f: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``PoseFilter.update`` on (3, 3, M) covariances P, R (R floored), (3, M) state and fix.

    The scalar's arithmetic in the scalar's order, on component-major matrices.

    Returns:
        The new state (3, M), covariance (3, 3, M) and det S (M,): rows with det S = 0 hold
        garbage.
    """
    sf = (p + r).reshape(9, -1)
    # S⁻¹ by its adjugate: adj[i, c] = X[i, c+1] Y[i, c+2] − X[i, c+2] Y[i, c+1], X[i] and Y[i]
    # S's columns i+1 and i+2 (mod 3), as the scalar's a_ic.
    adj = np.take(sf, _ADJ[0], axis=0) * np.take(sf, _ADJ[1], axis=0)
    adj -= np.take(sf, _ADJ[2], axis=0) * np.take(sf, _ADJ[3], axis=0)
    det = sf[0] * adj[0] + sf[1] * adj[3] + sf[2] * adj[6]
    inv = (adj / np.where(det == 0.0, 1.0, det)).reshape(3, 3, -1)
    k = _matmul(p, inv)  # K = P S⁻¹
    y = f - x
    y[2] = wrap_angle(y[2])
    xn = x + k[:, 0] * y[0] + k[:, 1] * y[1] + k[:, 2] * y[2]
    xn[2] = wrap_angle(xn[2])
    # Joseph's form with M = I − K: P ← M P Mᵀ + K R Kᵀ, summed as the scalar.
    m = -k
    m[_DIAG] = 1.0 - k[_DIAG]
    q, w = _matmul(m, p), _matmul(k, r)
    pn = q[:, None, 0] * m[None, :, 0]
    pn = pn + q[:, None, 1] * m[None, :, 1] + q[:, None, 2] * m[None, :, 2]
    pn = pn + w[:, None, 0] * k[None, :, 0] + w[:, None, 1] * k[None, :, 1]
    pn = pn + w[:, None, 2] * k[None, :, 2]
    return xn, pn, det


def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A B for (3, 3, M) component-major matrices, summed left to right as the scalar code."""
    return a[:, None, 0] * b[None, 0] + a[:, None, 1] * b[None, 1] + a[:, None, 2] * b[None, 2]
