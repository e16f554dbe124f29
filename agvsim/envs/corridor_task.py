"""``Corridor-v0``'s task over N envs at once: the commands of the actions, observations, rewards.

They follow the tables of :class:`agvsim.envs.corridor.CorridorEnv`.

One implementation for the single env (N = 1) and
:class:`agvsim.envs.vector.CorridorVectorEnv` (N envs): compiled kernels over the rows (numba,
``cache=True``, never ``fastmath``), whose rows never depend on each other or on N, so that each
env of the batch gets bit for bit what the single env would.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

import numpy as np
from gymnasium import spaces
from numba import njit

from agvsim.control.path import pose_errors, turn_ahead_at
from agvsim.envs.common import END_REASONS
from agvsim.loop import Tick
from agvsim.run_batch import BatchTick
from agvsim.scenario import Scenario, planned_path

# The ends (:data:`agvsim.envs.common.END_REASONS`) that cost the termination term.
CRASHES = ("collision", "left_corridor")
# Corridor-v0's default randomisation: the start within ±5 cm and ±2° of the start station.
RL_RANDOMISATION: dict[str, Any] = {"start_offset_m": 0.05, "start_yaw_deg": 2.0}
# Corridor-v0's reward weights by default (the class docstring's Rewards), in the terms' order.
REWARD_WEIGHTS = {
    "progress": 1.0,
    "cross_track": 1.0,
    "heading": 0.2,
    "smoothness": 0.05,
    "termination": 50.0,
}
# The observations' bounds (CorridorEnv's table), read by _observations as constants.
_HIGH = np.array([math.pi, 50.0, 5.0, 10.0, 1.0], np.float32)
_LOW = np.array([-math.pi, -50.0, -5.0, -10.0, 0.0], np.float32)
# A BatchTick's per-row fields (all but its ends), and the estimate of a row without one.
_ROW_FIELDS = [f.name for f in fields(BatchTick) if f.name != "ends"]
_NO_POSE = (0.0, 0.0, 0.0)


class CorridorTask:
    """``Corridor-v0``'s task over N envs at once: commands, observations and rewards.

    One implementation for :class:`CorridorEnv` (N = 1) and
    :class:`agvsim.envs.vector.CorridorVectorEnv`, so that each env of the batch gets exactly
    what the single env would.

    Args:
        scenario: the nominal scenario.
        control_speed: whether the action's second index sets the base speed.
        reward_weights: weights replacing the defaults (``REWARD_WEIGHTS``).
        n: the rows (envs) whose episodes it follows (:meth:`start`, :meth:`step`).
    """

    def __init__(
        self,
        scenario: Scenario,
        control_speed: bool,
        reward_weights: dict[str, float] | None,
        n: int = 1,
    ) -> None:
        self.control_speed = control_speed
        self.weights = {**REWARD_WEIGHTS, **(reward_weights or {})}
        self._weights = np.array([self.weights[k] for k in REWARD_WEIGHTS])
        self.action_space = spaces.Box(-1.0, 1.0, (2 if control_speed else 1,), np.float32)
        self.observation_space = spaces.Box(_LOW, _HIGH, dtype=np.float32)
        c = scenario.control
        self.v_nominal = c.base_speed_mps
        self.limit = c.track_speed_limit_mps
        self.nominal_step = max(self.v_nominal * scenario.timing.control_period_s, 1e-9)
        self.path = planned_path(scenario)
        # Each row's episode so far: the ground truth's path distance, the last action.
        self.s_m = np.zeros(n)
        self.prev_actions = np.zeros((n, *self.action_space.shape), np.float32)

    def start(self, i: int, tick: Tick) -> None:
        """Row i's episode starts at ``tick`` (:func:`agvsim.envs.common.start_episode`'s)."""
        self.s_m[i] = tick.errors.s_m
        self.prev_actions[i] = 0.0

    def step(
        self, rows: BatchTick, actions: np.ndarray, stepped: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The rewards and ends of the rows that ticked (``stepped``) with ``actions``.

        The rewards' terms (they sum to them) come from the ground truth: per tick about +1 on
        the path at the nominal speed, down to 0 at 0.5 m off, so that staying on the path
        always pays more than ending the episode, which costs the termination term. The loop
        decides the end (``rows.ends``): the task's terminates, the scenario's duration
        truncates. The rows not stepped get reward 0 and no end, and keep their episode so far.

        Returns:
            (reward, terms, terminated, truncated, reasons), each (N,) but the terms, (5, N) in
            the order of ``REWARD_WEIGHTS``;
            reasons: :data:`agvsim.envs.common.END_REASONS`' names, None where not terminated.
        """
        n = len(stepped)
        terminated, truncated, crashed = np.zeros((3, n), bool)
        reasons = np.full(n, None, dtype=object)
        for i, end in rows.ends.items():
            if end.terminal:
                terminated[i], reasons[i] = True, END_REASONS[end.reason]
                crashed[i] = reasons[i] in CRASHES
            else:
                truncated[i] = True
        reward, terms = _step_rows(
            rows.s_m,
            rows.cross_track_m,
            rows.heading_err_rad,
            actions,
            crashed,
            stepped,
            self.s_m,
            self.prev_actions,
            self._weights,
            self.nominal_step,
        )
        return reward, terms, terminated, truncated, reasons

    def actions(self, actions: Any, n: int) -> np.ndarray:
        """The actions as (n, A) float32, clipped to [−1, 1] (a copy)."""
        a = np.asarray(actions, np.float32).reshape(n, self.action_space.shape[0])
        return np.minimum(np.maximum(a, -1.0), 1.0)

    def commands(self, actions: np.ndarray) -> np.ndarray:
        """(N, 2) (left, right) track speeds of (N, A) actions: left = V − u, right = V + u."""
        return _commands(actions, self.v_nominal, self.limit, self.control_speed)

    def observe(self, rows: BatchTick, s_m: np.ndarray) -> np.ndarray:
        """(N, 5) float32 observations (:class:`CorridorEnv`'s table) of N rows' estimates.

        ``s_m``: (N,) path distance of the ground truth, used where a row has no fix.
        """
        path, est = self.path, rows.estimate
        return _observations(path.table, path.length_m, est, rows.has_estimate, s_m, rows.odometry)


