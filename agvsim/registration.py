"""Gymnasium registration of the agvsim environments (run on ``import agvsim``).

Only the ids are registered here; :mod:`agvsim.envs.corridor` or :mod:`agvsim.envs.gain_tuning`
(and with
them MuJoCo) is imported when an env is made, so that ``import agvsim.perception`` stays free of
MuJoCo.
"""

from __future__ import annotations

import gymnasium as gym

# No max_episode_steps: an episode is truncated where the loop's end rule says the scenario's
# duration is up (agvsim.loop.end_of_run), whatever the scenario. Pass max_episode_steps to
# gym.make for a shorter limit of your own (a TimeLimit around the env).


def register() -> None:
    """Registers ``AgvSim/Corridor-v0`` and ``AgvSim/GainTuning-v0`` (idempotent).

    Each comes with its batched ``vector_entry_point``: :class:`agvsim.envs.vector.
    CorridorVectorEnv` and :class:`agvsim.envs.gain_tuning.GainTuningVectorEnv`.
    """
    if "AgvSim/Corridor-v0" not in gym.registry:
        gym.register(
            id="AgvSim/Corridor-v0",
            entry_point="agvsim.envs.corridor:CorridorEnv",
            vector_entry_point="agvsim.envs.vector:CorridorVectorEnv",
        )
    if "AgvSim/GainTuning-v0" not in gym.registry:
        gym.register(
            id="AgvSim/GainTuning-v0",
            entry_point="agvsim.envs.gain_tuning:GainTuningEnv",
            vector_entry_point="agvsim.envs.gain_tuning:GainTuningVectorEnv",
        )
