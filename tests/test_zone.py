"""The ``zone`` render, the recogniser's regions of interest, and renderers kept from run to run.

Real MuJoCo renders throughout (EGL, llvmpipe); no timings (they are in benchmarks/).
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest

from agvsim import constants as names
from agvsim.perception.lens import make_lens
from agvsim.perception.pipeline import Perception
from agvsim.perception.search import merge_boxes
from agvsim.perception.tracker import N_BINS, ColourParticleFilter, _kernel, hsv_bins
from agvsim.perception_setup import build_perception
from agvsim.plant import camera as camera_module
from agvsim.plant.camera import Camera
from agvsim.plant.cubemap import layout_for
from agvsim.plant.sensing import RenderedSensor, with_full_render
from agvsim.plant.sim import Simulation
from agvsim.run_plan import plan_run
from agvsim.scenario import Scenario

DATA = Path(__file__).parent / "data"
WITH_DISTRACTORS = {
    "interference": [
        {"kind": "fire_hydrant", "x_m": 5.0},
        {"kind": "window", "x_m": 8.0, "side": "right"},
        {"kind": "radiator", "x_m": 12.0},
    ]
}
ZONE = math.radians(60.0)


def _place(sim: Simulation, x: float, y: float, yaw: float) -> None:
    q = sim.model.jnt_qposadr[sim.model.joint(names.AGV_FREEJOINT).id]
    sim.data.qpos[q : q + 7] = [x, y, 0.0, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    mujoco.mj_forward(sim.model, sim.data)


@pytest.fixture(scope="module")
def world():
    sc = Scenario(mode="manual", corridor=WITH_DISTRACTORS)
    sim = Simulation(sc, np.random.default_rng(0))
    full = Camera(sim.model, sim.info.beacons, sc.camera, np.random.default_rng(1))
    zone = Camera(sim.model, sim.info.beacons, sc.camera, np.random.default_rng(1), zone_rad=ZONE)
    yield sc, sim, full, zone
    full.close()
    zone.close()


# --- full mode is today's --------------------------------------------------------------------


def test_full_mode_images_are_unchanged(world):
    # tests/data/full_frame_before_zone.png: this pose rendered by the camera before the zone
    # mode existed (commit 0496b67), on these machines' llvmpipe.
    sc, sim, full, _ = world
    _place(sim, 6.0, 0.2, 0.3)
    reference = cv2.cvtColor(
        cv2.imread(str(DATA / "full_frame_before_zone.png")), cv2.COLOR_BGR2RGB
    )
    image = full.capture(sim.data).image
    assert image.shape == reference.shape
    assert np.array_equal(image, reference)
    # The rendered sensor with camera.render: full is that camera.
    sensor = RenderedSensor(
        with_full_render(sc), sim.model, sim.info.beacons, np.random.default_rng(1)
    )
    try:
        capture = sensor.capture(sim.data)
        assert capture.measurement.box is None
        assert np.array_equal(capture.measurement.image, reference)
    finally:
        sensor.close()


# --- the zone layout -------------------------------------------------------------------------


def test_zone_layout_is_one_wide_face_over_the_zone_and_its_margin():
    lens = make_lens("equidistant")
    cone = math.radians(62.0)
    lay = layout_for(lens, 0.7, cone)
    assert [f.name for f in lay.faces] == ["zenith"]
    assert lay.focal == pytest.approx(0.7 * lens.focal_px)
    (face,) = lay.faces
    # A square face reaching tan 62° (plus the interpolation margin) each way.
    assert face.tx1 == pytest.approx(math.tan(cone), abs=0.03)
    full = layout_for(lens, 1.0)
    drawn = sum(f.width * f.height for f in full.faces)
    assert face.width == face.height and face.width**2 < 0.6 * drawn  # fewer pixels to draw
    r0, r1, c0, c1 = lay.box
    assert lay.map_x.shape == (r1 - r0, c1 - c0)
    radius = lens.theta_to_radius(cone)
    assert (c1 - c0) == pytest.approx(2 * radius, abs=2) and (r1 - r0) == pytest.approx(
        2 * radius, abs=2
    )
    v, u = np.mgrid[0 : lens.height, 0 : lens.width]
    theta = np.nan_to_num(lens.radius_to_theta(np.hypot(u - lens.cx, v - lens.cy)), nan=9.0)
    assert lay.inside[theta <= math.radians(61.9)].all()
    assert not lay.inside[theta > math.radians(62.1)].any()
    # A wide zone takes the cube's faces cropped to it; the whole lens stays as it was.
    wide = layout_for(lens, 1.0, math.radians(85.0))
    assert len(wide.faces) == 5 and wide.faces[1].height < layout_for(lens, 1.0).faces[1].height
    assert layout_for(lens, 1.0).full_box and not lay.full_box


def _blob_centroid(image: np.ndarray, uv, rgb, radius: int = 20):
    u, v = round(uv[0]), round(uv[1])
    x0, y0 = max(u - radius, 0), max(v - radius, 0)
    hsv = cv2.cvtColor(image[y0 : v + radius + 1, x0 : u + radius + 1], cv2.COLOR_RGB2HSV)
    hue = int(cv2.cvtColor(np.uint8([[np.array(rgb) * 255]]), cv2.COLOR_RGB2HSV)[0, 0, 0])
    dh = np.abs((hsv[..., 0].astype(int) - hue + 90) % 180 - 90)
    blob = ((hsv[..., 1] > 120) & (dh < 15)).astype(np.uint8)
    n, labels, _, centres = cv2.connectedComponentsWithStats(blob)
    if n < 2:
        return None
    k = 1 + int(np.argmin(np.hypot(centres[1:, 0] + x0 - uv[0], centres[1:, 1] + y0 - uv[1])))
    vv, uu = np.nonzero(labels == k)
    return np.array([uu.mean() + x0, vv.mean() + y0]) if len(uu) >= 12 else None


def test_zone_image_is_the_full_image_inside_the_zone_and_black_outside(world):
    _, sim, full, zone = world
    rng = np.random.default_rng(4)
    lens = full.lens
    v, u = np.mgrid[0 : lens.height, 0 : lens.width]
    theta = np.nan_to_num(lens.radius_to_theta(np.hypot(u - lens.cx, v - lens.cy)), nan=9.0)
    in_zone = theta <= ZONE
    rim = 0.95 * lens.theta_to_radius(ZONE)
    errors = {"full": [], "zone": []}
    for _ in range(20):
        _place(sim, rng.uniform(2.0, 20.0), rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4))
        a, b = full.capture(sim.data), zone.capture(sim.data)
        assert b.box is not None and a.box is None
        assert not b.image[~zone.renderer.layout.inside].any()  # black beyond the cone
        assert np.abs(a.image[in_zone].astype(int) - b.image[in_zone]).mean() < 6.0
        for beacon, uv in zip(sim.info.beacons, b.landmarks_uv, strict=True):
            if uv is None or math.hypot(uv[0] - lens.cx, uv[1] - lens.cy) > rim:
                continue
            ca = _blob_centroid(a.image, uv, beacon.rgb)
            cb = _blob_centroid(b.image, uv, beacon.rgb)
            if ca is not None and cb is not None:
                errors["full"].append(np.hypot(*(ca - uv)))
                errors["zone"].append(np.hypot(*(cb - uv)))
    full_err, zone_err = np.array(errors["full"]), np.array(errors["zone"])
    assert len(zone_err) > 50
    # The blobs in the zone image agree with the ground truth as well as the full image's do.
    assert np.median(zone_err) <= 0.5 and zone_err.max() <= 1.5
    assert np.median(zone_err) <= np.median(full_err) + 0.1


def test_zone_is_the_default_and_follows_the_valid_zone(world):
    sc, sim, _, _ = world
    assert sc.camera.render == "zone"
    wide = sc.model_copy(
        update={"perception": sc.perception.model_copy(update={"valid_zone_deg": 70.0})}
    )
    sensor = RenderedSensor(wide, sim.model, sim.info.beacons, np.random.default_rng(1))
    try:
        lay = sensor.camera.renderer.layout
        assert lay.max_theta == pytest.approx(math.radians(72.0))
        assert sensor.capture(sim.data).measurement.box == lay.box
    finally:
        sensor.close()


# --- the recogniser's regions of interest ---------------------------------------------------------


def test_detect_in_finds_whole_blobs_and_reports_cut_ones(world):
    sc, sim, _, zone = world
    perception = build_perception(
        plan_run(sc, "rendered"), sim.model, sim.info.beacons, np.random.default_rng(0)
    )
    rec = perception.recogniser
    _place(sim, 6.0, 0.1, 0.1)
    frame = zone.capture(sim.data)
    hsv = rec.hsv(frame.image, frame.box)
    whole = rec.detect(hsv)
    assert len(whole) >= 4
    c = whole[0]
    u, v = c.uv
    box = (int(v) - 20, int(v) + 21, int(u) - 20, int(u) + 21)
    found, cut = rec.detect_in(hsv, [box])
    same = [d for d in found if d.colour == c.colour and np.hypot(*(d.uv - c.uv)) < 1e-6]
    assert len(same) == 1 and not cut
    assert all(any(np.hypot(*(d.uv - w.uv)) < 1e-6 for w in whole) for d in found)
    # A box through the blob's centre cuts it: left out, and reported.
    half = (int(v) - 20, int(v) + 21, int(u) - 20, int(u))
    found, cut = rec.detect_in(hsv, [half])
    assert cut and not any(np.hypot(*(d.uv - c.uv)) < 3 for d in found if d.colour == c.colour)


def test_merged_boxes_do_not_overlap():
    boxes = merge_boxes([(0, 10, 0, 10), (5, 15, 5, 15), (30, 40, 30, 40), (14, 20, 14, 20)])
    assert sorted(boxes) == [(0, 20, 0, 20), (30, 40, 30, 40)]


def test_regions_of_interest_give_the_whole_zone_answers():
    """Tracking on ROIs measures exactly what searching the whole zone every frame measures."""
    sc = Scenario(
        mode="manual", corridor=WITH_DISTRACTORS, agv={"start": {"x_m": 1.0, "y_m": 0.15}}
    )
    sim = Simulation(sc, np.random.default_rng(0))
    sensor = RenderedSensor(sc, sim.model, sim.info.beacons, np.random.default_rng(1))
    roi = build_perception(
        plan_run(sc, "rendered"), sim.model, sim.info.beacons, np.random.default_rng(2)
    )
    every = build_perception(
        plan_run(sc, "rendered"), sim.model, sim.info.beacons, np.random.default_rng(2)
    )
    every = Perception(
        every.map,
        every.mount,
        every.recogniser,
        dataclasses.replace(every.settings, full_search_every=1),
        every.pose_filter.estimate,
        np.random.default_rng(2),
    )
    roi = Perception(
        roi.map,
        roi.mount,
        roi.recogniser,
        roi.settings,
        roi.pose_filter.estimate,
        np.random.default_rng(2),
    )
    # The searches each stack's recogniser makes: the whole zone, regions of interest.
    calls = {p: {"whole": 0, "roi": 0} for p in ("roi", "every")}
    for name, p in (("roi", roi), ("every", every)):
        for kind, method in (("whole", "detect"), ("roi", "detect_in")):
            real = getattr(p.recogniser, method)

            def counted(*args, _real=real, _count=calls[name], _kind=kind):
                _count[_kind] += 1
                return _real(*args)

            setattr(p.recogniser, method, counted)
    regions_only = 0  # frames of ``roi`` without a whole-zone search
    try:
        for _ in range(150):
            sim.step(0.6, 0.62)
            m = sensor.capture(sim.data).measurement
            for p in (roi, every):
                p.pose_filter.predict(0.6, 0.62, 0.04)
            whole = calls["roi"]["whole"]
            a = roi.process_image(m.image, m.t_s, m.box)
            regions_only += calls["roi"]["whole"] == whole
            b = every.process_image(m.image, m.t_s, m.box)
            assert [t.id for t in a.beacons] == [t.id for t in b.beacons]
            for ta, tb in zip(a.beacons, b.beacons, strict=True):
                assert np.allclose(ta.uv, tb.uv, atol=1e-9, rtol=0)
            assert (a.fix is None) == (b.fix is None)
            if a.fix is not None:
                assert np.allclose(a.fix.pose, b.fix.pose, atol=1e-9, rtol=0)
    finally:
        sensor.close()
    assert regions_only > 100  # most frames searched only the regions
    assert calls["roi"]["whole"] >= 150 // roi.settings.full_search_every
    assert calls["every"] == {"whole": 150, "roi": 0}


def test_likelihood_terms_match_the_explicit_histograms():
    rng = np.random.default_rng(0)
    img = np.full((120, 160, 3), 225, np.uint8)
    cv2.circle(img, (60, 50), 7, (215, 20, 20), -1)
    cv2.circle(img, (3, 4), 6, (20, 20, 215), -1)  # at the image's corner: the ROI is cut
    img = np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
    for centre in [(60.0, 50.0), (3.0, 4.0)]:
        pf = ColourParticleFilter(200, np.random.default_rng(1))
        pf.initialise(hsv, np.array(centre), 10.5)
        uv = pf.particles[:, :2] + rng.normal(0, 3, (200, 2))
        # Each particle's histogram by its definition: the kernel's weights over the image.
        offsets, weights = _kernel(10.5)
        cols = np.clip(np.rint(uv[:, :1]).astype(int) + offsets[:, 0], 0, hsv.shape[1] - 1)
        rows = np.clip(np.rint(uv[:, 1:]).astype(int) + offsets[:, 1], 0, hsv.shape[0] - 1)
        hist = np.zeros((len(uv), N_BINS))
        np.add.at(hist, (np.arange(len(uv))[:, None], hsv_bins(hsv)[rows, cols]), weights)
        explicit = np.sqrt(hist * pf.reference).sum(axis=1)
        assert np.allclose(pf._rho(hsv, uv), explicit, atol=1e-12, rtol=0)


# --- renderers kept from run to run --------------------------------------------------------------


def test_a_kept_renderer_serves_the_same_world_compiled_again():
    sc = Scenario(mode="manual")
    camera_module.keep_renderers()
    try:
        sim = Simulation(sc, np.random.default_rng(0))
        first = RenderedSensor(sc, sim.model, sim.info.beacons, np.random.default_rng(1))
        renderer = first.camera.renderer
        first.close()
        again = Simulation(sc, np.random.default_rng(0))  # a new model object
        assert again.model is not sim.model
        second = RenderedSensor(sc, again.model, again.info.beacons, np.random.default_rng(1))
        assert second.camera.renderer is renderer
        _place(again, 5.0, 0.1, 0.2)
        kept = second.capture(again.data).measurement.image
        second.close()
    finally:
        camera_module.release_kept_renderers()
    assert renderer._closed
    fresh = RenderedSensor(sc, again.model, again.info.beacons, np.random.default_rng(1))
    try:
        assert fresh.camera.renderer is not renderer
        assert np.array_equal(fresh.capture(again.data).measurement.image, kept)
    finally:
        fresh.close()


def test_workers_default_to_the_cores():
    from agvsim.tools.sweep import default_workers

    assert default_workers() == len(os.sched_getaffinity(0))


def test_image_observations_and_rgb_render_get_the_full_image():
    from agvsim.envs.corridor import CorridorEnv

    env = CorridorEnv(sensor="rendered", observation="image")
    assert env.scenario.camera.render == "full"
    env = CorridorEnv(sensor="rendered", render_mode="rgb_array")
    assert env.scenario.camera.render == "full"
    assert CorridorEnv(sensor="rendered").scenario.camera.render == "zone"
