"""``GainTuning-v0`` through ``gym.make_vec``: env i of the batch is the single env seeded s + i."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import agvsim  # noqa: F401  (registers the ids)
from agvsim.envs.gain_tuning import GainTuningVectorEnv

# Short episodes (autoresets within a few steps), noisy sensor and a randomised world per
# episode: each env's own streams show.
KWARGS = {
    "overrides": [
        "duration_s=3",
        "perception.analytic.miss_probability=0.1",
        "perception.analytic.false_positives_per_frame=0.5",
    ],
    "segment_s": 0.8,
    "effort_weight": 0.5,
    "randomisation": {"start_offset_m": 0.1, "start_yaw_deg": 3.0, "light_scale": [0.8, 1.2]},
}


def _single_rollout(seed: int, actions: np.ndarray) -> list[tuple]:
    """The single env's rollout, with the vector env's next-step autoreset."""
    env = gym.make("AgvSim/GainTuning-v0", **KWARGS)
    try:
        obs, info = env.reset(seed=seed)
        out = [(obs, 0.0, False, False, info["t_s"])]
        ended = False
        for action in actions:
            if ended:
                obs, info = env.reset()
                out.append((obs, 0.0, False, False, info["t_s"]))
                ended = False
                continue
            obs, reward, term, trunc, info = env.step(action)
            out.append((obs, reward, term, trunc, info["t_s"]))
            ended = term or trunc
        return out
    finally:
        env.close()


@pytest.mark.parametrize("threads", [1, 2])
def test_env_i_of_the_vector_env_is_the_single_env_seeded_s_plus_i(threads: int) -> None:
    n, seed, steps = 3, 11, 9
    actions = np.random.default_rng(0).uniform([0, 0], [20, 40], (steps, n, 2))
    vec = gym.make_vec(
        "AgvSim/GainTuning-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        physics_threads=threads,
        **KWARGS,
    )
    try:
        assert isinstance(vec.unwrapped, GainTuningVectorEnv)
        obs, info = vec.reset(seed=seed)
        rollout = [(obs, np.zeros(n), np.zeros(n, bool), np.zeros(n, bool), info["t_s"])]
        for a in actions:
            obs, reward, term, trunc, info = vec.step(a)
            assert set(info["reward_terms"]) >= {"tracking", "effort", "_tracking"}
            rollout.append((obs, reward, term, trunc, info["t_s"]))
    finally:
        vec.close()
    ends = 0
    for i in range(n):
        single = _single_rollout(seed + i, actions[:, i])
        for k, (s_obs, s_reward, s_term, s_trunc, s_t) in enumerate(single):
            v_obs, v_reward, v_term, v_trunc, v_t = rollout[k]
            assert v_obs.dtype == np.float32 and v_obs[i].tobytes() == s_obs.tobytes(), (i, k)
            assert v_reward[i] == s_reward and v_t[i] == s_t, (i, k)
            assert (bool(v_term[i]), bool(v_trunc[i])) == (s_term, s_trunc), (i, k)
            ends += s_term or s_trunc
    assert ends >= n  # every env ended an episode and was autoreset


def test_a_list_of_seeds_and_bad_arguments() -> None:
    vec = GainTuningVectorEnv(2, **KWARGS)
    try:
        with pytest.raises(ValueError, match="2 envs"):
            vec.reset(seed=[1, 2, 3])
        obs, _ = vec.reset(seed=[4, 4])
        assert obs[0].tobytes() == obs[1].tobytes()  # the same seed, the same run
    finally:
        vec.close()
    with pytest.raises(ValueError):
        GainTuningVectorEnv(0)
