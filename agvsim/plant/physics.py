"""N simulations of one world stepped together: the physics of a batch of envs.

:class:`PhysicsBatch` advances N :class:`~agvsim.plant.sim.Simulation` s for one control period
from (N, 2) track-speed commands: the N drives at once (:func:`agvsim.plant.agv.lag_blocks` over
an (N, 2) array, the law's one implementation), each env's tick set by its own simulation
(:meth:`~agvsim.plant.sim.Simulation.set_tick`: the pads' surface velocity, the fine step of a
sharp turn), the integration on native threads, then the encoders over N
(:func:`agvsim.plant.agv.encoder_reading`). The sequence is :meth:`Simulation.step`'s, part for
part, and so are the values, bit for bit (tests/test_physics_batch.py).

**The backend** (:class:`MujocoBackend`: ``mujoco.batch.Batch``, persistent, on the envs' own
models, which it reads live, so whatever a run writes into its model, its faults and patches
included, is the physics' at the next step). What a backend must provide, so that another (MuJoCo
Warp on a GPU) can take its place:

- ``step(ids, nstep)``: ``nstep`` physics steps of the sims ``ids`` on their models as they are
  now, the sensors of the last step computed (MuJoCo's sensors change nothing else, so a backend
  may compute them on every step);
- ``time`` (N,), ``qpos`` (N, nq), ``sensordata`` (N, nsensordata): the state and the last
  step's sensor values as arrays;
- ``get(i, data)``: sim ``i`` into an MjData, derived fields those of its last step (contacts,
  sensors); ``put(i, data)``: sim ``i``'s state from one;
- ``set_models(models)`` after an env's model was replaced, and ``close()``.

**Each env's MjData** stays its simulation's (the sensors, faults, obstacles, pedestrians and
friction patches read and write it): after a tick the batch holds the newer state, and the first
read of :attr:`Simulation.data` fetches it (:meth:`PhysicsBatch.fetch`: ``get`` and the
kinematics at the new state, as :meth:`Simulation.after_tick` leaves them); before the env's next
tick the batch takes the state back (:meth:`PhysicsBatch._take`). The envs whose tick places
obstacles or pedestrians are fetched every tick; the others only when something reads them.
"""

from __future__ import annotations

import math

import mujoco
import mujoco.batch
import numpy as np
from numba import njit

from agvsim import constants as names
from agvsim.plant.agv import encoder_reading, lag_blocks, read_ranges
from agvsim.plant.sim import AgvState, Simulation

__all__ = ["MujocoBackend", "PhysicsBatch"]

_INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION
_ALL_STAGES_OFF = sum(
    int(bit) for name, bit in mujoco.mjtDisableBit.__members__.items() if name != "mjNDISABLE"
)


class MujocoBackend:
    """N simulations on ``mujoco.batch.Batch``: native threads, Python's lock released.

    Bit-identical to a loop over one MjData per simulation at any thread count (MuJoCo's
    guarantee). Persistent: each simulation keeps its MjData, so :meth:`get` gives its contacts
    and sensors as its last step left them.

    Args:
        models: the N models (one world: the same sizes), read live.
        threads: native threads (1: the calling thread only).
    """

    def __init__(self, models: list[mujoco.MjModel], threads: int) -> None:
        self.n = len(models)
        self._batch = mujoco.batch.Batch(models[0], self.n, max(1, threads), persistent=True)
        self.set_models(models)
        self.time = self._batch.bind("time")
        self.qpos = self._batch.bind("qpos")
        self.sensordata = self._batch.bind("sensordata")
        self._state = self._batch.state
        self._row = np.empty(self._state.shape[1])

    def set_models(self, models: list[mujoco.MjModel]) -> None:
        """Runs simulation i on ``models[i]`` (again, after one was replaced)."""
        self._models = list(models)
        self._batch.set_models(self._models)

    def step(self, ids: np.ndarray, nstep: int) -> None:
        """``nstep`` physics steps of the simulations ``ids``, with their sensors."""
        self._batch.step(ids, nstep)

    def get(self, i: int, data: mujoco.MjData) -> None:
        """Simulation ``i``'s whole MjData into ``data``, as its last step left it."""
        self._batch.get_data(i, data)

    def put(self, i: int, data: mujoco.MjData) -> None:
        """Simulation ``i``'s state from ``data`` (what the next step integrates from)."""
        mujoco.mj_getState(self._models[i], data, self._row, _INTEGRATION)
        self._state[i] = self._row

    def close(self) -> None:
        """Lets the threads go."""
        del self._batch


