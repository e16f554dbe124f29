"""The Gymnasium environments: checker, determinism, rewards, episode ends, vector envs."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import agvsim  # noqa: F401  (registers the ids)

# Warnings check_env may give, each for a reason: GainTuning's actions are gains, not [-1, 1].
ALLOWED_WARNINGS = ("we recommend using a symmetric and normalized space",)


def _check(env) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    unexpected = [
        str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED_WARNINGS)
    ]
    assert unexpected == []


@pytest.mark.parametrize("env_id", ["AgvSim/Corridor-v0", "AgvSim/GainTuning-v0"])
def test_check_env_passes(env_id):
    env = gym.make(env_id)
    try:
        _check(env)
    finally:
        env.close()


def _rollout(env, seed, noise):
    """A simple steering law on the observation plus the given noise, as the actions."""
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info)]
    for n in noise:
        a = np.clip([-1.5 * obs[0] - 3.0 * obs[1] + n[0]], -1, 1).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, info))
        if terminated or truncated:
            break
    return out


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


def test_same_seed_gives_bit_identical_rollouts_over_200_steps():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.2, 0.2, (200, 1))
    a = gym.make("AgvSim/Corridor-v0")
    b = gym.make("AgvSim/Corridor-v0")
    try:
        ra, rb = _rollout(a, 5, actions), _rollout(b, 5, actions)
        assert len(ra) == len(rb) == 201
        for (oa, wa, ia), (ob, wb, ib) in zip(ra, rb, strict=True):
            assert np.array_equal(oa, ob) and wa == wb and _same(ia, ib)
        # another seed: another start and other noise
        other = a.reset(seed=6)[0]
        assert not np.array_equal(other, ra[0][0])
    finally:
        a.close()
        b.close()


def test_observations_do_not_alias_internal_buffers():
    env = gym.make("AgvSim/Corridor-v0")
    try:
        obs, _ = env.reset(seed=1)
        kept = obs.copy()
        obs[:] = 99.0  # scribbling on what we were given ...
        nxt, *_ = env.step(np.zeros(1, np.float32))
        assert not np.shares_memory(obs, nxt)
        assert np.all(np.abs(nxt - kept) < 1.0)  # ... changed nothing inside the env
    finally:
        env.close()


def test_reward_terms_sum_to_the_reward():
    env = gym.make("AgvSim/Corridor-v0")
    try:
        env.reset(seed=2)
        for k in range(40):
            _, reward, _, _, info = env.step(np.array([0.2 * np.sin(k / 5)], np.float32))
            terms = info["reward_terms"]
            assert set(terms) == {"cross_track", "heading", "progress", "smoothness", "termination"}
            assert sum(terms.values()) == pytest.approx(reward, abs=1e-12)
    finally:
        env.close()


def test_steering_into_the_wall_terminates():
    env = gym.make("AgvSim/Corridor-v0")
    try:
        env.reset(seed=3)
        for _ in range(600):
            _, _, terminated, truncated, info = env.step(np.array([1.0], np.float32))
            if terminated or truncated:
                break
        assert terminated and info["terminated_reason"] in ("collision", "left_corridor")
    finally:
        env.close()


@pytest.mark.parametrize("engine", ["single", "batched", "loops"])
def test_the_scenarios_duration_truncates(engine):
    # No TimeLimit at registration: a scenario of 1.2 s ends at the loop's end rule, whatever
    # its length (30 ticks, the warm-up of reset included).
    over = ["duration_s=1.2"]
    if engine == "single":
        env = gym.make("AgvSim/Corridor-v0", overrides=over)
        action = np.zeros(1, np.float32)
    else:
        env = gym.make_vec("AgvSim/Corridor-v0", num_envs=2, overrides=over, engine=engine)
        action = np.zeros((2, 1), np.float32)
    try:
        env.reset(seed=0)
        ends = [tuple(np.atleast_1d(x) for x in env.step(action)[2:4]) for _ in range(40)]
        first = next(k for k, (t, u) in enumerate(ends) if t.any() or u.any())
        assert not ends[first][0].any() and ends[first][1].all()
        # The warm-up holds the AGV until the first fix is delivered: the rest of the 30 ticks.
        assert 20 <= first + 1 <= 30
    finally:
        env.close()


def test_gain_tuning_truncates_at_the_scenarios_duration():
    env = gym.make("AgvSim/GainTuning-v0", overrides=["duration_s=5"], segment_s=2.0)
    try:
        env.reset(seed=0)
        ends = [env.step(np.array([6.0, 12.0], np.float32))[2:5] for _ in range(2)]
        assert [e[:2] for e in ends] == [(False, False), (False, True)]
        assert ends[-1][2]["t_s"] == pytest.approx(5.0)  # the segment stops at the duration
    finally:
        env.close()


def test_time_limit_truncates():
    env = gym.make("AgvSim/Corridor-v0", max_episode_steps=30)
    try:
        env.reset(seed=0)
        ends = [env.step(np.zeros(1, np.float32))[2:4] for _ in range(30)]
        assert ends[-1] == (False, True)  # (terminated, truncated) at the 30th step
        assert not any(t or u for t, u in ends[:-1])
    finally:
        env.close()


def test_gain_tuning_rewards_good_gains():
    def segment_reward(gains):
        env = gym.make("AgvSim/GainTuning-v0")
        try:
            env.reset(seed=0)
            total = 0.0
            for _ in range(4):
                obs, reward, _, _, info = env.step(np.array(gains, np.float32))
                assert sum(info["reward_terms"].values()) == pytest.approx(reward)
                assert reward == pytest.approx(-obs[0])
                total += reward
            return total
        finally:
            env.close()

    assert segment_reward([6.0, 10.0]) > segment_reward([0.5, 30.0])


def test_render_gives_the_fisheye_or_a_third_person_view():
    env = gym.make("AgvSim/Corridor-v0", render_mode="rgb_array")
    try:
        env.reset(seed=0)
        view = env.render()
        assert view.shape == (240, 320, 3) and view.dtype == np.uint8 and view.std() > 5
    finally:
        env.close()
    env = gym.make("AgvSim/Corridor-v0", sensor="rendered", render_mode="rgb_array")
    try:
        env.reset(seed=0)
        env.step(np.zeros(1, np.float32))
        assert env.render().shape == (576, 720, 3)
    finally:
        env.close()


def test_image_observations():
    env = gym.make("AgvSim/Corridor-v0", sensor="rendered", observation="image")
    try:
        obs, _ = env.reset(seed=0)
        assert obs.shape == (72, 90, 3) and obs.dtype == np.uint8
        assert env.observation_space.contains(obs) and obs.max() > 100
    finally:
        env.close()


def test_sync_vector_env_of_analytic_envs():
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("AgvSim/Corridor-v0")] * 2)
    try:
        obs, _ = envs.reset(seed=[0, 1])
        assert obs.shape == (2, 5) and not np.array_equal(obs[0], obs[1])
        for _ in range(20):
            obs, reward, *_ = envs.step(np.zeros((2, 1), np.float32))
        assert reward.shape == (2,)
    finally:
        envs.close()


@pytest.mark.slow
def test_async_vector_env_of_rendered_envs_runs_and_closes():
    def make():
        return gym.make("agvsim:AgvSim/Corridor-v0", sensor="rendered")

    envs = gym.vector.AsyncVectorEnv([make, make], context="spawn")
    try:
        obs, _ = envs.reset(seed=[0, 1])
        for _ in range(50):
            obs, *_ = envs.step(np.zeros((2, 1), np.float32))
        assert obs.shape == (2, 5) and np.all(np.isfinite(obs))
    finally:
        envs.close()
    assert envs.closed


def test_corridor_env_randomises_each_episode_from_its_generator():
    dr = {"light_scale": [0.6, 1.2], "focal_scale": [0.98, 1.02], "start_offset_m": 0.1}
    env = gym.make("AgvSim/Corridor-v0", randomisation=dr)
    try:
        starts = []
        for seed in (3, 3, 4):
            env.reset(seed=seed)
            loop = env.unwrapped.loop
            starts.append((loop.world.agv.start.x_m, loop.draw.light_scale))
        assert starts[0] == starts[1] != starts[2]
    finally:
        env.close()


def test_corridor_env_reports_faults_and_the_safety_stop():
    faults = ["faults=[{kind: dropped_frames, onset_s: 1, duration_s: 30}]"]
    env = gym.make("AgvSim/Corridor-v0", overrides=faults, max_episode_steps=80)
    try:
        env.reset(seed=0)
        for _ in range(70):
            _, _, terminated, _, info = env.step(np.zeros(1, np.float32))
            assert not terminated
        assert info["faults"] == "0:dropped_frames" and info["status"] == "localisation_lost"
    finally:
        env.close()


# --- Loop.reset: a new run without recompiling ------------------------------------------------

FULL_RANDOMISATION = {
    "light_scale": [0.6, 1.2],
    "focal_scale": [0.98, 1.02],
    "center_offset_px": 2.0,
    "beacon_rgb_tolerance": 0.05,
    "camera_noise_std": [0.0, 4.0],
    "start_offset_m": 0.05,
    "start_yaw_deg": 2.0,
}
FAULTS = (
    "faults=[{kind: beacon_missing, beacon_id: 2, onset_s: 0.5, duration_s: 3},"
    " {kind: lighting_dim, onset_s: 1, duration_s: 2},"
    " {kind: beacon_occluded, beacon_id: 4, onset_s: 2, duration_s: 4},"
    " {kind: dropped_frames, onset_s: 3, duration_s: 1}]"
)


def _record(tick) -> tuple:
    """A tick as plain values (arrays as lists), for exact comparison."""
    est = None if tick.estimate is None else tick.estimate.tolist()
    cov = None if tick.covariance is None else tick.covariance.tolist()
    return (
        tick.state,
        tick.errors,
        tick.command,
        est,
        tick.n_beacons,
        tick.odometry,
        tick.ranges.tolist(),
        tick.status,
        tick.fix_age_s,
        tick.faults,
        tick.relocalised,
        tick.pid,
        cov,
        tick.frame_dropped,
        tick.end,
    )


def _run(loop, n):
    # The navigator drives, with an external command every 40th tick.
    return [_record(loop.tick(None if k % 40 else (0.2, 0.25))) for k in range(n)]


def _model_arrays(model) -> dict[str, np.ndarray]:
    return {
        n: getattr(model, n)
        for n in dir(model)
        if not n.startswith("_") and isinstance(getattr(model, n), np.ndarray)
    }


@pytest.mark.parametrize(
    "scenario",
    [
        pytest.param(("paper_corridor.yaml", [], FULL_RANDOMISATION), id="randomised"),
        pytest.param(("obstacle_stop.yaml", [FAULTS], None), id="obstacles-faults"),
    ],
)
def test_loop_reset_runs_as_a_new_loop(scenario):
    from agvsim.envs.common import with_randomisation
    from agvsim.loop import Loop
    from agvsim.scenario import load_scenario
    from tests.conftest import SCENARIOS

    name, overrides, dr = scenario
    sc = with_randomisation(load_scenario(SCENARIOS / name, overrides), dr)
    assert sc.randomisation.active == (dr is not None)
    reused = Loop(sc, "analytic", np.random.default_rng(1))
    try:
        _run(reused, 150)  # a run that moved, changed the model (faults, draw) and ended midway
        for seed in (2, 3):
            reused.reset(np.random.default_rng(seed))
            fresh = Loop(sc, "analytic", np.random.default_rng(seed))
            try:
                # The model rewritten in place equals a freshly compiled one, array for array.
                a, b = _model_arrays(reused.plant.model), _model_arrays(fresh.plant.model)
                assert [k for k in a if not np.array_equal(a[k], b[k], equal_nan=True)] == []
                assert reused.world == fresh.world
                assert _run(reused, 300) == _run(fresh, 300)
            finally:
                fresh.close()
    finally:
        reused.close()


def test_loop_reset_recompiles_only_when_the_geometry_changes():
    from agvsim.loop import Loop

    env = gym.make("AgvSim/Corridor-v0").unwrapped
    sim = Loop(env.scenario, None, np.random.default_rng(0)).plant.sim
    model = sim.model
    assert sim.reset(env.scenario, np.random.default_rng(1)) and sim.model is model
    wider = env.scenario.model_copy(
        update={"corridor": env.scenario.corridor.model_copy(update={"width_m": 2.5})}
    )
    assert not sim.reset(wider, np.random.default_rng(1)) and sim.model is not model


# --- Corridor-v0's task: each of N rows as that row alone ------------------------------------


def test_task_rows_equal_each_row_alone():
    from agvsim.envs.corridor import CorridorTask
    from agvsim.envs.corridor_task import CRASHES, REWARD_WEIGHTS
    from agvsim.records import End
    from agvsim.run_batch import BatchTick

    env = gym.make("AgvSim/Corridor-v0", control_speed=True).unwrapped
    rng = np.random.default_rng(1)
    n = 64
    est = np.column_stack([rng.uniform(0, 20, n), rng.uniform(-1, 1, n), rng.uniform(-3, 3, n)])
    has = rng.random(n) < 0.8
    odo, s_true = rng.uniform(-1, 1, (n, 2)), rng.uniform(0, 20, n)
    cross, head = rng.normal(0, 0.6, n), rng.normal(0, 0.6, n)
    stepped = rng.random(n) < 0.9  # the loop ends only rows that ticked
    kinds = np.where(
        stepped, rng.choice(["collision", "left_corridor", "goal_reached", "duration", ""], n), ""
    )
    ends = {i: End(str(k)) for i, k in enumerate(kinds) if k}
    start_s, prev = s_true - rng.normal(0, 0.05, n), rng.uniform(-1, 1, (n, 2))

    def run(rows: slice):
        task = CorridorTask(env.scenario, True, {"heading": 0.3}, len(s_true[rows]))
        task.s_m[:], task.prev_actions[:] = start_s[rows], task.actions(prev[rows], len(task.s_m))
        actions = task.actions(rng_actions[rows], len(task.s_m))
        tick = BatchTick(
            *(x[rows] for x in (np.zeros(n), s_true, cross, head, est, has, odo, np.zeros(n))),
            ends={i - (rows.start or 0): e for i, e in ends.items() if i in range(n)[rows]},
        )
        reward, terms, *out = task.step(tick, actions, stepped[rows])
        terms = dict(zip(REWARD_WEIGHTS, terms, strict=True))
        obs = task.observe(tick, s_true[rows])
        return (obs, task.commands(actions), task.s_m, task.prev_actions, reward, terms, *out)

    rng_actions = rng.uniform(-1.5, 1.5, (n, 2))
    obs, commands, s_after, prev_after, reward, terms, terminated, truncated, reasons = run(
        slice(None)
    )
    assert obs.dtype == np.float32 and obs.shape == (n, 5) and commands.shape == (n, 2)
    assert (obs[:, 4] == has).all() and (obs[~has, :2] == 0.0).all()
    assert np.array_equal(reward, sum(terms.values())) and (reward[~stepped] == 0.0).all()
    assert (terms["termination"] < 0).sum() == np.isin(kinds, CRASHES).sum()
    assert np.array_equal(s_after, np.where(stepped, s_true, start_s))
    assert (terminated == np.isin(kinds, [*CRASHES, "goal_reached"])).all()
    assert (truncated == (kinds == "duration")).all()
    whole = (obs, commands, s_after, prev_after, reward, terms, terminated, truncated, reasons)
    for k in range(n):
        alone = run(slice(k, k + 1))
        for a, b in zip(alone, whole, strict=True):
            if isinstance(b, dict):
                assert {key: v[0] for key, v in a.items()} == {key: v[k] for key, v in b.items()}
            else:
                assert np.array_equal(a[0], b[k]), k


# --- the batched Corridor-v0 ---------------------------------------------------------------


def test_make_vec_returns_the_batched_corridor():
    from gymnasium.vector import AutoresetMode

    from agvsim.envs.vector import CorridorVectorEnv

    for mode in ("vector_entry_point", None):
        envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=4, vectorization_mode=mode)
        try:
            assert isinstance(envs, CorridorVectorEnv) and envs.num_envs == 4
            assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
            single = gym.make("AgvSim/Corridor-v0")
            assert envs.single_observation_space == single.observation_space
            assert envs.single_action_space == single.action_space
            assert envs.observation_space.shape == (4, 5) and envs.action_space.shape == (4, 1)
            obs, info = envs.reset(seed=0)
            assert envs.observation_space.contains(obs)
            envs.action_space.seed(0)
            obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
            assert envs.observation_space.contains(obs)
            assert reward.shape == terminated.shape == truncated.shape == (4,)
            assert terminated.dtype == truncated.dtype == np.bool_
            assert info["t_s"].shape == (4,) and info["_t_s"].all()
            terms = info["reward_terms"]
            total = sum(terms[k] for k in terms if not k.startswith("_"))
            assert np.allclose(total, reward, atol=1e-12)
        finally:
            envs.close()
        assert envs.closed


def _steer(obs, noise):
    return np.clip(-1.5 * obs[:, :1] - 3.0 * obs[:, 1:2] + noise, -1, 1).astype(np.float32)


def test_vector_env_rows_equal_single_envs_through_autoresets():
    """On the ``loops`` engine, env i of the batch, seeded s + i, is ``Corridor-v0`` reset with
    s + i and stepped with the same actions: the same observations, rewards, ends (collisions,
    time limit) and, after each end, the same next episode (next-step autoreset: reward 0, no
    end flags). The batched engine's rows match in statistics: tests/test_envs_batched.py."""
    n, limit = 3, 70
    kw = {"max_episode_steps": limit, "randomisation": FULL_RANDOMISATION}
    envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=n, engine="loops", **kw)
    singles = [gym.make("AgvSim/Corridor-v0", **kw) for _ in range(n)]
    try:
        obs, _ = envs.reset(seed=20)
        for i, env in enumerate(singles):
            assert np.array_equal(env.reset(seed=20 + i)[0], obs[i])
        rng = np.random.default_rng(3)
        pending = [False] * n
        seen = {"terminated": 0, "truncated": 0, "autoreset": 0}
        for _ in range(150):
            actions = _steer(obs, rng.normal(0.0, 0.2, (n, 1)))
            actions[0] = 1.0  # env 0 into the wall (in about 60 steps), again and again
            obs, reward, terminated, truncated, info = envs.step(actions)
            for i, env in enumerate(singles):
                if pending[i]:
                    expect, r, te, tr = env.reset()[0], 0.0, False, False
                    seen["autoreset"] += 1
                    assert reward[i] == 0.0 and not terminated[i] and not truncated[i]
                else:
                    expect, r, te, tr, single_info = env.step(actions[i])
                    terms = {t: info["reward_terms"][t][i] for t in single_info["reward_terms"]}
                    assert terms == single_info["reward_terms"]
                    assert info["terminated_reason"][i] == single_info["terminated_reason"]
                assert np.array_equal(obs[i], expect)
                assert (reward[i], terminated[i], truncated[i]) == (r, te, tr)
                seen["terminated"] += bool(te)
                seen["truncated"] += bool(tr)
                pending[i] = te or tr
        assert all(v > 0 for v in seen.values()), seen
    finally:
        envs.close()
        for env in singles:
            env.close()


