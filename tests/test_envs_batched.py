"""The batched engine of ``Corridor-v0``'s vector env: env i of a batch is its single run.

Real parts: MuJoCo worlds, the analytic sensor, the on-board computer. Each env's plant,
generators and on-board computer are the single run's, its sensor, perception, link, dead
reckoning and EKF rows of the batch's (``RunBatch.step``): the batch's rows are compared with
single loops of
the same seeds and commands bit for bit, tick by tick (estimate, status, command, errors,
odometry, ends), in worlds with every fault kind, obstacles, noise and randomisation.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import agvsim  # noqa: F401  (registers the envs)
from agvsim.constants import SCENARIOS_DIR
from agvsim.envs.common import load_env_scenario, start_episode, with_randomisation
from agvsim.loop import Loop
from agvsim.run_batch import RunBatch
from agvsim.run_plan import plan_run
from agvsim.scenario import FAULT_KINDS, RandomisationConfig

# Every fault kind, one after the other, over a 12 s run (robustness.yaml's corridor).
_EVERY_FAULT = (
    "faults=[{kind: beacon_occluded, beacon_id: 5, onset_s: 1, duration_s: 2},"
    " {kind: beacon_missing, beacon_id: 8, onset_s: 2, duration_s: 3},"
    " {kind: dropped_frames, magnitude: 0.5, onset_s: 3, duration_s: 2},"
    " {kind: latency_spike, magnitude: 0.3, onset_s: 4, duration_s: 1},"
    " {kind: track_slip, magnitude: 0.15, onset_s: 5, duration_s: 2},"
    " {kind: camera_noise_burst, magnitude: 25, onset_s: 6, duration_s: 1},"
    " {kind: colour_distractor, beacon_id: 5, magnitude: 0.3, onset_s: 6, duration_s: 2},"
    " {kind: lighting_dim, magnitude: 0.3, onset_s: 7, duration_s: 1},"
    " {kind: estimate_jump, magnitude: 0.3, yaw_deg: 10, onset_s: 8, duration_s: 1},"
    " {kind: lighting_flicker, magnitude: 0.8, onset_s: 9, duration_s: 1},"
    " {kind: odometry_bias, magnitude: 0.2, onset_s: 9, duration_s: 2}]"
)
_NOISY = [
    "perception.analytic.miss_probability=0.1",
    "perception.analytic.false_positives_per_frame=1.0",
    "perception.analytic.pixel_noise_std_px=0.5",
]
_RANDOMISED = {
    "light_scale": [0.6, 1.2],
    "beacon_rgb_tolerance": 0.05,
    "focal_scale": [0.97, 1.03],
    "center_offset_px": 3.0,
    "start_offset_m": 0.1,
    "start_yaw_deg": 3.0,
    "camera_noise_std": [0.0, 4.0],
    "appearance": True,
}


def _steer(estimate: np.ndarray, has: np.ndarray) -> np.ndarray:
    """(N, 2) track speeds from each env's estimate: back onto y = 0, heading 0."""
    u = np.where(has, np.clip(-1.0 * estimate[:, 1] - 1.0 * estimate[:, 2], -0.3, 0.3), 0.0)
    return np.stack([0.5 - u, 0.5 + u], axis=1)


def _same_as_single_runs(scenario, seeds: list[int], ticks: int) -> int:
    """Ticks N envs batched and N single loops alike; asserts bit-identity; returns ends seen."""
    plan = plan_run(scenario, "analytic")
    batch = [Loop(plan, "analytic", np.random.default_rng(s), score=False) for s in seeds]
    single = [Loop(plan, "analytic", np.random.default_rng(s), score=False) for s in seeds]
    n, ends = len(seeds), 0
    first = [start_episode(lp) for lp in single]
    for lp in batch:
        start_episode(lp)
    engine = RunBatch(batch, threads=2)
    try:
        rows = np.ones(n, bool)
        est = np.array([t.estimate if t.estimate is not None else np.zeros(3) for t in first])
        has = np.array([t.estimate is not None for t in first])
        for _ in range(ticks):
            commands = _steer(est, has)
            bt = engine.step(rows, commands)
            for i, lp in enumerate(single):
                if not rows[i]:
                    continue
                tk = lp.tick((float(commands[i, 0]), float(commands[i, 1])))
                assert (tk.estimate is not None) == bool(bt.has_estimate[i])
                if tk.estimate is not None:
                    assert np.array_equal(tk.estimate, bt.estimate[i])
                lost = tk.status == "localisation_lost"
                assert tk.status in ("external", "localisation_lost")
                assert lost == bool(bt.lost[i])
                command = (0.0, 0.0) if lost else tuple(commands[i].tolist())
                assert tk.command == command
                assert tk.odometry == tuple(bt.odometry[i].tolist())
                assert tk.errors.s_m == bt.s_m[i]
                assert tk.errors.cross_track_m == bt.cross_track_m[i]
                assert tk.errors.heading_err_rad == bt.heading_err_rad[i]
                assert tk.end == bt.ends.get(i)
                if tk.end is not None:
                    rows[i] = False
                    ends += 1
            est, has = bt.estimate, bt.has_estimate
            if not rows.any():
                break
    finally:
        engine.close()
        for lp in batch + single:
            lp.close()
    return ends


