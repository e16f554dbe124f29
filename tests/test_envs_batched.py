"""The batched engine of ``Corridor-v0``'s vector env against the per-env loops.

Real parts: MuJoCo worlds, the analytic sensor, the on-board computer (batched and scalar). The
batched engine draws its sensor noise from one stream for the batch, so its rows are compared
with the loops' rows in statistics (and tick for tick until the first noise draw tells them
apart); the kernels themselves are compared row for row in tests/test_perception_batched.py.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import agvsim  # noqa: F401  (registers the envs)
from agvsim.envs.batched import batchable
from agvsim.envs.common import load_env_scenario, with_randomisation


def _steer(obs: np.ndarray) -> np.ndarray:
    return np.clip(-1.5 * obs[:, :1] - 3.0 * obs[:, 1:2], -1, 1).astype(np.float32)


def _rollout(engine: str, n: int, steps: int, seed: int = 0, **kw) -> dict[str, np.ndarray]:
    envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=n, engine=engine, **kw)
    try:
        assert envs.unwrapped.engine == engine
        obs, _ = envs.reset(seed=seed)
        out: dict[str, list] = {k: [] for k in ("obs", "cross", "heading", "reward", "end")}
        for _ in range(steps):
            obs, reward, terminated, truncated, info = envs.step(_steer(obs))
            out["obs"].append(obs.copy())
            out["cross"].append(info["cross_track_m"].copy())
            out["heading"].append(info["heading_err_rad"].copy())
            out["reward"].append(reward.copy())
            out["end"].append(terminated | truncated)
        return {k: np.array(v) for k, v in out.items()}
    finally:
        envs.close()


@pytest.fixture(scope="module")
def runs() -> dict[str, dict[str, np.ndarray]]:
    return {e: _rollout(e, 12, 250) for e in ("batched", "loops")}


def test_the_default_corridor_is_batched_and_other_worlds_say_why_not():
    envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=2)
    assert envs.unwrapped.engine == "batched"
    envs.close()
    base = load_env_scenario(None, None)
    assert batchable(base, "analytic") is None
    assert "rendered" in batchable(base, "rendered")
    lights = with_randomisation(base, {"light_scale": [0.6, 1.2]})
    assert "randomisation.light_scale" in batchable(lights, "analytic")
    faulty = load_env_scenario(
        None, ["faults=[{kind: beacon_missing, beacon_id: 2, onset_s: 0.5, duration_s: 3}]"]
    )
    assert "faults" in batchable(faulty, "analytic")
    with pytest.raises(ValueError, match="faults"):
        gym.make_vec(
            "AgvSim/Corridor-v0",
            num_envs=2,
            engine="batched",
            overrides=[
                "faults=[{kind: beacon_missing, beacon_id: 2, onset_s: 0.5, duration_s: 3}]"
            ],
        )
    auto = gym.make_vec("AgvSim/Corridor-v0", num_envs=2, randomisation={"light_scale": [0.6, 1]})
    assert auto.unwrapped.engine == "loops"
    auto.close()


@pytest.mark.slow  # 32 seeds on both engines
def test_batched_rows_start_as_the_loops_and_match_them_in_statistics(runs):
    batched, loops = runs["batched"], runs["loops"]
    # The same start (each env's own generator draws it), the same physics: the first ticks
    # agree until the sensor's noise (a different stream) moves the estimates apart.
    assert np.allclose(batched["cross"][:3], loops["cross"][:3], atol=1e-9)
    # Each env's run: cross-track and heading of the ground truth (the policy closes the loop
    # on the estimate), the localisation error (estimate against truth), the reward.
    for key, tol in (("cross", 0.006), ("heading", 0.01)):
        b = np.sqrt((batched[key][40:] ** 2).mean(axis=0))
        lp = np.sqrt((loops[key][40:] ** 2).mean(axis=0))
        assert np.abs(b - lp).max() < tol, (key, b, lp)
    for run in (batched, loops):
        loc = run["obs"][40:, :, 1] - run["cross"][40:]
        assert np.sqrt((loc**2).mean()) < 0.003  # m: the analytic fix, 0.25 px noise
        assert abs(loc.mean()) < 0.001  # no bias
    b_loc = batched["obs"][40:, :, 1] - batched["cross"][40:]
    l_loc = loops["obs"][40:, :, 1] - loops["cross"][40:]
    ratio = np.sqrt((b_loc**2).mean()) / np.sqrt((l_loc**2).mean())
    assert 0.8 < ratio < 1.25, ratio
    rel = abs(batched["reward"].sum() - loops["reward"].sum()) / abs(loops["reward"].sum())
    assert rel < 0.02


def test_batched_engine_is_deterministic_whatever_the_physics_threads():
    one = _rollout("batched", 4, 60, seed=5, physics_threads=1)
    two = _rollout("batched", 4, 60, seed=5, physics_threads=2)
    again = _rollout("batched", 4, 60, seed=5, physics_threads=2)
    for k in one:
        assert np.array_equal(one[k], two[k]) and np.array_equal(two[k], again[k]), k


def test_batched_engine_ends_and_autoresets_as_the_loops():
    """Into the wall: both engines crash each env at the same tick (the physics is the same and
    the noise too small to move a crash), then autoreset to the same next episode."""
    out = {}
    for engine in ("batched", "loops"):
        envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=3, engine=engine)
        try:
            obs, _ = envs.reset(seed=11)
            rows = []
            for _ in range(120):
                actions = np.ones((3, 1), np.float32)
                obs, reward, terminated, _, info = envs.step(actions)
                rows.append(
                    (terminated.copy(), reward.copy(), obs.copy(), info["terminated_reason"])
                )
            out[engine] = rows
        finally:
            envs.close()
    b_term = np.array([r[0] for r in out["batched"]])
    l_term = np.array([r[0] for r in out["loops"]])
    assert b_term.any() and np.array_equal(b_term, l_term)
    for (_, br, bo, breason), (_, lr, lo, lreason) in zip(
        out["batched"], out["loops"], strict=True
    ):
        assert list(breason) == list(lreason)
        restart = br == 0.0
        assert np.array_equal(restart, lr == 0.0)
        # The step after an end: the next episode's first observation, from the env's generator.
        assert np.array_equal(bo[restart], lo[restart])
        assert np.allclose(br, lr, atol=0.05)


def test_batched_engine_finds_a_wrong_estimate_out_and_relocalises():
    """An estimate 0.5 m off (as a kidnap would leave it): no frame confirms it, so after
    ``relocalise_after_frames`` frames with a full group in view the env stops trusting it and
    the group search (the scalar one) relocalises it; the other env is left alone."""
    envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=2)
    try:
        envs.reset(seed=3)
        ticks = envs.unwrapped._ticks
        onboard = ticks.onboard
        onboard.filter.x[0, 0] += 0.5
        before = onboard.relocalisations
        still = np.zeros((2, 1), np.float32)
        for _ in range(onboard.relocalise_after + 3):
            envs.step(still)
        assert onboard.relocalisations == before + 1
        assert onboard.trusted.all()
        pose, _ = onboard.filter.estimate()
        truth, _ = ticks.plants.poses()
        assert np.abs(pose[:, :2] - truth[:, :2]).max() < 0.01
    finally:
        envs.close()
