"""N plants at once, for the batched ``Corridor-v0``: the physics batched, the state as arrays.

:class:`PlantBatch` steps N :class:`~agvsim.plant.plant.Plant` s for one control period: their
simulations as one :class:`~agvsim.plant.physics.PhysicsBatch` (the drives over N, the
integration on MuJoCo's native threads, the encoders over N: :meth:`Simulation.step`'s sequence,
bit for bit), each plant's drive link and odometry faults around it where it has them (the same
calls as :meth:`~agvsim.plant.plant.Plant.step`). It gives what the batched on-board side needs
as arrays: the ground-truth pose and the camera pose.

:class:`BatchAnalyticSensor` is the analytic sensor over the N camera poses at once: every beacon
projected through the true lens, pixel noise, misses and false positives, the valid zone
(:class:`agvsim.plant.sensing.AnalyticSensor`'s model, for the worlds it covers:
:func:`agvsim.envs.batched.batchable`).
"""

from __future__ import annotations

import math
import os

import numpy as np

from agvsim import constants as names
from agvsim.perception.lens import Lens
from agvsim.plant.detector import CV_FROM_MJ
from agvsim.plant.physics import PhysicsBatch
from agvsim.plant.plant import Plant
from agvsim.plant.sensing import AnalyticSensor

__all__ = ["BatchAnalyticSensor", "PlantBatch", "default_threads"]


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

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) ground-truth (x, y, yaw) of the body and (N, 7) its free joint's qpos."""
        q = self.physics.free_qpos()
        w, x, y, z = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))  # yaw_from_quat
        return np.stack([q[:, 0], q[:, 1], yaw], axis=1), q

    def camera_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3, 3) rotations of the cameras' OpenCV-style frames and (N, 3) lens centres."""
        pos, mat = self.physics.camera_poses()
        return mat.reshape(-1, 3, 3) @ CV_FROM_MJ, pos

    def close(self) -> None:
        """Hands each plant its state back and stops the threads."""
        self.physics.close()


class BatchAnalyticSensor:
    """The analytic sensor of N envs of one world, over their camera poses at once.

    The model of :class:`agvsim.plant.sensing.AnalyticSensor` for a world without occluders,
    distractors or image noise (what :func:`agvsim.envs.batched.batchable` admits): each beacon
    imaged through the true lens, Gaussian pixel noise, independent misses, a Poisson number of
    false positives of random colour uniform in angle and radius within 0.9 of the image circle,
    and only what lands in the valid zone. The draws come from one generator for the batch (the
    statistics are the single sensor's, the streams are not).

    Args:
        sensor: one env's analytic sensor (its world's beacons, lens and settings).
        rng: the batch's generator.
    """

    def __init__(self, sensor: AnalyticSensor, rng: np.random.Generator) -> None:
        cfg = sensor.config
        self.lens: Lens = sensor.lens
        self.points = np.array([b.world_xyz for b in sensor.beacons], float).reshape(-1, 3)
        self.colours = np.array(sensor.colours, int)
        self.visible = sensor.visible_beacons()
        self.pixel_noise = float(cfg.pixel_noise_std_px)
        self.miss = float(cfg.miss_probability)
        self.false_rate = float(cfg.false_positives_per_frame)
        self.zone_px = sensor.zone_radius_px
        self.max_radius_px = self.lens.max_radius_px
        self.rng = rng

    def detect(
        self, rot: np.ndarray, origin: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The candidates of N frames.

        Args:
            rot: (N, 3, 3) camera rotations (OpenCV style) in the world.
            origin: (N, 3) lens centres.

        Returns:
            (N, C, 2) pixels, (N, C) colours and (N, C) bool (a detection): the detections of
            each frame first, in order (the beacons by id, then the false positives), C the most
            of any frame.
        """
        rng, lens = self.rng, self.lens
        n, b = len(origin), len(self.points)
        cam = np.einsum("nbk,nkj->nbj", self.points[None] - origin[:, None], rot)
        x, y, z = cam[..., 0], cam[..., 1], cam[..., 2]
        r = lens.theta_to_radius(np.arctan2(np.hypot(x, y), z))  # NaN outside the lens
        phi = np.arctan2(y, x)
        uv = np.empty((n, b, 2))
        uv[..., 0] = lens.cx + r * np.cos(phi)
        uv[..., 1] = lens.cy + r * np.sin(phi)
        uv += rng.normal(0.0, self.pixel_noise, (n, b, 2))
        ok = (r == r) & self.visible
        if self.miss > 0.0:
            ok &= rng.random((n, b)) >= self.miss
        colours = np.broadcast_to(self.colours, (n, b))
        if self.false_rate > 0.0:
            uv, colours, ok = self._false_positives(uv, colours, ok)
        du, dv = uv[..., 0] - lens.cx, uv[..., 1] - lens.cy
        ok &= du * du + dv * dv <= self.zone_px * self.zone_px
        # Only the detections go on, in their order (a handful of the beacons are in the zone).
        c = max(int(ok.sum(axis=1).max(initial=0)), 1)
        keep = np.argsort(~ok, axis=1, kind="stable")[:, :c]
        uv = np.take_along_axis(uv, keep[..., None], axis=1)
        return uv, np.take_along_axis(colours, keep, axis=1), np.take_along_axis(ok, keep, axis=1)

    def _false_positives(
        self, uv: np.ndarray, colours: np.ndarray, ok: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The frames' false positives after their beacons."""
        rng, lens = self.rng, self.lens
        counts = rng.poisson(self.false_rate, len(uv))
        f = int(counts.max(initial=0))
        if not f:
            return uv, colours, ok
        n = len(uv)
        radius = rng.random((n, f)) * self.max_radius_px * 0.9
        angle = rng.random((n, f)) * 2.0 * math.pi
        fuv = np.stack([lens.cx + radius * np.cos(angle), lens.cy + radius * np.sin(angle)], -1)
        fcol = rng.integers(0, 2, (n, f))
        fok = np.arange(f)[None] < counts[:, None]
        return (
            np.concatenate([uv, fuv], axis=1),
            np.concatenate([colours, fcol], axis=1),
            np.concatenate([ok, fok], axis=1),
        )
