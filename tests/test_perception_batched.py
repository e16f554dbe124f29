"""The batched perception kernels against the scalar on-board code, row by row."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agvsim.perception.batched import (
    BatchPoseFilter,
    consistent_mask,
    locate_batch,
    plane_points_batch,
    plausible_batch,
    propagate_batch,
)
from agvsim.perception.consistency import consistent_subset
from agvsim.perception.geometry import CameraMount
from agvsim.perception.lens import LENS_MODELS, make_lens
from agvsim.perception.localiser import Localiser, plane_points
from agvsim.perception.pipeline import Perception
from agvsim.perception.pose_filter import PoseEstimate, PoseFilter, propagate
from agvsim.perception.relocalise import distance_tolerance
from agvsim.scenario import camera_lens, load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper_corridor.yaml"
K = 6
COUNTS = (0, 1, 2, 3, 4, 6)
RTOL = ATOL = 1e-12


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SCENARIO)


@pytest.fixture(scope="module")
def mount(scenario):
    return CameraMount(
        lens=camera_lens(scenario.camera),
        height_m=scenario.camera.height_m,
        offset_xy_m=(0.3, 0.05),
    )


def _map(rng):
    """A corridor of two-beacon groups every 2 m, faces at about 2.9 m."""
    xs = np.repeat(np.arange(1.0, 25.0, 2.0), 2)
    ys = np.tile([-0.2, 0.2], len(xs) // 2)
    zs = 2.9 + rng.uniform(-0.02, 0.02, len(xs))
    xyz = np.stack([xs, ys, zs], axis=1)
    d_map = np.linalg.norm(xyz[:, None, :2] - xyz[None, :, :2], axis=2)
    return xyz, d_map, distance_tolerance(d_map, np.zeros(()), np.zeros(()))


def _frames(mount, xyz, rng, n=60):
    """Random frames: (N, K) ids, valid, uv (NaN padding), heights; some corrupted entries."""
    ids = np.full((n, K), -1)
    valid = np.zeros((n, K), dtype=bool)
    uv = np.full((n, K, 2), np.nan)
    heights = np.full((n, K), np.nan)
    for row in range(n):
        count = COUNTS[row % len(COUNTS)]
        pose = np.array([rng.uniform(3.0, 20.0), rng.uniform(-0.3, 0.3), rng.uniform(-3.2, 3.2)])
        near = np.argsort(np.hypot(xyz[:, 0] - pose[0], xyz[:, 1] - pose[1]))[:count]
        slots = np.sort(rng.choice(K, size=count, replace=False))
        px, _ = mount.project(pose, xyz[near])
        px = px + rng.normal(0.0, 0.4, px.shape)
        ids[row, slots], valid[row, slots] = near, True
        uv[row, slots] = px
        heights[row, slots] = xyz[near, 2] - mount.height_m
        if count >= 3 and row % 4 == 3:  # a wrong association: one beacon far off
            uv[row, slots[rng.integers(count)]] += rng.choice([-1, 1], 2) * rng.uniform(25, 60, 2)
        if count >= 2 and row % 7 == 5:  # a beacon whose ray misses the plane (NaN)
            uv[row, slots[0]] = [mount.lens.cx + 300.0, mount.lens.cy + 250.0]
        if count >= 3 and row % 11 == 2:  # a NaN pixel in a valid entry
            uv[row, slots[-1]] = np.nan
    return ids, valid, uv, heights


@pytest.fixture(scope="module")
def world(mount):
    rng = np.random.default_rng(7)
    xyz, d_map, plain_tol = _map(rng)
    ids, valid, uv, heights = _frames(mount, xyz, rng)
    plane, jac = plane_points_batch(mount.lens, uv, heights)
    return xyz, d_map, plain_tol, ids, valid, uv, heights, plane, jac


def _scalar_rows(lens, uv, heights, valid):
    """plane_points row by row on the valid entries: (N, K, 2) and (N, K, 2, 2), NaN elsewhere."""
    plane = np.full(uv.shape, np.nan)
    jac = np.full((*uv.shape[:2], 2, 2), np.nan)
    for row in range(len(uv)):
        idx = np.flatnonzero(valid[row])
        p, j = plane_points(lens, uv[row, idx].tolist(), heights[row, idx].tolist())
        plane[row, idx] = np.array(p).reshape(-1, 2)
        jac[row, idx] = np.array(j).reshape(-1, 2, 2)
    return plane, jac


def test_plane_points_paper_lens(mount, world):
    *_, valid, uv, heights, plane, jac = world
    sp, sj = _scalar_rows(mount.lens, uv, heights, valid)
    np.testing.assert_allclose(plane, sp, rtol=RTOL, atol=ATOL)  # NaN where NaN
    np.testing.assert_allclose(jac, sj, rtol=RTOL, atol=ATOL)
    assert np.isnan(plane[~valid]).all() and np.isnan(jac[~valid]).all()
    assert np.isnan(plane[valid]).any() and np.isfinite(plane[valid]).any()


@pytest.mark.parametrize("model", LENS_MODELS)
def test_plane_points_lens_models(model):
    kb = (-0.01, 0.002, 0.0, 0.0) if model == "kannala_brandt" else (0.0, 0.0, 0.0, 0.0)
    fov = 180.0 if model == "orthographic" else 185.0
    lens = make_lens(model, fov_deg=fov, kb_coeffs=kb)
    rng = np.random.default_rng(3)
    uv = np.stack([lens.cx, lens.cy]) + rng.uniform(-320, 320, (40, 5, 2))
    uv[0, 0] = [lens.cx, lens.cy]  # on the axis
    uv[1, 1] = [lens.cx + 0.7, lens.cy]
    uv[2, :2] = np.nan  # padding
    heights = rng.uniform(1.5, 2.5, (40, 5))
    plane, jac = plane_points_batch(lens, uv, heights)
    sp, sj = _scalar_rows(lens, uv, heights, np.isfinite(uv).all(axis=2))
    np.testing.assert_allclose(plane, sp, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(jac, sj, rtol=RTOL, atol=ATOL)
    assert np.isnan(plane).any() and np.isfinite(plane).sum() > 100


def _reference_keep(ids, valid, plane, jac, d_map, plain_tol, pixel_std_px):
    keep = np.zeros_like(valid)
    for row in range(len(valid)):
        idx = np.flatnonzero(valid[row])
        kept = consistent_subset(
            ids[row, idx].tolist(),
            [tuple(p) for p in plane[row, idx].tolist()],
            [tuple(j) for j in jac[row, idx].reshape(-1, 4).tolist()],
            d_map.tolist(),
            plain_tol.tolist(),
            pixel_std_px,
        )
        keep[row, idx[kept]] = True
    return keep


def test_consistent_mask(world):
    _, d_map, plain_tol, ids, valid, _, _, plane, jac = world
    keep = consistent_mask(ids, valid, plane, jac, d_map, plain_tol, 0.4)
    ref = _reference_keep(ids, valid, plane, jac, d_map, plain_tol, 0.4)
    np.testing.assert_array_equal(keep, ref)
    assert (keep <= valid).all()
    assert (keep != valid).sum() >= 5  # something was dropped
    # The usual frame: all agree.
    good = ~(keep != valid).any(axis=1)
    np.testing.assert_array_equal(
        consistent_mask(ids[good], valid[good], plane[good], jac[good], d_map, plain_tol, 0.4),
        valid[good],
    )


def _check_locate(mount, xyz, ids, plane, jac, mask, std=0.4):
    world_xy = xyz[np.where(mask, ids, 0), :2]
    pose, cov, n_used, ok = locate_batch(world_xy, plane, jac, mask, mount.offset_xy_m, std)
    loc = Localiser(mount, std)
    n_ok = 0
    for row in range(len(mask)):
        idx = np.flatnonzero(mask[row])
        assert n_used[row] == len(idx)
        fix = loc.locate_on_plane(
            xyz[ids[row, idx]].tolist(),
            [tuple(p) for p in plane[row, idx].tolist()],
            [tuple(j) for j in jac[row, idx].reshape(-1, 4).tolist()],
        )
        assert ok[row] == (fix is not None), row
        if fix is None:
            continue
        n_ok += 1
        np.testing.assert_allclose(pose[row], fix.pose, rtol=RTOL, atol=ATOL)
        np.testing.assert_allclose(cov[row], fix.cov, rtol=RTOL, atol=ATOL)
        # Tighter than atol on these small numbers: relative to the matrix.
        assert np.abs(cov[row] - fix.cov).max() <= 1e-12 * np.abs(fix.cov).max()
    return n_ok, ok


def test_locate_batch(mount, world):
    xyz, d_map, plain_tol, ids, valid, _, _, plane, jac = world
    keep = consistent_mask(ids, valid, plane, jac, d_map, plain_tol, 0.4)
    n_ok, ok = _check_locate(mount, xyz, ids, plane, jac, keep)
    assert n_ok >= 25
    assert {2, 3, 4, 6} <= set(keep[ok].sum(axis=1).tolist())
    # Unchecked entries: NaN plane points in the mask make no fix.
    _check_locate(mount, xyz, ids, plane, jac, valid)


def test_locate_batch_degenerate(mount, world):
    xyz, *_, ids, valid, _, _, plane, jac = world
    rows = np.flatnonzero(valid.sum(axis=1) >= 2)[:6]
    ids, valid, plane, jac = ids[rows].copy(), valid[rows], plane[rows].copy(), jac[rows]
    plane[:] = [0.5, -0.25]  # every plane point on one spot (exactly: its mean is it too)
    jac = np.where(np.isfinite(jac), jac, 0.01)
    _, ok = _check_locate(mount, xyz, ids, plane, jac, valid)
    assert not ok.any()


def test_propagate_batch():
    rng = np.random.default_rng(5)
    pose = rng.uniform(-4, 4, (50, 3))
    vl, vr = rng.uniform(-0.5, 0.5, 50), rng.uniform(-0.5, 0.5, 50)
    vr[:5] = vl[:5]
    out = propagate_batch(pose, vl, vr, 0.05, 1.7)
    for i in range(50):
        ref = propagate(*pose[i].tolist(), float(vl[i]), float(vr[i]), 0.05, 1.7)
        np.testing.assert_allclose(out[i], ref, rtol=RTOL, atol=ATOL)


def _random_cov(rng, n, scale):
    a = rng.normal(0.0, 1.0, (n, 3, 3)) * scale
    return a @ a.transpose(0, 2, 1) + np.eye(3) * scale**2


def test_batch_pose_filter():
    rng = np.random.default_rng(11)
    n, kw = 40, {"effective_gauge_m": 1.9, "slip_noise": 0.4, "random_walk_m": 0.02}
    pose0 = rng.uniform(-3, 3, (n, 3))
    cov0 = _random_cov(rng, n, 0.05)
    batch = BatchPoseFilter(n, **kw)
    batch.reset(np.ones(n, dtype=bool), pose0, cov0)
    scalar = [PoseFilter(PoseEstimate(pose0[i], cov0[i], 0), **kw) for i in range(n)]
    for step in range(50):
        vl, vr = rng.uniform(-0.4, 0.4, n), rng.uniform(-0.4, 0.4, n)
        vl[:4] = vr[:4]
        batch.predict(vl, vr, 0.05)
        for i, f in enumerate(scalar):
            f.predict(float(vl[i]), float(vr[i]), 0.05)
        rows = rng.random(n) < 0.4
        fix_pose = batch.x + rng.normal(0.0, 0.05, (n, 3))
        fix_pose[:3, 2] += 2 * math.pi  # yaw wrap
        fix_cov = _random_cov(rng, n, 0.02)
        updated = batch.update(rows, fix_pose, fix_cov)
        np.testing.assert_array_equal(updated, rows)
        for i in np.flatnonzero(rows):
            scalar[i].update(PoseEstimate(fix_pose[i], fix_cov[i], 2))
        if step == 25:  # relocalise a few
            idx = np.array([1, 7, 30])
            pose, cov = rng.uniform(-3, 3, (3, 3)), _random_cov(rng, 3, 0.1)
            batch.reset(idx, pose, cov)
            for j, i in enumerate(idx):
                scalar[i].reset(PoseEstimate(pose[j], cov[j], 0))
        x, p = batch.estimate()
        for i, f in enumerate(scalar):
            est = f.estimate
            np.testing.assert_allclose(x[i], est.pose, rtol=RTOL, atol=ATOL)
            np.testing.assert_allclose(p[i], est.cov, rtol=RTOL, atol=ATOL)
            assert np.abs(p[i] - est.cov).max() <= 1e-12 * np.abs(est.cov).max()
    assert (np.abs(x[:, 2]) <= math.pi).all()


def test_batch_pose_filter_singular():
    batch = BatchPoseFilter(3, effective_gauge_m=1.5)
    batch.reset(np.arange(3), np.zeros((3, 3)), np.stack([np.eye(3) * 0.01] * 3))
    batch.reset(np.array([False, True, False]), np.ones((1, 3)), np.zeros((1, 3, 3)))
    fix_cov = np.stack([np.eye(3) * 0.01, -1e-10 * np.eye(3), np.eye(3) * 0.01])
    before = batch.estimate()
    scalar = PoseFilter(PoseEstimate(np.ones(3), np.zeros((3, 3)), 0), effective_gauge_m=1.5)
    with pytest.raises(np.linalg.LinAlgError):
        scalar.update(PoseEstimate(np.zeros(3), fix_cov[1], 2))
    updated = batch.update(np.ones(3, dtype=bool), np.full((3, 3), 0.1), fix_cov)
    np.testing.assert_array_equal(updated, [True, False, True])
    np.testing.assert_array_equal(batch.x[1], before[0][1])
    np.testing.assert_array_equal(batch.p[1], before[1][1])
    assert not (batch.x[0] == before[0][0]).all()


def test_plausible_batch():
    rng = np.random.default_rng(2)
    sig = 0.03
    rows = []  # (fix pose, fix cov, pred pose, pred cov)
    tiny, wide = np.eye(3) * 1e-8, np.eye(3) * sig**2
    for r, cov in [
        ((0.049, 0.0, 0.0), tiny),  # close
        ((0.0, 0.0501, 0.0), tiny),  # just too far, certain prediction
        ((0.0, 0.0, math.radians(1.95)), tiny),
        ((0.0, 0.0, math.radians(2.05)), tiny),
        ((math.sqrt(16.27 * 0.99 * 2) * sig, 0.0, 0.0), wide),  # just inside the ellipsoid
        ((math.sqrt(16.27 * 1.01 * 2) * sig, 0.0, 0.0), wide),  # just outside
        ((0.0, 0.3, 0.0), np.zeros((3, 3))),  # singular S
        ((0.0, 0.3, 0.0), np.full((3, 3), np.nan)),
    ]:
        base = rng.uniform(-2, 2, 3)
        rows.append((base + r, cov, base, cov))
    base = np.array([1.0, 2.0, math.pi - 0.01])  # across the wrap
    rows.append((base + [0.01, 0.0, 0.015], tiny, base, tiny))
    for _ in range(30):
        base = rng.uniform(-2, 2, 3)
        rows.append((base + rng.normal(0, 0.1, 3), _random_cov(rng, 1, 0.03)[0], base, wide))
    fp, fc, pp, pc = (np.array(a) for a in zip(*rows, strict=True))
    out = plausible_batch(fp, fc, pp, pc)
    ref = [
        Perception._plausible(None, PoseEstimate(fp[i], fc[i], 2), PoseEstimate(pp[i], pc[i], 0))  # type: ignore[arg-type]
        for i in range(len(rows))
    ]
    np.testing.assert_array_equal(out, ref)
    np.testing.assert_array_equal(
        out[:9], [True, False, True, False, True, False, False, False, True]
    )
    assert 3 < out[9:].sum() < 27
    # Without a singular S the batched solve runs at once.
    np.testing.assert_array_equal(plausible_batch(fp[:6], fc[:6], pp[:6], pc[:6]), ref[:6])


def test_consistent_mask_widened():
    """Disagreements the pixel noise explains (kept) and ones it does not (dropped)."""
    rng = np.random.default_rng(4)
    xyz, d_map, plain_tol = _map(rng)
    ids = np.tile([0, 1, 2, 3, 4], (40, 1))
    valid = np.ones((40, 5), dtype=bool)
    valid[::3, 4] = False
    plane = xyz[ids, :2] + rng.normal(0.0, 0.002, (40, 5, 2))
    jac = np.tile(np.eye(2) * 0.01, (40, 5, 1, 1)) * rng.uniform(0.5, 1.5, (40, 5, 1, 1))
    # Beacon 2 moved along the corridor by 0.06-0.12 m: past the plain tolerance to its
    # neighbours (0.05 m + 5 %), some within the widened one (+ 4√2·0.4 px·|J|).
    plane[:, 2, 1] += np.linspace(0.06, 0.12, 40)
    plane[5, 3] = plane[5, 1]  # and one gross error
    keep = consistent_mask(ids, valid, plane, jac, d_map, plain_tol, 0.4)
    ref = _reference_keep(ids, valid, plane, jac, d_map, plain_tol, 0.4)
    np.testing.assert_array_equal(keep, ref)
    assert keep[:, 2].any() and not keep[:, 2].all()