def test_every_analytic_world_is_batched_and_the_rendered_sensor_is_not():
    envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=2)
    assert envs.unwrapped.engine == "batched"
    envs.close()
    faults = ["faults=[{kind: beacon_missing, beacon_id: 2, onset_s: 0.5, duration_s: 3}]"]
    envs = gym.make_vec(
        "AgvSim/Corridor-v0", num_envs=2, overrides=faults, randomisation=_RANDOMISED
    )
    assert envs.unwrapped.engine == "batched"
    envs.close()
    envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=2, sensor="rendered")
    assert envs.unwrapped.engine == "loops"
    envs.close()
    with pytest.raises(ValueError, match="rendered"):
        gym.make_vec("AgvSim/Corridor-v0", num_envs=2, sensor="rendered", engine="batched")


def test_env_i_of_the_batch_is_its_single_run_in_the_default_corridor():
    base = with_randomisation(load_env_scenario(None, None), {"start_offset_m": 0.05})
    _same_as_single_runs(base, [3, 4, 5], 200)


def test_env_i_of_the_batch_is_its_single_run_with_every_fault_noise_and_randomisation():
    assert set(FAULT_KINDS) == {p.split(",")[0] for p in _EVERY_FAULT.split("kind: ")[1:]}
    assert set(_RANDOMISED) == set(RandomisationConfig.model_fields)  # every field
    scenario = load_env_scenario(
        SCENARIOS_DIR / "robustness.yaml",
        [_EVERY_FAULT, "duration_s=12", *_NOISY],
    )
    scenario = with_randomisation(scenario, _RANDOMISED)
    _same_as_single_runs(scenario, [7, 8], 300)


def test_env_i_of_the_batch_is_its_single_run_among_obstacles_until_it_ends():
    scenario = load_env_scenario(SCENARIOS_DIR / "obstacle_stop.yaml", ["duration_s=8"])
    assert scenario.obstacles
    assert _same_as_single_runs(scenario, [1, 2], 400) == 2


def _rollout(
    engine: str, n: int, steps: int, seed: int = 0, wall: bool = False, **kw
) -> dict[str, np.ndarray]:
    envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=n, engine=engine, **kw)
    try:
        assert envs.unwrapped.engine == engine
        obs, _ = envs.reset(seed=seed)
        out: dict[str, list] = {k: [] for k in ("obs", "cross", "reward", "end", "status")}
        for _ in range(steps):
            actions = np.clip(-1.5 * obs[:, :1] - 3.0 * obs[:, 1:2], -1, 1).astype(np.float32)
            if wall:
                actions[:] = 1.0
            obs, reward, terminated, truncated, info = envs.step(actions)
            out["obs"].append(obs.copy())
            out["cross"].append(info["cross_track_m"].copy())
            out["reward"].append(reward.copy())
            out["end"].append(terminated | truncated)
            out["status"].append(info["status"].astype(str))
        return {k: np.array(v) for k, v in out.items()}
    finally:
        envs.close()


def test_the_batched_vector_env_steps_as_the_loops_engine_autoresets_included():
    """Into the wall and back: both engines give the same steps, ends and next episodes."""
    batched = _rollout("batched", 3, 160, seed=11, wall=True, physics_threads=2)
    loops = _rollout("loops", 3, 160, seed=11, wall=True)
    assert batched["end"].any()
    for k in batched:
        assert np.array_equal(batched[k], loops[k]), k


@pytest.mark.parametrize("threads", [1, 2])
def test_batched_engine_is_deterministic_whatever_the_physics_threads(threads):
    one = _rollout("batched", 4, 40, seed=5, physics_threads=threads)
    loops = _rollout("loops", 4, 40, seed=5)
    for k in one:
        assert np.array_equal(one[k], loops[k]), k


@pytest.mark.parametrize(
    "overrides",
    [
        ["timing.profile=reference", "duration_s=4"],
        ["perception.fusion=none", "duration_s=6"],
    ],
    ids=["reference_profile", "no_fusion"],
)
def test_env_i_of_the_batch_is_its_single_run_in_the_reality_gap(overrides):
    # paper_realistic: the reality gap's every source (survey error, frame-time jitter, the
    # camera's mast, ...), on the other timing profile, and without fusion.
    scenario = load_env_scenario(SCENARIOS_DIR / "paper_realistic.yaml", overrides)
    _same_as_single_runs(scenario, [11, 12], 150)
