"""Perception on real rendered frames: recogniser, particle filters, groups, localisation."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from agvsim.control.path import wrap_angle
from agvsim.loop import Loop
from agvsim.perception.backend import BackEnd, eq6, kabsch, lens_array, plane_points
from agvsim.perception.geometry import Beacon, CameraMount, LandmarkMap
from agvsim.perception.lens import LENS_MODELS, make_lens
from agvsim.perception.onboard_core import propagate
from agvsim.perception.pose_filter import PoseEstimate, PoseFilter
from agvsim.perception.recogniser import Recogniser
from agvsim.perception.rectify import pixels_to_plane
from agvsim.perception.tracker import ColourParticleFilter, hsv_bins
from agvsim.scenario import Scenario

HYDRANTS = [
    {"kind": "fire_hydrant", "x_m": 5.0, "side": "left"},
    {"kind": "fire_hydrant", "x_m": 9.0, "side": "right"},
    {"kind": "window", "x_m": 7.0, "side": "right"},
    {"kind": "radiator", "x_m": 11.0, "side": "left"},
]


def _drive(sensor: str, seconds: float, **sections):
    """A straight manual drive at 0.6 m/s; returns the loop's ticks with their frames."""
    data = {
        "mode": "manual",
        "duration_s": seconds,
        "manual": {"schedule": [{"t_s": 0.0, "left_mps": 0.6, "right_mps": 0.6}]},
        "agv": {"start": {"x_m": 1.0, "y_m": 0.15, "yaw_deg": 2.0}},
        **sections,
    }
    sc = Scenario.model_validate(data)
    loop = Loop(sc, sensor, np.random.default_rng(3))
    ticks = [loop.tick() for _ in range(round(seconds / 0.04))]
    loop.close()
    return sc, loop, ticks


@pytest.fixture(scope="module")
def rendered_drive():
    return _drive("rendered", 24.0, corridor={"interference": HYDRANTS})


# --- eq. 6 and the rigid fit -------------------------------------------------------------------


def test_eq6_against_a_hand_computed_pose():
    # Camera at (2, 1), its frame turned by 30°: a beacon at camera-frame (X, Y) sits at
    # (2, 1) + R(30°)(X, Y) in the world.
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    cam1, cam2 = np.array([0.5, 0.0]), np.array([0.5, 0.4])
    world1 = np.array([2 + 0.5 * c, 1 + 0.5 * s])  # (2.4330, 1.25)
    world2 = np.array([2 + 0.5 * c - 0.4 * s, 1 + 0.5 * s + 0.4 * c])  # (2.2330, 1.5964)
    assert world1 == pytest.approx([2.4330127, 1.25])
    assert world2 == pytest.approx([2.2330127, 1.5964102])
    x0, y0, theta = eq6(*world1, *world2, *cam1, *cam2)
    assert (x0, y0) == pytest.approx((2.0, 1.0), abs=1e-12)
    assert theta == pytest.approx(math.radians(30), abs=1e-12)
    # atan2 keeps the full circle: a camera turned by 170°
    c, s = math.cos(math.radians(170)), math.sin(math.radians(170))
    w1 = np.array([c * 0.5, s * 0.5])
    w2 = np.array([c * 0.5 - s * 0.4, s * 0.5 + c * 0.4])
    assert eq6(*w1, *w2, *cam1, *cam2) == pytest.approx((0, 0, math.radians(170)), abs=1e-12)


def test_rigid_fit_and_eq6_agree_on_two_beacons():
    rng = np.random.default_rng(0)
    for _ in range(50):
        theta, t = rng.uniform(-math.pi, math.pi), rng.uniform(-5, 5, 2)
        cam = rng.uniform(-2, 2, (2, 2))
        rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
        world = cam @ rot.T + t
        a = eq6(*world[0], *world[1], *cam[0], *cam[1])
        tx, ty, fit_theta, *_ = kabsch(world, cam)
        b = (tx, ty, wrap_angle(fit_theta))
        assert a == pytest.approx(b, abs=1e-9)
        assert a == pytest.approx((t[0], t[1], theta), abs=1e-9)


