"""The fish-eye camera on real MuJoCo renders: geometry, ground truth, seams, effects."""

from __future__ import annotations

import json

import cv2
import mujoco
import numpy as np
import pytest

from agvsim import constants as names
from agvsim.cli import main
from agvsim.perception.lens import make_lens
from agvsim.perception.rectify import ceiling_view, perspective_view, pixels_to_plane
from agvsim.plant.camera import Camera, FisheyeRenderer
from agvsim.plant.cubemap import layout_for
from agvsim.plant.image_effects import ImageEffects
from agvsim.plant.sim import Simulation
from agvsim.scenario import CameraEffects, Scenario, camera_lens

from .conftest import SCENARIOS

WITH_DISTRACTORS = {
    "interference": [
        {"kind": "fire_hydrant", "x_m": 5.0},
        {"kind": "window", "x_m": 8.0, "side": "right"},
        {"kind": "radiator", "x_m": 12.0},
    ]
}


@pytest.fixture(scope="module")
def world():
    sc = Scenario(mode="manual", corridor=WITH_DISTRACTORS)
    sim = Simulation(sc, np.random.default_rng(0))
    cam = Camera(sim.model, sim.info.beacons, sc.camera, np.random.default_rng(1))
    yield sc, sim, cam
    cam.close()


def _place(sim: Simulation, x: float, y: float, yaw: float) -> None:
    q = sim.model.jnt_qposadr[sim.model.joint(names.AGV_FREEJOINT).id]
    sim.data.qpos[q : q + 7] = [x, y, 0.0, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    mujoco.mj_forward(sim.model, sim.data)


def _colour_centroid(image, uv, rgb, radius=25):
    """Centroid of the blob of the beacon's hue nearest ``uv``, measured in the RGB image."""
    u, v = round(uv[0]), round(uv[1])
    x0, y0 = max(u - radius, 0), max(v - radius, 0)
    hsv = cv2.cvtColor(image[y0 : v + radius + 1, x0 : u + radius + 1], cv2.COLOR_RGB2HSV)
    hue = int(cv2.cvtColor(np.uint8([[np.array(rgb) * 255]]), cv2.COLOR_RGB2HSV)[0, 0, 0])
    dh = np.abs((hsv[..., 0].astype(int) - hue + 90) % 180 - 90)
    blob = ((hsv[..., 1] > 120) & (dh < 15)).astype(np.uint8)
    n, labels, _, centres = cv2.connectedComponentsWithStats(blob)
    if n < 2:
        return None, 0
    k = 1 + int(np.argmin(np.hypot(centres[1:, 0] + x0 - uv[0], centres[1:, 1] + y0 - uv[1])))
    vv, uu = np.nonzero(labels == k)
    return np.array([uu.mean() + x0, vv.mean() + y0]), len(uu)


def test_faces_sample_at_least_as_densely_as_the_lens():
    lens = make_lens("equidistant")
    lay = layout_for(lens, 1.0)
    assert lay.focal == pytest.approx(lens.focal_px)
    assert [f.name for f in lay.faces] == ["zenith", "side_px", "side_nx", "side_py", "side_ny"]
    zenith, *sides = lay.faces
    assert zenith.width >= 2 * lens.focal_px  # the ±45° square at f px per unit tangent
    for f in sides:
        # cropped: from the cube edge (45° up) to 2.5° below the horizon (lowest at the face's
        # side edges, 45° off its axis), plus the 2-px interpolation margin
        margin = 2.0 / lay.focal
        assert f.ty1 == pytest.approx(1.0 + margin, abs=0.01)
        assert f.ty0 == pytest.approx(-np.tan(np.radians(2.5)) * np.sqrt(2) - margin, abs=0.005)
        assert f.height < 0.6 * f.width
    assert layout_for(lens, 1.0) is lay  # built once, cached
    assert layout_for(lens, 1.6).focal == pytest.approx(1.6 * lens.focal_px)


def test_beacon_centroids_agree_with_ground_truth_over_50_poses(world):
    _, sim, cam = world
    rng = np.random.default_rng(5)
    errors = []
    for _ in range(50):
        _place(sim, rng.uniform(1.5, 22.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4))
        frame = cam.capture(sim.data)
        for beacon, uv in zip(sim.info.beacons, frame.landmarks_uv, strict=True):
            if uv is None:
                continue
            centroid, area = _colour_centroid(frame.image, uv, beacon.rgb)
            if centroid is not None and area >= 20:  # blobs a tracker can use (to ~60° off-axis)
                errors.append(np.hypot(*(centroid - uv)))
    errors = np.array(errors)
    assert len(errors) > 200
    assert np.median(errors) <= 0.5
    assert errors.max() <= 1.5


def test_id_mask_goes_through_the_same_look_up_table(world):
    _, sim, cam = world
    _place(sim, 6.0, 0.2, 0.3)
    frame = cam.capture(sim.data)
    mask = cam.landmark_mask(sim.data)
    checked = 0
    for beacon, uv in zip(sim.info.beacons, frame.landmarks_uv, strict=True):
        pixels = np.argwhere(mask == beacon.id)
        if uv is None or len(pixels) < 20:
            continue
        centroid = pixels.mean(axis=0)[::-1]
        assert np.hypot(*(centroid - uv)) < 0.6
        assert mask[round(uv[1]), round(uv[0])] == beacon.id
        checked += 1
    assert checked >= 4
    assert set(np.unique(mask)) <= {-1, *range(len(sim.info.beacons))}


def test_outside_the_image_circle_is_black(world):
    _, sim, cam = world
    _place(sim, 4.0, 0.0, 0.0)
    image = cam.capture(sim.data).image
    lay = cam.renderer.layout
    assert image.shape == (576, 720, 3) and image.dtype == np.uint8
    assert not image[~lay.inside].any()
    assert image[lay.inside].mean() > 40


def test_occluded_beacons_have_no_ground_truth():
    # A slab across the corridor, 1.5 m ahead, hides the beacons beyond it at low elevation.
    slab = {"position_m": [2.9, 0.0], "size_m": [0.1, 2.3, 2.6]}
    sc = Scenario(mode="manual", obstacles=[slab], agv={"start": {"x_m": 1.4}})
    sim = Simulation(sc, np.random.default_rng(0))
    with Camera(sim.model, sim.info.beacons, sc.camera, np.random.default_rng(1)) as cam:
        frame = cam.capture(sim.data)
        mask = cam.landmark_mask(sim.data)
    cam_x = frame.world_from_camera[0, 3]
    for beacon, uv in zip(sim.info.beacons, frame.landmarks_uv, strict=True):
        x = beacon.world_xyz[0]
        if x > 4.0:
            assert uv is None, beacon
            assert not np.any(mask == beacon.id)
        elif abs(x - cam_x) < 1.0:
            assert uv is not None, beacon


def test_no_seams_across_face_borders_under_ambient_light():
    sc = Scenario(mode="manual", corridor={"length_m": 60.0, "width_m": 40.0})
    sim = Simulation(sc, np.random.default_rng(0))
    m = sim.model
    # One uniform colour everywhere, ambient light only.
    m.geom_matid[:] = -1
    m.geom_rgba[:] = [0.6, 0.6, 0.6, 1.0]
    m.light_diffuse[:] = 0.0
    m.light_ambient[:] = 0.8
    _place(sim, 30.0, 0.0, 0.3)
    with FisheyeRenderer(m, camera_lens(sc.camera)) as renderer:
        image = renderer.render(sim.data).astype(int)
    lay = renderer.layout
    grey = image.mean(axis=2)
    inside = lay.inside
    # Face of every pixel, from the look-up table's atlas columns/rows.
    face = np.full(inside.shape, -1)
    for k, f in enumerate(lay.faces):
        sel = (
            (lay.map_x >= f.x0 - 1)
            & (lay.map_x < f.x0 + f.width)
            & (lay.map_y >= f.y0 - 1)
            & (lay.map_y < f.y0 + f.height)
            & inside
        )
        face[sel] = k
    steps = []
    for axis in (0, 1):
        a, b = face, np.roll(face, -1, axis=axis)
        ga, gb = grey, np.roll(grey, -1, axis=axis)
        border = (a != b) & (a >= 0) & (b >= 0) & inside & np.roll(inside, -1, axis=axis)
        steps.append(np.abs(ga - gb)[border])
    steps = np.concatenate(steps)
    assert len(steps) > 500  # the borders are really there
    assert steps.max() <= 2


def test_effects_are_seeded_and_do_what_they_say():
    lens = make_lens("equidistant")
    base = np.full((576, 720, 3), 128, np.uint8)

    def apply(seed=0, **cfg):
        return ImageEffects(CameraEffects(**cfg), lens, np.random.default_rng(seed)).apply(base)

    assert not ImageEffects(CameraEffects(), lens, np.random.default_rng(0)).active
    assert apply(exposure_gain=0.5).mean() == pytest.approx(64, abs=0.6)
    vig = apply(vignetting=0.5).astype(float)
    assert vig[288, 360].mean() == pytest.approx(128, abs=1)
    assert vig[288, 360 + 287].mean() == pytest.approx(64, abs=2)
    noisy = apply(noise_std=8.0).astype(float)
    assert np.std(noisy - 128) == pytest.approx(8.0, rel=0.05)
    assert np.array_equal(apply(noise_std=8.0), apply(noise_std=8.0))
    assert not np.array_equal(apply(noise_std=8.0), apply(seed=1, noise_std=8.0))
    edge = np.zeros((576, 720, 3), np.uint8)
    edge[:, 360:] = 255
    blurred = ImageEffects(CameraEffects(blur_sigma_px=2.0), lens, np.random.default_rng(0))
    row = blurred.apply(edge)[288, :, 0].astype(int)
    assert 0 < row[358] < row[361] < 255  # the step is spread over a few pixels


def test_rectified_ceiling_view_is_metric(world):
    _, sim, cam = world
    _place(sim, 8.0, 0.1, 0.2)
    frame = cam.capture(sim.data)
    r_wc, t_wc = frame.world_from_camera[:3, :3], frame.world_from_camera[:3, 3]
    height = sim.info.beacons[0].world_xyz[2] - t_wc[2]
    view = ceiling_view(cam.lens, plane_height_m=height, metres_per_px=0.005, width=720, height=576)
    rect = view.apply(frame.image)
    checked = 0
    for beacon, uv in zip(sim.info.beacons, frame.landmarks_uv, strict=True):
        if uv is None:
            continue
        xyz = r_wc.T @ (np.array(beacon.world_xyz) - t_wc)  # camera frame
        # point rectification of the ground-truth pixel lands on the beacon centre
        assert pixels_to_plane(cam.lens, np.array(uv), height) == pytest.approx(xyz[:2], abs=1e-9)
        col, row = (xyz[:2] - view.origin_m) / view.metres_per_px
        if 5 <= col < 715 and 5 <= row < 571:
            colour = rect[round(row), round(col)].astype(float) / 255
            assert np.argmax(colour) == np.argmax(beacon.rgb)  # the beacon's colour is there
            checked += 1
    assert checked >= 2


def test_perspective_view_looks_along_the_optical_axis():
    lens = make_lens("equidistant", center_px=(361.5, 287.0))
    view = perspective_view(lens, width=101, height=81, fov_deg=90)
    assert view.map_x[40, 50] == pytest.approx(361.5)
    assert view.map_y[40, 50] == pytest.approx(287.0)


def test_renderer_closes_once_and_refuses_afterwards(world):
    sc, sim, _ = world
    renderer = FisheyeRenderer(sim.model, camera_lens(sc.camera))
    renderer.close()
    renderer.close()
    with pytest.raises(RuntimeError):
        renderer.render(sim.data)


def test_render_command_writes_the_frame_contract(tmp_path, capsys):
    out = tmp_path / "frame"
    assert (
        main(["render", str(SCENARIOS / "manual_demo.yaml"), "--out", str(out), "--time", "2"]) == 0
    )
    assert sorted(p.name for p in out.iterdir()) == ["fisheye.png", "frame.json", "rectified.png"]
    info = json.loads((out / "frame.json").read_text())
    assert set(info["lens"]) >= {"model", "focal_px", "center_px", "fov_deg", "width", "height"}
    assert info["lens"]["model"] == "equidistant"
    pose = np.array(info["world_from_camera"])
    assert pose.shape == (4, 4)
    assert pose[:3, :3] @ pose[:3, :3].T == pytest.approx(np.eye(3), abs=1e-9)
    assert pose[:3, 2] == pytest.approx([0, 0, 1], abs=1e-3)  # optical axis up
    assert pose[2, 3] == pytest.approx(0.88, abs=2e-3)
    lens = make_lens("equidistant")
    for lm in info["landmarks"]:
        assert set(lm) == {"id", "group", "colour", "world_xyz", "uv"}
        if lm["uv"] is not None:
            p_cam = pose[:3, :3].T @ (np.array(lm["world_xyz"]) - pose[:3, 3])
            assert lm["uv"] == pytest.approx(lens.project(p_cam), abs=1e-9)
    assert sum(lm["uv"] is not None for lm in info["landmarks"]) >= 10
    image = cv2.imread(str(out / "fisheye.png"))
    assert image.shape == (576, 720, 3)


def test_render_rejects_a_time_outside_the_run(tmp_path, capsys):
    code = main(
        [
            "render",
            str(SCENARIOS / "manual_demo.yaml"),
            "--out",
            str(tmp_path / "o"),
            "--time",
            "99",
        ]
    )
    assert code == 2
    assert "--time" in capsys.readouterr().err


@pytest.mark.slow  # renders the dot target from many poses
def test_calibration_recovers_the_lens(tmp_path, capsys):
    assert (
        main(["calibrate", str(SCENARIOS / "calibration.yaml"), "--out", str(tmp_path / "c")]) == 0
    )
    result = json.loads((tmp_path / "c" / "calibration.json").read_text())
    assert result["views_used"] >= 10
    assert abs(result["errors"]["u0_px"]) <= 0.5
    assert abs(result["errors"]["v0_px"]) <= 0.5
    assert abs(result["errors"]["focal_rel"]) <= 0.005
    assert result["reprojection_rms_px"] < 0.3
    assert "reprojection RMS" in capsys.readouterr().out
