"""N plants at once, for a batch of runs: the physics batched, the state as arrays.

:class:`PlantBatch` steps N :class:`~agvsim.plant.plant.Plant` s for one control period: their
simulations as one :class:`~agvsim.plant.physics.PhysicsBatch` (the drives over N, the
integration on MuJoCo's native threads, the encoders over N: :meth:`Simulation.step`'s sequence,
bit for bit), each plant's drive link and odometry faults around it where it has them (the same
calls as :meth:`~agvsim.plant.plant.Plant.step`). It gives what the batched on-board side needs
as arrays: the ground-truth pose (the cameras' poses: :meth:`PhysicsBatch.camera_poses`), and
the camera frames of a tick in one compiled call (:meth:`PlantBatch.capture`: the analytic
sensors as rows of one :class:`~agvsim.plant.sensor_kernels.SensorRows`).
"""

from __future__ import annotations

import os

import numpy as np

from agvsim import constants as names
from agvsim.plant.physics import PhysicsBatch
from agvsim.plant.plant import Plant
from agvsim.plant.sensing import AnalyticSensor
from agvsim.plant.sensor_kernels import Frames, SensorRows, capture_rows

__all__ = ["PlantBatch", "default_threads"]


def default_threads() -> int:
    """The cores this process may run on (physics threads of a batch)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class PlantBatch:
    """N plants stepped together, their state gathered into arrays.

    The physics is a :class:`~agvsim.plant.physics.PhysicsBatch` of the plants' simulations;
    around it each plant's drive link (command quantisation and dead band, encoder counts) and
    odometry faults, for the plants that have them.

    Args:
        plants: the N plants (their models compiled alike: the same scenario).
        threads: physics threads (1: all in the calling thread).
    """

    def __init__(self, plants: list[Plant], threads: int) -> None:
        self.plants = list(plants)
        self.n = len(self.plants)
        self.threads = max(1, min(int(threads), self.n))
        self.physics = PhysicsBatch([p.sim for p in self.plants], self.threads)
        m = self.plants[0].model
        # How far an AGV geom reaches from the body origin in xy: a run can end on a wall only
        # when the body is nearer than this to it (the contacts are then looked at).
        agv = m.body(names.AGV_BODY).id
        geoms = np.flatnonzero(m.geom_bodyid == agv)
        reach = np.hypot(m.geom_pos[geoms, 0], m.geom_pos[geoms, 1]) + m.geom_rbound[geoms]
        self.reach_m = float(reach.max()) + 0.05
        self._encoders = np.zeros((self.n, 2))
        # The envs' analytic sensors, row i env i's (moved there at its first frame here).
        self.sensors = SensorRows(self.n, len(self.plants[0].beacons))
        # Each env's state now, fetched from the physics only for an occlusion ray.
        self._fetch = [lambda s=p.sim: s.data for p in self.plants]

    def refresh(self, i: int) -> None:
        """Env ``i`` was moved outside :meth:`step` (its loop ticked it): nothing to gather.

        Its simulation holds the newer state, which the physics batch takes at the env's next
        tick (:class:`~agvsim.plant.physics.PhysicsBatch`).
        """

    def step(self, rows: np.ndarray, t_s: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """Applies each row's (left, right) command for one control period.

        Args:
            rows: (M,) indices of the envs to step.
            t_s: (N,) each env's time at the start of the period.
            commands: (N, 2) track-speed commands.

        Returns:
            (N, 2) the track encoders' readings over the period (rows not stepped: as before).
        """
        out = self._encoders
        idx = rows.tolist()
        if not idx:
            return out
        plants = [self.plants[i] for i in idx]
        command = commands[rows]
        for k, plant in enumerate(plants):
            if not plant.link.passes_commands:
                command[k] = plant.link.command(*command[k].tolist())
        self.physics.step(rows, command)
        odometry = self.physics.odometry(rows)
        out[rows] = odometry
        t = t_s.tolist()
        for k, plant in enumerate(plants):
            if plant.faults.faults or not plant.link.passes_encoders:
                left, right = odometry[k].tolist()
                scale_left, scale_right = plant.faults.odometry_scale(t[idx[k]])
                out[idx[k]] = plant.link.encoders(left * scale_left, right * scale_right)
        return out

    def capture(
        self,
        idx: list[int],
        t_s: list[float],
        exposure_s: list[float],
        cam_xmat: np.ndarray,
        cam_xpos: np.ndarray,
    ) -> tuple[list[int], list[float], Frames | None, list[int]]:
        """The camera frames of the envs ``idx`` at their ticks: :meth:`Plant.capture` of each.

        Which frames are due, their faults and the frame clock's stamp stay each plant's; the
        analytic sensors' frames are one :func:`~agvsim.plant.sensor_kernels.capture_rows`. The
        cameras' poses come from :meth:`PhysicsBatch.camera_poses` (MuJoCo's, bit for bit), so
        an env's MjData is fetched from the physics only when an occlusion ray is cast.

        Args:
            idx: the envs that tick.
            t_s: each one's tick time.
            exposure_s: each one's simulated time now (the exposure's).
            cam_xmat: (N, 9) every env's camera orientation.
            cam_xpos: (N, 3) every env's camera position.

        Returns:
            The envs whose frame reaches the on-board computer, each one's stamp (its
            measurement's ``t_s``), their frames, row m the m-th env's (None: no frame;
            :func:`agvsim.plant.sensing.candidates_of` gives a row's detections), and the envs
            whose due frame was dropped.
        """
        rows = self.sensors
        due, stamps, dropped = [], [], []
        for i, t, exposure in zip(idx, t_s, exposure_s, strict=True):
            plant = self.plants[i]
            conditions, lost = plant.frame_conditions(t, exposure)
            if conditions is None:
                if lost:
                    dropped.append(i)
                continue
            sensor, sim = plant.sensor, plant.sim
            if getattr(sensor, "rows", None) is not rows or sensor.row != i:
                if not isinstance(sensor, AnalyticSensor):
                    raise ValueError("a batch's envs have the analytic sensor")
                sensor.move_to(rows, i)  # a new sensor (the world drawn again)
            # The world as last fetched; the state now only for an occlusion ray.
            sensor.prepare(cam_xmat[i], cam_xpos[i], sim.held_data, self._fetch[i], conditions)
            due.append(i)
            stamps.append(plant.link.stamp(exposure))  # the frame's time: the time now
        if not due:
            return due, stamps, None, dropped
        r = np.array(due, np.int64)
        return due, stamps, capture_rows(rows, r, cam_xmat[r], cam_xpos[r]), dropped

    def close(self) -> None:
        """Hands each plant its state back and stops the threads."""
        self.physics.close()
