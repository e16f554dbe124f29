"""The physics side of the loop: the MuJoCo world, the track drive and the on-board sensors.

:class:`Simulation` advances the world one control period at a time for a commanded pair of track
speeds and reports ground truth and sensor readings as plain values. It knows nothing of perception,
control or output files. How finely it integrates is the scenario's physics profile
(:mod:`agvsim.timing`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from agvsim import constants as names
from agvsim.plant.agv import OdometryReading, RangeSensors, TrackDrive, TrackEncoders
from agvsim.plant.appearance import People
from agvsim.plant.reality import MOUNT_FIELDS
from agvsim.plant.world import OBSTACLE_PARKING_Z_M, build_model, yaw_from_quat
from agvsim.scenario import Scenario
from agvsim.timing import DRIVE_STEP_S, PROFILES, divides, resolve_profile

if TYPE_CHECKING:
    from agvsim.plant.physics import PhysicsBatch

_SENSORS_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)


@dataclass(frozen=True)
class AgvState:
    """Ground truth of the AGV at one instant.

    Attributes:
        t_s: simulated time.
        x_m, y_m, yaw_rad: pose of the body frame in the world frame.
        speed_mps: forward speed (body x) of the body frame over the ground.
        yaw_rate_rps: yaw rate about +z.
        track_left_mps, track_right_mps: actual track speeds (motor output).
    """

    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float
    yaw_rate_rps: float
    track_left_mps: float
    track_right_mps: float


class Simulation:
    """The world of one scenario, stepped at the physics rate of its profile.

    The drive model runs at the physics step, or a whole fraction of it no longer than
    :data:`agvsim.timing.DRIVE_STEP_S` (2 ms: two drive steps per 4 ms physics step). MuJoCo
    computes the sensors on the last physics step of a tick only (they are read once a tick);
    after the tick the kinematics and the camera pose are brought up to the new state, so the
    camera and ray casts see the AGV where its ``qpos`` says. Sensor values (speed, gyro, ranges)
    are those of MuJoCo's last step, as MuJoCo gives them: one physics step old.

    Args:
        scenario: a validated scenario; an ``auto`` profile is resolved for physics alone
            (:func:`agvsim.timing.resolve_profile`; the loop resolves it for its sensor first).
        rng: the run's generator; the sensors draw from children spawned from it.
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        scenario = resolve_profile(scenario, None)
        self.scenario = scenario
        self.profile = PROFILES[scenario.timing.profile]
        self.model, self.info = build_model(scenario)
        self._data = mujoco.MjData(self.model)
        # The physics batch this simulation is an env of, if any (agvsim.plant.physics): its row
        # there, and whether the batch's state is newer than ``_data`` (``data`` fetches it).
        self.batch: PhysicsBatch | None = None
        self.row = 0
        self.stale = False
        m = self.model
        self.drive_steps_per_physics = max(1, round(m.opt.timestep / DRIVE_STEP_S))
        self._new_devices(scenario, rng)
        self.steps_per_control = scenario.physics_steps_per(scenario.timing.control_period_s)
        self._set_fine_steps(scenario)
        # The compiled world, before any run changes it (for reset): a copy of every model array
        # (about 1 ms; compiling the world again took 6).
        self._pristine = [(live, live.copy()) for live in map(m.__getattribute__, _model_arrays(m))]
        v = m.vis
        self._pristine_vis = (v.global_.offwidth, v.global_.offheight, v.quality.offsamples)

        # Views into the model, taken once (each attribute access builds a new wrapper).
        self._opt = m.opt
        self._surfacevel = m.geom_surfacevel
        # The pads of each track (its geoms on the floor): a slice of geom ids each (agv.xml
        # lists them side by side).
        self._track_left = _id_slice(m, names.TRACK_LEFT_PADS)
        self._track_right = _id_slice(m, names.TRACK_RIGHT_PADS)
        # Each track's pads' surface velocity along x: views into the model (set_speeds).
        self._pad_speeds = (
            self._surfacevel[self._track_left, 0],
            self._surfacevel[self._track_right, 0],
        )
        agv_body = m.body(names.AGV_BODY).id
        self._qpos = m.jnt_qposadr[m.joint(names.AGV_FREEJOINT).id]
        self._vel_adr = m.sensor_adr[m.sensor("base_vel").id]
        self._gyro_adr = m.sensor_adr[m.sensor("base_gyro").id]
        range_adr = [int(m.sensor_adr[m.sensor(s).id]) for s in names.RANGE_SENSORS]
        first = range_adr[0]
        # One slice when the rangefinders sit side by side in sensordata (they do: agv.xml).
        contiguous = range_adr == list(range(first, first + len(range_adr)))
        self._range_adr = slice(first, first + len(range_adr)) if contiguous else range_adr
        self._agv_geoms = frozenset(np.flatnonzero(m.geom_bodyid == agv_body).tolist())
        self._blocking_geoms = frozenset(
            i
            for i in range(m.ngeom)
            if m.geom(i).name.startswith(
                (names.WALL_PREFIX, names.OBSTACLE_PREFIX, names.PERSON_PREFIX)
            )
        )
        self._obstacle_mocap = [
            m.body_mocapid[m.body(names.obstacle(i)).id] for i in range(len(scenario.obstacles))
        ]
        # The pedestrians (agvsim.plant.appearance), placed per tick like the obstacles.
        self._people = People(scenario.appearance.people, m)
        # How near a wall the body origin must be for the AGV to touch it within a tick: its
        # geoms' reach in xy, with room for a period's travel (0.05 m) and 0.05 m to spare.
        geoms = np.flatnonzero(m.geom_bodyid == agv_body)
        reach = np.hypot(m.geom_pos[geoms, 0], m.geom_pos[geoms, 1]) + m.geom_rbound[geoms]
        self.wall_reach_m = float(reach.max()) + 0.1
        # Obstacles and people can be touched anywhere.
        self.touches_anywhere = bool(scenario.obstacles or scenario.appearance.people)
        self._place_obstacles()
        self._people.place(self.data)
        self._patches: np.ndarray | None = None  # friction patches (set_friction_patches)
        mujoco.mj_forward(m, self.data)

    @property
    def time_s(self) -> float:
        """Simulated time."""
        if self.stale:
            assert self.batch is not None
            return float(self.batch.backend.time[self.row])
        return float(self._data.time)

    def _place_obstacles(self) -> bool:
        """Puts each obstacle where it is now (present or parked); True if any moved."""
        t = self.data.time + 1e-9
        moved = False
        for ob, mocap, pose in zip(
            self.scenario.obstacles, self._obstacle_mocap, self.info.obstacle_poses, strict=True
        ):
            present = t >= ob.appear_s and (ob.disappear_s is None or t < ob.disappear_s)
            z = pose[2] if present else OBSTACLE_PARKING_Z_M
            moved = moved or self.data.mocap_pos[mocap][2] != z
            self.data.mocap_pos[mocap] = (pose[0], pose[1], z)
        return moved

    def step(self, left_cmd_mps: float, right_cmd_mps: float) -> None:
        """Advances one control period with the given track-speed commands.

        Obstacles appear and disappear at control-period boundaries. The tick's sequence is
        :meth:`before_tick`, the drive, :meth:`set_tick` (or :meth:`set_speeds` before each
        step of the reference), the integration and :meth:`after_tick`: the same methods a
        :class:`~agvsim.plant.physics.PhysicsBatch` runs for each of its envs, with the drives
        advanced at once and the integration on its threads.
        """
        d = self.data  # an env of a physics batch: its state fetched (the batch takes it back)
        self.before_tick()
        m, opt = self.model, self._opt
        n, per_step = self.steps_per_control, self.drive_steps_per_physics
        flags = opt.disableflags
        if self.profile.per_tick:
            n = self.set_tick(*self.drive.advance(left_cmd_mps, right_cmd_mps, n * per_step))
            if n > 1:
                opt.disableflags = flags | _SENSORS_OFF
                mujoco.mj_step(m, d, n - 1)
                opt.disableflags = flags
            mujoco.mj_step(m, d)
        else:
            # The reference: the exact track speeds before every step, as MuJoCo always had them.
            speeds = self.drive.advance_in_blocks(left_cmd_mps, right_cmd_mps, n, per_step)
            opt.disableflags = flags | _SENSORS_OFF
            for k, (v_left, v_right) in enumerate(speeds):
                if k == n - 1:
                    opt.disableflags = flags
                self.set_speeds(v_left, v_right)
                mujoco.mj_step(m, d)
        self.after_tick()

    # --- the parts of a tick (shared with agvsim.plant.physics.PhysicsBatch) ------------------

    def before_tick(self) -> None:
        """What the world needs before a tick's integration: the pads' friction patches."""
        if self._patches is not None:
            self._pad_friction()

    def set_speeds(self, v_left: float, v_right: float) -> None:
        """Writes the track speeds into the pads' surface velocity.

        A surface moving -x pushes the body +x: a track speed v is a surface velocity -v.
        """
        left, right = self._pad_speeds
        left.fill(-v_left)
        right.fill(-v_right)

    def set_tick(self, v_left: float, v_right: float) -> int:
        """Sets a per-tick profile's tick: the mean track speeds and the step; its step count.

        A sharp turn takes the finer step (timing.PhysicsProfile.fine_step_s).
        """
        self.set_speeds(v_left, v_right)
        if not self._fine_steps:
            return self.steps_per_control
        fine = abs(v_left - v_right) > self.profile.fine_above_mps
        if fine != self._fine:  # the options change with the step only
            self._fine = fine
            opt = self._opt
            opt.timestep = self._fine_step_s if fine else self._step_s
            for option, coarse_value, fine_value in self._fine_options:
                setattr(opt, option, fine_value if fine else coarse_value)
        return self._fine_steps if fine else self.steps_per_control

    @property
    def moves_things(self) -> bool:
        """Whether :meth:`after_tick` places obstacles or pedestrians.

        (Otherwise it only brings the kinematics up to the new state.)
        """
        return bool(self._obstacle_mocap) or bool(self._people.people)

    def after_tick(self) -> None:
        """Places the obstacles and pedestrians; brings the kinematics to the new state."""
        m, d = self.model, self._data
        moved = bool(self._obstacle_mocap) and self._place_obstacles()
        moved = self._people.place(d) or moved
        if moved or (self._obstacle_mocap and not self.profile.per_tick):
            # The reference's way with obstacles (it also warm-starts the next step); fast's when
            # one appears or goes, so that the range sensors see it at once.
            mujoco.mj_forward(m, d)
        else:
            # mj_step leaves positions as they were before its last integration: bring the
            # bodies, geoms (moved obstacles too) and the camera up to the new qpos.
            mujoco.mj_kinematics(m, d)
            mujoco.mj_camlight(m, d)

    # --- in a physics batch ---------------------------------------------------------------

    @property
    def data(self) -> mujoco.MjData:
        """The MuJoCo data, current.

        In a physics batch the batch holds the state between ticks: the first read after a tick
        fetches it (:meth:`agvsim.plant.physics.PhysicsBatch.fetch`), and the batch takes it
        back, with whatever was written into it, before the env's next tick.
        """
        if self.stale:
            assert self.batch is not None
            self.batch.fetch(self.row)
        return self._data

    @property
    def held_data(self) -> mujoco.MjData:
        """The MuJoCo data as last fetched, not fetched again (for what the AGV does not move).

        In a physics batch it is a tick old, but for the world around the AGV: the beacons,
        the fault bodies (a fault moves them on the fetched state:
        :meth:`agvsim.plant.faults.FaultInjector.update` reads :attr:`data`) and the obstacles
        and pedestrians (their envs are fetched every tick) are where they are now; the AGV, its
        camera, the time, contacts and sensors are not.
        """
        return self._data

    def _set_fine_steps(self, scenario: Scenario) -> None:
        """The finer step of sharp turns (:class:`agvsim.timing.PhysicsProfile`), if any.

        The profile's, when the scenario's step is the profile's own and the fine step divides
        the control period.
        """
        profile, step = self.profile, self.model.opt.timestep
        fine = profile.fine_step_s
        own = scenario.timing.physics_step_s in (None, profile.step_s)
        period = scenario.timing.control_period_s
        usable = profile.per_tick and fine is not None and own and divides(period, fine)
        self._step_s = step
        self._fine_step_s = fine if usable else step
        self._fine_steps = round(period / fine) if usable else 0
        opt = self.model.opt
        self._fine_options = [
            (name, getattr(opt, name), value) for name, value in profile.fine_options if usable
        ]
        self._fine = False  # the model holds the coarse step and options (set_tick)

    def set_friction_patches(self, patches: np.ndarray) -> None:
        """Sets the floor's friction patches for this run.

        (:func:`agvsim.plant.reality.friction_patches` draws them.)

        Args:
            patches: (N, 5) rows (x_min, x_max, y_min, y_max, friction); the last row covering a
                point wins. The model must give the pads priority over the floor
                (``reality.friction`` on: :func:`agvsim.plant.reality.build_into`).
        """
        m = self.model
        pads = np.r_[np.arange(m.ngeom)[self._track_left], np.arange(m.ngeom)[self._track_right]]
        self._patches = np.asarray(patches, dtype=np.float64).reshape(-1, 5)
        self._pads = pads
        self._floor = m.geom(names.FLOOR_GEOM).id
        self._floor_mu = float(m.geom_friction[self._floor, 0])  # as built: agv.track_friction
        self._pad_friction()

    def _pad_friction(self) -> None:
        """Each pad's sliding friction from the patch under its centre, for the tick to come.

        The floor's where no patch is under it. The pads move 2.4 cm a tick at 0.6 m/s, a patch is
        metres wide.

        Scaled by the floor's friction now over as built: the ``track_slip`` fault scales the
        floor and pads alike, and the pads' contacts take the pads' friction.
        """
        m, p = self.model, self._patches
        xy = self.data.geom_xpos[self._pads, :2]
        x, y = xy[:, 0:1], xy[:, 1:2]
        inside = (x >= p[:, 0]) & (x < p[:, 1]) & (y >= p[:, 2]) & (y < p[:, 3])  # (pads, N)
        last = p.shape[0] - 1 - np.argmax(inside[:, ::-1], axis=1)
        mu = np.where(inside.any(axis=1), p[last, 4], self._floor_mu)
        share = m.geom_friction[self._floor, 0] / self._floor_mu
        m.geom_friction[self._pads, 0] = mu * share

    def state(self) -> AgvState:
        """Ground truth now."""
        if self.stale:  # the batch's arrays (the fields a step leaves as a serial one does)
            assert self.batch is not None
            backend, i = self.batch.backend, self.row
            t, qpos, sensors = float(backend.time[i]), backend.qpos[i], backend.sensordata[i]
        else:
            d = self._data
            t, qpos, sensors = d.time, d.qpos, d.sensordata
        q = qpos[self._qpos : self._qpos + 7].tolist()
        return AgvState(
            t_s=t,
            x_m=q[0],
            y_m=q[1],
            yaw_rad=yaw_from_quat(q[3:7]),
            speed_mps=float(sensors[self._vel_adr]),
            yaw_rate_rps=float(sensors[self._gyro_adr + 2]),
            track_left_mps=self.drive.left_mps,
            track_right_mps=self.drive.right_mps,
        )

    def odometry(self) -> OdometryReading:
        """Reads the track encoders (one noise draw per call)."""
        return self.encoders.read(self.drive.left_mps, self.drive.right_mps)

    def range_readings(self) -> np.ndarray:
        """Range sensors in :data:`agvsim.constants.RANGE_SENSORS` order: (5,) float64, m."""
        if self.stale:
            assert self.batch is not None
            return self.ranges.read(self.batch.backend.sensordata[self.row, self._range_adr])
        return self.ranges.read(self._data.sensordata[self._range_adr])

    def blocking_contact(self) -> str | None:
        """Name of a wall or obstacle geom the AGV touches, or None.

        The first such contact in MuJoCo's order. Most ticks hold only the tracks' contacts with
        the floor: one set test on the contacts' geoms settles them.
        """
        d = self.data
        ncon = d.ncon
        if ncon == 0:
            return None
        geoms = d.contact.geom[:ncon]
        blocking, agv = self._blocking_geoms, self._agv_geoms
        if blocking.isdisjoint(geoms.ravel().tolist()):
            return None
        for g1, g2 in geoms.tolist():
            other = g2 if g1 in agv else (g1 if g2 in agv else -1)
            if other in blocking:
                return self.model.geom(other).name
        return None

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far, by name (empty when none)."""
        return {
            mujoco.mjtWarning(i).name: int(w.number)
            for i, w in enumerate(self.data.warning)
            if w.number > 0
        }

    # --- a new run without recompiling ---------------------------------------------------------

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> bool:
        """Starts a new run in place, as a new ``Simulation(scenario, rng)`` would.

        Where ``scenario`` builds the same geometry as the compiled one (it may differ in the
        start pose, the camera's lens and noise: what the randomisation draws), the model is not
        recompiled: every model array is rewritten from a pristine copy (undoing the track
        speeds, faults and model-level draws of the last run), the start pose is written into the
        AGV body and ``qpos0``, and ``mj_setConst`` recomputes what depends on it; the data are
        reset. The result equals a freshly compiled model bit for bit (tests/test_envs.py).
        Otherwise the world is compiled again.

        Returns:
            True when the model was rewritten, False when it was recompiled.
        """
        scenario = resolve_profile(scenario, None)
        if not hasattr(self, "_geometry"):
            self._geometry = geometry_key(self.scenario)
        if geometry_key(scenario) != self._geometry:
            del self._geometry
            batch, row = self.batch, self.row
            self.__init__(scenario, rng)  # type: ignore[misc]
            # Still the batch's env: it takes the new model and state at the env's next tick.
            self.batch, self.row = batch, row
            return False
        self.scenario = scenario
        self.profile = PROFILES[scenario.timing.profile]
        m, d = self.model, self.data
        m.opt.timestep = self._step_s  # a sharp turn of the last run may have left the fine one
        for option, coarse_value, _ in self._fine_options:
            setattr(m.opt, option, coarse_value)
        self._fine = False
        for live, pristine in self._pristine:
            np.copyto(live, pristine)
        # The camera sizes the offscreen buffer for its lens (agvsim.plant.camera): as compiled.
        vis, compiled = m.vis, self._pristine_vis
        vis.global_.offwidth, vis.global_.offheight = compiled[0], compiled[1]
        vis.quality.offsamples = compiled[2]
        start = scenario.agv.start
        body = m.body(names.AGV_BODY).id
        yaw = math.radians(start.yaw_deg)
        quat = np.array([math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)])
        mujoco.mju_normalize4(quat)  # as the compiler does
        m.body_pos[body] = (start.x_m, start.y_m, 0.0)
        m.body_quat[body] = quat
        m.qpos0[self._qpos : self._qpos + 3] = m.body_pos[body]
        m.qpos0[self._qpos + 3 : self._qpos + 7] = m.body_quat[body]
        m.qpos_spring[self._qpos : self._qpos + 7] = m.qpos0[self._qpos : self._qpos + 7]
        mujoco.mj_resetData(m, d)
        mujoco.mj_setConst(m, d)
        mujoco.mj_resetData(m, d)
        self._new_devices(scenario, rng)
        self._place_obstacles()
        self._people.place(d)
        self._patches = None
        mujoco.mj_forward(m, d)
        return True

    def _new_devices(self, scenario: Scenario, rng: np.random.Generator) -> None:
        """The drive (tracks at rest), the encoders and the range sensors, drawing from ``rng``."""
        odo_rng, range_rng = rng.spawn(2)
        self.drive = TrackDrive(
            scenario.agv.motor,
            self.model.opt.timestep / self.drive_steps_per_physics,
            scenario.control.track_speed_limit_mps,
        )
        self.encoders = TrackEncoders(scenario.agv.odometry, odo_rng)
        self.ranges = RangeSensors(scenario.agv.range_sensors, range_rng)


_MODEL_ARRAYS: list[str] = []


def _model_arrays(m: mujoco.MjModel) -> list[str]:
    """The names of the model's array fields (the same for every model; looked up once)."""
    if not _MODEL_ARRAYS:
        _MODEL_ARRAYS.extend(
            n for n in dir(m) if not n.startswith("_") and isinstance(getattr(m, n), np.ndarray)
        )
    return _MODEL_ARRAYS


def _id_slice(m: mujoco.MjModel, geoms: tuple[str, ...]) -> slice:
    """The geom ids of ``geoms`` as a slice (they must be consecutive, in this order)."""
    ids = [m.geom(g).id for g in geoms]
    if ids != list(range(ids[0], ids[0] + len(ids))):
        raise RuntimeError(f"geoms {geoms} are not consecutive in the model")
    return slice(ids[0], ids[-1] + 1)


def geometry_key(scenario: Scenario) -> dict:
    """What of a scenario the compiled world depends on.

    All but the start pose, the camera (of which only its height and true mount are built into
    the model) and the perception.
    """
    data = scenario.model_dump()
    data["agv"]["start"] = None
    data["camera"] = {k: data["camera"][k] for k in ("height_m", *MOUNT_FIELDS)}
    data["perception"] = None  # the on-board side: nothing of it is built into the world
    return data
