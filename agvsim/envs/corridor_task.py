"""``Corridor-v0``'s task over N envs at once: the commands of the actions, observations, rewards.

They follow the tables of :class:`agvsim.envs.corridor.CorridorEnv`.

One implementation for the single env (N = 1, on plain floats) and
:class:`agvsim.envs.vector.CorridorVectorEnv` (NumPy over N), doing the same IEEE operations so
that each env of the batch gets bit for bit what the single env would.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from agvsim.scenario import Scenario, planned_path

# The ends (:data:`agvsim.envs.common.END_REASONS`) that cost the termination term.
CRASHES = ("collision", "left_corridor")
# Corridor-v0's default randomisation: the start within ±5 cm and ±2° of the start station.
RL_RANDOMISATION: dict[str, Any] = {"start_offset_m": 0.05, "start_yaw_deg": 2.0}
# Corridor-v0's reward weights by default (the class docstring's Rewards).
REWARD_WEIGHTS = {
    "progress": 1.0,
    "cross_track": 1.0,
    "heading": 0.2,
    "smoothness": 0.05,
    "termination": 50.0,
}


class CorridorTask:
    """``Corridor-v0``'s task over N envs at once: commands, observations and rewards.

    One implementation for :class:`CorridorEnv` (N = 1) and
    :class:`agvsim.envs.vector.CorridorVectorEnv`, so that each env of the batch gets exactly
    what the single env would.

    Args:
        scenario: the nominal scenario.
        control_speed: whether the action's second index sets the base speed.
        reward_weights: weights replacing the defaults (``REWARD_WEIGHTS``).
    """

    def __init__(
        self, scenario: Scenario, control_speed: bool, reward_weights: dict[str, float] | None
    ) -> None:
        self.control_speed = control_speed
        self.weights = {**REWARD_WEIGHTS, **(reward_weights or {})}
        self.action_space = spaces.Box(-1.0, 1.0, (2 if control_speed else 1,), np.float32)
        high = np.array([math.pi, 50.0, 5.0, 10.0, 1.0], np.float32)
        low = np.array([-math.pi, -50.0, -5.0, -10.0, 0.0], np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._low, self._high = low, high
        c = scenario.control
        self.v_nominal = c.base_speed_mps
        self.limit = c.track_speed_limit_mps
        self.nominal_step = max(self.v_nominal * scenario.timing.control_period_s, 1e-9)
        self.path = planned_path(scenario)

    # --- one env ----------------------------------------------------------------------------

    def action_one(self, action: Any) -> np.ndarray:
        """The action as (A,) float32, clipped to [−1, 1] (a copy)."""
        a = np.asarray(action, np.float32).reshape(self.action_space.shape)
        return np.minimum(np.maximum(a, -1.0), 1.0)

    def command_one(self, action: np.ndarray) -> tuple[float, float]:
        """(left, right) track speeds: left = V − u, right = V + u."""
        a = action.tolist()
        v = self.v_nominal
        if self.control_speed:
            v = v * (0.5 * (a[1] + 1.0))
        u = a[0] * max(self.limit - v, 0.0)
        return v - u, v + u

    def observe_one(
        self, estimate: np.ndarray | None, odometry: tuple[float, float], s_m: float
    ) -> np.ndarray:
        """(5,) float32 observation (:class:`CorridorEnv`'s table) of one env.

        Args:
            estimate: the on-board pose estimate, or None before the first fix.
            odometry: encoder speeds (left, right) over the last period.
            s_m: path distance of the ground truth (used where there is no fix).
        """
        if estimate is None:
            theta = r = fix = 0.0
            s = s_m
        else:
            e = self.path.errors(*estimate.tolist())
            s, r, theta = e.s_m, e.cross_track_m, e.heading_err_rad
            fix = 1.0
        speed = 0.5 * (odometry[0] + odometry[1])
        obs = np.array([theta, r, speed, self.path.turn_ahead(s) / 1.0, fix], np.float32)
        return np.minimum(np.maximum(obs, self._low), self._high)

    def reward_one(
        self,
        progress_m: float,
        cross_track_m: float,
        heading_err_rad: float,
        action: np.ndarray,
        prev_action: np.ndarray,
        crashed: bool,
    ) -> tuple[float, dict[str, float]]:
        """The reward and its terms (they sum to it), from the ground truth.

        Per tick about +1 on the path at the nominal speed, down to 0 at 0.5 m off: staying on
        the path always pays more than ending the episode, which costs the termination term.
        """
        w = self.weights
        change = float(((action - prev_action) ** 2).sum())
        terms = {
            "progress": w["progress"] * progress_m / self.nominal_step,
            "cross_track": -w["cross_track"] * min(abs(cross_track_m) / 0.5, 1.0),
            "heading": -w["heading"] * min(abs(heading_err_rad) / 0.5, 1.0),
            "smoothness": -w["smoothness"] * change,
            "termination": -w["termination"] if crashed else 0.0,
        }
        return float(sum(terms.values())), terms

    # --- N envs (the same operations, over arrays) ---------------------------------------------

    def actions(self, actions: Any, n: int) -> np.ndarray:
        """The actions as (n, A) float32, clipped to [−1, 1] (a copy)."""
        a = np.asarray(actions, np.float32).reshape(n, self.action_space.shape[0])
        return np.minimum(np.maximum(a, -1.0), 1.0)

    def commands(self, actions: np.ndarray) -> list[tuple[float, float]]:
        """:meth:`command_one` of each row of (N, A) actions."""
        c = self.command_array(actions)
        return list(zip(c[:, 0].tolist(), c[:, 1].tolist(), strict=True))

    def command_array(self, actions: np.ndarray) -> np.ndarray:
        """:meth:`command_one` of each row of (N, A) actions: (N, 2) (left, right)."""
        v = np.full(len(actions), self.v_nominal)
        if self.control_speed:
            v = v * (0.5 * (actions[:, 1].astype(np.float64) + 1.0))
        u = actions[:, 0].astype(np.float64) * np.maximum(self.limit - v, 0.0)
        return np.stack([v - u, v + u], axis=1)

    def observe(
        self, estimates: np.ndarray, has_fix: np.ndarray, odometry: np.ndarray, s_m: np.ndarray
    ) -> np.ndarray:
        """:meth:`observe_one` of N envs: (N, 5) float32.

        Args:
            estimates: (N, 3) on-board pose estimates (rows without a fix are ignored).
            has_fix: (N,) bool, whether an estimate has been delivered.
            odometry: (N, 2) encoder speeds (left, right) over the last period.
            s_m: (N,) path distance of the ground truth (used where there is no fix).
        """
        s, r, theta = self.path.errors_many(estimates)
        s = np.where(has_fix, s, s_m)
        r, theta = np.where(has_fix, r, 0.0), np.where(has_fix, theta, 0.0)
        speed = 0.5 * (odometry[:, 0] + odometry[:, 1])
        turn = self.path.turn_ahead_many(s) / 1.0
        obs = np.stack([theta, r, speed, turn, has_fix.astype(np.float64)], axis=1)
        return np.minimum(np.maximum(obs.astype(np.float32), self._low), self._high)

    def rewards(
        self,
        progress_m: np.ndarray,
        cross_track_m: np.ndarray,
        heading_err_rad: np.ndarray,
        actions: np.ndarray,
        prev_actions: np.ndarray,
        crashed: np.ndarray,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """:meth:`reward_one` of N envs: (N,) rewards and (N,) terms."""
        w = self.weights
        change = ((actions - prev_actions) ** 2).sum(axis=1).astype(np.float64)
        terms = {
            "progress": w["progress"] * progress_m / self.nominal_step,
            "cross_track": -w["cross_track"] * np.minimum(np.abs(cross_track_m) / 0.5, 1.0),
            "heading": -w["heading"] * np.minimum(np.abs(heading_err_rad) / 0.5, 1.0),
            "smoothness": -w["smoothness"] * change,
            "termination": np.where(crashed, -w["termination"], 0.0),
        }
        reward = 0.0 + terms["progress"]  # summed in the order sum() adds the terms
        for k in ("cross_track", "heading", "smoothness", "termination"):
            reward = reward + terms[k]
        return reward, terms
