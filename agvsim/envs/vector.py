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
from typing import Any, ClassVar

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from agvsim.envs.common import (
    END_REASONS,
    load_env_scenario,
    reseed,
    seed_from,
    start_episode,
    with_randomisation,
)
from agvsim.envs.corridor_task import CRASHES, RL_RANDOMISATION, CorridorTask
from agvsim.loop import Loop, Tick
from agvsim.plant.batch import default_threads
from agvsim.run_batch import RunBatch
from agvsim.run_plan import RunPlan, plan_run
from agvsim.scenario import Scenario

__all__ = ["CorridorVectorEnv"]


class CorridorVectorEnv(VectorEnv):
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

    Autoreset (``AutoresetMode.NEXT_STEP``): the step after an env terminated or was truncated
    resets it and returns its first observation with reward 0, ``terminated`` and ``truncated``
    False; that env's action is ignored.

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

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": [],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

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
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, not {num_envs}")
        if sensor not in ("analytic", "rendered"):
            raise ValueError("sensor must be 'analytic' or 'rendered'")
        if render_mode is not None:
            raise ValueError("the vector env does not render: render_mode must be None")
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
        self.task = CorridorTask(self.scenario, control_speed, reward_weights)
        self.num_envs = num_envs
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.render_mode = None
        self.single_action_space = self.task.action_space
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.single_observation_space = self.task.observation_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        n, a = num_envs, self.single_action_space.shape[0]
        self.loops: list[Loop] = []
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._s = np.zeros(n)
        self._prev = np.zeros((n, a), np.float32)
        self._steps = np.zeros(n, np.int64)
        self._autoreset = np.zeros(n, bool)
        # Gathered from the ticks (rewritten in place each step).
        self._est = np.zeros((n, 3))
        self._has = np.zeros(n, bool)
        self._odo = np.zeros((n, 2))

    # --- one env's episode start --------------------------------------------------------------

    def _start(self, i: int) -> Tick:
        """Starts env i's next episode from its generator, as ``CorridorEnv.reset`` does."""
        rng = self._rngs[i]
        if rng is None:  # as gym.Env.np_random: seeded from the OS when first needed
            rng = self._rngs[i] = seeding.np_random()[0]
        loop_rng = seed_from(rng)
        if i < len(self.loops):
            self.loops[i].reset(loop_rng)
        else:
            if self._plan is None:  # the run resolved once for every env
                self._plan = plan_run(self.scenario, self.sensor)
            self.loops.append(Loop(self._plan, self.sensor, loop_rng, score=False))
        tick = start_episode(self.loops[i])
        self._s[i] = tick.errors.s_m
        self._prev[i] = 0.0
        self._steps[i] = 0
        return tick

    # --- the API --------------------------------------------------------------------------------

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts a new episode in every env (seeds as ``SyncVectorEnv``: ``seed + i``)."""
        super().reset(seed=seed if isinstance(seed, int) else None)
        n = self.num_envs
        reseed(self._rngs, seed)
        ticks = [self._start(i) for i in range(n)]
        if self.engine == "batched":
            if self._ticks is None:
                self._ticks = RunBatch(self.loops, self.physics_threads)
            for i in range(n):
                self._ticks.load(i)
        self._autoreset[:] = False
        obs = self._observe(ticks)
        zeros = np.zeros(n)
        terms = {k: zeros.copy() for k in self.task.weights}
        return obs, self._info(ticks, terms, [None] * n)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Applies each env's action for one control period.

        The envs that ended at the previous step are autoreset instead.
        """
        assert self.loops, "call reset() first"
        if self._ticks is not None:
            return self._step_batched(actions)
        task, n = self.task, self.num_envs
        actions = task.actions(actions, n)
        commands = task.commands(actions)
        resetting = self._autoreset
        stepped = ~resetting
        s_prev = self._s.copy()
        ticks, terminal, reasons = [], np.zeros(n, bool), [None] * n
        timed_out = np.zeros(n, bool)
        for i, (loop, command) in enumerate(zip(self.loops, commands, strict=True)):
            if resetting[i]:
                ticks.append(self._start(i))
                continue
            tick = loop.tick(command)
            ticks.append(tick)
            end = tick.end
            if end is not None and end.terminal:
                terminal[i] = True
                reasons[i] = END_REASONS[end.reason]
            elif end is not None:
                timed_out[i] = True
        s_now = np.array([t.errors.s_m for t in ticks])
        cross = np.array([t.errors.cross_track_m for t in ticks])
        heading = np.array([t.errors.heading_err_rad for t in ticks])
        crashed = np.array([r in CRASHES for r in reasons])
        prev = np.where(stepped[:, None], self._prev, 0.0).astype(np.float32)
        reward, terms = task.rewards(s_now - s_prev, cross, heading, actions, prev, crashed)
        self._s[:] = s_now
        obs = self._observe(ticks)
        reward = np.where(stepped, reward, 0.0)
        for k, v in terms.items():
            terms[k] = np.where(stepped, v, 0.0)
        self._prev[stepped] = actions[stepped]
        self._steps += stepped
        terminated = terminal & stepped
        truncated = stepped & ~terminated & (timed_out | self._limit_reached())
        self._autoreset = terminated | truncated
        return obs, reward, terminated, truncated, self._info(ticks, terms, reasons)

    def _step_batched(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """:meth:`step` on the batched engine (the same rules, over N)."""
        ticks, task, n = self._ticks, self.task, self.num_envs
        assert ticks is not None
        actions = task.actions(actions, n)
        resetting = self._autoreset
        stepped = ~resetting
        bt = ticks.step(stepped, task.command_array(actions))
        terminal, crashed = np.zeros(n, bool), np.zeros(n, bool)
        timed_out = np.zeros(n, bool)
        reasons = np.full(n, None, dtype=object)
        for i, end in bt.ends.items():
            if end.terminal:
                terminal[i] = True
                reasons[i] = END_REASONS[end.reason]
                crashed[i] = reasons[i] in CRASHES
            else:
                timed_out[i] = True
        prev = np.where(stepped[:, None], self._prev, 0.0).astype(np.float32)
        reward, terms = task.rewards(
            bt.s_m - self._s, bt.cross_track_m, bt.heading_err_rad, actions, prev, crashed
        )
        self._s[:] = np.where(stepped, bt.s_m, self._s)
        obs = task.observe(bt.estimate, bt.has_estimate, bt.odometry, bt.s_m)
        reward = np.where(stepped, reward, 0.0)
        for k, v in terms.items():
            terms[k] = np.where(stepped, v, 0.0)
        self._prev[stepped] = actions[stepped]
        self._steps += stepped
        self._has[:] = bt.has_estimate
        t_s, cross = bt.t_s.copy(), bt.cross_track_m.copy()
        heading = bt.heading_err_rad.copy()
        status = np.where(bt.lost, "localisation_lost", "external").astype(object)
        for i in np.flatnonzero(resetting).tolist():
            tick = self._start(i)
            ticks.load(i)
            obs[i] = task.observe_one(tick.estimate, tick.odometry, float(self._s[i]))
            self._has[i] = tick.estimate is not None
            t_s[i], cross[i] = tick.state.t_s, tick.errors.cross_track_m
            heading[i], status[i] = tick.errors.heading_err_rad, tick.status
        terminated = terminal
        truncated = stepped & ~terminated & (timed_out | self._limit_reached())
        self._autoreset = terminated | truncated
        info = self._info_arrays(t_s, cross, heading, status, reasons, terms)
        return obs, reward, terminated, truncated, info

    def _limit_reached(self) -> np.ndarray:
        """(N,) bool: the envs at ``max_episode_steps`` (none when it is None)."""
        if self.max_episode_steps is None:
            return np.zeros(self.num_envs, bool)
        return self._steps >= self.max_episode_steps

    def reset_env(self, i: int) -> np.ndarray:
        """Starts env i's next episode now, not at the next step; returns its first observation.

        For adapters to libraries that reset in the same step, as stable-baselines3's ``VecEnv``.
        The observation is (5,) float32.
        """
        tick = self._start(i)
        if self._ticks is not None:
            self._ticks.load(i)
        self._autoreset[i] = False
        return self.task.observe_one(tick.estimate, tick.odometry, float(self._s[i]))

    def _observe(self, ticks: list[Tick]) -> np.ndarray:
        est, has, odo = self._est, self._has, self._odo
        for i, tick in enumerate(ticks):
            has[i] = tick.estimate is not None
            if has[i]:
                est[i] = tick.estimate
            odo[i] = tick.odometry
        return self.task.observe(est, has, odo, self._s)

    def _info(self, ticks: list[Tick], terms: dict[str, np.ndarray], reasons: list) -> dict:
        return self._info_arrays(
            np.array([t.state.t_s for t in ticks]),
            np.array([t.errors.cross_track_m for t in ticks]),
            np.array([t.errors.heading_err_rad for t in ticks]),
            np.array([t.status for t in ticks], dtype=object),
            np.array(reasons, dtype=object),
            terms,
        )

    def _info_arrays(
        self,
        t_s: np.ndarray,
        cross: np.ndarray,
        heading: np.ndarray,
        status: np.ndarray,
        reasons: np.ndarray,
        terms: dict[str, np.ndarray],
    ) -> dict:
        n = self.num_envs
        info: dict[str, Any] = {
            "t_s": t_s,
            "cross_track_m": cross,
            "heading_err_rad": heading,
            "has_fix": self._has.copy(),
            "status": status,
            "terminated_reason": reasons,
        }
        nested = dict(terms)
        for k in terms:
            nested[f"_{k}"] = np.ones(n, bool)
        info["reward_terms"] = nested
        for k in list(info):
            info[f"_{k}"] = np.ones(n, bool)
        return info

    def close_extras(self, **kwargs: Any) -> None:
        """Frees the loops' renderers and the batched engine's threads."""
        if self._ticks is not None:
            self._ticks.close()
            self._ticks = None
        for loop in self.loops:
            loop.close()
        self.loops = []
