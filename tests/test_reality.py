"""The reality gap's sources (agvsim.plant.reality, agvsim.plant.drive_link) against hand
calculations."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from agvsim import constants as names
from agvsim.loop import Loop
from agvsim.plant import reality
from agvsim.plant.drive_link import DriveLink
from agvsim.plant.sim import Simulation
from agvsim.plant.world import build_model
from agvsim.scenario import DriveLinkConfig, Scenario, camera_lens, load_scenario
from agvsim.tools.runner import run_scenario

from .conftest import SCENARIOS

CORRIDOR = SCENARIOS / "paper_corridor.yaml"


def corridor(*sets: str, duration_s: float = 25.0) -> Scenario:
    return load_scenario(CORRIDOR, [f"duration_s={duration_s}", *sets])


def settled_cross_track(scenario: Scenario, after_s: float = 15.0) -> tuple[float, float]:
    """(mean true cross-track after ``after_s``, localisation RMS) of an analytic run."""
    r = run_scenario(scenario, sensor="analytic")
    t, ct = r.trajectory.array("t"), r.trajectory.array("cross_track_m")
    assert r.summary["completed"]
    return float(ct[t > after_s].mean()), float(r.summary["localisation_rms_m"])


def test_sources_off_leave_the_model_as_it_was():
    base, _ = build_model(corridor())
    same, _ = build_model(corridor("reality.drive.dead_band_mps=0.0", "camera.mount_roll_deg=0"))
    for name in (
        "cam_quat",
        "cam_pos",
        "geom_pos",
        "geom_type",
        "body_mass",
        "hfield_data",
        "geom_priority",
        "geom_friction",
    ):
        assert np.array_equal(getattr(base, name), getattr(same, name)), name
    assert base.nbody == same.nbody and base.njnt == same.njnt and base.nhfield == 0


# --- 1. camera mount ------------------------------------------------------------------------------


def test_mount_roll_moves_the_steady_cross_track_by_h_tan_roll():
    """A 1° roll under a ceiling 1.91 m above the lens: the AGV steers to where the tilted camera
    sees the path, 1.91 · tan 1° ≈ 3.3 cm off it."""
    sc = corridor("camera.mount_roll_deg=1.0")
    h = sc.corridor.ceiling_height_m - 0.01 - sc.camera.height_m
    expected = h * math.tan(math.radians(1.0))
    ideal, _ = settled_cross_track(corridor())
    tilted, _ = settled_cross_track(sc)
    assert abs(ideal) < 0.002
    assert tilted - ideal == pytest.approx(expected, rel=0.1)


def test_lens_offset_error_is_unknown_to_perception():
    """The lens 2 cm left of where the AGV believes it: the AGV ends 2 cm right of the path."""
    sc = corridor("camera.lens_offset_error_m=[0.0, 0.02]")
    model, _ = build_model(sc)
    cam = model.camera(names.CAMERA).id
    assert model.cam_pos[cam][1] == pytest.approx(0.02)
    assert reality.nominal_lens_xy(sc, model) == pytest.approx((-0.20, 0.0))
    shifted, _ = settled_cross_track(sc)
    assert shifted == pytest.approx(-0.02, abs=0.004)


def test_perception_told_the_mount_loses_its_bias():
    """Told the true mount (perception.camera_mount: exact), the 1° roll's h · tan 1° ≈ 3.3 cm of
    steady offset vanishes (under 0.5 cm), as does a 2 cm lens offset; a calibrated mount
    given by its numbers is the same belief."""
    ideal, _ = settled_cross_track(corridor())
    told, _ = settled_cross_track(
        corridor("camera.mount_roll_deg=1.0", "perception.camera_mount=exact")
    )
    assert abs(told - ideal) < 0.005
    calibrated = "{mount_roll_deg: 1.0, lens_offset_error_m: [0, 0.02]}"
    given = corridor(
        "camera.mount_roll_deg=1.0",
        "camera.lens_offset_error_m=[0.0, 0.02]",
        f"perception.camera_mount={calibrated}",
    )
    both, _ = settled_cross_track(given)
    assert abs(both - ideal) < 0.005


def test_a_calibrated_mount_inverts_the_tilted_projection():
    """Pixels of a camera tilted 3° / -2° and offset: the localiser told that mount recovers the
    pose exactly, and the consistency check's Jacobian is the finite difference of the plane."""
    from agvsim.perception.backend import BackEnd, lens_array, level_plane_points
    from agvsim.perception.geometry import CameraMount, LandmarkMap, mount_tilt
    from agvsim.perception.lens import make_lens

    tilt = mount_tilt(math.radians(3.0), math.radians(-2.0))
    mount = CameraMount(make_lens("equidistant"), 0.88, (-0.2, 0.03), tilt)
    world = np.array([[3.8, 0.0, 2.79], [4.2, 0.0, 2.79], [5.8, 0.1, 2.79], [6.2, 0.3, 2.79]])
    pose = np.array([4.6, 0.12, math.radians(7.0)])
    uv, _ = mount.project(pose, world)
    level = CameraMount(mount.lens, 0.88, (-0.2, 0.03))
    assert not np.allclose(uv, level.project(pose, world)[0], atol=1.0)  # the tilt shows
    loc = BackEnd(LandmarkMap(()), mount, 0.0, 0.5, 2)  # its locate takes any beacons
    for ids in ([0, 1], [0, 1, 2, 3]):
        assert loc.locate(world[ids], uv[ids]).pose == pytest.approx(pose, abs=1e-9)
    nominal = BackEnd(LandmarkMap(()), level, 0.0, 0.5, 2)
    assert nominal.locate(world, uv).pose[:2] != pytest.approx(pose[:2], abs=0.05)

    # ∂plane/∂pixel against a finite difference of the plane itself.
    def plane_of(pixels):
        plane, jac = level_plane_points(mount, lens_array(mount.lens), pixels, world[:, 2] - 0.88)
        return plane, jac.reshape(-1, 2, 2)

    _, jac = plane_of(uv)
    h = 1e-4
    for axis in (0, 1):
        step = np.zeros(2)
        step[axis] = h
        fd = (plane_of(uv + step)[0] - plane_of(uv - step)[0]) / (2 * h)
        assert jac[:, :, axis] == pytest.approx(fd, rel=1e-5, abs=1e-9)
    # The camera pose's rotation carries the tilt: its optical axis is the tilted one.
    rot, _ = mount.camera_pose(np.zeros(3))
    assert math.degrees(math.acos(rot[2, 2])) == pytest.approx(math.hypot(3.0, 2.0), rel=1e-3)