class PhysicsBatch:
    """The physics of N envs of one world, stepped together.

    Args:
        sims: the N simulations (one compiled world: the same scenario, drawn start poses and
            model-level draws allowed).
        threads: physics threads.
    """

    def __init__(self, sims: list[Simulation], threads: int) -> None:
        self.sims = list(sims)
        self.n = n = len(self.sims)
        first = self.sims[0]
        self.per_tick = first.profile.per_tick
        self.drive_steps = first.steps_per_control * first.drive_steps_per_physics
        for s in self.sims:
            if (s.profile.per_tick, s.steps_per_control, s.drive_steps_per_physics) != (
                self.per_tick,
                first.steps_per_control,
                first.drive_steps_per_physics,
            ):
                raise ValueError("the simulations of a physics batch need one timing")
        self.backend = MujocoBackend([s.model for s in self.sims], threads)
        # The drives' speeds: each env's TrackDrive points at its row (agvsim.plant.agv).
        self.speeds = np.zeros((n, 2))
        self._rows = [self.speeds[i] for i in range(n)]
        self._alpha = np.zeros((n, 1))
        self._max_dv = np.zeros((n, 1))
        self._limit = np.zeros((n, 1))
        self._scale = np.ones((n, 2))
        self._sigma = np.zeros((n, 1))
        self._z = np.zeros((n, 2))
        self._z_rows = [self._z[i] for i in range(n)]
        self._range_sigma, self._range_max = np.zeros(n), np.zeros(n)
        self._moves = [s.moves_things for s in self.sims]
        # Env-ticks by physics steps taken (a per-tick profile: the straight and the fine ticks).
        self.ticks_by_steps: dict[int, int] = {}
        m = first.model
        self._cam = c = m.camera(names.CAMERA).id
        free = m.joint(names.AGV_FREEJOINT)
        self._qpos = int(m.jnt_qposadr[free.id])
        # The camera's pose follows from the free body's qpos alone when it sits on that body,
        # fixed: MuJoCo's kinematics of a free body carrying the camera give it (_CameraRig).
        on_free_body = int(m.cam_bodyid[c]) == int(free.bodyid[0])
        fixed = int(m.cam_mode[c]) == int(mujoco.mjtCamLight.mjCAMLIGHT_FIXED)
        self._rig = _CameraRig(n) if on_free_body and fixed else None
        for i in range(n):
            self._take(i)

    # --- each env's MjData ------------------------------------------------------------------

    def _take(self, i: int) -> None:
        """The batch takes env ``i`` (state, drive, devices) from its simulation."""
        s = self.sims[i]
        if s.model is not self.backend._models[i]:  # recompiled by a reset
            self.backend.set_models([sim.model for sim in self.sims])
            self._moves[i] = s.moves_things
        s.batch, s.row = self, i
        self.backend.put(i, s._data)
        drive, row = s.drive, self._rows[i]
        if drive.speeds is not row:
            row[:] = drive.speeds
            drive.speeds = row
        self._alpha[i, 0], self._max_dv[i, 0], self._limit[i, 0] = (
            drive.alpha,
            drive.max_dv,
            drive.limit,
        )
        self._scale[i] = s.encoders.scale
        self._sigma[i, 0] = s.encoders.sigma
        self._range_sigma[i], self._range_max[i] = s.ranges.sigma, s.ranges.max_m
        if self._rig is not None:
            self._rig.mount(i, s.model.cam_pos[self._cam], s.model.cam_quat[self._cam])

    def fetch(self, i: int) -> None:
        """Brings env ``i``'s MjData up to the batch's state (its first read after a tick).

        Contacts and sensors as the last step left them, the kinematics and the camera at the
        new state: what :meth:`Simulation.after_tick` leaves.
        """
        s = self.sims[i]
        d = s._data
        self.backend.get(i, d)
        mujoco.mj_kinematics(s.model, d)
        mujoco.mj_camlight(s.model, d)
        s.stale = False

    # --- a tick ----------------------------------------------------------------------------

    def step(self, rows: np.ndarray, commands: np.ndarray) -> None:
        """Applies each row's (left, right) track-speed command for one control period.

        Args:
            rows: (M,) int, the envs to step.
            commands: (M, 2) their commanded track speeds, m/s (after the drive link).
        """
        ids = rows.tolist()
        if not ids:
            return
        sims = self.sims
        for i in ids:
            s = sims[i]
            s.before_tick()
            if not s.stale:
                self._take(i)
        alpha, max_dv, limit = self._alpha[rows], self._max_dv[rows], self._limit[rows]
        target = np.minimum(np.maximum(commands, -limit), limit)
        backend = self.backend
        if self.per_tick:
            v, (mean,) = lag_blocks(self.speeds[rows], target, alpha, max_dv, 1, self.drive_steps)
            self.speeds[rows] = v
            groups: dict[int, list[int]] = {}
            for i, (v_left, v_right) in zip(ids, mean.tolist(), strict=True):
                groups.setdefault(sims[i].set_tick(v_left, v_right), []).append(i)
            for nstep, group in groups.items():
                backend.step(np.array(group), nstep)
                self.ticks_by_steps[nstep] = self.ticks_by_steps.get(nstep, 0) + len(group)
        else:
            first = sims[ids[0]]
            blocks = first.steps_per_control
            v, means = lag_blocks(
                self.speeds[rows], target, alpha, max_dv, blocks, first.drive_steps_per_physics
            )
            self.speeds[rows] = v
            for mean in means:
                for i, (v_left, v_right) in zip(ids, mean.tolist(), strict=True):
                    sims[i].set_speeds(v_left, v_right)
                backend.step(rows, 1)
        moves = self._moves
        for i in ids:
            sims[i].stale = True
            if moves[i]:
                self.fetch(i)
                sims[i].after_tick()

    def odometry(self, rows: np.ndarray) -> np.ndarray:
        """(M, 2) the track encoders' readings of the envs ``rows`` (one noise draw each)."""
        z, sims = self._z_rows, self.sims
        for i in rows.tolist():  # each env's own generator, in Python (see read_ranges)
            sims[i].encoders.draw(z[i])
        return encoder_reading(
            self._scale[rows], self.speeds[rows], self._sigma[rows], self._z[rows]
        )

    # --- the state as arrays -----------------------------------------------------------------

    def free_qpos(self) -> np.ndarray:
        """(N, 7) the AGV free joint's qpos (position, quaternion) of every env."""
        a = self._qpos
        q = self.backend.qpos[:, a : a + 7].copy()
        for i, s in enumerate(self.sims):
            if not s.stale:
                q[i] = s._data.qpos[a : a + 7]
        return q

    def truth(self, rows: np.ndarray, qpos: np.ndarray) -> np.ndarray:
        """(M, 5) time, x, y, yaw and forward speed of the envs ``rows``, the AGV's ground truth.

        :meth:`Simulation.state`'s numbers, bit for bit, from the batch's arrays (the yaw as
        :func:`agvsim.plant.world.yaw_from_quat` works it out, libm's atan2).

        Args:
            rows: (M,) int, the envs.
            qpos: (N, 7) every env's free-joint qpos (:meth:`free_qpos`).
        """
        b, vel = self.backend, self.sims[0]._vel_adr
        out = np.empty((len(rows), 5))
        out[:, 0], out[:, 4] = b.time[rows], b.sensordata[rows, vel]
        for k, i in enumerate(rows.tolist()):
            s = self.sims[i]
            if not s.stale:
                out[k, 0], out[k, 4] = s._data.time, s._data.sensordata[vel]
        q = qpos[rows]
        out[:, 1:3] = q[:, :2]
        out[:, 3] = _yaws(q)
        return out

    def states(self, rows: np.ndarray, qpos: np.ndarray) -> list[AgvState]:
        """:meth:`Simulation.state` of the envs ``rows``, bit for bit, from the batch's arrays.

        Args:
            rows: (M,) int, the envs.
            qpos: (N, 7) every env's free-joint qpos (:meth:`free_qpos`).
        """
        truth = self.truth(rows, qpos)
        gyro = self.sims[0]._gyro_adr + 2
        rate = self.backend.sensordata[rows, gyro]
        for k, i in enumerate(rows.tolist()):
            if not self.sims[i].stale:
                rate[k] = self.sims[i]._data.sensordata[gyro]
        speeds = self.speeds[rows].tolist()
        return [
            AgvState(t, x, y, yaw, v, w, left, right)
            for (t, x, y, yaw, v), w, (left, right) in zip(
                truth.tolist(), rate.tolist(), speeds, strict=True
            )
        ]

    def ranges(self, rows: np.ndarray) -> np.ndarray:
        """(M, K) :meth:`Simulation.range_readings` of the envs ``rows``, in one compiled call."""
        adr = self.sims[0]._range_adr
        raw = self.backend.sensordata[rows][:, adr]
        z = np.empty_like(raw)
        for k, i in enumerate(rows.tolist()):
            s = self.sims[i]
            if not s.stale:
                raw[k] = s._data.sensordata[adr]
            s.ranges.draw(z[k])  # each env's draws, from its own generator
        out = np.empty_like(raw)
        read_ranges(rows, raw, z, self._range_sigma, self._range_max, out)
        return out

    def camera_poses(self, qpos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) lens centres and (N, 9) rotations (MuJoCo's camera frame) of every env.

        As :func:`mujoco.mj_kinematics` and :func:`mujoco.mj_camlight` give them at the state
        now (MuJoCo's own arithmetic, bit for bit: NumPy's differs in the last bit). The envs the
        batch does not hold (not stale: fetched, or moved outside it since their last tick) give
        their MjData's own, which may come from a model the rig has not mounted yet. ``qpos``:
        :meth:`free_qpos`, when the caller has it.
        """
        c = self._cam
        if self._rig is not None:
            pos, mat = self._rig.poses(self.free_qpos() if qpos is None else qpos)
            for i, s in enumerate(self.sims):
                if not s.stale:
                    pos[i], mat[i] = s._data.cam_xpos[c], s._data.cam_xmat[c]
            return pos, mat
        pos, mat = np.zeros((self.n, 3)), np.zeros((self.n, 9))
        for i, s in enumerate(self.sims):  # the camera on a moving mast (the reality gap)
            d = s.data
            pos[i], mat[i] = d.cam_xpos[c], d.cam_xmat[c]
        return pos, mat

    def close(self) -> None:
        """Hands each env's state back to its simulation and lets the threads go."""
        for i, s in enumerate(self.sims):
            if s.stale:
                self.fetch(i)
            s.batch = None
            s.drive.speeds = s.drive.speeds.copy()
        self.backend.close()


@njit(cache=True)
def _yaws(q: np.ndarray) -> np.ndarray:
    """(M,) yaw of (M, 7) free-joint qpos rows: :func:`agvsim.plant.world.yaw_from_quat`'s."""
    out = np.empty(q.shape[0])
    for k in range(q.shape[0]):
        w, x, y, z = q[k, 3], q[k, 4], q[k, 5], q[k, 6]
        out[k] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


class _CameraRig:
    """The AGV's camera on a bare free body, N of them: the cameras' poses from the AGV's qpos.

    MuJoCo's position stage of a model of one free body and the camera, mounted as on the AGV
    (``cam_pos``, ``cam_quat`` per env): the same functions as the AGV model's kinematics and
    camera update, on the same numbers, so the same poses bit for bit, for a microsecond an env
    and no Python per env.
    """

    def __init__(self, n: int) -> None:
        spec = mujoco.MjSpec()
        body = spec.worldbody.add_body(name=names.AGV_BODY)
        body.add_freejoint()
        body.add_geom(size=[0.1, 0.0, 0.0], mass=1.0)
        body.add_camera(name=names.CAMERA)
        model = spec.compile()
        # Every stage but the kinematics off (they have nothing to do here, and cost).
        model.opt.disableflags = _ALL_STAGES_OFF
        # One thread: the work is too small to share (a second thread costs more than it saves).
        self._batch = mujoco.batch.Batch(model, n, 1)
        self._qpos = self._batch.bind("qpos")
        self._pos = self._batch.bind("cam_xpos")
        self._mat = self._batch.bind("cam_xmat")
        self._cam_pos = self._batch.expand("cam_pos")
        self._cam_quat = self._batch.expand("cam_quat")

    def mount(self, i: int, pos: np.ndarray, quat: np.ndarray) -> None:
        """Env ``i``'s camera mount on the body (its model's ``cam_pos``, ``cam_quat``)."""
        self._cam_pos[i, 0] = pos
        self._cam_quat[i, 0] = quat

    def poses(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) lens centres and (N, 9) rotations for the bodies at ``qpos`` ((N, 7))."""
        self._qpos[:] = qpos
        self._batch.forward(None, mujoco.mjtStage.mjSTAGE_POS)
        return self._pos[:, 0].copy(), self._mat[:, 0].copy()
