"""``AgvSim/Corridor-v0`` batched: N corridors in one process, the task computed over N at once.

``gym.make_vec("AgvSim/Corridor-v0", num_envs=N)`` (or ``vectorization_mode="vector_entry_point"``)
returns a :class:`CorridorVectorEnv`, the id's ``vector_entry_point``. It holds N
:class:`agvsim.loop.Loop` s (one MuJoCo model and data each); the commands, observations,
rewards, terminations, truncations and autoresets are worked out over the N envs at once in
NumPy (:class:`agvsim.envs.corridor_task.CorridorTask`, the same operations as the single env's).

Two engines tick the N envs:

- ``batched`` (the default with the analytic sensor, in any world):
  :meth:`agvsim.run_batch.RunBatch.step`, the batch engine of every tool: the physics on
  ``mujoco.batch``'s native threads, the analytic sensors' frames, perception, each env's link,
  dead reckoning and EKF as rows of compiled calls, each env drawing from its own generators.
- ``loops``: each loop's own tick, one after the other (any world, any sensor: the rendered
  sensor's frames are rendered one by one).

On either engine each env of the batch gets bit for bit what a ``Corridor-v0`` seeded alike gets
for the same actions.

A reset rewrites each loop in place (:meth:`agvsim.loop.Loop.reset`), without recompiling.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from agvsim.envs.common import (
    BatchEnv,
    load_env_scenario,
    seed_from,
    start_episode,
    with_masks,
    with_randomisation,
)
from agvsim.envs.corridor_task import REWARD_WEIGHTS, RL_RANDOMISATION, CorridorTask, tick_rows
from agvsim.loop import Loop, Tick
from agvsim.plant.batch import default_threads
from agvsim.run_batch import BatchTick, RunBatch
from agvsim.run_plan import RunPlan, plan_run
from agvsim.scenario import Scenario

__all__ = ["CorridorVectorEnv"]


class CorridorVectorEnv(BatchEnv):
    """N ``Corridor-v0`` envs stepped together (Gymnasium 1.x, next-step autoreset).

    Spaces, actions, observations, rewards and episode ends are those of
    :class:`agvsim.envs.corridor.CorridorEnv` (its docstring has the tables), batched: observations
    (N, 5) float32, actions (N, A) float32, rewards (N,) float64. An env is truncated where the
    loop's end rule says its scenario's duration is up, or after ``max_episode_steps`` steps
    when that is given (no ``TimeLimit`` around a vector env).

    Seeds: ``reset(seed=s)`` seeds env i with ``s + i`` (a list gives each its own), as
    ``SyncVectorEnv`` does; env i then runs as ``gym.make("AgvSim/Corridor-v0")`` reset with
    that seed and stepped with the same actions, autoresets included (each env draws its next
    episode from its own generator).

    Autoreset: :class:`~agvsim.envs.common.BatchEnv`'s (next step).

    ``info`` holds, per env, ``t_s``, ``cross_track_m``, ``heading_err_rad``, ``has_fix``,
    ``status``, ``terminated_reason`` (None or the reason) and ``reward_terms`` (each term an
    (N,) array), each key with its ``_key`` mask (all True).

    Args:
        num_envs: N.
        scenario, overrides, sensor, control_speed, reward_weights, randomisation: as for
            :class:`~agvsim.envs.corridor.CorridorEnv` (state observations only; no rendering).
        max_episode_steps: steps after which an episode is truncated as well (None: only at
            the scenario's duration).
        render_mode: None only.
        engine: ``auto`` (``batched`` where the world allows it, else ``loops``), ``batched``
            or ``loops`` (module docstring).
        physics_threads: threads stepping the batched engine's physics (None: one per core
            this process may use).
    """

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | Path | Scenario | None = None,
        overrides: list[str] | None = None,
        *,
        sensor: str = "analytic",
        control_speed: bool = False,
        reward_weights: dict[str, float] | None = None,
        randomisation: dict[str, Any] | None = RL_RANDOMISATION,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        engine: str = "auto",
        physics_threads: int | None = None,
    ) -> None:
        super().__init__(num_envs, render_mode)
        if sensor not in ("analytic", "rendered"):
            raise ValueError("sensor must be 'analytic' or 'rendered'")
        if engine not in ("auto", "batched", "loops"):
            raise ValueError("engine must be 'auto', 'batched' or 'loops'")
        self.scenario = with_randomisation(load_env_scenario(scenario, overrides), randomisation)
        self.sensor = sensor
        if engine == "batched" and sensor != "analytic":
            raise ValueError(
                "the batched engine cannot run this env: the rendered sensor's frames are"
                " rendered one by one (engine='loops')"
            )
        self.engine = "loops" if engine == "loops" or sensor != "analytic" else "batched"
        self.physics_threads = default_threads() if physics_threads is None else physics_threads
        self._ticks: RunBatch | None = None
        self._plan: RunPlan | None = None
        self.task = CorridorTask(self.scenario, control_speed, reward_weights, num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self._spaces(self.task.action_space, self.task.observation_space)
        self.loops: list[Loop] = []
        self._steps = np.zeros(num_envs, np.int64)

    # --- one env's episode start --------------------------------------------------------------

    def _start(self, i: int) -> Tick:
        """Starts env i's next episode from its generator, as ``CorridorEnv.reset`` does."""
        loop_rng = seed_from(self._rngs[i])
        if i < len(self.loops):
            self.loops[i].reset(loop_rng)
        else:
            if self._plan is None:  # the run resolved once for every env
                self._plan = plan_run(self.scenario, self.sensor)
            self.loops.append(Loop(self._plan, self.sensor, loop_rng, score=False))
        tick = start_episode(self.loops[i])
        if self._ticks is not None:  # the batch takes it back
            self._ticks.load(i)
        self.task.start(i, tick)
        self._steps[i] = 0
        return tick

    # --- the API --------------------------------------------------------------------------------

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts a new episode in every env (seeds as ``SyncVectorEnv``: ``seed + i``)."""
        self._reseed(seed)
        n = self.num_envs
        rows = tick_rows({i: self._start(i) for i in range(n)}, n)
        if self.engine == "batched" and self._ticks is None:
            self._ticks = RunBatch(self.loops, self.physics_threads)
        self._autoreset[:] = False
        obs = self.task.observe(rows, self.task.s_m)
        terms = {k: np.zeros(n) for k in self.task.weights}
        return obs, self._info(rows, terms, np.full(n, None, dtype=object))

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Applies each env's action for one control period.

        The envs that ended at the previous step are autoreset instead.
        """
        assert self.loops, "call reset() first"
        task, n = self.task, self.num_envs
        actions = task.actions(actions, n)
        resetting = self._autoreset
        stepped = ~resetting
        commands = task.commands(actions)
        if self._ticks is not None:
            rows = self._ticks.step(stepped, commands)
        else:  # each loop's own tick
            loops = self.loops
            ticked = np.flatnonzero(stepped).tolist()
            rows = tick_rows({i: loops[i].tick(tuple(commands[i].tolist())) for i in ticked}, n)
        reward, terms, terminated, timed_out, reasons = task.step(rows, actions, stepped)
        self._steps += stepped
        restarted = np.flatnonzero(resetting).tolist()  # their first tick in place of the row
        if restarted:
            tick_rows({i: self._start(i) for i in restarted}, n, into=rows)
        obs = task.observe(rows, task.s_m)
        limit = self.max_episode_steps  # None: the scenario's duration alone
        timed_out |= limit is not None and self._steps >= limit
        truncated = stepped & ~terminated & timed_out
        self._autoreset = terminated | truncated
        terms = dict(zip(REWARD_WEIGHTS, terms, strict=True))
        return obs, reward, terminated, truncated, self._info(rows, terms, reasons)

    def reset_env(self, i: int) -> np.ndarray:
        """Starts env i's next episode now, not at the next step; returns its first observation.

        For adapters to libraries that reset in the same step, as stable-baselines3's ``VecEnv``.
        The observation is (5,) float32.
        """
        row = tick_rows({0: self._start(i)}, 1)
        self._autoreset[i] = False
        return self.task.observe(row, self.task.s_m[i : i + 1])[0]

    def _info(self, rows: BatchTick, terms: dict[str, np.ndarray], reasons: np.ndarray) -> dict:
        info = {
            "t_s": rows.t_s,
            "cross_track_m": rows.cross_track_m,
            "heading_err_rad": rows.heading_err_rad,
            "has_fix": rows.has_estimate,
            "status": np.where(rows.lost, "localisation_lost", "external").astype(object),
            "terminated_reason": reasons,
            "reward_terms": terms,
        }
        return with_masks(info, np.ones(self.num_envs, bool))

    def close_extras(self, **kwargs: Any) -> None:
        """Frees the loops' renderers and the batched engine's threads."""
        if self._ticks is not None:
            self._ticks.close()
            self._ticks = None
        for loop in self.loops:
            loop.close()
        self.loops = []
