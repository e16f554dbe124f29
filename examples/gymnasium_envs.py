"""The Gymnasium environments: the state env, the image env, gain tuning, two vector envs.

Run it as a script: ``python examples/gymnasium_envs.py``. The vector env's workers are spawned
processes, which re-import this file: the ``if __name__ == "__main__":`` guard keeps them from
running it again.
"""

import gymnasium as gym

import agvsim  # noqa: F401  (registers the ids)


def main() -> None:
    env = gym.make("AgvSim/Corridor-v0")  # analytic sensor, state observations
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    done = terminated or truncated
    terms = " + ".join(f"{k} {v:.3f}" for k, v in info["reward_terms"].items())
    print(f"Corridor-v0 state: {obs.shape}, reward {reward:.3f} = {terms}, done {done}")
    env.close()

    env = gym.make(
        "AgvSim/Corridor-v0",
        sensor="rendered",
        observation="image",
        render_mode="rgb_array",
        overrides=["control.base_speed_mps=0.4"],
    )
    obs, info = env.reset(seed=0)
    print("Corridor-v0 image:", obs.shape, "render:", env.render().shape)
    env.close()

    tune = gym.make("AgvSim/GainTuning-v0", segment_s=2.0)  # actions: (K1, K2) per 2 s segment
    tune.reset(seed=0)
    _, reward, *_ = tune.step(tune.action_space.sample())
    print(f"GainTuning-v0 reward: {reward:.4f}")
    tune.close()

    vec = gym.vector.AsyncVectorEnv(
        [lambda: gym.make("agvsim:AgvSim/Corridor-v0")] * 2, context="spawn"
    )
    obs, info = vec.reset(seed=0)
    obs, reward, *_ = vec.step(vec.action_space.sample())
    print("AsyncVectorEnv:", obs.shape, reward.shape)
    vec.close()

    # One process, next-step autoreset; engine="batched" (the default where it applies: the
    # analytic sensor in a world without faults or obstacles) or engine="loops" (any world).
    batch = gym.make_vec("AgvSim/Corridor-v0", num_envs=32)
    obs, info = batch.reset(seed=0)
    obs, reward, *_ = batch.step(batch.action_space.sample())
    print("make_vec:", obs.shape, reward.shape)
    batch.close()

    # GainTuning-v0's vector_entry_point: N single runs as one batch (GainTuningVectorEnv).
    tunes = gym.make_vec("AgvSim/GainTuning-v0", num_envs=2, segment_s=2.0)
    print("make_vec GainTuning-v0:", type(tunes).__name__)
    tunes.close()


if __name__ == "__main__":
    main()
