"""The tracked AGV on the real MuJoCo physics: speed, drift, turning, motor lag, range sensors."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from agvsim import constants as names
from agvsim.plant.agv import RangeSensors, TrackDrive, lag_blocks
from agvsim.plant.sim import Simulation
from agvsim.plant.world import build_model, unnamed_elements
from agvsim.tools.runner import run_scenario

from .conftest import manual_scenario


def _column(result, name: str) -> np.ndarray:
    return result.trajectory.array(name)


def test_straight_at_0_6_mps_keeps_speed_and_line():
    # 1 s to get up to speed, then 5 s at 0.6/0.6 m/s.
    sc = manual_scenario([(0.0, 0.6, 0.6)], duration_s=6.0)
    result = run_scenario(sc, sensor=None)
    t, x, y = _column(result, "t"), _column(result, "x"), _column(result, "y")
    i0 = int(np.argmin(np.abs(t - 1.0)))
    mean_speed = (x[-1] - x[i0]) / (t[-1] - t[i0])
    assert mean_speed == pytest.approx(0.6, rel=0.02)
    assert np.max(np.abs(y - y[0])) < 0.01
    assert result.summary["completed"]


def test_left_slower_than_right_turns_left():
    sc = manual_scenario([(0.0, 0.4, 0.6)], duration_s=4.0)
    yaw = _column(run_scenario(sc, sensor=None), "yaw")
    assert yaw[-1] > 0.1
    assert np.all(np.diff(yaw[5:]) > 0.0)  # yaw grows steadily once moving


def test_right_slower_than_left_turns_right():
    sc = manual_scenario([(0.0, 0.6, 0.4)], duration_s=4.0)
    assert _column(run_scenario(sc, sensor=None), "yaw")[-1] < -0.1


def test_motor_lag_is_visible_in_logged_speeds():
    # Command a step from 0 to 0.6 m/s at t = 1 s; τ = 0.12 s with a 1.5 m/s² limit.
    sc = manual_scenario([(0.0, 0.0, 0.0), (1.0, 0.6, 0.6)], duration_s=2.5)
    result = run_scenario(sc, sensor=None)
    t = _column(result, "t")
    cmd, track, speed = (
        _column(result, "v_left_cmd"),
        _column(result, "v_left_track"),
        _column(result, "speed_mps"),
    )
    after = (t > 1.0) & (t <= 1.2)
    assert np.all(cmd[after] == 0.6)
    assert np.all(track[after] < 0.55)  # the track lags its command ...
    assert np.all(np.diff(track[(t >= 1.0) & (t < 1.6)]) > 0)  # ... rising monotonically ...
    assert track[-1] == pytest.approx(0.6, abs=1e-3)  # ... and settling on it
    assert speed[t == 1.04][0] < track[t == 1.04][0] + 1e-3  # the body follows the tracks


@pytest.mark.parametrize("distance", [0.5, 1.5, 3.0])
def test_front_rangefinder_sees_box_at_the_right_distance(distance):
    start_x = 2.0
    sensor_x = start_x + 0.36  # range_front site, models/agv/agv.xml
    box = {"position_m": [sensor_x + distance + 0.2, 0.0], "size_m": [0.4, 0.6, 0.5]}
    sc = manual_scenario(
        [(0.0, 0.0, 0.0)], duration_s=0.2, obstacles=[box], agv={"start": {"x_m": start_x}}
    )
    front = _column(run_scenario(sc, sensor=None), "range_front_m")
    assert np.all(np.abs(front - distance) < 0.02)


def test_side_rangefinders_see_the_walls():
    sc = manual_scenario([(0.0, 0.0, 0.0)], duration_s=0.2, agv={"start": {"y_m": 0.3}})
    result = run_scenario(sc, sensor=None)
    half_w = sc.corridor.width_m / 2
    assert np.all(np.abs(_column(result, "range_left_m") - (half_w - 0.3 - 0.31)) < 0.02)
    assert np.all(np.abs(_column(result, "range_right_m") - (half_w + 0.3 - 0.31)) < 0.02)


def test_obstacle_appears_on_schedule():
    box = {"position_m": [3.0, 0.0], "appear_s": 0.5, "disappear_s": 1.0}
    sc = manual_scenario([(0.0, 0.0, 0.0)], duration_s=1.5, obstacles=[box])
    result = run_scenario(sc, sensor=None)
    t, front = _column(result, "t"), _column(result, "range_front_m")
    present = (t >= 0.5) & (t < 1.0)
    assert np.all(np.isfinite(front[present]))
    assert np.all(np.isinf(front[~present]))


def test_driving_into_a_wall_terminates_the_run():
    sc = manual_scenario([(0.0, 0.6, 0.6)], duration_s=10.0, corridor={"length_m": 4.0})
    s = run_scenario(sc, sensor=None).summary
    assert not s["completed"]
    assert s["terminated_reason"] == "collision with wall_end"


def test_model_steps_10_s_without_warnings(rng):
    sc = manual_scenario([(0.0, 0.6, 0.6)], duration_s=10.0)
    sim = Simulation(sc, rng)
    commands = [(0.6, 0.6), (0.3, 0.8), (-0.4, 0.4), (0.0, 0.0)]
    for k in range(250):
        sim.step(*commands[(k // 60) % len(commands)])
    assert sim.time_s == pytest.approx(10.0)
    assert sim.warnings() == {}
    assert np.all(np.isfinite(sim.data.qpos))


def test_every_element_is_named():
    sc = manual_scenario(
        [(0.0, 0.0, 0.0)],
        obstacles=[{"position_m": [3.0, 0.0]}],
        corridor={"interference": [{"kind": "window", "x_m": 3.0}]},
    )
    model, _ = build_model(sc)
    assert unnamed_elements(model) == []
    for sensor in names.RANGE_SENSORS:
        assert model.sensor(sensor).type == mujoco.mjtSensor.mjSENS_RANGEFINDER


def test_agv_mass_and_camera_height():
    model, _ = build_model(manual_scenario([(0.0, 0.0, 0.0)], camera={"height_m": 1.0}))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert model.body(names.AGV_BODY).mass[0] == pytest.approx(59.0)
    assert data.cam(names.CAMERA).xpos[2] == pytest.approx(1.0)
    # looking straight up: MuJoCo cameras look along their -z
    assert data.cam(names.CAMERA).xmat.reshape(3, 3)[:, 2] == pytest.approx([0, 0, -1])


def test_drive_blocks_match_one_step_at_a_time():
    # The lag and the acceleration limit both bind here (a step from rest and a reversal).
    sc = manual_scenario([(0.0, 0.6, 0.6)])
    blocks, steps = (TrackDrive(sc.agv.motor, 0.002, 0.8) for _ in range(2))
    for left, right in ((0.6, -0.9), (-0.3, 0.7), (0.0, 0.0)):
        means = blocks.advance_in_blocks(left, right, 5, 2)
        for mean in means:
            one, two = steps.step(left, right), steps.step(left, right)
            assert mean == ((one[0] + two[0]) / 2, (one[1] + two[1]) / 2)
        assert (blocks.left_mps, blocks.right_mps) == (steps.left_mps, steps.right_mps)


def test_the_drive_law_over_n_envs_is_each_envs_own_bit_for_bit():
    # lag_blocks on an (N, 2) array (a physics batch) against each drive on its floats, with
    # envs of their own motor, the limit and the acceleration limit binding in some.
    rng = np.random.default_rng(3)
    drives = [
        TrackDrive(
            manual_scenario(
                [(0.0, 0.6, 0.6)],
                agv={"motor": {"time_constant_s": tau, "max_accel_mps2": accel}},
            ).agv.motor,
            0.002,
            limit,
        )
        for tau, accel, limit in ((0.12, 1.5, 0.8), (0.05, 0.5, 0.6), (0.3, 3.0, 1.0))
    ]
    v = np.zeros((3, 2))
    alpha = np.array([[d.alpha] for d in drives])
    max_dv = np.array([[d.max_dv] for d in drives])
    limit = np.array([[d.limit] for d in drives])
    for _ in range(30):
        commands = rng.uniform(-1.2, 1.2, (3, 2))
        target = np.minimum(np.maximum(commands, -limit), limit)
        v, means = lag_blocks(v, target, alpha, max_dv, 2, 4)
        for i, drive in enumerate(drives):
            expected = drive.advance_in_blocks(*commands[i].tolist(), 2, 4)
            assert [tuple(m[i].tolist()) for m in means] == expected
            assert v[i].tolist() == [drive.left_mps, drive.right_mps]


def test_a_wall_contact_is_named_and_track_floor_contacts_are_not():
    sc = manual_scenario([(0.0, 0.6, 0.6)])
    sim = Simulation(sc, np.random.default_rng(0))
    for _ in range(10):
        sim.step(0.0, 0.0)
    assert sim.data.ncon > 0 and sim.blocking_contact() is None  # the tracks on the floor
    # Put the AGV against the end wall: its body touches it.
    wall = sim.model.geom("wall_end")
    q = sim.model.jnt_qposadr[sim.model.joint(names.AGV_FREEJOINT).id]
    sim.data.qpos[q] = sim.data.geom_xpos[wall.id][0] - wall.size[0] - 0.3
    mujoco.mj_forward(sim.model, sim.data)
    assert sim.blocking_contact() == "wall_end"


def test_range_readings_clip_and_mark_no_return():
    sc = manual_scenario([(0.0, 0.6, 0.6)])
    cfg = sc.agv.range_sensors.model_copy(update={"noise_std_m": 0.0})
    top = cfg.max_range_m
    raw = np.array([-1.0, 0.0, 1.25, top, top + 1.0, -0.0])
    readings = RangeSensors(cfg, np.random.default_rng(0)).read(raw)
    assert readings.tolist() == [np.inf, 0.0, 1.25, np.inf, np.inf, 0.0]
    assert readings.dtype == np.float64


def test_a_world_compiled_before_is_a_copy_of_it():
    """Scenarios differing only where the world builder never reads share a compiled world."""
    from agvsim.plant import world

    base = manual_scenario([(0.0, 0.6, 0.6)])
    world._COMPILED.clear()
    first, info = build_model(base)
    other = base.model_copy(update={"seed": 7, "duration_s": 3.0, "name": "another"})
    copied, copied_info = build_model(other)
    assert len(world._COMPILED) == 1
    assert copied is not first and copied_info.beacons == info.beacons
    assert copied_info.beacons is not info.beacons  # each caller owns its record
    fresh, _ = world._compile(other)
    for name in ("geom_pos", "geom_size", "geom_friction", "body_pos", "opt.timestep"):
        path = name.split(".")
        a, b = copied, fresh
        for part in path:
            a, b = getattr(a, part), getattr(b, part)
        assert np.array_equal(a, b), name
    moved = base.model_copy(
        update={"camera": base.camera.model_copy(update={"height_m": base.camera.height_m + 0.1})}
    )
    build_model(moved)  # another world: compiled, kept beside the first
    assert len(world._COMPILED) == 2