def test_vector_env_is_deterministic_and_does_not_alias_its_buffers():
    envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=2, max_episode_steps=20)
    try:
        runs = []
        for _ in range(2):
            obs, _ = envs.reset(seed=[7, 8])
            first = obs
            out = [obs.copy()]
            for _ in range(30):
                obs, reward, *_ = envs.step(_steer(obs, 0.1))
                out.append((obs.copy(), reward.copy()))
            assert np.array_equal(first, out[0])  # later steps left the first obs alone
            runs.append(out)
        assert all(_same_nested(a, b) for a, b in zip(*runs, strict=True))
        other, _ = envs.reset(seed=[9, 8])
        assert not np.array_equal(other[0], runs[0][0][0])
        assert np.array_equal(other[1], runs[0][0][1])
    finally:
        envs.close()


def _same_nested(a, b) -> bool:
    if isinstance(a, tuple):
        return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    return np.array_equal(a, b)


@pytest.mark.slow
def test_loop_reset_runs_as_a_new_loop_with_the_rendered_camera():
    from agvsim.envs.common import with_randomisation
    from agvsim.loop import Loop
    from agvsim.scenario import load_scenario
    from tests.conftest import SCENARIOS

    sc = with_randomisation(load_scenario(SCENARIOS / "paper_corridor.yaml"), FULL_RANDOMISATION)

    def run(loop):
        ticks = [loop.tick() for _ in range(40)]
        images = [t.frame.image for t in ticks if t.frame is not None]
        return [_record(t) for t in ticks], images

    reused = Loop(sc, "rendered", np.random.default_rng(1))
    fresh = Loop(sc, "rendered", np.random.default_rng(2))
    try:
        run(reused)
        reused.reset(np.random.default_rng(2))
        (ra, ia), (rb, ib) = run(reused), run(fresh)
        assert ra == rb and len(ia) == len(ib) > 5
        assert all(np.array_equal(a, b) for a, b in zip(ia, ib, strict=True))
    finally:
        reused.close()
        fresh.close()