def test_a_bad_calibrated_mount_is_bad_input(tmp_path):
    import subprocess
    import sys

    for value, field in (
        ("{mount_roll_deg: 20}", "camera_mount.mount_roll_deg"),
        ("{yaw_deg: 1}", "camera_mount.yaw_deg"),
        ("level", "perception.camera_mount"),
        ("{lens_offset_error_m: [0.2, 0]}", "camera_mount.lens_offset_error_m[0]"),
    ):
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "agvsim",
                "validate",
                str(CORRIDOR),
                "--set",
                f"perception.camera_mount={value}",
            ],
            capture_output=True,
            text=True,
        )
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "paper_corridor.yaml" in lines[0] and field in lines[0], lines


# --- 2. mast and floor ---------------------------------------------------------------------------


MAST = ("reality.mast.stiffness_nm_per_rad=1200", "reality.mast.damping_nms_per_rad=0.5")


def test_mast_rings_at_its_natural_frequency():
    """A free swing of the mast (the AGV at rest) has ω² = (k − m g l) / I_hinge."""
    sim = Simulation(corridor(*MAST), np.random.default_rng(0))
    m, d = sim.model, sim.data
    f_expected = reality.mast_natural_frequency_hz(m, 0)
    for _ in range(10):
        sim.step(0.0, 0.0)
    adr = m.jnt_qposadr[m.joint(reality.MAST_JOINTS[0]).id]
    d.qpos[adr] += 0.01
    angle = []
    for _ in range(1000):
        mujoco.mj_step(m, d)
        angle.append(d.qpos[adr])
    a = np.array(angle) - np.mean(angle[-250:])
    up = np.flatnonzero((a[:-1] < 0) & (a[1:] >= 0))
    f_measured = (len(up) - 1) / ((up[-1] - up[0]) * m.opt.timestep)
    assert 8.0 < f_expected < 12.0
    assert f_measured == pytest.approx(f_expected, rel=0.02)


