"""The batched tick of ``Corridor-v0``: N loops' plants, one batched on-board computer.

:class:`BatchedTicks` ticks N envs of one world together: the N plants' physics on a thread pool
(:class:`agvsim.plant.batch.PlantBatch`: each plant's own step), the analytic sensor over the N
camera poses (:class:`agvsim.plant.batch.BatchAnalyticSensor`), the on-board computer over N
(:class:`agvsim.onboard_batch.OnboardBatch`), the ground truth's path errors and the ends of the
runs, all in NumPy over N. An episode starts on its env's scalar :class:`agvsim.loop.Loop` (reset
without recompiling, held still until the first fix is delivered) and goes on here from the
state the loop's on-board computer exports.

Which worlds it covers: :func:`batchable` (the default ``Corridor-v0`` and the reality gap's
plant-side parts; the envs fall back to ticking each loop otherwise).

The statistics of each env are those of ``Corridor-v0`` (tests/test_envs_batched.py); its
random streams are not: the batch draws the sensor's noise from one generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agvsim.loop import GOAL_TOLERANCE_M, Loop
from agvsim.onboard_batch import OnboardBatch
from agvsim.plant.batch import BatchAnalyticSensor, PlantBatch
from agvsim.plant.sensing import AnalyticSensor
from agvsim.scenario import Scenario

__all__ = ["BatchTick", "BatchedTicks", "batchable"]

# End codes of a batched tick (0: the run goes on).
GOES_ON, COLLISION, LEFT_CORRIDOR, GOAL_REACHED, DURATION = range(5)
END_NAMES = {COLLISION: "collision", LEFT_CORRIDOR: "left_corridor", GOAL_REACHED: "goal_reached"}


def batchable(scenario: Scenario, sensor: str) -> str | None:
    """Why the batched tick cannot run ``scenario`` with ``sensor``, or None when it can.

    It covers the analytic sensor with EKF fusion in a world of beacons alone: no faults,
    obstacles, pedestrians or wall clutter (nothing that occludes or distracts), no image
    noise, and a randomisation of the start pose only; the reality gap's plant-side parts
    (mast, floor, friction, drive link) run in each plant's own step.
    """
    if sensor != "analytic":
        return f"the {sensor} sensor (the batched tick is the analytic sensor's)"
    checks = {
        "faults": bool(scenario.faults),
        "obstacles": bool(scenario.obstacles),
        "appearance.people": bool(scenario.appearance.people),
        "appearance.clutter": any(v for k, v in scenario.appearance.clutter if k != "seed"),
        "camera.effects.noise_std": scenario.camera.effects.noise_std > 0.0,
        "perception.fusion": scenario.perception.fusion != "ekf",
        "reality.survey": any(v for _, v in scenario.reality.survey),
        "reality.drive.frame_time_jitter_ms": scenario.reality.drive.frame_time_jitter_ms > 0.0,
    }
    r = scenario.randomisation
    for name, value in r:
        if name not in ("start_offset_m", "start_yaw_deg") and value not in (None, 0.0, False):
            checks[f"randomisation.{name}"] = True
    reasons = [name for name, bad in checks.items() if bad]
    return f"{', '.join(reasons)} (not batched)" if reasons else None


@dataclass(frozen=True)
class BatchTick:
    """One batched tick of N envs (rows that did not tick hold stale values).

    Attributes:
        t_s: (N,) each env's time at the tick.
        s_m, cross_track_m, heading_err_rad: (N,) the ground truth's path errors at the tick.
        estimate: (N, 3) the on-board estimate at the tick; rows without one: ``has_estimate``.
        has_estimate: (N,) bool.
        odometry: (N, 2) the encoders' readings of the previous period.
        lost: (N,) bool, the localisation timeout held the AGV (status ``localisation_lost``).
        end: (N,) end codes (:data:`END_NAMES`; 0 goes on, 4 the duration).
        contact: env → what it touched, for the collisions.
    """

    t_s: np.ndarray
    s_m: np.ndarray
    cross_track_m: np.ndarray
    heading_err_rad: np.ndarray
    estimate: np.ndarray
    has_estimate: np.ndarray
    odometry: np.ndarray
    lost: np.ndarray
    end: np.ndarray
    contact: dict[int, str]


class BatchedTicks:
    """N envs' loops ticked together (:func:`batchable` worlds).

    Args:
        loops: the N loops, each just started (:meth:`load` them before ticking).
        rng: the batch's generator (the sensor's noise).
        threads: physics threads.
    """

    def __init__(self, loops: list[Loop], rng: np.random.Generator, threads: int) -> None:
        first = loops[0]
        sensor = first.plant.sensor
        perception = first.onboard.perception
        if not isinstance(sensor, AnalyticSensor) or perception is None:
            raise ValueError("the batched tick needs loops with the analytic sensor")
        if perception.mount.tilt is not None:
            raise ValueError("the batched tick needs a level camera mount on board")
        self.n = n = len(loops)
        self.loops = loops
        self.plants = PlantBatch([lp.plant for lp in loops], threads)
        self.sensor = BatchAnalyticSensor(sensor, rng)
        self.onboard = OnboardBatch(n, first.scenario, perception)
        self.path = first.path
        self.period = first.period
        self.n_ticks = first.n_ticks
        c = first.scenario.corridor
        self.half_width, self.length = c.width_m / 2.0, c.length_m
        self.k = np.zeros(n, np.int64)

    def load(self, i: int) -> None:
        """Env ``i`` goes on from its loop, just started (``envs.common.start_episode``)."""
        loop = self.loops[i]
        perception = loop.onboard.perception
        assert perception is not None
        self.onboard.load(i, loop.onboard.export_state(), perception, loop.plant.next_frame_s)
        self.plants.refresh(i)
        self.k[i] = loop.ticks

    def tick(self, rows: np.ndarray, commands: np.ndarray) -> BatchTick:
        """Observes at each env's time, applies its (left, right) command for one period.

        Args:
            rows: (N,) bool, the envs that tick (the others hold still and are left as they are).
            commands: (N, 2) track-speed commands.
        """
        onboard, plants = self.onboard, self.plants
        t = self.k * self.period
        pose, _ = plants.poses()
        s, cross, heading = self.path.errors_many(pose)
        due = onboard.frames_due(rows, t)
        if due.any():
            rot, origin = plants.camera_poses()
            uv, colours, ok = self.sensor.detect(rot, origin)
            onboard.perceive(due, t, uv, colours, ok)
        estimate, has, lost = onboard.decide(rows, t)
        odometry = onboard.last_odometry.copy()
        command = np.where(lost[:, None], 0.0, commands)
        encoders = plants.step(np.flatnonzero(rows), t, command)
        self.k += rows
        onboard.odometry(rows, self.k * self.period, encoders)
        # The ends (Loop._end, over N): a wall touched, the corridor left, the goal, the time.
        x, y = pose[:, 0], pose[:, 1]
        # (The pose before the step: the reach has room for a period's travel.)
        reach = plants.reach_m + 0.05
        near = np.abs(y) > self.half_width - reach
        near = rows & (near | (x < reach) | (x > self.length - reach))
        contact = plants.blocking(np.flatnonzero(near)) if near.any() else {}
        end = np.zeros(self.n, np.int64)
        end[self.k - 1 >= self.n_ticks] = DURATION
        end[self.path.length_m - s < GOAL_TOLERANCE_M] = GOAL_REACHED
        end[(np.abs(y) > self.half_width) | (x < 0.0) | (x > self.length)] = LEFT_CORRIDOR
        end[list(contact)] = COLLISION
        end[~rows] = GOES_ON
        return BatchTick(t, s, cross, heading, estimate, has, odometry, lost, end, contact)

    def close(self) -> None:
        """Stops the physics threads."""
        self.plants.close()
