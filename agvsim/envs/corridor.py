"""Gymnasium environments: ``AgvSim/Corridor-v0`` (RL on the steering) and ``AgvSim/GainTuning-v0``.

Both wrap :class:`agvsim.loop.Loop` — the real physics, camera (or analytic sensor), perception
and delivery delays — and are registered on ``import agvsim``. In spawned vector-env workers make
them as ``gym.make("agvsim:AgvSim/Corridor-v0")`` so that the worker imports the package; the
renderer is created in ``reset``, inside the worker. ``gym.make_vec("AgvSim/Corridor-v0",
num_envs=N)`` gives the batched env of :mod:`agvsim.envs.vector`, in one process.

This module holds ``Corridor-v0``'s env; its task (commands, observations, rewards) is
:mod:`agvsim.envs.corridor_task`, what the envs share :mod:`agvsim.envs.common`, and
``GainTuning-v0`` :mod:`agvsim.envs.gain_tuning` (imported here too, as
``agvsim.envs.corridor.GainTuningEnv``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from agvsim.envs.common import DEFAULT_SCENARIO, LoopEnv, start_episode
from agvsim.envs.corridor_task import (
    REWARD_WEIGHTS,
    RL_RANDOMISATION,
    CorridorTask,
    tick_rows,
)
from agvsim.envs.gain_tuning import GainTuningEnv
from agvsim.loop import Tick
from agvsim.plant.sensing import with_full_render
from agvsim.run_batch import BatchTick
from agvsim.scenario import Scenario

__all__ = [
    "DEFAULT_SCENARIO",
    "IMAGE_SHAPE",
    "REWARD_WEIGHTS",
    "RL_RANDOMISATION",
    "CorridorEnv",
    "CorridorTask",
    "GainTuningEnv",
    "start_episode",
]

IMAGE_SHAPE = (72, 90, 3)
_ONE_ROW = np.ones(1, bool)  # the single env's row of the task, stepped at every step


class CorridorEnv(LoopEnv):
    """The AGV in its corridor; the policy replaces the PID's output u.

    The loop runs as in ``agvsim run``: physics at 2 ms, camera and perception at 25 Hz with their
    latency, and the policy acting at the control rate. Track speeds are left = V − u and
    right = V + u (paper eq. 9), u = action[0] · (limit − V).

    ## Action space

    | index | meaning | range | unit |
    |---|---|---|---|
    | 0 | steering u, normalised to the track-speed room left by V | [−1, 1] | — |
    | 1 | base speed V, share of the scenario's (``control_speed`` only) | [−1, 1] ↦ [0, 1] | — |

    ## Observation space

    ``observation="state"``: float32, from what the AGV itself knows (its on-board estimate):

    | index | meaning | unit |
    |---|---|---|
    | 0 | heading error θ of the estimate against the path (> 0: pointing left of it) | rad |
    | 1 | cross-track error r of the estimate (> 0: left of the path) | m |
    | 2 | speed from the track encoders | m/s |
    | 3 | turn of the path over the next metre per metre (curvature ahead, > 0: left) | 1/m |
    | 4 | 1 if a localisation fix has been delivered, else 0 | — |

    ``observation="image"`` (``sensor="rendered"``): the fish-eye frame downscaled to 72×90×3,
    uint8.

    ## Rewards

    ``info["reward_terms"]`` holds the terms; they sum to the reward (from ground truth):
    ``progress`` = w_p · (path distance gained) / (V·T), about w_p per tick on the path;
    ``cross_track`` = −w_r · min(|r| / 0.5 m, 1); ``heading`` = −w_θ · min(|θ| / 0.5 rad, 1);
    ``smoothness`` = −w_u · (Δaction)²; ``termination`` = −w_t on a collision or leaving the
    corridor. Defaults: w_p = 1, w_r = 1, w_θ = 0.2, w_u = 0.05, w_t = 50.

    ## Episode end

    ``terminated`` when the AGV touches a wall or an obstacle, leaves the corridor, or comes
    within 5 cm of the end of the path; ``truncated`` at the tick the scenario's duration is
    up. Both are the loop's end rule (:attr:`agvsim.loop.Tick.end`), so any scenario truncates
    at its own duration; ``max_episode_steps`` given to ``gym.make`` adds a shorter
    ``TimeLimit`` of your own.

    ## Arguments

    ``scenario`` (file or :class:`~agvsim.scenario.Scenario`; default the paper corridor),
    ``overrides`` (``--set``-style strings), ``sensor`` (``"analytic"`` or ``"rendered"``),
    ``observation`` (``"state"`` or ``"image"``), ``control_speed``, ``render_mode``,
    ``reward_weights`` (``progress``, ``cross_track``, ``heading``, ``smoothness``,
    ``termination``),
    ``randomisation`` (fields of the scenario's ``randomisation`` section that replace its own,
    e.g. ``{"light_scale": [0.6, 1.2], "focal_scale": [0.98, 1.02]}``; each episode's world is
    drawn from the env's generator; default ``RL_RANDOMISATION``: the start pose within ±5 cm
    and ±2° of the start station; ``{}`` keeps the scenario's section). ``reset`` holds the AGV
    still until the first localisation fix has been delivered.

    Faults in the scenario are injected in every episode; the loop's protective stop on lost
    localisation overrides the policy (``info["status"]`` says ``localisation_lost``).

    ``gym.make_vec("AgvSim/Corridor-v0", num_envs=N)`` gives N of them batched in one process
    (:class:`agvsim.envs.vector.CorridorVectorEnv`, the id's ``vector_entry_point``); a reset
    rewrites the world in place (:meth:`agvsim.loop.Loop.reset`) rather than compiling it again.

    ## Version history

    * v0: first version.
    """

    def __init__(
        self,
        scenario: str | Path | Scenario | None = None,
        overrides: list[str] | None = None,
        *,
        sensor: str = "analytic",
        observation: str = "state",
        control_speed: bool = False,
        render_mode: str | None = None,
        reward_weights: dict[str, float] | None = None,
        randomisation: dict[str, Any] | None = RL_RANDOMISATION,
    ) -> None:
        super().__init__(scenario, overrides, sensor, render_mode, randomisation)
        if observation not in ("state", "image"):
            raise ValueError("observation must be 'state' or 'image'")
        if observation == "image" and sensor != "rendered":
            raise ValueError("image observations need sensor='rendered'")
        if observation == "image":
            self.scenario = with_full_render(self.scenario)  # the whole image, downscaled
        # The Ticks keep their frames only where an image is read: the observation, render().
        self.keep_frames = observation == "image" or render_mode is not None
        self.observation_mode = observation
        self.task = CorridorTask(self.scenario, control_speed, reward_weights)
        self.action_space = self.task.action_space
        if observation == "state":
            self.observation_space = self.task.observation_space
        else:
            self.observation_space = spaces.Box(0, 255, IMAGE_SHAPE, np.uint8)

    # --- observation --------------------------------------------------------------------------

    def _observe(self, tick: Tick, row: BatchTick) -> np.ndarray:
        if self.observation_mode == "image":
            import cv2

            image = tick.frame.image if tick.frame is not None else None
            if image is None:
                return np.zeros(IMAGE_SHAPE, np.uint8)
            return cv2.resize(image, IMAGE_SHAPE[1::-1], interpolation=cv2.INTER_AREA)
        return self.task.observe(row, self.task.s_m)[0]

    # --- the API --------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Starts a new run of the scenario (a new world; the renderer is made here)."""
        super().reset(seed=seed)
        tick = start_episode(self._new_loop())
        self.task.start(0, tick)
        self._last = tick
        return self._observe(tick, tick_rows({0: tick}, 1)), self._info(tick, {})

    def step(self, action):
        """Applies the action for one control period: the task's rows (of one env)."""
        assert self.loop is not None, "call reset() first"
        task = self.task
        action = task.actions(action, 1)
        ((left, right),) = task.commands(action).tolist()
        tick = self.loop.tick((left, right))
        self._last = tick
        row = tick_rows({0: tick}, 1)
        reward, terms, terminated, truncated, reasons = task.step(row, action, _ONE_ROW)
        terms = dict(zip(REWARD_WEIGHTS, terms[:, 0].tolist(), strict=True))
        info = self._info(tick, terms, reasons[0])
        obs = self._observe(tick, row)
        return obs, reward.item(), terminated.item(), truncated.item(), info

    def _info(self, tick: Tick, terms: dict[str, float], reason: str | None = None) -> dict:
        s = tick.state
        return {
            "reward_terms": dict(terms),
            "t_s": s.t_s,
            "pose": np.array([s.x_m, s.y_m, s.yaw_rad]),
            "cross_track_m": tick.errors.cross_track_m,
            "heading_err_rad": tick.errors.heading_err_rad,
            "has_fix": tick.estimate is not None,
            "status": tick.status,
            "faults": tick.faults,
            "terminated_reason": reason,
        }
