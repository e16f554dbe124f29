"""The loop: physics → camera → perception → (delivery over the serial link) → commands → physics.

:class:`Loop` advances one control period per :meth:`Loop.tick` and returns what happened as a
:class:`Tick`. Perception runs at the camera rate on the frame exposed at the tick; its result
reaches the on-board computer ``perception_latency_frames`` camera periods plus the serial delay
later, and is carried forward to the current tick with the track odometry (dead reckoning).
The scenario's faults act on the world, the frames and the links (:mod:`agvsim.faults`); its
randomisation draws the world the AGV meets (:mod:`agvsim.randomisation`). When no vision fix
has reached the controller for ``control.localisation_timeout_s`` the loop stops the AGV
(status ``localisation_lost``) until one does. Simulated time never depends on the wall clock.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from agvsim import constants as names
from agvsim.control.manual import ManualSchedule
from agvsim.control.navigator import Navigator, NavigatorSettings, OperatorAction
from agvsim.control.path import PathErrors
from agvsim.control.pid import IncrementalGains
from agvsim.faults import FaultInjector
from agvsim.perception.geometry import wrap
from agvsim.perception.localiser import PoseEstimate, propagate_pose
from agvsim.randomisation import WorldDraw, apply_to_model, draw_world
from agvsim.scenario import Scenario, landmark_layout
from agvsim.sensing import SENSORS, SensedFrame, make_sensor
from agvsim.sim import AgvState, Simulation
from agvsim.timing import resolve_profile


def make_navigator(scenario: Scenario) -> Navigator:
    """The navigator the scenario's control section describes (operator actions when semi)."""
    c = scenario.control
    rate = None if c.max_turn_rate_dps is None else math.radians(c.max_turn_rate_dps)
    settings = NavigatorSettings(
        base_speed_mps=c.base_speed_mps, k1=c.K1, k2=c.K2,
        gains=IncrementalGains(*c.pid.incremental()), track_speed_limit_mps=c.track_speed_limit_mps,
        stop_distance_m=c.protective_stop_distance_m, resume_clearance_m=c.resume_clearance_m,
        turn_speed_mps=c.turn_speed_mps, approach_decel_mps2=c.approach_decel_mps2,
        control_period_s=scenario.timing.control_period_s,
        max_turn_rate_rps=rate,
        gauge_m=scenario.perception.effective_gauge_m,
    )  # fmt: skip
    operator = []
    if scenario.mode == "semi_automatic":
        operator = [
            OperatorAction(op.t_s, op.action, op.speed_mps)
            for op in scenario.semi_automatic.commands
        ]
    return Navigator(scenario.path(), settings, operator)


def manual_schedule(scenario: Scenario) -> ManualSchedule:
    """The scenario's manual track-speed schedule."""
    return ManualSchedule(
        [c.t_s for c in scenario.manual.schedule],
        [(c.left_mps, c.right_mps) for c in scenario.manual.schedule],
    )


@dataclass(frozen=True)
class Tick:
    """One control tick.

    Attributes:
        state: ground truth at the tick.
        errors: ground-truth path errors.
        command: (left, right) track-speed command applied until the next tick.
        estimate: the on-board pose estimate at the tick (delivered and carried forward), or None.
        n_beacons: beacons measured in the last delivered frame (None without perception).
        odometry: encoder readings (left, right) over the previous period.
        ranges: range-sensor readings (m, inf = no return).
        status: what the mode logic did (``manual``, ``following``, ``turning``,
            ``protective_stop``, ``operator_stop``, ``waiting_for_fix``, ``localisation_lost``,
            ``goal``, ``external``).
        frame: the frame sensed at this tick, if one was.
        fix_age_s: time since the exposure of the last vision fix that reached the controller
            (None without perception).
        faults: the faults in force (``index:kind``, space-separated; empty: none).
        relocalised: the frame sensed at this tick relocalised the AGV from vision alone after
            its estimate had stopped being trusted (the run's first fix does not count).
    """

    state: AgvState
    errors: PathErrors
    command: tuple[float, float]
    estimate: np.ndarray | None
    n_beacons: int | None
    odometry: tuple[float, float]
    ranges: np.ndarray
    status: str
    frame: SensedFrame | None = None
    fix_age_s: float | None = None
    faults: str = ""
    relocalised: bool = False


FRAME_COLUMNS = (
    "t", "n_candidates", "n_beacons", "beacon_ids", "groups", "fix", "x_fix", "y_fix", "yaw_fix",
    "x_est", "y_est", "yaw_est", "position_err_m", "heading_err_rad", "pixel_err_max_px",
    "reinits", "relocalised",
)  # fmt: skip


