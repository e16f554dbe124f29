"""The loop: glue between the plant and the on-board computer, one control period per tick.

:class:`Loop` advances one control period per :meth:`Loop.tick` and returns what happened as a
:class:`Tick`: the plant (:class:`agvsim.plant.plant.Plant`: world, drive, faults, camera) gives the
ground truth, the range readings and, at the camera rate, a measurement with its ground truth
kept apart; the on-board computer (:class:`agvsim.onboard.OnboardComputer`: perception, serial
link, dead reckoning, supervisor, navigator) gets only the measurement, the ranges and the
odometry, and decides the command; the plant applies it. The loop scores each frame against the
ground truth (:class:`agvsim.metrics.PerceptionStats`) and is the one place that decides when a
run ends (:attr:`Tick.end`). Observers (Rerun, video, the envs) read the :class:`Tick` and the
run's :class:`RunInfo`, never the loop's parts. Simulated time never depends on the wall clock.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agvsim.control.path import PathErrors
from agvsim.metrics import FrameScore, PerceptionStats, pixel_errors
from agvsim.onboard import Decision, OnboardComputer, PidTerms, perceive_detections
from agvsim.perception.frame_rows import DetectionRows
from agvsim.perception.lens import Lens
from agvsim.perception.pipeline import RowFix
from agvsim.perception.records import PerceptionOutput
from agvsim.perception_setup import build_perception, renew_perception
from agvsim.plant import reality
from agvsim.plant.camera import body_from_camera
from agvsim.plant.plant import Plant
from agvsim.plant.randomisation import WorldDraw
from agvsim.plant.sensing import SENSORS, truth_of
from agvsim.plant.sensor_kernels import Frames
from agvsim.plant.sim import AgvState
from agvsim.records import (
    FRAME_COLUMNS,
    Capture,
    End,
    InstalledBeacon,
    Measurement,
    SensedFrame,
    Status,
)
from agvsim.run_plan import RunBounds, RunPlan, plan_run
from agvsim.scenario import Scenario, planned_path

__all__ = [
    "FRAME_COLUMNS",
    "GOAL_TOLERANCE_M",
    "STOPPED_MPS",
    "Loop",
    "Observed",
    "Pending",
    "RunBounds",
    "RunInfo",
    "RunPlan",
    "Sensed",
    "Tick",
    "end_of_run",
    "may_touch",
]

# The navigator's goal counts as reached once the AGV has stopped there (below this speed).
STOPPED_MPS = 0.005
# Driven from outside (an env's policy), the goal is reached this close to the path's end.
GOAL_TOLERANCE_M = 0.05


@dataclass(frozen=True, kw_only=True)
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
        pid: the navigator's PID terms after this tick's decision (None without a navigator).
        covariance: (3, 3) covariance of the on-board perception's estimate (x, y, yaw) after
            this tick's odometry, on ticks with a frame (None otherwise).
        particles: each particle filter's particles after this tick's frame (beacon id →
            (N, 2) pixels), on ticks with a frame (None otherwise).
        frame_dropped: a frame was due at this tick and a fault dropped it.
        end: why the run ends at this tick, or None (decided by :meth:`Loop.tick`, once).
    """

    state: AgvState
    errors: PathErrors
    command: tuple[float, float]
    estimate: np.ndarray | None
    n_beacons: int | None
    odometry: tuple[float, float]
    ranges: np.ndarray
    status: Status
    frame: SensedFrame | None = None
    fix_age_s: float | None = None
    faults: str = ""
    relocalised: bool = False
    pid: PidTerms | None = None
    covariance: np.ndarray | None = None
    particles: dict[int, np.ndarray] | None = None
    frame_dropped: bool = False
    end: End | None = None


# The tick's hand-offs (Observed, Sensed, Pending) are made for every run at every tick and are
# not kept: plain slotted records (a frozen one's __init__ costs about four times as much).
@dataclass(slots=True)
class Observed:
    """A tick's start (:meth:`Loop.observe`): its time, the ground truth, the path errors."""

    t_s: float
    state: AgvState
    errors: PathErrors


