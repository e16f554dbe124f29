"""The batched tick of ``Corridor-v0``: N loops' plants and on-board computers ticked together.

:class:`BatchedTicks` ticks N envs of one world as a set of single runs: each env's own plant
(faults, camera frame, analytic sensor with its own generator; the cameras' poses all at once
from :meth:`agvsim.plant.physics.PhysicsBatch.camera_poses`, so that no env's MjData is fetched
for its frame: :meth:`agvsim.plant.sensing.AnalyticSensor.capture_at`) and its own on-board
computer, whose link, dead reckoning and EKF are rows of one on-board core
(:class:`agvsim.perception.onboard_core.OnboardCore`): the deliveries, the estimates carried
to the tick and the odometry's prediction run over the N rows in one compiled call each; the
tick's frames go through perception over rows (:func:`agvsim.onboard.perceive_rows`: one
compiled call for the trusted rows, whose perception state is a row of the same core); the
physics runs at once
(:class:`agvsim.plant.batch.PlantBatch` on :class:`agvsim.plant.physics.PhysicsBatch`:
``mujoco.batch``). The ends are
:func:`agvsim.loop.end_of_run`'s, the loop's one rule, asked of the envs near one of its bounds.

An episode starts on its env's :class:`agvsim.loop.Loop` (reset without recompiling, held still
until the first fix is delivered: :func:`agvsim.envs.common.start_episode`); its on-board computer
then moves onto the batch's core (its row copied there) and goes on there. Env i of the batch is
the single run of its seed and actions, bit for bit (tests/test_envs_batched.py).

Which worlds it covers: :func:`batchable` (every world of the analytic sensor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agvsim.loop import GOAL_TOLERANCE_M, Loop, end_of_run, may_touch
from agvsim.onboard import perceive_rows
from agvsim.perception.onboard_core import OnboardCore
from agvsim.plant.batch import PlantBatch
from agvsim.plant.sensing import candidates_of
from agvsim.records import End, Measurement
from agvsim.scenario import Scenario

__all__ = ["BatchTick", "BatchedTicks", "batchable"]


def batchable(scenario: Scenario, sensor: str) -> str | None:
    """Why the batched tick cannot run ``scenario`` with ``sensor``, or None when it can.

    It covers the analytic sensor in any world: each env's plant and perception are its own.
    """
    if sensor != "analytic":
        return f"the {sensor} sensor (the batched tick is the analytic sensor's)"
    return None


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
        loops: the N loops, each just started (:meth:`load` them before ticking); each env's
            sensor draws from its own loop's generator.
        threads: physics threads.
    """

    def __init__(self, loops: list[Loop], threads: int) -> None:
        first = loops[0]
        if first.onboard.perception is None or first.info.sensor != "analytic":
            raise ValueError("the batched tick needs loops with the analytic sensor")
        self.n = n = len(loops)
        self.loops = loops
        self.plants = PlantBatch([lp.plant for lp in loops], threads)
        self.core = OnboardCore(n)
        self.timeout = first.onboard.localisation_timeout
        self.path = first.path
        self.period = first.period
        self.bounds = first.bounds
        # Obstacles and people can be touched anywhere: every tick asks for contacts then.
        sim = first.plant.sim
        self._contact_anywhere, self._reach_m = sim.touches_anywhere, sim.wall_reach_m
        self.k = np.zeros(n, np.int64)
        self.relocalisations = np.zeros(n, np.int64)
        # The envs whose faults need a look every tick (Plant.begin_tick does nothing without).
        self._faulty = np.array([bool(lp.plant.faults.faults) for lp in loops])

    def load(self, i: int) -> None:
        """Env ``i`` goes on from its loop, just started (``envs.common.start_episode``)."""
        loop = self.loops[i]
        loop.onboard.move_to(self.core, i)
        self._faulty[i] = bool(loop.plant.faults.faults)
        self.plants.refresh(i)
        self.k[i] = loop.ticks

    def tick(self, rows: np.ndarray, commands: np.ndarray) -> BatchTick:
        """Observes at each env's time, applies its (left, right) command for one period.

        Each env as :meth:`agvsim.loop.Loop.tick` with an external command.

        Args:
            rows: (N,) bool, the envs that tick (the others hold still and are left as they are).
            commands: (N, 2) track-speed commands.
        """
        core, n = self.core, self.n
        t = self.k * self.period
        idx = np.flatnonzero(rows)
        physics = self.plants.physics
        for i in idx[self._faulty[idx]].tolist():  # the faults in force (and kidnaps) first
            for left_m, yaw_rad in self.loops[i].plant.begin_tick(float(t[i])):
                self.loops[i].onboard.kidnap(left_m, yaw_rad)
        # The ground truth and every camera's pose at once, MuJoCo's numbers (no env's MjData
        # fetched for them).
        qpos = physics.free_qpos()
        truth = physics.truth(idx, qpos)
        cam_xpos, cam_xmat = physics.camera_poses(qpos)
        s, cross, heading = np.zeros(n), np.zeros(n), np.zeros(n)
        s[idx], cross[idx], heading[idx] = self.path.errors_many(truth[:, 1:4])
        # The frames due, all at once (the analytic sensors as rows: one compiled call), then
        # through perception over rows (one compiled call for the trusted rows).
        ticked = idx.tolist()
        exposure = truth[:, 0].tolist()
        due, stamps, frames = self.plants.capture(
            ticked, t[idx].tolist(), exposure, cam_xmat, cam_xpos
        )
        if frames is not None:
            exposed_at = dict(zip(ticked, exposure, strict=True))
            got = perceive_rows(
                [self.loops[i].onboard for i in due],
                [
                    Measurement(stamps[m], detections=candidates_of(frames, m))
                    for m in range(len(due))
                ],
                [self.loops[i].plant.link_delay_s(exposed_at[i]) for i in due],
            )
            for i, (_, relocalised) in zip(due, got, strict=True):
                self.relocalisations[i] += relocalised
        out = core.decide_rows(idx, t)
        estimate, has = out[:, :3].copy(), out[:, 3] > 0.0
        lost = out[:, 5] > self.timeout + 1e-9
        odometry = core.f[:, 10:12].copy()  # onboard_core's last reading
        command = np.where(lost[:, None], 0.0, commands)
        encoders = self.plants.step(idx, t, command)
        self.k += rows
        core.odometry_rows(idx, self.k * self.period, encoders, True)
        ends = self._ends(idx, truth, s[idx])
        return BatchTick(t, s, cross, heading, estimate, has, odometry, lost, ends)

    def _ends(self, idx: np.ndarray, truth: np.ndarray, s: np.ndarray) -> dict[int, End]:
        """The runs that end at this tick: :func:`agvsim.loop.end_of_run` of each env that may.

        Which may: a wide margin around each of the rule's bounds picks them (a handful of
        rows, or none), and the rule decides.

        Args:
            idx: (M,) the envs that ticked.
            truth: (M, 5) their ground truth before the step (:meth:`PhysicsBatch.truth`).
            s: (M,) their arc lengths then.
        """
        b, plants = self.bounds, self.plants
        x, y = truth[:, 1], truth[:, 2]
        # Where a wall can be touched (the loop's rule: may_touch), at the goal, at the last tick.
        near = may_touch(b, self._reach_m, x, y) | self._contact_anywhere
        k = self.k[idx]
        may = near | (b.path_length_m - s < GOAL_TOLERANCE_M + 0.05) | (k - 1 >= b.n_ticks)
        ends = {}
        for j in np.flatnonzero(may).tolist():
            i = int(idx[j])
            contact = plants.plants[i].blocking_contact() if near[j] else None
            xj, yj, speed = float(x[j]), float(y[j]), float(truth[j, 4])
            end = end_of_run(b, contact, xj, yj, float(s[j]), "external", speed, True, int(k[j]))
            if end is not None:
                ends[i] = end
        return ends

    def close(self) -> None:
        """Stops the physics threads."""
        self.plants.close()