def tick_rows(ticks: dict[int, Tick], n: int, into: BatchTick | None = None) -> BatchTick:
    """Loops' ticks as N rows of a batch's (:meth:`agvsim.run_batch.RunBatch.step`'s record).

    Row i is ``ticks[i]``'s; the other rows hold zeros, or ``into``'s, where given (the ticks
    are written into it, its ends left as they are).
    """
    idx = list(ticks)
    # The record's columns, gathered in one call.
    gathered = [
        (
            t.state.t_s,
            t.errors.s_m,
            t.errors.cross_track_m,
            t.errors.heading_err_rad,
            t.estimate is not None,
            t.status == "localisation_lost",
            *(_NO_POSE if t.estimate is None else t.estimate.tolist()),
            *t.odometry,
        )
        for t in ticks.values()
    ]
    if idx == list(range(n)):
        table = np.array(gathered)
    else:
        table = np.zeros((n, 11))
        if idx:
            table[idx] = gathered
    rows = BatchTick(
        table[:, 0],
        table[:, 1],
        table[:, 2],
        table[:, 3],
        estimate=table[:, 6:9],
        has_estimate=table[:, 4] > 0.0,
        odometry=table[:, 9:],
        lost=table[:, 5] > 0.0,
        ends={i: t.end for i, t in ticks.items() if t.end is not None},
    )
    if into is None:
        return rows
    for name in _ROW_FIELDS:
        getattr(into, name)[idx] = getattr(rows, name)[idx]
    return into


@njit(cache=True)
def _commands(
    actions: np.ndarray, v_nominal: float, limit: float, control_speed: bool
) -> np.ndarray:
    out = np.empty((len(actions), 2))
    for k in range(len(actions)):
        v = v_nominal
        if control_speed:
            v = v * (0.5 * (np.float64(actions[k, 1]) + 1.0))
        u = np.float64(actions[k, 0]) * max(limit - v, 0.0)
        out[k, 0], out[k, 1] = v - u, v + u
    return out


@njit(cache=True)
def _observations(
    path: np.ndarray,
    length_m: float,
    estimates: np.ndarray,
    has_fix: np.ndarray,
    s_m: np.ndarray,
    odometry: np.ndarray,
) -> np.ndarray:
    # path: the path's table (Polyline.table); without a fix r = θ = 0 at the true s.
    obs = np.empty((len(has_fix), 5), np.float32)
    for k in range(len(has_fix)):
        s, r, theta, fix = s_m[k], 0.0, 0.0, 0.0
        if has_fix[k]:
            s, r, theta = pose_errors(path, estimates[k, 0], estimates[k, 1], estimates[k, 2])
            fix = 1.0
        turn = turn_ahead_at(path, length_m, s, 1.0)  # rad over 1 m: per metre
        speed = 0.5 * (odometry[k, 0] + odometry[k, 1])
        row = (theta, r, speed, turn, fix)
        for j in range(5):
            x = np.float32(row[j])  # clipped as NumPy's maximum then minimum
            if x < _LOW[j]:
                x = _LOW[j]
            if x > _HIGH[j]:
                x = _HIGH[j]
            obs[k, j] = x
    return obs


@njit(cache=True)
def _step_rows(
    s_m: np.ndarray,
    cross: np.ndarray,
    heading: np.ndarray,
    actions: np.ndarray,
    crashed: np.ndarray,
    stepped: np.ndarray,
    s_prev: np.ndarray,
    prev: np.ndarray,
    w: np.ndarray,
    nominal_step: float,
) -> tuple[np.ndarray, np.ndarray]:
    # The terms in REWARD_WEIGHTS' order, (5, N), and their sum in that order; each stepped
    # row's path distance and action then replace its previous ones (s_prev, prev).
    n = len(s_m)
    terms, reward = np.zeros((5, n)), np.zeros(n)
    for k in np.flatnonzero(stepped):
        change = np.float32(0.0)  # Σ (Δaction)² in float32, as NumPy's sum of the squares
        for j in range(actions.shape[1]):
            d = actions[k, j] - prev[k, j]
            change += d * d
            prev[k, j] = actions[k, j]
        terms[0, k] = w[0] * (s_m[k] - s_prev[k]) / nominal_step
        terms[1, k] = -w[1] * min(abs(cross[k]) / 0.5, 1.0)
        terms[2, k] = -w[2] * min(abs(heading[k]) / 0.5, 1.0)
        terms[3, k] = -w[3] * np.float64(change)
        terms[4, k] = -w[4] if crashed[k] else 0.0
        total = 0.0
        for j in range(5):
            total += terms[j, k]
        reward[k] = total
        s_prev[k] = s_m[k]
    return reward, terms