@dataclass(slots=True)
class Sensed:
    """A tick's frame (:meth:`Loop.sense`).

    Attributes:
        capture: the camera's capture, or None (no frame due, or it was dropped).
        output: perception's output of it, or None.
        relocalised: the frame relocalised the AGV from vision alone after an earlier fix.
        dropped: a due frame was dropped on its way to the on-board computer.
        score: what the run's scoring reads of the frame (when it scores), or None.
    """

    capture: Capture | None
    output: PerceptionOutput | None
    relocalised: bool
    dropped: bool
    score: FrameScore | None = None


@dataclass(slots=True, kw_only=True)
class Pending:
    """A tick between :meth:`Loop.begin` and :meth:`Loop.finish`: decided, not yet stepped.

    Attributes:
        t_s: the tick's time (the period to step starts here).
        command: (left, right) track-speed command to apply for the period.
        state, errors, frame, relocalised, ranges, odometry, pid: the :class:`Tick`'s.
        dropped: the :class:`Tick`'s ``frame_dropped``.
        decision: the on-board computer's decision.
        external: the command came from outside (an env's policy).
    """

    t_s: float
    command: tuple[float, float]
    state: AgvState
    errors: PathErrors
    frame: SensedFrame | None
    relocalised: bool
    dropped: bool
    ranges: np.ndarray
    decision: Decision
    odometry: tuple[float, float]
    pid: PidTerms | None
    external: bool


@dataclass(frozen=True)
class RunInfo:
    """What an observer may know of a run before its first tick (static, no live parts).

    Attributes:
        scenario: the nominal scenario.
        world: the world's scenario (the randomisation's draw, or the scenario itself).
        beacons: the world's beacons.
        sensor: ``rendered``, ``analytic`` or None.
        ceiling_plane: (lens, ceiling plane height above the lens in m) as calibrated on
            board, or None without perception.
        body_from_camera: (4, 4) the camera's true mount: its OpenCV-style frame in the body
            frame (:func:`agvsim.plant.camera.body_from_camera`), or None.
    """

    scenario: Scenario
    world: Scenario
    beacons: list[InstalledBeacon]
    sensor: str | None
    ceiling_plane: tuple[Lens, float] | None
    body_from_camera: np.ndarray | None = None


def end_of_run(
    bounds: RunBounds,
    contact: str | None,
    x_m: float,
    y_m: float,
    s_m: float,
    status: str,
    speed_mps: float,
    external: bool,
    ticks: int,
) -> End | None:
    """Why a run ends at a tick, or None: the one rule (the loop's and the batched envs').

    Args:
        bounds: the run's corridor, path and duration.
        contact: the wall or obstacle touched after the tick's step, or None.
        x_m: the ground-truth position at the tick, along the corridor.
        y_m: across it.
        s_m: its distance along the path.
        status: what the on-board computer did at the tick.
        speed_mps: the ground-truth forward speed at the tick.
        external: whether the tick was commanded from outside (an env's policy).
        ticks: ticks run, this one included.
    """
    if contact is not None:
        return End("collision", contact)
    if abs(y_m) > bounds.half_width_m or not 0.0 <= x_m <= bounds.length_m:
        return End("left_corridor")
    if external:
        if bounds.path_length_m - s_m < GOAL_TOLERANCE_M:
            return End("goal_reached")
    elif status == "goal" and abs(speed_mps) < STOPPED_MPS:
        return End("goal_reached")
    if ticks - 1 >= bounds.n_ticks:
        return End("duration")
    return None


