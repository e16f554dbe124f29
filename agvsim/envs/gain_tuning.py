"""``AgvSim/GainTuning-v0``: gain scheduling and black-box tuning of the incremental PID.

One path segment per step. Registered on ``import agvsim``; importable as
``agvsim.envs.corridor.GainTuningEnv``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from agvsim.envs.common import END_REASONS, LoopEnv
from agvsim.loop import Tick
from agvsim.metrics import max_abs, rms
from agvsim.scenario import Scenario


class GainTuningEnv(LoopEnv):
    """Gain scheduling / black-box tuning: each step runs the closed loop for one path segment.

    The incremental PID navigates as in ``agvsim run``; the action sets its K1 and K2 for the next
    segment (``segment_s`` simulated seconds, default 2 s), and the observation is that segment's
    tracking statistics. An episode is one run of the scenario.

    ## Action space

    | index | meaning | range | unit |
    |---|---|---|---|
    | 0 | K1, weight of the angle error | [0, ``k1_max``] (20) | 1/rad |
    | 1 | K2, weight of the position error | [0, ``k2_max``] (40) | 1/m |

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
    ``segment_s``; ``effort_weight``; ``k1_max``, ``k2_max``; ``randomisation`` (fields replacing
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
    ) -> None:
        super().__init__(scenario, overrides, sensor, render_mode, randomisation)
        if self.scenario.mode == "manual":
            raise ValueError("gain tuning needs mode automatic or semi_automatic")
        self.ticks_per_step = max(1, round(segment_s / self.scenario.timing.control_period_s))
        self.effort_weight = effort_weight
        self.action_space = spaces.Box(
            np.array([0.0, 0.0], np.float32), np.array([k1_max, k2_max], np.float32)
        )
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

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Starts a new run with the scenario's gains for the first segment."""
        super().reset(seed=seed)
        loop = self._new_loop()
        ticks = [loop.tick() for _ in range(self.ticks_per_step)]
        self._last = ticks[-1]
        return self._segment(ticks), {"reward_terms": {}, "t_s": ticks[-1].state.t_s}

    def step(self, action):
        """Runs one segment with gains (K1, K2) = action."""
        assert self.loop is not None, "call reset() first"
        k1, k2 = np.clip(
            np.asarray(action, np.float64), self.action_space.low, self.action_space.high
        )
        self.loop.set_gains(float(k1), float(k2))
        ticks, du = [], []
        terminated, truncated, reason = False, False, None
        u0 = self._last.pid.u
        for _ in range(self.ticks_per_step):
            tick = self.loop.tick()
            ticks.append(tick)
            du.append(abs(tick.pid.u - u0))
            u0 = tick.pid.u
            if tick.end is not None:
                if tick.end.terminal:
                    terminated, reason = True, END_REASONS[tick.end.reason]
                else:
                    truncated = True
                break
        self._last = ticks[-1]
        obs = self._segment(ticks)
        terms = {"tracking": -float(obs[0]), "effort": -self.effort_weight * float(np.mean(du))}
        info = {
            "reward_terms": terms,
            "t_s": ticks[-1].state.t_s,
            "terminated_reason": reason,
            "gains": (float(k1), float(k2)),
        }
        return obs, float(sum(terms.values())), terminated, truncated, info
