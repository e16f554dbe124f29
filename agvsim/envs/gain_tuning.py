"""``AgvSim/GainTuning-v0``: gain scheduling and black-box tuning of the incremental PID.

One path segment per step. Registered on ``import agvsim``; importable as
``agvsim.envs.corridor.GainTuningEnv``. ``gym.make_vec(..., vectorization_mode=
"vector_entry_point")`` gives :class:`GainTuningVectorEnv`, N of them as one batch of single runs.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from agvsim.envs.common import END_REASONS, BatchEnv, LoopEnv, seed_from, with_masks
from agvsim.loop import Loop, Tick
from agvsim.metrics import max_abs, rms
from agvsim.run_batch import RunBatch
from agvsim.scenario import TUNABLE, Scenario


def _tuned(law: str | None) -> list[tuple[str, float, float]] | None:
    """The tunable parameters of ``law`` (None: the PID's K1 and K2, as before ``law=``)."""
    if law is None or law == "incremental_pid":
        return None
    if law not in TUNABLE:
        raise ValueError(f"law must be one of {', '.join(TUNABLE)}, not {law!r}")
    return TUNABLE[law]


class GainTuningEnv(LoopEnv):
    """Gain scheduling / black-box tuning: each step runs the closed loop for one path segment.

    The incremental PID navigates as in ``agvsim run``; the action sets its K1 and K2 for the next
    segment (``segment_s`` simulated seconds, default 2 s), and the observation is that segment's
    tracking statistics. An episode is one run of the scenario. With ``law=`` another built-in
    steering law navigates (docs/controllers.md), and the action sets its two tunable parameters.

    ## Action space

    | index | meaning | range | unit |
    |---|---|---|---|
    | 0 | K1, weight of the angle error | [0, ``k1_max``] (20) | 1/rad |
    | 1 | K2, weight of the position error | [0, ``k2_max``] (40) | 1/m |

    With ``law=`` (``control.law_params``; the ranges of ``agvsim.scenario.TUNABLE``):

    | law | index 0 | index 1 |
    |---|---|---|
    | ``pure_pursuit`` | ``lookahead_m`` [0.2, 3] m | ``lookahead_gain_s`` [0, 3] s |
    | ``stanley`` | ``k_per_s`` [0.1, 10] 1/s | ``wheelbase_m`` [0.2, 3] m |
    | ``lqr`` | ``q_cross`` [0.5, 500] 1/m² | ``q_heading`` [0, 50] 1/rad² |

    ## Observation space (float32, ground truth of the segment)

    | index | meaning | unit |
    |---|---|---|
    | 0 | cross-track RMS over the segment | m |
    | 1 | largest |cross-track error| over the segment | m |
    | 2 | heading-error RMS over the segment | rad |
    | 3 | cross-track error at the segment's end | m |
    | 4 | heading error at the segment's end | rad |
    | 5 | mean speed over the segment | m/s |

    ## Rewards

    ``info["reward_terms"]``: ``tracking`` = −(cross-track RMS of the segment) and ``effort`` =
    −``effort_weight`` · mean |Δu| (the PID's steering changes, m/s per tick); their sum is the
    reward.

    ## Episode end

    ``terminated`` on a collision, on leaving the corridor, or once the AGV has stopped at the
    goal; ``truncated`` in the segment in which the scenario's duration is up (that segment
    ends there). Both are the loop's end rule (:attr:`agvsim.loop.Tick.end`, as in ``agvsim
    run``); ``max_episode_steps`` given to ``gym.make`` adds a shorter ``TimeLimit``.

    ## Arguments

    ``scenario``, ``overrides``, ``sensor``, ``render_mode`` as for ``Corridor-v0``;
    ``segment_s``; ``effort_weight``; ``k1_max``, ``k2_max``; ``law`` (``incremental_pid``,
    ``pure_pursuit``, ``stanley`` or ``lqr``; None: the scenario's ``control.law``, a built-in
    one); ``randomisation`` (fields replacing
    the scenario's ``randomisation`` section; default: the scenario's own), drawn per episode from
    the env's generator.

    ## Version history

    * v0: first version (the episode ends at the goal once the AGV has stopped there; before
      the loop decided the end, it ended at the tick the navigator reached it).
    """

    def __init__(
        self,
        scenario: str | Path | Scenario | None = None,
        overrides: list[str] | None = None,
        *,
        sensor: str = "analytic",
        segment_s: float = 2.0,
        effort_weight: float = 0.0,
        k1_max: float = 20.0,
        k2_max: float = 40.0,
        render_mode: str | None = None,
        randomisation: dict[str, Any] | None = None,
        law: str | None = None,
    ) -> None:
        _tuned(law)  # an unknown law is refused before the scenario loads
        if law is not None and isinstance(scenario, Scenario):
            control = scenario.control.model_copy(update={"law": law, "law_params": {}})
            scenario = scenario.model_copy(update={"control": control})
        elif law is not None:
            overrides = [*(overrides or []), f"control.law={law}"]
        super().__init__(scenario, overrides, sensor, render_mode, randomisation)
        if law is None and self.scenario.control.law != "incremental_pid":
            law = self.scenario.control.law  # the scenario's law: its parameters are the action
            if law not in TUNABLE:
                raise ValueError(f"gain tuning acts on a built-in law's parameters, not {law!r}")
        self.law = law
        self.keep_frames = render_mode is not None  # the segments read the errors and the PID
        self._tuned = tuned = _tuned(law)
        if self.scenario.mode == "manual":
            raise ValueError("gain tuning needs mode automatic or semi_automatic")
        self.ticks_per_step = max(1, round(segment_s / self.scenario.timing.control_period_s))
        self.effort_weight = effort_weight
        low, high = [0.0, 0.0], [k1_max, k2_max]
        if tuned is not None:
            low, high = [t[1] for t in tuned], [t[2] for t in tuned]
        self.action_space = spaces.Box(np.array(low, np.float32), np.array(high, np.float32))
        self.observation_space = spaces.Box(
            np.array([0, 0, 0, -50, -math.pi, -5], np.float32),
            np.array([50, 50, math.pi, 50, math.pi, 5], np.float32),
        )

    def _segment(self, ticks: list[Tick]) -> np.ndarray:
        r = np.array([t.errors.cross_track_m for t in ticks])
        h = np.array([t.errors.heading_err_rad for t in ticks])
        v = np.array([t.state.speed_mps for t in ticks])
        obs = np.array([rms(r), max_abs(r), rms(h), r[-1], h[-1], np.mean(v)], np.float32)
        return np.clip(obs, self.observation_space.low, self.observation_space.high)

    def _act(self, loop: Loop, action: Any) -> np.ndarray:
        """Sets the loop's gains (the PID's) or its law's two parameters: the action, clipped."""
        space = self.action_space
        values = np.clip(np.asarray(action, np.float64), space.low, space.high)
        if self._tuned is None:
            loop.set_gains(float(values[0]), float(values[1]))
        else:
            named = zip(self._tuned, values.tolist(), strict=True)
            loop.set_law_params({name: v for (name, _, _), v in named})
        return values

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Starts a new run with the scenario's gains for the first segment."""
        super().reset(seed=seed)
        loop = self._new_loop()
        ticks = [loop.tick() for _ in range(self.ticks_per_step)]
        self._last = ticks[-1]
        return self._segment(ticks), {"reward_terms": {}, "t_s": ticks[-1].state.t_s}

    def step(self, action):
        """Runs one segment with gains (K1, K2) = action (or the law's two parameters)."""
        assert self.loop is not None, "call reset() first"
        k1, k2 = self._act(self.loop, action).tolist()
        u0 = self._last.pid.u
        ticks = []
        for _ in range(self.ticks_per_step):
            ticks.append(self.loop.tick())
            if ticks[-1].end is not None:
                break
        self._last = ticks[-1]
        obs, terms, terminated, truncated, reason = self._outcome(ticks, u0)
        info = {
            "reward_terms": terms,
            "t_s": ticks[-1].state.t_s,
            "terminated_reason": reason,
            "gains": (k1, k2),
        }
        return obs, float(sum(terms.values())), terminated, truncated, info

    def _outcome(
        self, ticks: list[Tick], u0: float
    ) -> tuple[np.ndarray, dict[str, float], bool, bool, str | None]:
        """A stepped segment's observation, reward terms, terminated, truncated and end reason.

        ``u0``: the PID's u before the segment (its first change counts in the effort).
        """
        du = []
        for tick in ticks:
            du.append(abs(tick.pid.u - u0))
            u0 = tick.pid.u
        obs = self._segment(ticks)
        terms = {"tracking": -float(obs[0]), "effort": -self.effort_weight * float(np.mean(du))}
        end = ticks[-1].end
        terminated = end is not None and end.terminal
        reason = END_REASONS[end.reason] if terminated else None
        return obs, terms, terminated, end is not None and not terminated, reason


class GainTuningVectorEnv(BatchEnv):
    """N ``GainTuning-v0`` envs stepped together: a batch of single runs (Gymnasium 1.x).

    ``gym.make_vec("AgvSim/GainTuning-v0", num_envs=N, vectorization_mode="vector_entry_point")``
    (the id's ``vector_entry_point``). The N runs are one :class:`agvsim.run_batch.RunBatch`: each
    segment's ticks run in lockstep, every env's tick in two halves around one physics step of
    all of them, so env i is, bit for bit, ``gym.make("AgvSim/GainTuning-v0")`` reset with seed
    ``s + i`` (a list of seeds gives each its own, as ``SyncVectorEnv`` does) and stepped with the
    same actions, autoresets included (each env draws its next episode from its own generator).
    Spaces, actions, observations, rewards and episode ends are :class:`GainTuningEnv`'s,
    batched: observations (N, 6) float32, actions (N, 2), rewards (N,) float64.

    Autoreset: :class:`~agvsim.envs.common.BatchEnv`'s (next step).

    ``info`` holds ``t_s`` (every env), and for the envs stepped (not reset) ``reward_terms``
    (``tracking`` and ``effort``, each (N,)), ``terminated_reason`` (None or the reason) and
    ``gains`` ((N, 2), the K1 and K2 applied), each key with its ``_key`` mask.

    Args:
        num_envs: N.
        scenario, overrides, sensor, segment_s, effort_weight, k1_max, k2_max, randomisation: as
            for :class:`GainTuningEnv` (no rendering).
        law: as for :class:`GainTuningEnv`.
        render_mode: None only.
        physics_threads: threads stepping the physics (None: one per core this process may use).
    """

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | Path | Scenario | None = None,
        overrides: list[str] | None = None,
        *,
        sensor: str = "analytic",
        segment_s: float = 2.0,
        effort_weight: float = 0.0,
        k1_max: float = 20.0,
        k2_max: float = 40.0,
        render_mode: str | None = None,
        randomisation: dict[str, Any] | None = None,
        physics_threads: int | None = None,
        law: str | None = None,
    ) -> None:
        super().__init__(num_envs, render_mode)
        # One env's parts (its scenario, spaces, segment and observation), never reset itself.
        self.env = GainTuningEnv(
            scenario,
            overrides,
            sensor=sensor,
            segment_s=segment_s,
            effort_weight=effort_weight,
            k1_max=k1_max,
            k2_max=k2_max,
            randomisation=randomisation,
            law=law,
        )
        self.physics_threads = physics_threads
        self._spaces(self.env.action_space, self.env.observation_space)
        self._batch: RunBatch | None = None
        self._last: list[Tick | None] = [None] * num_envs

    @property
    def loops(self) -> list[Loop]:
        """The N runs (after the first reset)."""
        return [] if self._batch is None else self._batch.loops

    def _new_runs(self, rows: list[int]) -> None:
        """Starts the next episode of each row, as ``GainTuningEnv.reset`` does (its loop)."""
        env = self.env
        if self._batch is None:
            loops = [
                Loop(env.scenario, env.sensor, seed_from(self._rngs[i]), score=False, frames=False)
                for i in range(self.num_envs)
            ]
            self._batch = RunBatch(loops, self.physics_threads)
            return
        for i in rows:
            self._batch.reset(i, seed_from(self._rngs[i]))

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts a new episode in every env (seeds as ``SyncVectorEnv``: ``seed + i``)."""
        self._reseed(seed)
        n = self.num_envs
        rows = list(range(n))
        self._new_runs(rows)
        segments = self._segments(rows, [])
        self._autoreset[:] = False
        obs = np.stack([self.env._segment(segments[i]) for i in rows])
        t_s = np.array([segments[i][-1].state.t_s for i in rows])
        return obs, {"t_s": t_s, "_t_s": np.ones(n, bool)}

    def _segments(self, starting: list[int], stepping: list[int]) -> dict[int, list[Tick]]:
        """One segment of ticks of each row, in lockstep.

        ``starting``: rows whose episode has just begun (their first segment, whatever the
        end rule says, as ``GainTuningEnv.reset``); ``stepping``: rows that stop at their run's
        end (``GainTuningEnv.step``).
        """
        assert self._batch is not None
        ticks: dict[int, list[Tick]] = {i: [] for i in [*starting, *stepping]}
        ends_early = set(stepping)
        active = sorted(ticks)
        for _ in range(self.env.ticks_per_step):
            if not active:
                break
            done, errors = self._batch.tick(active)
            if errors:
                raise next(iter(errors.values()))
            for i in active:
                ticks[i].append(done[i])
            active = [i for i in active if not (i in ends_early and done[i].end is not None)]
        for i, seg in ticks.items():
            self._last[i] = seg[-1]
        return ticks

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Runs one segment of each env with gains (K1, K2) = its action.

        The envs that ended at the previous step are autoreset instead.
        """
        assert self._batch is not None, "call reset() first"
        n, env = self.num_envs, self.env
        actions = np.asarray(actions).reshape(n, 2)
        mask = ~self._autoreset
        resetting, stepping = np.flatnonzero(~mask).tolist(), np.flatnonzero(mask).tolist()
        gains = np.zeros((n, 2))  # the actions applied, clipped (0 where reset)
        u0: dict[int, float] = {}
        for i in stepping:
            gains[i] = env._act(self._batch.loops[i], actions[i])
            last = self._last[i]
            assert last is not None and last.pid is not None
            u0[i] = last.pid.u
        self._new_runs(resetting)
        segments = self._segments(resetting, stepping)
        obs = np.zeros((n, *env.observation_space.shape), np.float32)
        for i in resetting:
            obs[i] = env._segment(segments[i])
        reward = np.zeros(n)
        terminated, truncated = np.zeros(n, bool), np.zeros(n, bool)
        tracking, effort = np.zeros(n), np.zeros(n)
        reasons = np.full(n, None, dtype=object)
        for i in stepping:
            obs[i], terms, terminated[i], truncated[i], reasons[i] = env._outcome(
                segments[i], u0[i]
            )
            tracking[i], effort[i] = terms["tracking"], terms["effort"]
            reward[i] = float(sum(terms.values()))
        self._autoreset = terminated | truncated
        stepped = {
            "reward_terms": {"tracking": tracking, "effort": effort},
            "terminated_reason": reasons,
            "gains": gains,
        }
        info = {
            "t_s": np.array([segments[i][-1].state.t_s for i in range(n)]),
            "_t_s": np.ones(n, bool),
            **with_masks(stepped, mask),
        }
        return obs, reward, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        """Frees the runs' renderers and the physics threads."""
        if self._batch is not None:
            self._batch.close()
            for loop in self._batch.loops:
                loop.close()
            self._batch = None