def test_localiser_inverts_the_projection_with_a_covariance():
    lens = make_lens("equidistant")
    mount = CameraMount(lens=lens, height_m=0.88, offset_xy_m=(-0.2, 0.0))
    beacons = tuple(
        Beacon(id=i, group=i // 2, colour=i % 2, xyz=np.array([x, y, 2.79]))
        for i, (x, y) in enumerate([(3.8, 0.0), (4.2, 0.0), (5.8, 0.1), (6.2, 0.1)])
    )
    landmarks = LandmarkMap(beacons)
    pose = np.array([4.6, 0.12, math.radians(7.0)])
    uv, _ = mount.project(pose, landmarks.xyz())
    loc = BackEnd(landmarks, mount, math.radians(60.0), 0.5, 2)
    for ids in ([0, 1], [0, 1, 2, 3]):
        est = loc.locate(landmarks.xyz()[ids], uv[ids])
        assert est.pose == pytest.approx(pose, abs=1e-9)
        assert np.all(np.linalg.eigvalsh(est.cov) > 0)
    two = loc.locate(landmarks.xyz()[[0, 1]], uv[[0, 1]])
    four = loc.locate(landmarks.xyz(), uv)
    assert four.cov[2, 2] < two.cov[2, 2]  # a longer baseline pins the heading better
    assert loc.locate(landmarks.xyz()[:1], uv[:1]) is None


def _numerical_cov(
    loc: BackEnd, world: np.ndarray, uv: np.ndarray, h: float, central: bool
) -> np.ndarray:
    """The oracle: σ² J Jᵀ, J = ∂pose/∂pixel by finite differences of the whole localiser."""

    def pose(p: np.ndarray) -> np.ndarray:
        return loc.locate(world, p).pose

    base = pose(uv)
    jac = np.empty((3, uv.size))
    for k in range(uv.size):
        up, down = uv.copy(), uv.copy()
        up.flat[k] += h
        down.flat[k] -= h
        diff = pose(up) - (pose(down) if central else base)
        diff[2] = wrap_angle(diff[2])
        jac[:, k] = diff / (2 * h if central else h)
    return 0.4**2 * jac @ jac.T  # the pixel σ the test's back end is given


def _lens(model: str):
    kw = {"fov_deg": 180.0} if model == "orthographic" else {}
    if model == "kannala_brandt":
        kw["kb_coeffs"] = (-0.02, 0.003, 0.0, 0.0)
    return make_lens(model, **kw)


@pytest.mark.parametrize("model", LENS_MODELS)
def test_analytic_covariance_matches_numerical_differences(model):
    # Noisy pixels (non-zero residuals: eq. 6 and the rigid fit differ there), 2 to 6 beacons at
    # uneven heights, poses all round the circle, an off-centre lens.
    mount = CameraMount(lens=_lens(model), height_m=0.88, offset_xy_m=(-0.2, 0.05))
    loc = BackEnd(LandmarkMap(()), mount, 0.0, 0.4, 2)  # its locate takes any beacons
    rng = np.random.default_rng(7)
    checked = 0
    for n in (2, 2, 3, 4, 6):
        for _ in range(6):
            pose = np.array([rng.uniform(0, 10), rng.uniform(-1, 1), rng.uniform(-3.1, 3.1)])
            xy = pose[:2] + rng.uniform(-1.5, 1.5, (n, 2))
            world = np.column_stack([xy, rng.uniform(2.6, 2.9, n)])
            uv = mount.project(pose, world)[0] + rng.normal(0.0, 0.5, (n, 2))
            est = loc.locate(world, uv)
            assert est is not None and est.n_beacons == n
            scale = np.abs(est.cov).max()
            central = _numerical_cov(loc, world, uv, 1e-4, central=True)
            assert np.abs(est.cov - central).max() <= 1e-5 * scale
            # The numerical covariance this replaces differenced 0.05 px (and 0.1 mm on the
            # plane) forwards: off by its truncation error, ~1e-4 of the covariance.
            forward = _numerical_cov(loc, world, uv, 0.05, central=False)
            assert np.abs(est.cov - forward).max() <= 3e-3 * scale
            assert np.all(np.linalg.eigvalsh(est.cov) > 0)
            checked += 1
    assert checked == 30


@pytest.mark.parametrize("model", LENS_MODELS)
def test_plane_jacobian_is_the_derivative_of_pixels_to_plane(model):
    lens = _lens(model)
    rng = np.random.default_rng(3)
    uv = np.array([lens.cx, lens.cy]) + rng.uniform(-300, 300, (60, 2))
    uv[0], uv[1] = (lens.cx, lens.cy), (lens.cx + 1e-3, lens.cy - 2e-3)  # on and next to the axis
    heights = rng.uniform(1.5, 2.1, len(uv))
    plane, jac = plane_points(lens_array(lens), uv, heights)
    jac = jac.reshape(-1, 2, 2)
    ref = pixels_to_plane(lens, uv, heights)
    seen = np.isfinite(ref).all(axis=1)
    assert 40 <= seen.sum() < len(uv)  # some rays miss the plane or the image circle
    assert np.array_equal(np.isfinite(plane).all(axis=1), seen)
    assert np.isnan(jac[~seen]).all(axis=(1, 2)).all()
    assert np.abs(plane[seen] - ref[seen]).max() <= 1e-12
    e = 1e-4
    num = np.stack(
        [
            (pixels_to_plane(lens, uv + d, heights) - pixels_to_plane(lens, uv - d, heights))
            / (2 * e)
            for d in (np.array([e, 0.0]), np.array([0.0, e]))
        ],
        axis=2,
    )
    assert np.abs(jac[seen] - num[seen]).max() <= 1e-7 * np.abs(num[seen]).max()


def test_pose_filter_matches_filterpy():
    from filterpy.kalman import ExtendedKalmanFilter  # the oracle

    start = PoseEstimate(np.array([1.0, 0.2, 3.1]), np.diag([0.01, 0.02, 0.003]), 0)
    ours = PoseFilter(start, effective_gauge_m=1.9)
    ekf = ExtendedKalmanFilter(dim_x=3, dim_z=3)
    ekf.x, ekf.P = start.pose.reshape(3, 1).copy(), start.cov.copy()

    def oracle_predict(vl: float, vr: float, dt: float) -> None:
        # The process model and noise as the filter documents them, in plain matrices.
        v, w = 0.5 * (vl + vr), (vr - vl) / ours.gauge
        mid = float(ekf.x[2, 0]) + 0.5 * w * dt
        ekf.x = np.array(propagate(*ekf.x.ravel().tolist(), vl, vr, dt, ours.gauge)).reshape(3, 1)
        f = np.array([[1, 0, -v * math.sin(mid) * dt], [0, 1, v * math.cos(mid) * dt], [0, 0, 1]])
        sv = (ours.speed_noise * abs(v) + ours.slip_noise * abs(vr - vl)) * dt + 1e-4
        sw = ours.yaw_rate_noise * dt + 0.5 * abs(w) * dt
        walk = ours.random_walk_m**2 * dt
        q = np.diag(
            [
                (sv * math.cos(mid)) ** 2 + walk + 1e-8,
                (sv * math.sin(mid)) ** 2 + walk + 1e-8,
                sw**2 + ours.random_walk_rad**2 * dt,
            ]
        )
        ekf.P = f @ ekf.P @ f.T + q

    def residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        r = a - b
        r[2, 0] = wrap_angle(float(r[2, 0]))
        return r

    rng = np.random.default_rng(5)
    updates = 0
    for k in range(400):
        vl, vr = rng.uniform(-0.6, 0.6, 2)
        ours.predict(vl, vr, 0.04)
        oracle_predict(vl, vr, 0.04)
        if k % 3 == 0:  # fixes around the truth, some across the ±π seam
            pose = ours.estimate.pose + rng.normal(0.0, 0.02, 3)
            pose[2] = wrap_angle(pose[2])
            fix = PoseEstimate(pose, np.diag(rng.uniform(1e-6, 1e-3, 3)), 2)
            ours.update(fix)
            ekf.update(
                fix.pose.reshape(3, 1),
                HJacobian=lambda _x: np.eye(3),
                Hx=lambda x: x,
                R=fix.cov + np.eye(3) * 1e-10,
                residual=residual,
            )
            ekf.x[2, 0] = wrap_angle(float(ekf.x[2, 0]))
            updates += 1
        est = ours.estimate
        x = ekf.x.ravel().copy()
        x[2] = wrap_angle(x[2])
        assert np.abs(est.pose - x).max() <= 1e-12
        assert np.abs(est.cov - ekf.P).max() <= 1e-12 * np.abs(ekf.P).max()
    assert updates == 134
    assert abs(ours.estimate.pose[2]) > 2.5  # it did run near the seam


# --- the particle filter -----------------------------------------------------------------------


def _disc_image(u: float, v: float, r: float = 5.0) -> np.ndarray:
    import cv2

    img = np.full((120, 160, 3), 180, np.uint8)
    cv2.circle(img, (round(u * 8), round(v * 8)), round(r * 8), (215, 20, 20), -1, cv2.LINE_AA, 3)
    return cv2.cvtColor(img, cv2.COLOR_RGB2HSV)


def test_particle_filter_follows_a_moving_blob_and_is_seeded():
    def run(seed):
        pf = ColourParticleFilter(200, np.random.default_rng(seed))
        pf.initialise(_disc_image(40, 60), np.array([40.0, 60.0]), 7.0)
        out = []
        for k in range(1, 30):
            out.append(pf.step(_disc_image(40 + 1.5 * k, 60 - 0.5 * k), 7.0))
        return out

    steps = run(1)
    assert not any(s is None for s in steps)
    final = steps[-1]
    assert final == pytest.approx([40 + 1.5 * 29, 60 - 0.5 * 29], abs=1.5)
    again = run(1)
    assert all(np.array_equal(a, b) for a, b in zip(steps, again, strict=True))
    assert not np.array_equal(run(2)[-1], final)


def test_particle_filter_reports_collapse_when_the_blob_is_gone():
    pf = ColourParticleFilter(200, np.random.default_rng(0))
    pf.initialise(_disc_image(40, 60), np.array([40.0, 60.0]), 7.0)
    empty = np.zeros((120, 160, 3), np.uint8)
    empty[..., 2] = 180  # grey: no colour anywhere
    assert pf.step(empty, 7.0) is None  # collapsed


def test_histogram_bins_cover_colour_and_grey():
    import cv2

    hsv = cv2.cvtColor(
        np.uint8([[[220, 20, 20], [128, 128, 128], [20, 40, 220]]]), cv2.COLOR_RGB2HSV
    )
    bins = hsv_bins(hsv)[0]
    assert bins[0] < 64 and bins[2] < 64 and bins[1] >= 64  # grey goes to the value bins
    assert bins[0] != bins[2]


# --- on rendered frames of a drive -------------------------------------------------------------


def test_tracked_beacons_and_pose_are_accurate_over_a_drive(rendered_drive):
    _, loop, ticks = rendered_drive
    stats = loop.stats.summary()
    assert stats["frames"] == len(ticks)
    assert stats["beacon_pixel_rms_px"] <= 0.7
    assert stats["localisation_rms_m"] <= 0.02
    assert stats["localisation_heading_rms_deg"] <= 0.5
    assert stats["frames_without_fix"] == 0
    # The current group is kept until one of its beacons leaves the 60° zone, ~3.3 m behind the
    # lens at this ceiling height: over ~14 m that is at least three switches, each to a group
    # further along.
    groups = [t.frame.output.groups[0] for t in ticks if t.frame.output.groups]
    switches = [(a, b) for a, b in itertools.pairwise(groups) if a != b]
    assert len(switches) >= 3
    assert all(b > a for a, b in switches)
    assert ticks[-1].state.x_m > 14.0


def test_fire_hydrants_never_capture_a_red_filter(rendered_drive):
    _, loop, ticks = rendered_drive
    red = [b.id for b in loop.info.beacons if b.colour == "red"]
    checked = 0
    for t in ticks:
        f = t.frame
        for b in f.output.beacons:
            if b.id in red:
                gt = f.truth_uv[b.id]
                assert gt is not None and math.hypot(*(b.uv - gt)) < 2.0
                checked += 1
    assert checked > 500


def test_recogniser_rejects_hydrants_by_size_even_without_the_zone(rendered_drive):
    sc, loop, ticks = rendered_drive
    per = loop.onboard.perception
    wide = Recogniser(
        [c.resolved_rgb() for c in sc.landmarks.colours],
        per.mount.lens,
        plane_height_m=per.recogniser.plane_height_m,
        disc_diameter_m=sc.landmarks.disc_diameter_m,
        valid_zone_rad=math.radians(92.5),
    )
    seen = 0
    for t in ticks[::10]:
        image = t.frame.image
        hsv = wide.hsv(image)
        for c in wide.detect(hsv):
            if c.colour != 0:
                continue
            # every red candidate is a beacon: close to some red beacon's ground truth
            d = [
                math.hypot(*(c.uv - uv))
                for b, uv in zip(loop.info.beacons, t.frame.truth_uv, strict=True)
                if uv is not None and b.colour == "red"
            ]
            assert d and min(d) < 3.0
        # the hydrants are in the picture: plenty of saturated red pixels the zone cut would hide
        seen += int(np.count_nonzero(wide.colour_mask(hsv, 0, wide.zone_box)) > 400)
    assert seen >= 3


def test_an_occluded_beacon_is_reacquired_and_the_pose_does_not_jump():
    # A plate hangs under beacon 3 (group 1, x = 3.2 m) from 3 s to 4 s.
    occluder = {
        "position_m": [3.2, 0.0],
        "size_m": [0.25, 0.25, 0.01],
        "elevation_m": 2.7,
        "appear_s": 3.0,
        "disappear_s": 4.0,
    }
    _, _, ticks = _drive("rendered", 6.0, obstacles=[occluder])
    times = [round(t.state.t_s, 6) for t in ticks]
    hidden = [t for t, s in zip(ticks, times, strict=True) if 3.0 <= s < 4.0]
    assert len(hidden) == 25
    assert all(3 not in {b.id for b in t.frame.output.beacons} for t in hidden)
    before = [t for t, s in zip(ticks, times, strict=True) if s < 3.0]
    assert 3 in {b.id for b in before[-1].frame.output.beacons}
    after = [t for t, s in zip(ticks, times, strict=True) if s >= 4.0]
    back = next(i for i, t in enumerate(after) if 3 in {b.id for b in t.frame.output.beacons})
    assert back <= 3
    poses = np.array([t.frame.output.estimate.pose for t in ticks])
    truth = np.array([[t.state.x_m, t.state.y_m] for t in ticks])
    assert np.max(np.hypot(*(poses[:, :2] - truth).T)) < 0.10
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert np.max(steps) < 0.10


def test_analytic_sensor_localises_through_misses_and_false_positives():
    analytic = {
        "analytic": {
            "pixel_noise_std_px": 0.3,
            "miss_probability": 0.2,
            "false_positives_per_frame": 2.0,
        }
    }
    _, loop, ticks = _drive("analytic", 12.0, perception=analytic)
    stats = loop.stats.summary()
    assert stats["localisation_rms_m"] < 0.02
    assert stats["frames_without_fix"] < 0.1 * stats["frames"]
    _, _, ticks2 = _drive("analytic", 12.0, perception=analytic)
    a = [t.frame.output.estimate.pose for t in ticks]
    b = [t.frame.output.estimate.pose for t in ticks2]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_rows_of_one_core_in_one_call_are_each_stack_alone():
    """Two stacks on rows of one core, their frames in one call, are each stack on its own.

    The second stack sees its detections 30 px off for a while, so that its row goes through
    frames without a fix (Python's full-group count, the estimate lost, a relocalisation) while
    the first's are fixed in the kernel (``frame_rows.track_rows``); both start untrusted.
    """
    import dataclasses

    from agvsim.perception.frame_rows import DetectionRows
    from agvsim.perception.onboard_core import OnboardCore
    from agvsim.perception.pipeline import process_rows
    from agvsim.perception_setup import build_perception
    from agvsim.plant.sensing import AnalyticSensor
    from agvsim.plant.sim import Simulation
    from agvsim.run_plan import plan_run

    sc = Scenario(mode="manual", agv={"start": {"x_m": 1.0, "y_m": 0.15}})
    sim = Simulation(sc, np.random.default_rng(0))
    sensor = AnalyticSensor(sc, sim.model, sim.info.beacons, np.random.default_rng(1))

    def stack():
        plan = plan_run(sc, "analytic")
        return build_perception(plan, sim.model, sim.info.beacons, np.random.default_rng(2))

    rows_of = DetectionRows.of_candidates  # the frames' candidate lists as process_rows's rows
    alone = [stack(), stack()]
    shared = [stack(), stack()]
    core = OnboardCore(3)
    for p, row in zip(shared, (2, 0), strict=True):
        core.copy_row(row, p.pose_filter.core, p.pose_filter.row)
        p.pose_filter.move_to(core, row)
    fixed, relocalisations = 0, [0, 0]
    for k in range(150):
        sim.step(0.6, 0.62)
        m = sensor.capture(sim.data).measurement
        seen = m.detections or []
        off = [dataclasses.replace(c, uv=c.uv + np.array([30.0, 0.0])) for c in seen]
        frames = [seen, off if 60 <= k < 90 else seen]
        for p in (*alone, *shared):
            p.pose_filter.predict(0.6, 0.62, 0.04)
        pairs = zip(alone, frames, strict=True)
        ones = [process_rows([p], rows_of([f]), [m.t_s], None, True)[0][0] for p, f in pairs]
        both, errors = process_rows(shared, rows_of(frames), [m.t_s, m.t_s], None, True)
        assert not errors
        for a, b in zip(ones, both, strict=True):
            assert a is not None and b is not None
            assert [(t.id, t.uv.tolist()) for t in a.beacons] == [
                (t.id, t.uv.tolist()) for t in b.beacons
            ]
            assert a.groups == b.groups
            assert (a.fix is None) == (b.fix is None) and a.relocalised == b.relocalised
            if a.fix is not None:
                assert np.array_equal(a.fix.pose, b.fix.pose)
                assert np.array_equal(a.fix.cov, b.fix.cov)
            assert np.array_equal(a.estimate.pose, b.estimate.pose)
            assert np.array_equal(a.estimate.cov, b.estimate.cov)
            fixed += a.fix is not None and not a.relocalised
        relocalisations = [n + b.relocalised for n, b in zip(relocalisations, both, strict=True)]
        for a, b in zip(alone, shared, strict=True):
            assert np.array_equal(a._ps, b._ps)  # trusted, unconfirmed, group ...
    assert fixed > 150  # most frames of both stacks were fixed in the kernel
    assert relocalisations[0] == 1  # the first fix
    assert relocalisations[1] > 1  # the second lost its estimate and found it again