def test_rough_floor_shakes_the_mast_at_its_natural_frequency():
    """Driven over the rough floor, the mast's roll spectrum peaks at its natural frequency."""
    sc = corridor(*MAST, "reality.floor.flatness_mm_per_m=2.0")
    sim = Simulation(sc, np.random.default_rng(0))
    reality.write_floor(sim.model, sc, reality.draw_floor(sc, np.random.default_rng(1)))
    m, d = sim.model, sim.data
    mujoco.mj_forward(m, d)
    for side in (names.TRACK_LEFT_GEOM, names.TRACK_RIGHT_GEOM):
        m.geom_surfacevel[m.geom(side).id, 0] = -0.6
    adr = m.jnt_qposadr[m.joint(reality.MAST_JOINTS[0]).id]
    angle = []
    for _ in range(2000):  # 8 s at 4 ms
        mujoco.mj_step(m, d)
        angle.append(d.qpos[adr])
    a = np.array(angle[250:]) - np.mean(angle[250:])
    spectrum = np.abs(np.fft.rfft(a * np.hanning(len(a))))
    freq = np.fft.rfftfreq(len(a), m.opt.timestep)
    band = freq > 2.0  # above the floor's slow tilts under the AGV
    peak = freq[band][np.argmax(spectrum[band])]
    assert np.ptp(a) > 1e-4  # it does shake
    assert peak == pytest.approx(reality.mast_natural_frequency_hz(m, 0), rel=0.1)


def test_floor_flatness_is_the_one_asked_for():
    """Height differences 1 m apart have the std ``flatness_mm_per_m``; the slope is the mean."""
    sc = corridor("reality.floor.flatness_mm_per_m=3.0", "reality.floor.slope_percent=0.5")
    h = reality.draw_floor(sc, np.random.default_rng(3))
    step = round(1.0 / sc.reality.floor.grid_m)
    diffs = h[:, step:] - h[:, :-step]
    assert diffs.mean() == pytest.approx(0.005, abs=0.0005)
    assert diffs.std() == pytest.approx(0.003, rel=0.15)