@dataclass
class PerceptionStats:
    """Per-frame diagnostics of perception against ground truth, accumulated over a run.

    ``rows`` holds one row per camera frame in :data:`FRAME_COLUMNS` order (``frames.csv``).
    """

    frames: int = 0
    frames_without_fix: int = 0
    frames_dropped: int = 0
    reinits: int = 0
    relocalisations: int = 0
    first_fix_s: float | None = None
    pixel_errors: list[float] = field(default_factory=list)
    position_errors: list[float] = field(default_factory=list)
    heading_errors: list[float] = field(default_factory=list)
    rows: list[list] = field(default_factory=list)

    def add(self, frame: SensedFrame, truth: AgvState) -> bool:
        """Scores one frame against the ground truth at its exposure.

        Returns:
            Whether the frame relocalised the AGV (a search fix after the first fix).
        """
        out = frame.output
        self.frames += 1
        self.reinits += out.reinits
        relocalised = out.relocalised and self.first_fix_s is not None
        self.relocalisations += relocalised
        if out.fix is None:
            self.frames_without_fix += 1
        elif self.first_fix_s is None:
            self.first_fix_s = truth.t_s
        errors = []
        for b in out.beacons:
            gt = frame.truth_uv[b.id]
            if gt is not None:
                errors.append(float(math.hypot(b.uv[0] - gt[0], b.uv[1] - gt[1])))
        self.pixel_errors += errors
        pos = head = None
        if out.estimate is not None:
            e = out.estimate.pose
            pos = math.hypot(e[0] - truth.x_m, e[1] - truth.y_m)
            head = wrap(e[2] - truth.yaw_rad)
            self.position_errors.append(pos)
            self.heading_errors.append(head)
        fix = out.fix.pose if out.fix is not None else (None, None, None)
        est = out.estimate.pose if out.estimate is not None else (None, None, None)
        self.rows.append([
            round(truth.t_s, 9), len(out.candidates), len(out.beacons),
            " ".join(str(b.id) for b in out.beacons), " ".join(map(str, out.groups)),
            int(out.fix is not None), *map(_opt_float, fix), *map(_opt_float, est), pos, head,
            max(errors) if errors else None, out.reinits, int(relocalised),
        ])  # fmt: skip
        return relocalised

    def summary(self) -> dict[str, float | int | None]:
        """The run's perception metrics for ``summary.json``."""

        def rms(values: list[float]) -> float | None:
            return float(np.sqrt(np.mean(np.square(values)))) if values else None

        heading = rms(self.heading_errors)
        return {
            "localisation_rms_m": rms(self.position_errors),
            "localisation_max_m": max(self.position_errors) if self.position_errors else None,
            "localisation_heading_rms_deg": None if heading is None else math.degrees(heading),
            "beacon_pixel_rms_px": rms(self.pixel_errors),
            "tracker_reinits": self.reinits,
            "relocalisations": self.relocalisations,
            "first_fix_s": self.first_fix_s,
            "frames": self.frames,
            "frames_without_fix": self.frames_without_fix,
            "frames_dropped": self.frames_dropped,
        }


def _opt_float(value: float | None) -> float | None:
    return None if value is None else float(value)


