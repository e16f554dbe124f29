"""The loop's structure: the plant / on-board split, the per-tick record, the one end rule, the
columnar logs and the metrics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from agvsim.envs.corridor import GainTuningEnv
from agvsim.loop import Loop
from agvsim.metrics import CrossTrack, max_abs, rms
from agvsim.records import ColumnLog, End, Measurement
from agvsim.scenario import load_scenario
from agvsim.tools.runner import run_scenario

from .conftest import SCENARIOS, manual_scenario


def _ticks(loop: Loop, n: int, command=None) -> list:
    try:
        return [loop.tick(command) for _ in range(n)]
    finally:
        loop.close()


# --- the per-tick record ------------------------------------------------------------------------


def test_tick_carries_what_observers_need_on_frame_ticks_only():
    sc = load_scenario(SCENARIOS / "paper_corridor.yaml", ["duration_s=2"])
    ticks = _ticks(Loop(sc, "analytic", np.random.default_rng(0)), 20)
    framed = [t for t in ticks if t.frame is not None]
    assert framed and len(framed) == len(ticks)  # camera at the control rate
    for t in framed:
        cov = t.covariance
        assert cov.shape == (3, 3) and np.allclose(cov, cov.T)
        assert np.all(np.linalg.eigvalsh(cov) >= -1e-12)
        assert t.particles == {}  # the analytic sensor's detections need no particle filter
    # The PID's terms are the controller's own: the command is V ∓ u (within its limits).
    following = [t for t in ticks if t.status == "following"]
    assert following
    for t in following:
        left, right = t.command
        assert t.pid is not None and (t.pid.k1, t.pid.k2) == (sc.control.K1, sc.control.K2)
        assert right - left == pytest.approx(2 * t.pid.u, abs=1e-9) or t.pid.saturated


def test_a_rendered_tick_carries_each_tracked_beacons_particles_around_it():
    sc = load_scenario(SCENARIOS / "paper_corridor.yaml", ["duration_s=1"])
    ticks = _ticks(Loop(sc, "rendered", np.random.default_rng(0)), 5)
    last = ticks[-1]
    tracked = {b.id: np.asarray(b.uv) for b in last.frame.output.beacons}
    assert len(tracked) >= 2
    assert set(last.particles) == set(tracked)
    for beacon_id, uv in tracked.items():
        particles = last.particles[beacon_id]
        assert particles.shape == (sc.perception.particles, 2)
        assert np.all(np.isfinite(particles))
        # The cloud sits on the beacon it tracks (the disc is ~10 px across), not elsewhere.
        assert np.linalg.norm(particles.mean(axis=0) - uv) < 2.0
        assert np.max(np.linalg.norm(particles - uv, axis=1)) < 20.0


def test_a_manual_run_has_no_pid_and_no_frames_without_a_sensor():
    ticks = _ticks(Loop(manual_scenario([(0.0, 0.3, 0.3)]), None, np.random.default_rng(0)), 5)
    assert all(t.pid is None and t.frame is None and t.covariance is None for t in ticks)
    assert {t.status for t in ticks} == {"manual"}


def test_the_on_board_measurement_holds_no_ground_truth():
    # box: where a zone render's picture is (camera.render), not truth.
    fields = {f.name for f in dataclasses.fields(Measurement)}
    assert fields == {"t_s", "image", "detections", "box"}


def test_a_dropped_frame_is_in_the_tick():
    sc = load_scenario(
        SCENARIOS / "robustness.yaml",
        ["faults=[{kind: dropped_frames, onset_s: 0.2, duration_s: 0.2}]", "duration_s=1"],
    )
    ticks = _ticks(Loop(sc, "analytic", np.random.default_rng(0)), 15)
    dropped = [round(t.state.t_s, 2) for t in ticks if t.frame_dropped]
    assert dropped == [0.2, 0.24, 0.28, 0.32, 0.36]
    assert all(t.frame is None for t in ticks if t.frame_dropped)


# --- one end rule ---------------------------------------------------------------------------------


def test_the_loop_ends_a_run_at_its_duration_tick():
    sc = manual_scenario([(0.0, 0.0, 0.0)], duration_s=0.2)
    ticks = _ticks(Loop(sc, None, np.random.default_rng(0)), 7)
    assert [t.end for t in ticks] == [None] * 5 + [End("duration")] * 2
    assert not ticks[5].end.terminal
    result = run_scenario(sc, sensor=None)
    assert result.summary["end_reason"] == "duration" and result.summary["sim_time_s"] == 0.2
    assert len(result.trajectory) == 6


def test_a_collision_ends_the_run_once_for_the_runner_and_the_loop():
    sc = manual_scenario([(0.0, 0.6, 0.6)], duration_s=10.0, corridor={"length_m": 4.0})
    loop = Loop(sc, None, np.random.default_rng(0))
    try:
        ends = []
        while not ends:
            tick = loop.tick()
            ends = [tick.end] if tick.end is not None else []
    finally:
        loop.close()
    assert ends == [End("collision", "wall_end")] and ends[0].terminal
    s = run_scenario(sc, sensor=None).summary
    assert s["sim_time_s"] == pytest.approx(tick.state.t_s, abs=1e-9)
    assert s["terminated_reason"] == "collision with wall_end"


def test_the_goal_ends_a_navigated_run_only_once_the_agv_has_stopped():
    sc = load_scenario(SCENARIOS / "paper_corridor.yaml")
    result = run_scenario(sc, sensor="analytic")
    log = result.trajectory
    status, speed = log.values("status"), log.array("speed_mps")
    first_goal = status.index("goal")
    assert result.summary["end_reason"] == "goal_reached"
    assert len(log) > first_goal + 1  # the navigator reached the goal while still moving...
    assert abs(speed[-1]) < 0.005 and np.all(np.abs(speed[first_goal:-1]) >= 0.005)  # ...then


def test_gain_tuning_sets_the_gains_through_the_loop():
    env = GainTuningEnv(segment_s=0.4)
    try:
        env.reset(seed=0)
        _, _, _, _, info = env.step(np.array([3.0, 7.5], np.float32))
        assert env._last.pid.k1 == 3.0 and env._last.pid.k2 == 7.5
        assert info["gains"] == (3.0, 7.5)
    finally:
        env.close()


def test_set_gains_needs_a_navigator():
    loop = Loop(manual_scenario([(0.0, 0.0, 0.0)]), None, np.random.default_rng(0))
    try:
        with pytest.raises(ValueError, match="manual"):
            loop.set_gains(1.0, 2.0)
    finally:
        loop.close()


# --- columnar logs and metrics -------------------------------------------------------------------


def test_column_log_keeps_values_and_writes_the_csv_only_at_the_edge(tmp_path):
    log = ColumnLog(("t", "x", "n", "s"))
    log.append((0.0, 0.1, 3, "a b"))
    log.append((0.04, None, None, ""))
    assert len(log) == 2 and log.values("s") == ["a b", ""]
    x = log.array("x")
    assert x[0] == 0.1 and math.isnan(x[1])
    with pytest.raises(ValueError, match="3 values for 4 columns"):
        log.append((1.0, 2.0, 3))
    log.to_csv(tmp_path / "log.csv")
    assert (tmp_path / "log.csv").read_text() == "t,x,n,s\n0.0,0.1,3,a b\n0.04,,,\n"


def test_metrics_are_none_without_values_and_settle_after_5_s():
    assert rms([]) is None and max_abs(np.zeros(0)) is None
    assert rms([3.0, -4.0]) == pytest.approx(math.sqrt(12.5)) and max_abs([3.0, -4.0]) == 4.0
    times = np.arange(0.0, 8.0, 1.0)
    cross = np.array([0.5, 0.4, 0.3, 0.2, 0.1, 0.02, -0.01, 0.01])
    m = CrossTrack.of(times, cross)
    assert m.max_m == 0.5 and m.max_after_m == 0.02 and m.final_m == 0.01
    assert m.rms_after_m == pytest.approx(math.sqrt((0.02**2 + 0.01**2 + 0.01**2) / 3))
    short = CrossTrack.of(times[:3], cross[:3])
    assert short.rms_after_m is None and short.max_after_m is None


def test_column_log_reads_between_appends_see_every_record():
    log = ColumnLog(("t", "x"))
    log.append((0.0, 1.0))
    assert log.values("x") == [1.0] and log.last("t") == 0.0
    log.append([0.04, None])
    log.append((0.08, 3.0))
    assert log.values("t") == [0.0, 0.04, 0.08] and len(log) == 3
    assert np.isnan(log.array("x")[1]) and log.last("x") == 3.0
    assert list(log.rows()) == [(0.0, 1.0), (0.04, None), (0.08, 3.0)]
    other = ColumnLog(("t", "x"))
    for row in log.rows():
        other.append(row)
    assert other == log
    with pytest.raises(ValueError):
        log.append((1.0,))


def test_fault_windows_answer_as_the_faults_do_at_any_time():
    faults = (
        "[{kind: odometry_bias, onset_s: 1, duration_s: 2, magnitude: 0.1},"
        " {kind: latency_spike, onset_s: 2, duration_s: 1.5, magnitude: 0.3},"
        " {kind: odometry_bias, onset_s: 2.5, duration_s: 1, magnitude: 0.05},"
        " {kind: track_slip, onset_s: 0.04, duration_s: 0.04, magnitude: 0.5}]"
    )
    sc = load_scenario(SCENARIOS / "robustness.yaml", [f"faults={faults}"])
    loop = Loop(sc, None if sc.mode == "manual" else "analytic", np.random.default_rng(0))
    injector = loop.plant.faults
    eps = 1e-9
    # Out of order, on the edges and a hair either side of them.
    times = [3.0, 0.5, 2.5 - eps, 2.5 - 2 * eps, 1.0 - eps, 0.04, 0.08 - eps, 0.0799, 2.0, 9.0]
    times += [1.0, 3.5 - eps, 3.5, 2.7, 0.06, 1.0 - 1.5 * eps]
    for t in times:
        on = [i for i, f in enumerate(sc.faults) if f.onset_s - eps <= t < f.end_s - eps]
        assert injector.active(t) == on, t
        assert injector.labels(t) == " ".join(f"{i}:{sc.faults[i].kind}" for i in on)
        bias = sum(sc.faults[i].strength() for i in on if sc.faults[i].kind == "odometry_bias")
        assert injector.odometry_scale(t) == (1.0 + bias, 1.0)
        delay = sum(sc.faults[i].strength() for i in on if sc.faults[i].kind == "latency_spike")
        assert injector.extra_delay_s(t) == delay
        injector.update(t)
        friction = loop.plant.model.geom_friction[injector._friction_geoms, 0]
        slip = 0.5 if 3 in on else 1.0
        assert friction.tolist() == (injector._friction * slip).tolist()
    loop.close()


# --- the run, resolved once ---------------------------------------------------------------------


@pytest.mark.parametrize(("sensor", "profile"), [("analytic", "fast"), ("rendered", "reference")])
def test_a_run_is_resolved_once_into_a_concrete_plan(sensor, profile):
    from agvsim.run_plan import plan_run

    sc = load_scenario(SCENARIOS / "paper_corridor.yaml", ["duration_s=2"])
    assert sc.timing.profile == "auto" and sc.perception.effective_gauge_m == "auto"
    plan = plan_run(sc, sensor)
    assert plan.profile.name == profile == plan.scenario.timing.profile
    assert isinstance(plan.effective_gauge_m, float)
    assert plan.scenario.perception.effective_gauge_m == plan.effective_gauge_m
    assert plan.physics_step_s == plan.scenario.timing.physics_step_s
    assert plan.n_ticks == 50 and plan.bounds.path_length_m > 0
    # Latency of one frame plus the serial delay.
    t = sc.timing
    assert plan.delivery_delay_s == pytest.approx(
        t.perception_latency_frames * sc.camera_period_s + t.serial_delay_s
    )
    assert plan_run(plan, sensor) is plan
    with pytest.raises(ValueError, match="plan for sensor"):
        plan_run(plan, None)
    # The loop and the on-board computer take it as it is.
    loop = Loop(plan, sensor, np.random.default_rng(0)) if sensor == "analytic" else None
    if loop is not None:
        try:
            assert loop.plan is plan and loop.scenario is plan.scenario
            assert loop.onboard._gauge == plan.effective_gauge_m
            assert loop.n_ticks == plan.n_ticks and loop.bounds == plan.bounds
        finally:
            loop.close()