def may_touch(bounds: RunBounds, reach_m: float, x_m, y_m):
    """Whether an AGV at (x, y) before a tick may touch a wall in it (floats, or arrays of them).

    Within ``reach_m`` (:attr:`agvsim.plant.sim.Simulation.wall_reach_m`) of a side wall or an
    end of the corridor: elsewhere only the tracks touch the floor, and
    :meth:`agvsim.plant.sim.Simulation.blocking_contact` is None (obstacles and people aside).
    """
    half, length = bounds.half_width_m - reach_m, bounds.length_m - reach_m
    return (abs(y_m) > half) | (x_m < reach_m) | (x_m > length)


def perceive_frames(
    computers: Sequence[OnboardComputer],
    stamps: Sequence[float],
    worlds: Sequence[Frames],
    link_delays_s: Sequence[float],
    outputs: bool,
    scores: bool,
) -> tuple[list[Sensed | None], dict[int, Exception]]:
    """The analytic sensor's frames through on-board perception: :meth:`Loop.sense` of M runs.

    A single run's tick (M = 1) and a batch's (:class:`agvsim.run_batch.RunBatch`) alike: the
    frames go to perception as they are, in CSR form (:func:`agvsim.onboard.
    perceive_detections`); a frame's candidates and truth are made only where its output is,
    and a frame the compiled fix settled without an output is scored from the kernel's arrays.

    Args:
        computers: the runs' on-board computers.
        stamps: each frame's time stamp (its measurement's ``t_s``).
        worlds: the frames of each world in turn; the runs' frames are their rows, in order.
        link_delays_s: extra delay of each one's link for this result (a fault).
        outputs: build each frame's capture and perception output (a :class:`Tick`'s); else
            only what a batch's arrays need (whether the frame relocalised).
        scores: give each frame's :class:`agvsim.metrics.FrameScore` (:attr:`Sensed.score`).

    Returns:
        (sensed, errors): each run's frame (None where it failed), and what each failed frame
        raised (a singular fix), by its index: that run is in a state of its own.
    """
    rows = DetectionRows.concat([DetectionRows(w.offsets, w.colour, w.uv, w.area) for w in worlds])
    fixes: dict[int, RowFix] | None = {} if scores and not outputs else None
    perceived, errors = perceive_detections(computers, stamps, rows, link_delays_s, outputs, fixes)
    where = [(w, m) for w in worlds for m in range(len(w.offsets) - 1)]
    sensed: list[Sensed | None] = []
    for k, (stamp, (w, m), (output, relocalised)) in enumerate(
        zip(stamps, where, perceived, strict=True)
    ):
        if k in errors:
            sensed.append(None)
            continue
        capture = score = None
        if outputs:  # the capture, with the ground truth, for the Tick's frame
            assert output is not None
            capture = Capture(Measurement(stamp, detections=output.candidates), truth_of(w, m))
        if scores and output is not None:
            score = FrameScore.of(output, truth_of(w, m) if capture is None else capture.truth_uv)
        elif scores:  # the kernel's fix (fixes holds it)
            assert fixes is not None and computers[k].perception is not None
            score = _fixed_score(fixes[k], w, m, computers[k].perception.estimate_pose())
        sensed.append(Sensed(capture, output, relocalised, False, score))
    return sensed, errors


def _fixed_score(fix: RowFix, frames: Frames, m: int, estimate: list[float]) -> FrameScore:
    """The score of row m's frame, which the rows' kernel fixed (no output made for it).

    What :meth:`agvsim.metrics.FrameScore.of` gives for the output it would have had.
    """
    start, end = int(frames.offsets[m]), int(frames.offsets[m + 1])
    uv = frames.uv[start:end].tolist()
    measured = [(bid, uv[k]) for bid, k in fix.measured]
    errors = pixel_errors(measured, truth_of(frames, m))
    ids = tuple([bid for bid, _ in fix.measured])
    return FrameScore(end - start, ids, fix.groups, fix.pose, estimate, 0, errors)


