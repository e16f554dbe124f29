"""The physics batch: env i of a batch is the single run of its seed and commands, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from agvsim.plant.batch import PlantBatch
from agvsim.plant.plant import Plant
from agvsim.plant.sensing import candidates_of, truth_of
from agvsim.records import Capture, Measurement
from agvsim.scenario.loading import load_scenario
from agvsim.timing import resolve_profile

from .conftest import manual_scenario

N = 3


def _plants(scenario, seed: int) -> list[Plant]:
    plants = []
    for i in range(N):
        sim_rng, fault_rng, world_rng, gap_rng = np.random.default_rng([seed, i]).spawn(4)
        gap = gap_rng if scenario.reality.active else None
        plants.append(Plant(scenario, sim_rng, fault_rng, world_rng, gap))
    return plants


def _commands(rng: np.random.Generator, ticks: int) -> np.ndarray:
    """Straight runs, gentle arcs and spot turns (the fine step), held a few ticks each."""
    kinds = np.array([[0.6, 0.6], [0.55, 0.65], [0.3, -0.3], [0.7, 0.2], [0.0, 0.0]])
    held = kinds[rng.integers(0, len(kinds), (ticks // 5 + 1, N))].repeat(5, axis=0)[:ticks]
    return held + rng.normal(0.0, 0.02, held.shape)


def _observe(plant: Plant) -> tuple:
    s = plant.truth()
    d = plant.sim.data
    return (
        s,
        plant.ranges().tolist(),
        plant.blocking_contact(),
        d.cam_xpos.tolist(),
        d.cam_xmat.tolist(),
        d.qvel.tolist(),
        d.geom_xpos.tolist(),
    )


_OVERRIDES = {
    "faults": [
        "faults=[{kind: beacon_missing, onset_s: 0.4, duration_s: 0.8, beacon_id: 1},"
        " {kind: track_slip, onset_s: 0.6, duration_s: 1.0, magnitude: 0.3},"
        " {kind: odometry_bias, onset_s: 0.2, duration_s: 2.0, magnitude: 0.2},"
        " {kind: colour_distractor, onset_s: 1.0, duration_s: 1.0, beacon_id: 3}]"
    ],
    "people": ["appearance.people=[{path_m: [[1.5, 1], [1.5, -1]], start_s: 0.3, speed_mps: 1.0}]"],
    "randomised": [
        "randomisation.start_offset_m=0.1",
        "randomisation.start_yaw_deg=5",
        "randomisation.light_scale=[0.7, 1.3]",
        "randomisation.focal_scale=[0.98, 1.02]",
    ],
}


def _scenario(name: str):
    if name in _OVERRIDES:
        sc = load_scenario("scenarios/paper_corridor.yaml", _OVERRIDES[name])
        return resolve_profile(sc, "analytic")
    if name == "reference":
        return manual_scenario([(0.0, 0.6, 0.6)], duration_s=10.0, timing={"profile": "reference"})
    return resolve_profile(load_scenario(f"scenarios/{name}.yaml"), "analytic")


@pytest.mark.parametrize(
    "name",
    [
        "paper_corridor",
        "obstacle_stop",
        "robustness",
        "paper_realistic",
        "reference",
        "faults",
        "people",
        "randomised",
    ],
)
def test_each_env_of_a_batch_is_its_single_run(name):
    scenario = _scenario(name)
    ticks = 60
    commands = _commands(np.random.default_rng(7), ticks)
    period = scenario.timing.control_period_s
    single, batched = _plants(scenario, 3), _plants(scenario, 3)
    batch = PlantBatch(batched, threads=2)
    rows = np.arange(N)
    try:
        for k in range(ticks):
            t = k * period
            for a, b in zip(single, batched, strict=True):
                assert a.begin_tick(t) == b.begin_tick(t)
            expected = np.array([p.step(t, tuple(commands[k, i])) for i, p in enumerate(single)])
            got = batch.step(rows, np.full(N, t), commands[k])
            assert np.array_equal(got, expected), k
            truth = batch.physics.truth(rows, batch.physics.free_qpos())
            origin, rotation = batch.physics.camera_poses()
            for i, (a, b) in enumerate(zip(single, batched, strict=True)):
                s = a.truth()
                assert truth[i].tolist() == [s.t_s, s.x_m, s.y_m, s.yaw_rad, s.speed_mps]
                cam = batch.physics._cam
                assert origin[i].tolist() == a.sim.data.cam_xpos[cam].tolist()
                assert rotation[i].tolist() == a.sim.data.cam_xmat[cam].tolist()
                if k % 7 == 0:  # the whole MjData fetched (it goes back at the next tick)
                    assert _observe(a) == _observe(b), (k, i)
                else:
                    assert a.truth() == b.truth()
                    assert a.ranges().tolist() == b.ranges().tolist()
    finally:
        batch.close()
    for a, b in zip(single, batched, strict=True):
        assert _observe(a) == _observe(b)


def test_an_env_ticked_alone_between_batch_ticks_stays_its_single_run():
    # A vector env (RunBatch.step) starts each episode on its loop: the plant steps itself,
    # then the batch.
    scenario = _scenario("paper_corridor")
    commands = _commands(np.random.default_rng(1), 30)
    single, batched = _plants(scenario, 5), _plants(scenario, 5)
    batch = PlantBatch(batched, threads=1)
    try:
        for k in range(30):
            t = k * 0.04
            expected = np.array([p.step(t, tuple(commands[k, i])) for i, p in enumerate(single)])
            if k % 4 == 1:
                got = np.array([p.step(t, tuple(commands[k, i])) for i, p in enumerate(batched)])
            else:
                got = batch.step(np.arange(N), np.full(N, t), commands[k]).copy()
            assert np.array_equal(got, expected), k
    finally:
        batch.close()
    for a, b in zip(single, batched, strict=True):
        assert _observe(a) == _observe(b)


def test_an_env_reset_between_batch_ticks_is_the_single_runs_reset():
    # A reset rewrites the model in place (the drawn start pose, mj_setConst, the faults anew):
    # the batch steps the rewritten model (it reads each env's model live).
    scenario = _scenario("randomised")
    commands = _commands(np.random.default_rng(2), 40)
    single, batched = _plants(scenario, 9), _plants(scenario, 9)
    batch = PlantBatch(batched, threads=2)
    rows = np.arange(N)
    try:
        for k in range(40):
            t = (k % 20) * scenario.timing.control_period_s
            if k == 20:
                for i, (a, b) in enumerate(zip(single, batched, strict=True)):
                    for plant in (a, b):
                        rngs = np.random.default_rng([99, i]).spawn(3)
                        assert plant.reset(scenario, *rngs)  # rewritten, not recompiled
            expected = np.array([p.step(t, tuple(commands[k, i])) for i, p in enumerate(single)])
            got = batch.step(rows, np.full(N, t), commands[k])
            assert np.array_equal(got, expected), k
    finally:
        batch.close()
    for a, b in zip(single, batched, strict=True):
        assert _observe(a) == _observe(b)


def _frame(capture) -> tuple | None:
    """A capture as plain values (its detections, their pixels, its ground truth)."""
    if capture is None:
        return None
    m = capture.measurement
    found = [(c.colour, c.uv.tolist(), c.area_px, c.expected_area_px) for c in m.detections]
    return m.t_s, found, capture.truth_uv


@pytest.mark.parametrize(
    "name", ["paper_corridor", "obstacle_stop", "paper_realistic", "faults", "people", "randomised"]
)
def test_a_batch_envs_analytic_sensor_sees_its_single_run_from_the_batchs_camera_pose(name):
    # PlantBatch.capture: the sensors as rows of one compiled call, the pose from
    # PhysicsBatch.camera_poses, the world from the MjData as last fetched, the state fetched
    # only for an occlusion ray.
    scenario = _scenario(name)
    ticks = 60
    commands = _commands(np.random.default_rng(7), ticks)
    period = scenario.timing.control_period_s
    single, batched = _plants(scenario, 3), _plants(scenario, 3)
    for i, (a, b) in enumerate(zip(single, batched, strict=True)):
        a.mount_sensor("analytic", np.random.default_rng([9, i]))
        b.mount_sensor("analytic", np.random.default_rng([9, i]))
    batch = PlantBatch(batched, threads=2)
    rows = np.arange(N)
    frames = 0
    try:
        for k in range(ticks):
            t = k * period
            for a, b in zip(single, batched, strict=True):
                assert a.begin_tick(t) == b.begin_tick(t)
            xpos, xmat = batch.physics.camera_poses()
            now = [b.sim.time_s for b in batched]  # the exposure: the simulated time now
            due, stamps, got, dropped = batch.capture(list(range(N)), [t] * N, now, xmat, xpos)
            for i, a in enumerate(single):
                expected, lost = a.capture(t, a.sim.time_s)
                assert (i in dropped) == lost, (k, i)
                seen = None
                if i in due:
                    m = due.index(i)
                    measurement = Measurement(stamps[m], detections=candidates_of(got, m))
                    seen = Capture(measurement, truth_of(got, m))
                assert _frame(seen) == _frame(expected), (k, i)
                frames += expected is not None
            for i, p in enumerate(single):
                p.step(t, tuple(commands[k, i]))
            batch.step(rows, np.full(N, t), commands[k])
    finally:
        batch.close()
    assert frames > ticks  # frames were seen, in every env