class Loop:
    """The simulated AGV with its sensor, perception and mode logic.

    Args:
        scenario: a validated scenario.
        sensor: ``"rendered"``, ``"analytic"`` or None (no perception at all).
        rng: the run's generator (split between physics noise, sensor and perception, faults
            and the randomisation draw).
    """

    def __init__(self, scenario: Scenario, sensor: str | None, rng: np.random.Generator) -> None:
        if sensor is not None and sensor not in SENSORS:
            raise ValueError(f"unknown sensor {sensor!r}; expected one of {SENSORS}")
        scenario = resolve_profile(scenario, sensor)  # the physics profile (agvsim.timing)
        self.scenario = scenario
        sim_rng, sensor_rng = rng.spawn(2)
        fault_rng, world_rng = rng.spawn(2)
        self.draw: WorldDraw | None = None
        world = scenario
        if scenario.randomisation.active:
            self.draw = draw_world(scenario, len(landmark_layout(scenario)), world_rng)
            world = self.draw.scenario
        self.world = world
        self.sim = Simulation(world, sim_rng)
        if self.draw is not None:
            apply_to_model(self.draw, self.sim.model, self.sim.info.beacons)
        self.faults = FaultInjector(world.faults, self.sim, fault_rng)
        self.path = scenario.path()
        self.period = scenario.timing.control_period_s
        self.camera_period = scenario.camera_period_s
        self.sensor = (
            None
            if sensor is None
            else make_sensor(
                sensor, world, scenario, self.sim.model, self.sim.info.beacons, sensor_rng
            )
        )
        self.stats = PerceptionStats()
        self.schedule = manual_schedule(scenario)
        self.navigator = make_navigator(scenario) if scenario.mode != "manual" else None
        t = scenario.timing
        self.delivery_delay = t.perception_latency_frames * self.camera_period + t.serial_delay_s
        self.localisation_timeout = scenario.control.localisation_timeout_s
        # (delivery time, exposure time, estimate, beacons measured, whether it holds a fix)
        self._in_flight: collections.deque[tuple[float, float, PoseEstimate, int, bool]] = (
            collections.deque()
        )
        self._delivered: tuple[float, PoseEstimate, int] | None = None
        self._last_fix_exposed = 0.0  # the start station counts as the first fix
        self._odometry: collections.deque[tuple[float, float, float]] = collections.deque()
        self._last_odometry = (0.0, 0.0)
        self._k = 0
        self._next_frame_s = 0.0
        self._relocalised = False

    @property
    def time_s(self) -> float:
        """Simulated time of the next tick."""
        return self._k * self.period

    def _sense(self, state: AgvState) -> SensedFrame | None:
        if self.sensor is None or self.time_s + 1e-9 < self._next_frame_s:
            return None
        self._next_frame_s += self.camera_period
        conditions = self.faults.frame(state.t_s)
        if conditions.dropped:
            self.stats.frames_dropped += 1
            return None
        frame = self.sensor.sense(self.sim.data, conditions)
        self._relocalised = self.stats.add(frame, state)
        est = frame.output.estimate
        if est is not None:
            # The serial link keeps the order of what it carries: a delayed result holds up the
            # ones behind it.
            deliver_at = state.t_s + self.delivery_delay + self.faults.extra_delay_s(state.t_s)
            if self._in_flight:
                deliver_at = max(deliver_at, self._in_flight[-1][0])
            has_fix = frame.output.fix is not None
            self._in_flight.append((deliver_at, state.t_s, est, len(frame.output.beacons), has_fix))
        return frame

    def _on_board_estimate(self, t: float) -> tuple[np.ndarray | None, int | None]:
        while self._in_flight and self._in_flight[0][0] <= t + 1e-9:
            _, exposed, est, n, has_fix = self._in_flight.popleft()
            self._delivered = (exposed, est, n)
            if has_fix:
                self._last_fix_exposed = exposed
        if self._delivered is None:
            return None, (0 if self.sensor is not None else None)
        exposed, est, n = self._delivered
        pose = est.pose
        gauge = self.scenario.perception.effective_gauge_m
        for t_read, left, right in self._odometry:
            if t_read > exposed + 1e-9:
                pose = propagate_pose(pose, left, right, self.period, gauge)
        return pose, n

    def tick(self, command: tuple[float, float] | None = None) -> Tick:
        """Observes at the current time, applies a command for one control period.

        Args:
            command: (left, right) track speeds; None lets the scenario's mode decide (manual
                mode: the schedule). Either way the localisation timeout stops the AGV.
        """
        t = self.time_s
        self.faults.update(t)
        if self.sensor is not None:
            for left_m, yaw_rad in self.faults.estimate_jumps(t):
                # Kidnap the on-board estimate: it jumps to the AGV's (believed) left and turns.
                yaw = float(self.sensor.perception.estimate.pose[2])
                delta = np.array([-math.sin(yaw) * left_m, math.cos(yaw) * left_m, yaw_rad])
                self.sensor.perception.displace(delta)
        state = self.sim.state()
        errors = self.path.errors(state.x_m, state.y_m, state.yaw_rad)
        self._relocalised = False
        frame = self._sense(state)
        estimate, n_beacons = self._on_board_estimate(t)
        fix_age = None if self.sensor is None else t - self._last_fix_exposed
        lost = fix_age is not None and fix_age > self.localisation_timeout + 1e-9
        ranges = self.sim.range_readings()
        if command is not None:
            status = "external"
            if lost:
                command, status = (0.0, 0.0), "localisation_lost"
        elif self.navigator is None:
            command, status = self.schedule.command(t), "manual"
        else:
            front = ranges[: len(names.FRONT_RANGE_SENSORS)]
            command = self.navigator.command(t, estimate, front, localised=not lost)
            status = self.navigator.status
        tick = Tick(
            state, errors, command, estimate, n_beacons, self._last_odometry, ranges, status,
            frame, fix_age, self.faults.labels(t), self._relocalised,
        )  # fmt: skip
        self.sim.step(*command)
        self._k += 1
        odo = self.sim.odometry()
        scale_left, scale_right = self.faults.odometry_scale(t)
        self._last_odometry = (odo.left_mps * scale_left, odo.right_mps * scale_right)
        left, right = self._last_odometry
        # Readings are stamped with the end of their period and kept while an estimate exposed
        # before them may still need carrying forward.
        self._odometry.append((self.time_s, left, right))
        if self._delivered is not None:
            horizon = self._delivered[0]
        else:
            horizon = self.time_s - self.delivery_delay - 2 * self.camera_period
        while self._odometry and self._odometry[0][0] <= horizon + 1e-9:
            self._odometry.popleft()
        if self.sensor is not None:
            self.sensor.perception.predict(left, right, self.period)
        return tick

    def close(self) -> None:
        """Frees the sensor's renderer."""
        if self.sensor is not None:
            self.sensor.close()