def test_floor_is_under_the_tracks():
    sc = corridor("reality.floor.cross_slope_percent=2.0")
    sim = Simulation(sc, np.random.default_rng(0))
    h = reality.draw_floor(sc, np.random.default_rng(1))
    reality.write_floor(sim.model, sc, h)
    for _ in range(25):
        sim.step(0.0, 0.0)
    # A 2 % cross slope rolls the AGV by atan(0.02) (positive roll: the left side up).
    q = sim.data.qpos[3:7]
    roll = math.atan2(2 * (q[0] * q[1] + q[2] * q[3]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
    assert roll == pytest.approx(math.atan(0.02), abs=0.001)


# --- friction patches -----------------------------------------------------------------------------


def patch(x: float, y: float, length: float, width: float, mu: float) -> str:
    return f"{{x_m: {x}, y_m: {y}, length_m: {length}, width_m: {width}, friction: {mu}}}"


def driven(scenario: Scenario, command: tuple[float, float], ticks: int) -> tuple[Simulation, list]:
    """A Simulation of ``scenario`` with its reality installed, driven ``ticks`` ticks."""
    sim = Simulation(scenario, np.random.default_rng(0))
    reality.install(scenario, sim, reality.gap_rng(scenario, np.random.default_rng(1)))
    states = []
    for _ in range(ticks):
        sim.step(*command)
        states.append(sim.state())
    return sim, states


def test_a_patch_bounds_the_acceleration_by_mu_g():
    """On a patch of μ = 0.1 the tracks spin (the drive ramps at 1.5 m/s²) and the body gains
    speed at μ g = 0.981 m/s², the sliding friction of its whole weight; on the dry floor it
    follows the drive."""
    mu, g = 0.1, 9.81
    sc = corridor(f"reality.friction.patches=[{patch(1.0, 0.3, 4.0, 2.0, mu)}]")
    sim, states = driven(sc, (0.6, 0.6), 12)
    pads = sim.model.geom_friction[sim._pads, 0]
    assert np.all(pads == mu) and sim.model.geom_priority[sim._pads].min() == reality.PAD_PRIORITY
    d = sim.data
    assert d.ncon > 0 and np.all(d.contact.friction[: d.ncon, 0] == mu)  # the pad's, not max
    t = np.array([s.t_s for s in states])
    v = np.array([s.speed_mps for s in states])
    span = (t > 0.1) & (t < 0.4)
    accel = np.polyfit(t[span], v[span], 1)[0]
    assert accel == pytest.approx(mu * g, rel=0.03)
    assert states[-1].track_left_mps > v[-1] + 0.1  # the tracks slip
    _, dry = driven(corridor(), (0.6, 0.6), 12)
    v_dry = np.array([s.speed_mps for s in dry])
    assert np.polyfit(t[span], v_dry[span], 1)[0] > 1.4


def test_a_patch_takes_the_slip_fault_as_the_floor_does():
    """The ``track_slip`` fault scales the floor's friction; a pad on a patch gets the patch's
    friction times the same share, a pad off it the floor's."""
    sc = corridor(f"reality.friction.patches=[{patch(0.6, 0.0, 0.4, 2.0, 0.4)}]")
    sim, _ = driven(sc, (0.0, 0.0), 1)
    floor = sim.model.geom(names.FLOOR_GEOM).id
    sim.model.geom_friction[floor, 0] *= 0.5
    sim._pad_friction()
    x = sim.data.geom_xpos[sim._pads, 0]
    on = (x >= 0.4) & (x < 0.8)
    assert on.sum() == 2  # the two rear pads, 0.28 m behind the body origin
    assert np.allclose(sim.model.geom_friction[sim._pads, 0], np.where(on, 0.2, 0.5))


def test_on_a_slope_a_patch_slides_when_mu_is_under_tan_alpha():
    """Tracks at rest on a 5 % cross slope: on μ = 0.08 > tan α = 0.05 the AGV holds; on
    μ = 0.03 it slides sideways downhill at g (sin α − μ cos α) = 0.196 m/s².

    The slope is gravity turned by α about x over the plane floor: the same for the AGV as a
    tilted plane. (The height field's slope is not used: a sphere on its triangles also touches
    their edges, contacts whose normals lean up to ~15° and resist the slide; docs/fidelity.md.)
    """
    alpha, g = math.atan(0.05), 9.81
    for mu, holds in ((0.08, True), (0.03, False)):
        sc = corridor(f"reality.friction.patches=[{patch(1.0, 0.0, 4.0, 2.4, mu)}]")
        sim = Simulation(sc, np.random.default_rng(0))
        reality.install(sc, sim, reality.gap_rng(sc, np.random.default_rng(1)))
        sim.model.opt.gravity[:] = (0.0, -g * math.sin(alpha), -g * math.cos(alpha))
        t, y = [], []
        for _ in range(50):
            sim.step(0.0, 0.0)
            t.append(sim.time_s)
            y.append(sim.state().y_m)
        t, y = np.array(t), np.array(y)
        if holds:
            assert abs(y[-1] - y[5]) < 0.001
        else:
            late = t > 0.3
            accel = 2.0 * np.polyfit(t[late], y[late], 2)[0]
            assert accel == pytest.approx(-g * (math.sin(alpha) - mu * math.cos(alpha)), rel=0.01)


def test_drawn_patches_are_seeded():
    """Drawn patches: the same seed gives the same patches and the same run to the bit; another
    seed others. Given patches come first, then the drawn ones."""
    sets = (
        "reality.friction.drawn_count=30",
        "reality.friction.drawn_size_m=[1.0, 3.0]",
        "reality.friction.drawn_friction=[0.2, 0.4]",
        f"reality.friction.patches=[{patch(5.0, 0.0, 1.0, 1.0, 0.5)}]",
    )
    sc = corridor(*sets, duration_s=8.0)
    draw = [reality.friction_patches(sc, np.random.default_rng(s)) for s in (3, 3, 4)]
    assert draw[0].shape == (31, 5) and np.array_equal(draw[0], draw[1])
    assert not np.array_equal(draw[0], draw[2])
    assert draw[0][0].tolist() == [4.5, 5.5, -0.5, 0.5, 0.5]
    assert np.all((draw[0][1:, 4] >= 0.2) & (draw[0][1:, 4] <= 0.4))
    a = run_scenario(sc, sensor="analytic")
    b = run_scenario(sc, sensor="analytic")
    assert a.trajectory == b.trajectory
    c = run_scenario(corridor(*sets, "seed=5", duration_s=8.0), sensor="analytic")
    assert c.trajectory != a.trajectory


# --- the true lens --------------------------------------------------------------------------------


def test_true_lens_moves_each_beacon_out_by_f_k1_theta_cubed():
    """reality.lens_kb_coeffs = [k1, 0, 0, 0]: the camera images a beacon θ off-axis at
    r = f (θ + k1 θ³), f k1 θ³ further out than the equidistant lens perception keeps (2.4 px at
    50° for k1 = 0.02); the rendered blob's centroid moves by as much."""
    from agvsim.perception_setup import camera_mount
    from agvsim.plant.camera import Camera

    from .test_camera import _colour_centroid, _place

    k1 = 0.02
    sc = corridor(f"reality.lens_kb_coeffs=[{k1}, 0, 0, 0]")
    true = reality.sensed_world(sc)
    assert reality.sensed_world(corridor()) == corridor()  # off: the world itself
    sim = Simulation(sc, np.random.default_rng(0))
    lens = camera_lens(sc.camera)
    assert camera_mount(sc, sim.model).lens == lens  # perception keeps the equidistant lens
    f = lens.focal_px
    assert camera_lens(true.camera).focal_px == f and true.camera.lens_model == "kannala_brandt"
    shifts = []
    with (
        Camera(sim.model, sim.info.beacons, sc.camera, np.random.default_rng(1)) as nominal,
        Camera(sim.model, sim.info.beacons, true.camera, np.random.default_rng(1)) as kb,
    ):
        for x in (2.0, 4.3, 6.6, 8.9):
            _place(sim, x, 0.1, 0.05)
            a, b = nominal.capture(sim.data), kb.capture(sim.data)
            for beacon, uv0, uv1 in zip(
                sim.info.beacons, a.landmarks_uv, b.landmarks_uv, strict=True
            ):
                if uv0 is None or uv1 is None:
                    continue
                d0 = np.array(uv0) - (lens.cx, lens.cy)
                theta = np.hypot(*d0) / f
                if not 0.3 < theta < math.radians(60.0):
                    continue
                expected = f * k1 * theta**3
                assert np.hypot(*(np.array(uv1) - (lens.cx, lens.cy))) - np.hypot(*d0) == (
                    pytest.approx(expected, abs=1e-6)
                )
                c0, n0 = _colour_centroid(a.image, uv0, beacon.rgb)
                c1, n1 = _colour_centroid(b.image, uv1, beacon.rgb)
                if c0 is None or c1 is None or min(n0, n1) < 20:
                    continue
                radial = d0 / np.hypot(*d0)
                shifts.append((float((c1 - c0) @ radial), expected))
    assert len(shifts) >= 6
    measured, expected = np.array(shifts).T
    assert expected.max() > 1.5
    assert measured == pytest.approx(expected, abs=0.3)


def test_true_lens_is_seen_by_both_sensors_not_by_perception():
    """The analytic sensor projects through the true lens too: the run's localisation is off
    by what the lens's deviation makes of the plane, and the same seed gives the same run."""
    sc = corridor("reality.lens_kb_coeffs=[0.02, 0, 0, 0]", duration_s=12.0)
    a = run_scenario(sc, sensor="analytic")
    b = run_scenario(sc, sensor="analytic")
    ideal = run_scenario(corridor(duration_s=12.0), sensor="analytic")
    assert a.trajectory == b.trajectory
    assert a.summary["localisation_rms_m"] > 3 * ideal.summary["localisation_rms_m"]


def test_a_far_true_lens_still_runs():
    """k3 = k4 = 1 (found by the fuzzer): beacons the analytic sensor detects inside the valid
    zone lie past 90° for the believed lens; the relocaliser's plane errors are NaN there, not
    an SVD that does not converge."""
    r = run_scenario(
        corridor("reality.lens_kb_coeffs=[0, 0, 1, 1]", duration_s=6.0), sensor="analytic"
    )
    assert r.summary["completed"]


def test_a_true_lens_off_an_equidistant_camera_is_bad_input():
    from agvsim.errors import InputError

    with pytest.raises(InputError, match=r"reality\.lens_kb_coeffs"):
        corridor("reality.lens_kb_coeffs=[-0.9, 0, 0, 0]")
    with pytest.raises(InputError, match=r"reality\.lens_kb_coeffs"):
        corridor("camera.lens_model=equisolid", "reality.lens_kb_coeffs=[0.01, 0, 0, 0]")


# --- 3. survey -----------------------------------------------------------------------------------


def test_survey_moves_the_installed_beacons_not_the_map():
    sc = corridor(
        "reality.survey.position_std_m=0.02",
        "reality.survey.height_std_m=0.01",
        "reality.survey.group_yaw_std_deg=2.0",
    )
    loop = Loop(sc, "analytic", np.random.default_rng(sc.seed))
    plant, m = loop.plant, loop.plant.model
    nominal = np.array([b.world_xyz for b in plant.nominal_beacons])
    true = np.array([b.world_xyz for b in plant.beacons])
    d = true - nominal
    assert 0.01 < np.abs(d[:, :2]).max() < 0.1
    assert np.allclose(d[:, 2].std(), 0.01, rtol=0.5)
    # The pair keeps its separation (a rigid turn and shift of the group).
    sep = np.linalg.norm(true[1::2, :2] - true[0::2, :2], axis=1)
    assert np.allclose(sep, sc.landmarks.beacon_separation_m)
    # The geoms are where the installed beacons say; the AGV's map is the layout.
    for b in plant.beacons:
        assert m.geom_pos[b.geom][:2] == pytest.approx(b.world_xyz[:2])
    perception = loop.onboard.perception
    assert perception is not None
    map_xy = np.array([b.xyz[:2] for b in perception.map.beacons])
    assert np.allclose(map_xy, nominal[:, :2])


def test_survey_error_becomes_localisation_error():
    """Each group's centre off by N(0, σ) in x and y: the fix is off by the group's shift, a 2-D
    error of RMS √2 σ (the EKF smooths it a little between groups)."""
    sigma = 0.02
    _, loc = settled_cross_track(corridor(f"reality.survey.position_std_m={sigma}"))
    assert 0.6 * sigma < loc < 1.5 * math.sqrt(2) * sigma


def test_survey_keeps_the_model_across_resets():
    sc = corridor("reality.survey.position_std_m=0.02")
    loop = Loop(sc, "analytic", np.random.default_rng(1))
    first = [b.world_xyz for b in loop.plant.beacons]
    loop.reset(np.random.default_rng(2))
    fresh = Loop(sc, "analytic", np.random.default_rng(2))
    assert [b.world_xyz for b in loop.plant.beacons] == [b.world_xyz for b in fresh.plant.beacons]
    assert [b.world_xyz for b in loop.plant.beacons] != first
    assert np.array_equal(loop.plant.model.geom_pos, fresh.plant.model.geom_pos)


# --- 6. drive and link ------------------------------------------------------------------------


def test_link_quantises_then_dead_band_stops():
    link = DriveLink(DriveLinkConfig(link_speed_step_mps=0.01, dead_band_mps=0.05), 0.04, None)
    assert link.command(0.6049, 0.5951) == pytest.approx((0.60, 0.60))
    assert link.command(0.6051, -0.034) == pytest.approx((0.61, 0.0))
    assert link.command(0.0449, -0.0449) == pytest.approx((0.0, 0.0))
    assert link.command(-0.0551, 0.051) == pytest.approx((-0.06, 0.05))


def test_encoders_count_whole_counts():
    """100 counts/m at 0.6 m/s: 2.4 counts a 40 ms period, read as 2 or 3 counts (0.5 or
    0.75 m/s), 0.6 m/s on average."""
    link = DriveLink(DriveLinkConfig(encoder_counts_per_m=100), 0.04, None)
    readings = np.array([link.encoders(0.6, -0.6) for _ in range(500)])
    assert set(np.round(readings[:, 0], 9)) == {0.5, 0.75}
    assert readings.mean(axis=0) == pytest.approx((0.6, -0.6), abs=0.002)


def test_frame_stamps_jitter_uniformly():
    link = DriveLink(DriveLinkConfig(frame_time_jitter_ms=15.6), 0.04, np.random.default_rng(0))
    err = np.array([link.stamp(1.0) - 1.0 for _ in range(4000)])
    assert np.abs(err).max() <= 0.0078
    assert err.std() == pytest.approx(0.0156 / math.sqrt(12), rel=0.05)


def test_dead_band_stops_the_agv():
    """A dead band above the track-speed limit: no command moves anything."""
    r = run_scenario(corridor("reality.drive.dead_band_mps=1.5", duration_s=3.0), sensor="analytic")
    assert r.summary["distance_m"] < 0.01


# --- the whole ----------------------------------------------------------------------------------


def test_same_seed_same_run_with_every_source_on():
    sc = corridor(
        *MAST,
        "camera.mount_roll_deg=0.3",
        "reality.floor.flatness_mm_per_m=2.0",
        "reality.survey.position_std_m=0.005",
        "reality.drive.frame_time_jitter_ms=15.6",
        "reality.drive.encoder_counts_per_m=4000",
        duration_s=6.0,
    )
    a = run_scenario(sc, sensor="analytic")
    b = run_scenario(sc, sensor="analytic")
    assert a.trajectory == b.trajectory and a.frames == b.frames


def test_a_mast_too_stiff_for_the_step_is_bad_input():
    from agvsim.errors import InputError

    with pytest.raises(InputError, match=r"reality\.mast\.stiffness_nm_per_rad"):
        corridor("reality.mast.stiffness_nm_per_rad=50000")
    corridor("reality.mast.stiffness_nm_per_rad=50000", "timing.physics_step_s=0.001")


def test_a_link_step_finer_than_any_link_is_bad_input():
    # Found by the fuzzer: a subnormal step made v / step overflow in the link's rounding.
    from agvsim.errors import InputError

    with pytest.raises(InputError, match=r"reality\.drive\.link_speed_step_mps"):
        corridor("reality.drive.link_speed_step_mps=5e-324")
    corridor("reality.drive.link_speed_step_mps=0")
    corridor("reality.drive.link_speed_step_mps=0.001")


def test_render_shows_the_beacons_as_installed(tmp_path):
    """``agvsim render``'s ground truth is where the survey error put the beacons."""
    from agvsim.tools.snapshot import render_snapshot

    sc = corridor("reality.survey.position_std_m=0.02")
    info = render_snapshot(sc, tmp_path / "snap", time_s=0.0, sensor="analytic")
    loop = Loop(sc, "analytic", np.random.default_rng(sc.seed))
    installed = [list(b.world_xyz) for b in loop.plant.beacons]
    assert np.allclose([lm["world_xyz"] for lm in info["landmarks"]], installed)
    nominal = [list(b.world_xyz) for b in loop.plant.nominal_beacons]
    assert installed != nominal
