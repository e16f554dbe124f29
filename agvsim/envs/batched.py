"""The batched tick of ``Corridor-v0``: N loops' plants, one batched on-board computer.

:class:`BatchedTicks` ticks N envs of one world together: the N plants' physics at once
(:class:`agvsim.plant.batch.PlantBatch` on :class:`agvsim.plant.physics.PhysicsBatch`:
``mujoco.batch``), the analytic sensor over the N camera poses
(:class:`agvsim.plant.batch.BatchAnalyticSensor`), the on-board computer over N
(:class:`agvsim.onboard_batch.OnboardBatch`) and the ground truth's path errors, all in NumPy
over N; the ends are :func:`agvsim.loop.end_of_run`'s, the loop's one rule, asked of the envs
near one of its bounds. An episode starts on its env's scalar :class:`agvsim.loop.Loop` (reset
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

from agvsim.loop import GOAL_TOLERANCE_M, Loop, end_of_run
from agvsim.onboard_batch import OnboardBatch
from agvsim.plant.batch import BatchAnalyticSensor, PlantBatch
from agvsim.plant.sensing import AnalyticSensor
from agvsim.records import End
from agvsim.scenario import Scenario

__all__ = ["BatchTick", "BatchedTicks", "batchable"]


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
        ends: env → why its run ends at this tick (:func:`agvsim.loop.end_of_run`), for the envs
            whose run does.
    """

    t_s: np.ndarray
    s_m: np.ndarray
    cross_track_m: np.ndarray
    heading_err_rad: np.ndarray
    estimate: np.ndarray
    has_estimate: np.ndarray
    odometry: np.ndarray
    lost: np.ndarray
    ends: dict[int, End]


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
        self.bounds = first.bounds
        self.k = np.zeros(n, np.int64)

    def load(self, i: int) -> None:
        """Env ``i`` goes on from its loop, just started (``envs.common.start_episode``)."""
        loop = self.loops[i]
        self.onboard.load(i, loop.onboard.export_state(), loop.plant.next_frame_s)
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
        return BatchTick(
            t, s, cross, heading, estimate, has, odometry, lost, self._ends(rows, pose, s)
        )

    def _ends(self, rows: np.ndarray, pose: np.ndarray, s: np.ndarray) -> dict[int, End]:
        """The runs that end at this tick: :func:`agvsim.loop.end_of_run` of each env that may.

        Which may: a wide margin around each of the rule's bounds picks them (a handful of
        rows, or none), and the rule decides.
        """
        b, plants = self.bounds, self.plants
        x, y = pose[:, 0], pose[:, 1]
        # Near a wall (the pose before the step: the reach has room for a period's travel), at
        # the corridor's ends, at the goal, at the last tick.
        reach = plants.reach_m + 0.05
        near = (np.abs(y) > b.half_width_m - reach) | (x < reach) | (x > b.length_m - reach)
        may = near | (b.path_length_m - s < GOAL_TOLERANCE_M + 0.05) | (self.k - 1 >= b.n_ticks)
        ends = {}
        for i in np.flatnonzero(rows & may).tolist():
            contact = plants.plants[i].blocking_contact() if near[i] else None
            end = end_of_run(b, contact, x[i], y[i], s[i], "external", 0.0, True, int(self.k[i]))
            if end is not None:
                ends[i] = end
        return ends

    def close(self) -> None:
        """Stops the physics threads."""
        self.plants.close()