class Loop:
    """The simulated AGV: the plant and the on-board computer, ticked together.

    Args:
        run: the run's plan (:func:`agvsim.run_plan.plan_run`), or a validated scenario, which
            is planned here for ``sensor``.
        sensor: ``"rendered"``, ``"analytic"`` or None (no perception at all); a plan's own.
        rng: the run's generator (split between physics noise, sensor and perception, faults
            and the randomisation draw).
        score: score every frame's perception against the ground truth (:attr:`stats`, for
            the run's summary); the Gym envs, which report no perception statistics, skip it.
        frames: keep each frame in its :class:`Tick` (:attr:`Tick.frame`, with the estimate's
            covariance and the particles); False: the Ticks hold none and perception builds
            no output for a frame the compiled fix settles (``GainTuning-v0``, which reads the
            errors and the PID only).
    """

    def __init__(
        self,
        run: Scenario | RunPlan,
        sensor: str | None,
        rng: np.random.Generator,
        *,
        score: bool = True,
        frames: bool = True,
    ) -> None:
        if sensor is not None and sensor not in SENSORS:
            raise ValueError(f"unknown sensor {sensor!r}; expected one of {SENSORS}")
        # The profile, the step, the gauge, the ticks and the bounds, settled once.
        self.plan = plan = plan_run(run, sensor)
        self.scenario = scenario = plan.scenario
        sim_rng, sensor_rng = rng.spawn(2)
        fault_rng, world_rng = rng.spawn(2)
        gap_rng = reality.gap_rng(scenario, rng)
        self.plant = Plant(scenario, sim_rng, fault_rng, world_rng, gap_rng)
        perception = None
        if sensor is not None:
            perception_rng, detector_rng = sensor_rng.spawn(2)
            plant = self.plant
            # The on-board map is the layout, whatever the survey error did to the beacons.
            perception = build_perception(plan, plant.model, plant.nominal_beacons, perception_rng)
            plant.mount_sensor(sensor, detector_rng)
        self.onboard = OnboardComputer(plan, perception)
        self.score, self.frames = score, frames
        self.stats = PerceptionStats()
        self.info = RunInfo(
            scenario,
            self.plant.world,
            self.plant.beacons,
            sensor,
            self.onboard.ceiling_plane(),
            body_from_camera=body_from_camera(self.plant.model),
        )
        self.path = planned_path(scenario)
        self.period = plan.control_period_s
        self.n_ticks = plan.n_ticks  # the last tick at or before the duration
        self.bounds: RunBounds = plan.bounds
        self._k = 0

    @property
    def time_s(self) -> float:
        """Simulated time of the next tick."""
        return self._k * self.period

    @property
    def ticks(self) -> int:
        """Ticks run so far (the next tick's time is ``ticks`` control periods)."""
        return self._k

    @property
    def world(self) -> Scenario:
        """The world's scenario (the randomisation's draw, or the scenario itself)."""
        return self.plant.world

    @property
    def draw(self) -> WorldDraw | None:
        """The randomisation's draw, or None."""
        return self.plant.draw

    def tick(self, command: tuple[float, float] | None = None) -> Tick:
        """Observes at the current time, applies a command for one control period.

        :meth:`begin`, the plant's step, then :meth:`finish` (a :class:`agvsim.run_batch.
        RunBatch` steps the physics of many loops at once between the two).

        Args:
            command: (left, right) track speeds; None lets the scenario's mode decide (manual
                mode: the schedule). Either way the localisation timeout stops the AGV.
        """
        pending = self.begin(command)
        return self.finish(pending, self.plant.step(pending.t_s, pending.command))

    def begin(self, command: tuple[float, float] | None = None) -> Pending:
        """The tick up to the plant's step: observe, perceive, decide (:meth:`tick`'s first half).

        :meth:`observe`, :meth:`sense` and :meth:`decide`, one after the other (a
        :class:`agvsim.run_batch.RunBatch` runs each over its runs in turn). The caller applies
        :attr:`Pending.command` for one control period from :attr:`Pending.t_s`
        (:meth:`agvsim.plant.plant.Plant.step`, alone or in a batch) and hands the encoders'
        readings to :meth:`finish`.
        """
        seen = self.observe()
        return self.decide(seen, self.sense(seen.t_s, seen.state.t_s), command)

    def observe(self) -> Observed:
        """The tick's start: the faults in force, the ground truth and its path errors."""
        t = self.begin_faults()
        state = self.plant.truth()
        return Observed(t, state, self.path.errors(state.x_m, state.y_m, state.yaw_rad))

    def begin_faults(self) -> float:
        """:meth:`observe`'s first part: the faults in force at the tick; the tick's time.

        The estimate's jumps among them. A batch works out the rest over its runs at once.
        """
        t = self.time_s
        for left_m, yaw_rad in self.plant.begin_tick(t):
            self.onboard.kidnap(left_m, yaw_rad)
        return t

    def sense(self, t: float, exposure_s: float) -> Sensed:
        """The camera's frame of the tick at ``t``, when one is due, through on-board perception.

        ``exposure_s``: the simulated time now (:attr:`Observed.state`'s), the frame's exposure.
        """
        plant = self.plant
        if self.info.sensor == "analytic":  # the batch's path, with one row
            stamp, frames, dropped = plant.analytic_frame(t, exposure_s)
            if frames is None:
                return Sensed(None, None, False, dropped)
            delay = plant.link_delay_s(exposure_s)
            sensed, errors = perceive_frames(
                [self.onboard], [stamp], [frames], [delay], self.frames, self.score
            )
            if errors:
                raise errors[0]
            assert sensed[0] is not None
            return sensed[0]
        capture, dropped = plant.capture(t, exposure_s)
        if capture is None:
            return Sensed(None, None, False, dropped)
        delay = plant.link_delay_s(exposure_s)
        output, relocalised = self.onboard.perceive(capture.measurement, delay)
        score = None
        if self.score and output is not None:
            score = FrameScore.of(output, capture.truth_uv)
        return Sensed(capture, output, relocalised, False, score)

    def decide(
        self,
        seen: Observed,
        sensed: Sensed,
        command: tuple[float, float] | None = None,
        ranges: np.ndarray | None = None,
    ) -> Pending:
        """The tick's decision, after its frame: the command to apply (see :meth:`begin`).

        ``ranges``: the range sensors' readings now, where a batch has read them (None: the
        plant's, :meth:`agvsim.plant.plant.Plant.ranges`).
        """
        state, capture, frame = seen.state, sensed.capture, None
        if sensed.dropped:
            self.stats.frames_dropped += 1
        else:
            if self.score and sensed.score is not None:
                truth_pose = (state.x_m, state.y_m, state.yaw_rad)
                self.stats.add(sensed.score, state.t_s, truth_pose, sensed.relocalised)
            if self.frames and capture is not None and sensed.output is not None:
                frame = SensedFrame(sensed.output, capture.truth_uv, capture.measurement.image)
        onboard = self.onboard
        if ranges is None:
            ranges = self.plant.ranges()
        decision = onboard.decide(seen.t_s, ranges, command)
        return Pending(
            t_s=seen.t_s,
            command=decision.command,
            state=state,
            errors=seen.errors,
            frame=frame,
            relocalised=sensed.relocalised,
            dropped=sensed.dropped,
            ranges=ranges,
            decision=decision,
            odometry=onboard.last_odometry,
            pid=onboard.pid_terms,
            external=command is not None,
        )

    def finish(self, pending: Pending, encoders: tuple[float, float]) -> Tick:
        """The tick after the plant's step (:meth:`tick`'s second half): odometry, the end.

        Args:
            pending: what :meth:`begin` returned for this tick.
            encoders: the (left, right) track encoders' readings over the period (what
                :meth:`agvsim.plant.plant.Plant.step` returned for :attr:`Pending.command`).
        """
        onboard, decision, state = self.onboard, pending.decision, pending.state
        self._k += 1
        onboard.odometry(self.time_s, *encoders)
        cov = particles = None
        if pending.frame is not None:
            cov, particles = onboard.covariance(), onboard.particles()
        return Tick(
            state=state,
            errors=pending.errors,
            command=decision.command,
            estimate=decision.estimate,
            n_beacons=decision.n_beacons,
            odometry=pending.odometry,
            ranges=pending.ranges,
            status=decision.status,
            frame=pending.frame,
            fix_age_s=decision.fix_age_s,
            faults=self.plant.fault_labels(pending.t_s),
            relocalised=pending.relocalised,
            pid=pending.pid,
            covariance=cov,
            particles=particles,
            frame_dropped=pending.dropped,
            end=self._end(state, pending.errors, decision.status, pending.external),
        )

    def _end(
        self, state: AgvState, errors: PathErrors, status: Status, external: bool
    ) -> End | None:
        """Why the run ends at this tick (after its step), or None (:func:`end_of_run`).

        The contacts are looked at only where the AGV can touch something
        (:func:`may_touch`).
        """
        sim, x, y = self.plant.sim, state.x_m, state.y_m
        touch = sim.touches_anywhere or may_touch(self.bounds, sim.wall_reach_m, x, y)
        return end_of_run(
            self.bounds,
            self.plant.blocking_contact() if touch else None,
            state.x_m,
            state.y_m,
            errors.s_m,
            status,
            state.speed_mps,
            external,
            self._k,
        )

    def third_person_view(self) -> np.ndarray:
        """An RGB image of the AGV from behind and above (for an env's ``render``)."""
        return self.plant.third_person_view()

    def set_gains(self, k1: float, k2: float) -> None:
        """Sets the navigator's K1 and K2 from the next tick on."""
        self.onboard.set_gains(k1, k2)

    def set_law_params(self, values: dict[str, float]) -> None:
        """Sets the steering law's parameters by name from the next tick on."""
        self.onboard.set_law_params(values)

    def mujoco_warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far, by name."""
        return self.plant.warnings()

    def close(self) -> None:
        """Frees the sensor's and views' renderers."""
        self.plant.close()

    # --- a new run without recompiling ---------------------------------------------------------

    def reset(self, rng: np.random.Generator) -> None:
        """Starts a new run of the same scenario and sensor, without recompiling the world.

        Tick for tick as a new ``Loop(scenario, sensor, rng)`` would (tests/test_envs.py).

        The plant rewrites its model in place (:meth:`agvsim.plant.plant.Plant.reset`; it compiles
        again only if a draw changes the geometry, which no randomisation range does); the
        perception stack keeps its map, mount and recogniser (:func:`agvsim.plant.sensing.
        renew_perception`); the sensor, the on-board computer and the statistics are new.
        """
        sensor = self.info.sensor
        sim_rng, sensor_rng = rng.spawn(2)
        fault_rng, world_rng = rng.spawn(2)
        gap_rng = reality.gap_rng(self.scenario, rng)
        plant = self.plant
        rewritten = plant.reset(self.scenario, sim_rng, fault_rng, world_rng, gap_rng)
        perception = None
        if sensor is not None:
            perception_rng, detector_rng = sensor_rng.spawn(2)
            old = self.onboard.perception
            if rewritten and old is not None:
                perception = renew_perception(old, self.scenario, perception_rng)
            else:
                perception = build_perception(
                    self.plan, plant.model, plant.nominal_beacons, perception_rng
                )
            plant.mount_sensor(sensor, detector_rng)
        self.onboard = OnboardComputer(self.plan, perception)
        self.stats = PerceptionStats()
        # The mount is the model's: a world rewritten in place keeps it (and a reset its speed).
        mount = self.info.body_from_camera if rewritten else body_from_camera(plant.model)
        self.info = RunInfo(
            self.scenario,
            plant.world,
            plant.beacons,
            sensor,
            self.onboard.ceiling_plane(),
            body_from_camera=mount,
        )
        self._k = 0
