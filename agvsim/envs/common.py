"""What the agvsim envs share.

The scenario they load, each episode's world and generator, the start of an episode, the base
class that owns the loop (:class:`LoopEnv`) and the vector envs' (:class:`BatchEnv`).

Used by :mod:`agvsim.envs.corridor` (``Corridor-v0``), :mod:`agvsim.envs.gain_tuning`
(``GainTuning-v0``) and :mod:`agvsim.envs.vector` (``Corridor-v0`` batched).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from agvsim.constants import SCENARIOS_DIR
from agvsim.loop import Loop, Tick
from agvsim.plant.sensing import with_full_render
from agvsim.scenario import Override, Scenario, load_scenario, scenario_from_mapping

DEFAULT_SCENARIO = SCENARIOS_DIR / "paper_corridor.yaml"
# The env's name for each end of the task the loop decides (``info["terminated_reason"]``).
END_REASONS = {"collision": "collision", "left_corridor": "left_corridor", "goal_reached": "goal"}


def load_env_scenario(
    scenario: str | Path | Scenario | None, overrides: list[str] | None
) -> Scenario:
    """The env's scenario: a :class:`Scenario` as given, else the file's.

    The file (default: the paper corridor) is loaded with its ``--set``-style overrides.
    """
    if isinstance(scenario, Scenario):
        if overrides:
            raise ValueError("give overrides with a scenario file, not with a Scenario object")
        return scenario
    given = [Override(o, f"overrides=[{o!r}]") for o in overrides or []]
    return load_scenario(scenario or DEFAULT_SCENARIO, given)


def with_randomisation(scenario: Scenario, fields: dict[str, Any] | None) -> Scenario:
    """The scenario with ``fields`` replacing those of its randomisation section (validated)."""
    if not fields:
        return scenario
    data = scenario.model_dump(mode="json")
    data["randomisation"].update(fields)
    return scenario_from_mapping(data, "randomisation")


def seed_from(np_random: np.random.Generator) -> np.random.Generator:
    """A new generator for a loop, seeded from the env's own."""
    return np.random.default_rng(int(np_random.integers(0, 2**63 - 1)))


def start_episode(loop: Loop) -> Tick:
    """Holds the AGV still until the first localisation fix is delivered; returns the last tick.

    At most 10 ticks: the perception latency.
    """
    for _ in range(10):
        tick = loop.tick((0.0, 0.0))
        if tick.estimate is not None:
            break
    return tick


def with_masks(info: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """A vector env's ``info``: each key (of nested dicts too) followed by its ``_key`` mask."""
    out = {k: with_masks(v, mask) if isinstance(v, dict) else v for k, v in info.items()}
    out.update({f"_{k}": mask.copy() for k in info})
    return out


class LoopEnv(gym.Env):
    """Shared parts: scenario loading, the loop's lifetime, rendering."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        scenario,
        overrides,
        sensor: str,
        render_mode: str | None,
        randomisation: dict[str, Any] | None = None,
    ) -> None:
        self.scenario = with_randomisation(load_env_scenario(scenario, overrides), randomisation)
        if sensor not in ("analytic", "rendered"):
            raise ValueError("sensor must be 'analytic' or 'rendered'")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}")
        if sensor == "rendered" and render_mode == "rgb_array":
            self.scenario = with_full_render(self.scenario)  # render() shows the whole image
        self.sensor = sensor
        self.render_mode = render_mode
        self.keep_frames = True  # the Ticks' frames (render, image observations): Loop's frames
        self.loop: Loop | None = None
        self._last: Tick | None = None

    def _new_loop(self) -> Loop:
        """A new run; its world (randomisation, faults' draws) comes from np_random.

        The first builds the loop; later ones reset it (:meth:`Loop.reset`: the same run as a
        new loop's, without recompiling the world).
        """
        rng = seed_from(self.np_random)
        if self.loop is None:
            self.loop = Loop(self.scenario, self.sensor, rng, score=False, frames=self.keep_frames)
        else:
            self.loop.reset(rng)
        return self.loop

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the latest fish-eye frame (rendered sensor) or a third-person view."""
        if self.render_mode is None or self.loop is None:
            return None
        frame = self._last.frame if self._last is not None else None
        if frame is not None and frame.image is not None:
            return frame.image.copy()
        return self.loop.third_person_view()

    def close(self) -> None:
        """Frees the renderers."""
        if self.loop is not None:
            self.loop.close()
            self.loop = None


class BatchEnv(VectorEnv):
    """What the vector envs share: N envs' generators, seeded as ``SyncVectorEnv``'s, autoreset.

    Autoreset (``AutoresetMode.NEXT_STEP``): the step after an env terminated or was truncated
    resets it and returns its first observation with reward 0, ``terminated`` and ``truncated``
    False; that env's action is ignored.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": [],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(self, num_envs: int, render_mode: str | None) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, not {num_envs}")
        if render_mode is not None:
            raise ValueError("the vector env does not render: render_mode must be None")
        self.num_envs = num_envs
        self.render_mode = None
        # Each env's generator (as gym.Env.np_random: from the OS until a seed is given).
        self._rngs = [seeding.np_random()[0] for _ in range(num_envs)]
        self._autoreset = np.zeros(num_envs, bool)

    def _spaces(self, action_space: gym.Space, observation_space: gym.Space) -> None:
        """One env's spaces, and the batch's."""
        self.single_action_space = action_space
        self.action_space = batch_space(action_space, self.num_envs)
        self.single_observation_space = observation_space
        self.observation_space = batch_space(observation_space, self.num_envs)

    def _reseed(self, seed: int | list[int | None] | None) -> None:
        """A reset's seeds, as ``SyncVectorEnv``'s: env i gets ``seed + i``, or its own.

        Each env given a seed gets a new generator (as ``gym.Env.np_random``); one without
        keeps its stream.

        Raises:
            ValueError: a list of seeds whose length is not the number of envs.
        """
        super().reset(seed=seed if isinstance(seed, int) else None)
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"{len(seeds)} seeds for {n} envs")
        for i, s in enumerate(seeds):
            if s is not None:
                self._rngs[i] = seeding.np_random(s)[0]
