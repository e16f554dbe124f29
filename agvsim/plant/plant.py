"""The plant: what MuJoCo simulates around the on-board computer.

:class:`Plant` holds the world (drawn by the scenario's randomisation), the physics with the
drive, the faults, and the camera or analytic detector. Per tick it gives the ground truth, the
range readings, a camera frame when one is due (a :class:`~agvsim.records.Capture`: the
measurement and, apart, the ground truth to score it) and, after the step, the track encoders'
readings. It never runs perception: that is the on-board computer's (:mod:`agvsim.onboard`).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from agvsim.plant import reality
from agvsim.plant.faults import FaultInjector, FrameConditions
from agvsim.plant.randomisation import WorldDraw, apply_to_model, draw_world
from agvsim.plant.sensing import SENSORS, AnalyticSensor, RenderedSensor, make_sensor
from agvsim.plant.sensor_kernels import Frames
from agvsim.plant.sim import AgvState, Simulation
from agvsim.records import Capture, InstalledBeacon
from agvsim.scenario import Scenario, landmark_layout


class Plant:
    """The simulated world, the AGV's drive, the faults and the camera.

    Args:
        scenario: a validated scenario (the nominal one; the world may be drawn from it).
        sim_rng, fault_rng, world_rng: generators for the physics noise, the faults' draws and
            the randomisation draw.
        gap_rng: generator for the reality gap's draws (floor, survey, frame clock); None when
            ``reality`` is off (:func:`agvsim.plant.reality.install`).
    """

    def __init__(
        self,
        scenario: Scenario,
        sim_rng: np.random.Generator,
        fault_rng: np.random.Generator,
        world_rng: np.random.Generator,
        gap_rng: np.random.Generator | None = None,
    ) -> None:
        self.draw = self._draw(scenario, world_rng)
        world = self.world = scenario if self.draw is None else self.draw.scenario
        self.sim = Simulation(world, sim_rng)
        if self.draw is not None:
            apply_to_model(self.draw, self.sim.model, self.sim.info.beacons)
        self._installed, self.link = reality.install(world, self.sim, gap_rng)
        self.faults = FaultInjector(world.faults, self.sim, fault_rng)
        self.sensor: RenderedSensor | AnalyticSensor | None = None
        self.camera_period = scenario.camera_period_s
        self._next_frame_s = 0.0
        self._view: mujoco.Renderer | None = None
        # The analytic sensor of the last run, kept by reset for mount_sensor: (key, model, it).
        self._spare: tuple | None = None
        self._sensor_key: tuple = ()

    @staticmethod
    def _draw(scenario: Scenario, world_rng: np.random.Generator) -> WorldDraw | None:
        """The randomisation's draw of the world, or None when it is off."""
        if not scenario.randomisation.active:
            return None
        return draw_world(scenario, len(landmark_layout(scenario)), world_rng)

    @property
    def model(self) -> mujoco.MjModel:
        """The MuJoCo model (for building the on-board map and camera mount once)."""
        return self.sim.model

    @property
    def beacons(self) -> list[InstalledBeacon]:
        """The world's beacons, as installed (off the layout by the survey error, if any)."""
        return self._installed

    @property
    def nominal_beacons(self) -> list[InstalledBeacon]:
        """The beacons as the layout (the AGV's map) has them."""
        return self.sim.info.beacons

    def mount_sensor(self, name: str, rng: np.random.Generator) -> None:
        """Fits the named sensor."""
        if name not in SENSORS:
            raise ValueError(f"unknown sensor {name!r}; expected one of {SENSORS}")
        world = reality.sensed_world(self.world)  # the true lens, if it is not the camera's
        key = (name, world.camera, world.perception, world.corridor, world.faults, self.beacons)
        spare = self._spare
        self._spare = None
        if spare is not None and spare[0] == key and spare[1] is self.sim.model:
            # The analytic sensor of the last run, in the same world (a new start pose only):
            # it holds nothing of that run but its generator, which is new.
            self.sensor = spare[2]
            self.sensor.reuse(rng)
        else:
            self.sensor = make_sensor(name, world, self.sim.model, self.beacons, rng)
        self._sensor_key = key

    # --- per tick ---------------------------------------------------------------------------

    def begin_tick(self, t: float) -> list[tuple[float, float]]:
        """Puts the faults in force at ``t`` into the world.

        Returns:
            The jumps of the on-board estimate due at ``t`` (the kidnap fault).
        """
        self.faults.update(t)
        return self.faults.estimate_jumps(t)

    def truth(self) -> AgvState:
        """The AGV's ground-truth state."""
        return self.sim.state()

    def frame_conditions(self, t: float, exposure_s: float) -> tuple[FrameConditions | None, bool]:
        """Whether the camera frame of the control tick at ``t`` is due, and its conditions.

        Args:
            t: the tick's time (the camera runs on the control clock).
            exposure_s: the simulated time of the exposure (for the faults in force).

        Returns:
            (conditions, dropped): the frame's faults (None when no frame is due or it was
            dropped) and whether a due frame was dropped on its way to the on-board computer.
        """
        if self.sensor is None or t + 1e-9 < self._next_frame_s:
            return None, False
        self._next_frame_s += self.camera_period
        conditions = self.faults.frame(exposure_s)
        if conditions.dropped:
            return None, True
        return conditions, False

    def capture(self, t: float, exposure_s: float) -> tuple[Capture | None, bool]:
        """The camera frame of the control tick at ``t``, when one is due.

        A batch's envs take theirs together (:meth:`agvsim.plant.batch.PlantBatch.capture`).

        Args:
            t: the tick's time (the camera runs on the control clock).
            exposure_s: the simulated time of the exposure (for the faults in force).

        Returns:
            (capture, dropped): the capture (None when no frame is due or it was dropped) and
            whether a due frame was dropped on its way to the on-board computer.
        """
        conditions, dropped = self.frame_conditions(t, exposure_s)
        if conditions is None or self.sensor is None:
            return None, dropped
        return self.link.stamped(self.sensor.capture(self.sim.data, conditions)), False

    def analytic_frame(self, t: float, exposure_s: float) -> tuple[float, Frames | None, bool]:
        """:meth:`capture` of the analytic sensor, as the frame's time stamp and its one row.

        Returns:
            (stamp, frames, dropped): the measurement's time, the frame as the one row of
            :class:`~agvsim.plant.sensor_kernels.Frames` (None when no frame is due or it was
            dropped), and whether a due frame was dropped.
        """
        conditions, dropped = self.frame_conditions(t, exposure_s)
        if conditions is None:
            return exposure_s, None, dropped
        assert isinstance(self.sensor, AnalyticSensor)
        frames = self.sensor.frames(self.sim.data, conditions)
        return self.link.stamp(exposure_s), frames, False

    @property
    def next_frame_s(self) -> float:
        """When the next camera frame is due (the camera runs on the control clock)."""
        return self._next_frame_s

    def fault_labels(self, t: float) -> str:
        """The faults in force at ``t`` (``index:kind``, space-separated; empty: none)."""
        return self.faults.labels(t)

    def link_delay_s(self, t: float) -> float:
        """Extra serial-link delay (a fault) of a result sent at ``t``."""
        return self.faults.extra_delay_s(t)

    def ranges(self) -> np.ndarray:
        """The range sensors' readings (m, inf = no return)."""
        return self.sim.range_readings()

    def step(self, t: float, command: tuple[float, float]) -> tuple[float, float]:
        """Applies the track-speed command for one control period started at ``t``.

        Returns:
            The (left, right) track encoders' readings over the period (with their faults).
        """
        self.sim.step(*self.link.command(*command))
        odo = self.sim.odometry()
        scale_left, scale_right = self.faults.odometry_scale(t)
        return self.link.encoders(odo.left_mps * scale_left, odo.right_mps * scale_right)

    def blocking_contact(self) -> str | None:
        """The wall or obstacle the AGV touches, or None."""
        return self.sim.blocking_contact()

    def third_person_view(self, width: int = 320, height: int = 240) -> np.ndarray:
        """An RGB image of the AGV from behind and above (for an env's ``render``)."""
        if self._view is None:
            self._view = mujoco.Renderer(self.sim.model, height, width)
        cam = mujoco.MjvCamera()
        s = self.sim.state()
        cam.lookat[:] = [s.x_m, s.y_m, 0.3]
        cam.distance, cam.elevation, cam.azimuth = 3.5, -30.0, math.degrees(s.yaw_rad) + 180.0
        self._view.update_scene(self.sim.data, camera=cam)
        return self._view.render().copy()

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far, by name."""
        return self.sim.warnings()

    def close(self) -> None:
        """Frees the renderers."""
        if self._view is not None:
            self._view.close()
            self._view = None
        if self.sensor is not None:
            self.sensor.close()

    # --- a new run without recompiling ---------------------------------------------------------

    def reset(
        self,
        scenario: Scenario,
        sim_rng: np.random.Generator,
        fault_rng: np.random.Generator,
        world_rng: np.random.Generator,
        gap_rng: np.random.Generator | None = None,
    ) -> bool:
        """Starts a new run of ``scenario`` (the nominal one) in place.

        The same as a new ``Plant(scenario, ...)`` with these generators: a new draw of the
        world, the physics reset (:meth:`Simulation.reset`: the model rewritten, not recompiled,
        when the draw leaves the geometry as it is, which every randomisation range does), the
        draw's light and colours written into it, the faults anew. The sensor is taken off: mount
        one again (:meth:`mount_sensor`).

        Returns:
            True when the model was rewritten, False when it was recompiled (a new model
            object: whatever was built on the old one must be built again).
        """
        self.draw = self._draw(scenario, world_rng)
        world = self.world = scenario if self.draw is None else self.draw.scenario
        old_model = self.sim.model
        rewritten = self.sim.reset(world, sim_rng)
        if self.draw is not None:
            apply_to_model(self.draw, self.sim.model, self.sim.info.beacons)
        self._installed, self.link = reality.install(world, self.sim, gap_rng)
        self.faults = FaultInjector(world.faults, self.sim, fault_rng)
        if isinstance(self.sensor, AnalyticSensor):
            self._spare = (self._sensor_key, old_model, self.sensor)  # mount_sensor may reuse it
        elif self.sensor is not None:
            self.sensor.close()
        self.sensor = None
        if not rewritten and self._view is not None:
            self._view.close()
            self._view = None
        self._next_frame_s = 0.0
        return rewritten
