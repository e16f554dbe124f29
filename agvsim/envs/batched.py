"""The batched tick of ``Corridor-v0``: N loops' plants and on-board computers ticked together.

:class:`BatchedTicks` ticks N envs of one world as a set of single runs: each env's own plant
(faults, camera frame, analytic sensor with its own generator; the frames due, all envs' at once:
:meth:`agvsim.plant.batch.PlantBatch.capture`, one compiled call over the sensors as rows, the
cameras' poses from :meth:`agvsim.plant.physics.PhysicsBatch.camera_poses`, so that no env's
MjData is fetched for its frame) and its own on-board
computer, whose link, dead reckoning and EKF are rows of one on-board core
(:class:`agvsim.perception.onboard_core.OnboardCore`): the deliveries, the estimates carried
to the tick and the odometry's prediction run over the N rows in one compiled call each; the
frames go through each env's perception
(:meth:`agvsim.onboard.OnboardComputer.perceive`); the physics runs at once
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

from agvsim.loop import GOAL_TOLERANCE_M, Loop, end_of_run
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
        world = first.scenario
        self._contact_anywhere = bool(world.obstacles or world.appearance.people)
        self.k = np.zeros(n, np.int64)
        self.relocalisations = np.zeros(n, np.int64)

    def load(self, i: int) -> None:
        """Env ``i`` goes on from its loop, just started (``envs.common.start_episode``)."""
        loop = self.loops[i]
        loop.onboard.move_to(self.core, i)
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
        s, cross, heading = np.zeros(n), np.zeros(n), np.zeros(n)
        states = {}
        # Every camera's pose at once, MuJoCo's numbers (no env's MjData fetched for it).
        cam_xpos, cam_xmat = self.plants.physics.camera_poses()
        for i in idx.tolist():
            plant, onboard = self.loops[i].plant, self.loops[i].onboard
            ti = float(t[i])
            for left_m, yaw_rad in plant.begin_tick(ti):
                onboard.kidnap(left_m, yaw_rad)
            states[i] = state = plant.truth()
            e = self.path.errors(state.x_m, state.y_m, state.yaw_rad)
            s[i], cross[i], heading[i] = e.s_m, e.cross_track_m, e.heading_err_rad
        # The frames due, all at once (the analytic sensors as rows: one compiled call).
        ticked = idx.tolist()
        exposure = [states[i].t_s for i in ticked]
        due, stamps, frames = self.plants.capture(
            ticked, t[idx].tolist(), exposure, cam_xmat, cam_xpos
        )
        for m, i in enumerate(due if frames is not None else []):
            plant, onboard, state = self.loops[i].plant, self.loops[i].onboard, states[i]
            measurement = Measurement(stamps[m], detections=candidates_of(frames, m))
            _, relocalised = onboard.perceive(measurement, plant.link_delay_s(state.t_s))
            self.relocalisations[i] += relocalised
        out = core.decide_rows(idx, t)
        estimate, has = out[:, :3].copy(), out[:, 3] > 0.0
        lost = out[:, 5] > self.timeout + 1e-9
        odometry = core.f[:, 10:12].copy()  # onboard_core's last reading
        command = np.where(lost[:, None], 0.0, commands)
        encoders = self.plants.step(idx, t, command)
        self.k += rows
        core.odometry_rows(idx, self.k * self.period, encoders, True)
        ends = self._ends(idx, states, s)
        return BatchTick(t, s, cross, heading, estimate, has, odometry, lost, ends)

    def _ends(self, idx: np.ndarray, states: dict, s: np.ndarray) -> dict[int, End]:
        """The runs that end at this tick: :func:`agvsim.loop.end_of_run` of each env that may.

        Which may: a wide margin around each of the rule's bounds picks them (a handful of
        rows, or none), and the rule decides.
        """
        b, plants = self.bounds, self.plants
        reach = plants.reach_m + 0.05
        ends = {}
        for i in idx.tolist():
            st = states[i]
            x, y = st.x_m, st.y_m
            # Near a wall (the pose before the step: the reach has room for a period's travel), at
            # the corridor's ends, at the goal, at the last tick.
            near = abs(y) > b.half_width_m - reach or x < reach or x > b.length_m - reach
            near = near or self._contact_anywhere
            k = int(self.k[i])
            if not (near or b.path_length_m - s[i] < GOAL_TOLERANCE_M + 0.05 or k - 1 >= b.n_ticks):
                continue
            contact = plants.plants[i].blocking_contact() if near else None
            end = end_of_run(b, contact, x, y, float(s[i]), "external", st.speed_mps, True, k)
            if end is not None:
                ends[i] = end
        return ends

    def close(self) -> None:
        """Stops the physics threads."""
        self.plants.close()
