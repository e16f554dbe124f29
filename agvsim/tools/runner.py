"""Running a scenario and writing its output directory (docs/architecture.md#outputs).

:func:`run_scenario` steps the loop and logs each control tick (a columnar log);
:func:`write_run_files` writes ``summary.json``, ``trajectory.csv``, ``frames.csv``,
``scenario.resolved.yaml`` and ``trajectory.png`` into the temporary directory that
:func:`agvsim.outputs.atomic_output_dir` turns into ``--out`` only once everything is written.
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from agvsim.control.navigator import LawError
from agvsim.errors import InputError
from agvsim.loop import Loop, RunInfo, Tick
from agvsim.metrics import (
    SETTLE_S,
    CrossTrack,
    fault_report,
    longest_without_fix,
    rms,
    settling_time,
    tracking_cost,
)
from agvsim.plant.randomisation import describe
from agvsim.records import FRAME_COLUMNS, TRAJECTORY_COLUMNS, ColumnLog, End, RunResult
from agvsim.run_plan import plan_run
from agvsim.scenario import Scenario, dump_scenario

__all__ = [
    "FRAME_COLUMNS",
    "RUN_MARKER_FILES",
    "SETTLE_S",
    "TRAJECTORY_COLUMNS",
    "Observer",
    "RunRecorder",
    "RunResult",
    "run_batch",
    "run_scenario",
    "run_scenarios",
    "terminated_reason",
    "versions",
    "write_run_files",
]

RUN_MARKER_FILES = ("summary.json", "scenario.resolved.yaml")


class Observer(Protocol):
    """Sees every tick of a run; closed at its end."""

    def __call__(self, tick: Tick) -> None:
        """Sees one tick of the run."""
        ...

    def close(self) -> None:
        """Ends the observation, once, at the end of the run."""
        ...


def versions() -> dict[str, str]:
    """Versions of agvsim and the libraries that shape its results."""
    return dict(_versions())


@functools.cache
def _versions() -> dict[str, str]:
    """:func:`versions`, looked up once a process (about 15 ms: every run of a batch needs it)."""
    dists = {
        "agvsim": "agvsim",
        "mujoco": "mujoco",
        "numpy": "numpy",
        "opencv": "opencv-python-headless",
        "gymnasium": "gymnasium",
    }
    out = {}
    for key, dist in dists.items():
        try:
            out[key] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[key] = "unknown"
    return out


def _check_sensor(scenario: Scenario, sensor: str | None, source: str) -> None:
    """A navigating scenario needs a sensor (InputError otherwise)."""
    if scenario.mode != "manual" and sensor is None:
        raise InputError(
            source, "--sensor", f"mode '{scenario.mode}' navigates by the camera: it needs a sensor"
        )


def run_scenario(
    scenario: Scenario,
    *,
    sensor: str | None = "rendered",
    source: str = "scenario",
    progress: bool = False,
    observers: list[Callable[[RunInfo], Observer]] | None = None,
) -> RunResult:
    """Runs a scenario to its end (or until the AGV hits something).

    Args:
        scenario: a validated scenario.
        sensor: ``"rendered"``, ``"analytic"``, or None to run the physics alone.
        source: the scenario's file name, for error messages.
        progress: show a progress bar (on a terminal).
        observers: factories, each given the run's :class:`~agvsim.loop.RunInfo`, of callables
            that see every tick and are closed at the end (the Rerun recorder, the video writer).

    Raises:
        InputError: when the scenario asks for what this version cannot simulate yet.
    """
    _check_sensor(scenario, sensor, source)
    from tqdm import tqdm

    wall_start = time.perf_counter()
    # The run resolved once (an 'auto' gauge that cannot be identified is bad input).
    plan = plan_run(scenario, sensor, source)
    # The Ticks' frames are for the observers alone (the summary scores every frame anyway).
    loop = Loop(plan, sensor, np.random.default_rng(scenario.seed), frames=bool(observers))
    record: RunRecorder | None = None
    try:
        record = RunRecorder(scenario, loop, sensor, observers)
        with tqdm(total=loop.n_ticks, disable=not progress, unit="tick", desc=scenario.name) as bar:
            while record.end is None and record.failure is None:
                try:
                    tick = loop.tick()
                except LawError as e:
                    record.fail(e)
                    break
                record.add(tick)
                if record.end is None:
                    bar.update(1)
            bar.total = bar.n  # a run that ends early (at the goal, say) ends its bar at 100 %
            bar.refresh()
    finally:
        if record is not None:
            record.close()
        loop.close()
    assert record is not None
    return record.result(time.perf_counter() - wall_start)


def run_batch(
    scenarios: Sequence[Scenario],
    *,
    sensor: str | None = "analytic",
    sources: Sequence[str] | None = None,
    observers: Sequence[list[Callable[[RunInfo], Observer]] | None] | None = None,
    threads: int | None = None,
) -> list[RunResult | Exception]:
    """Runs N scenarios (each with its own seed) as one :class:`agvsim.run_batch.RunBatch`.

    Result i is what ``run_scenario(scenarios[i], sensor=sensor)`` returns, bit for bit, but for
    the wall-clock fields: in a batch ``wall_time_s`` is the run's share of the batch's wall
    time (each tick's wall time split evenly among the runs ticked in it; the shares add up to
    the batch's time) and ``real_time_factor`` its simulated time over that share. A run that
    fails (bad input included) gives its exception in its place; the others go on.

    Args:
        scenarios: validated scenarios.
        sensor: as for :func:`run_scenario`.
        sources: each scenario's file name, for error messages.
        observers: each run's observer factories (as for :func:`run_scenario`), or None.
        threads: physics threads (None: one per core this process may run on).
    """
    runs = _BatchRuns(len(scenarios))
    try:
        for i, scenario in enumerate(scenarios):
            source = "scenario" if sources is None else sources[i]
            runs.start(i, scenario, sensor, source, None if observers is None else observers[i])
        runs.run(threads)
    finally:
        runs.close()
    return [r if r is not None else RuntimeError("the run did not finish") for r in runs.results]


class _BatchRuns:
    """The runs of :func:`run_batch`: their loops, records, results and wall-time shares."""

    def __init__(self, n: int) -> None:
        self.results: list[RunResult | Exception | None] = [None] * n
        self.loops: dict[int, Loop] = {}
        self.records: dict[int, RunRecorder] = {}
        self.wall = [0.0] * n

    def start(
        self,
        i: int,
        scenario: Scenario,
        sensor: str | None,
        source: str,
        observers: list[Callable[[RunInfo], Observer]] | None,
    ) -> None:
        """Builds run i (its failure, bad input included, is its result)."""
        t0 = time.perf_counter()
        try:
            _check_sensor(scenario, sensor, source)
            plan = plan_run(scenario, sensor, source)
            rng = np.random.default_rng(scenario.seed)
            self.loops[i] = Loop(plan, sensor, rng, frames=bool(observers))  # as run_scenario
            self.records[i] = RunRecorder(scenario, self.loops[i], sensor, observers)
        except Exception as e:
            self.end(i, e)
        self.wall[i] += time.perf_counter() - t0

    def run(self, threads: int | None) -> None:
        """Ticks the runs together until each has ended."""
        from agvsim.run_batch import RunBatch

        if not self.loops:
            return
        members = sorted(self.loops)
        row_of = {i: r for r, i in enumerate(members)}
        batch = RunBatch([self.loops[i] for i in members], threads)
        try:
            while self.records:
                active = sorted(self.records)
                t0 = time.perf_counter()
                ticks, errors = batch.tick([row_of[i] for i in active])
                ended = []
                for i in active:
                    r = row_of[i]
                    try:
                        if r in errors:
                            raise errors[r]
                        self.records[i].add(ticks[r])
                    except LawError as e:  # as in a single run: the ticks so far are its result
                        self.records[i].fail(e)
                        ended.append(i)
                        continue
                    except Exception as e:
                        self.end(i, e)
                        continue
                    if self.records[i].end is not None:
                        ended.append(i)
                share = (time.perf_counter() - t0) / len(active)
                for i in active:
                    self.wall[i] += share
                for i in ended:
                    self.end(i)
        finally:
            batch.close()

    def end(self, i: int, error: Exception | None = None) -> None:
        """Closes run i: its result, or ``error``."""
        record = self.records.pop(i, None)
        loop = self.loops.pop(i, None)
        try:
            if record is not None:
                record.close()
        finally:
            if loop is not None:
                loop.close()
        if error is None and record is not None:
            self.results[i] = record.result(self.wall[i])
        else:
            self.results[i] = error

    def close(self) -> None:
        """Closes the runs left (after an interrupt)."""
        for i in list(self.loops):
            record, loop = self.records.pop(i, None), self.loops.pop(i)
            try:
                if record is not None:
                    record.close()
            finally:
                loop.close()


def run_scenarios(
    scenarios: Sequence[Scenario],
    *,
    sensor: str | None = "analytic",
    sources: Sequence[str] | None = None,
    threads: int | None = None,
) -> list[RunResult]:
    """N runs as one batch (:func:`run_batch`); the first run that fails raises its error."""
    results = run_batch(scenarios, sensor=sensor, sources=sources, threads=threads)
    for r in results:
        if isinstance(r, Exception):
            raise r
    return [r for r in results if isinstance(r, RunResult)]


class RunRecorder:
    """One run's record as its ticks come: observers, the trajectory log, counters; the summary.

    Args:
        scenario: the scenario as given (the summary names it).
        loop: the run's loop (before its first tick).
        sensor: the run's sensor.
        observers: factories of the run's observers (:func:`run_scenario`).
    """

    def __init__(
        self,
        scenario: Scenario,
        loop: Loop,
        sensor: str | None,
        observers: list[Callable[[RunInfo], Observer]] | None = None,
    ) -> None:
        self.scenario = scenario
        self.loop = loop
        self.sensor = sensor
        self.log = ColumnLog(TRAJECTORY_COLUMNS)
        self.end: End | None = None
        # Why the steering law ended the run (summary.json's terminated_reason), or None.
        self.failure: str | None = None
        self._protective_stops = 0
        self._localisation_stops = 0
        self._previous_status = ""
        self._distance = 0.0
        self._prev_xy: tuple[float, float] | None = None
        self._k = 0
        self._watchers: list[Observer] = []
        for make in observers or []:
            self._watchers.append(make(loop.info))

    def add(self, tick: Tick) -> None:
        """Records one tick (the next of the run)."""
        for watch in self._watchers:
            watch(tick)
        s, e = tick.state, tick.estimate
        if self._prev_xy is not None:
            self._distance += math.hypot(s.x_m - self._prev_xy[0], s.y_m - self._prev_xy[1])
        self._prev_xy = (s.x_m, s.y_m)
        self.log.append(
            (
                round(self._k * self.loop.period, 9),
                s.x_m,
                s.y_m,
                s.yaw_rad,
                *((None,) * 3 if e is None else e[:3].tolist()),
                tick.errors.cross_track_m,
                tick.errors.heading_err_rad,
                *tick.command,
                tick.n_beacons,
                s.track_left_mps,
                s.track_right_mps,
                s.speed_mps,
                s.yaw_rate_rps,
                *tick.odometry,
                *tick.ranges.tolist(),
                tick.status,
                tick.fix_age_s,
                tick.faults,
                int(tick.relocalised),
            )
        )
        if tick.status != self._previous_status:
            self._protective_stops += tick.status == "protective_stop"
            self._localisation_stops += tick.status == "localisation_lost"
        self._previous_status = tick.status
        self.end = tick.end
        self._k += 1

    def fail(self, error: LawError) -> None:
        """Ends the record at a tick whose steering law failed: the run is incomplete."""
        self.failure = f"control.law {self.scenario.control.law} failed {error}"

    def close(self) -> None:
        """Closes the observers (once)."""
        watchers, self._watchers = self._watchers, []
        for watch in watchers:
            watch.close()

    def result(self, wall: float) -> RunResult:
        """The run's result, its wall time ``wall`` seconds (after its last tick)."""
        loop, log, sensor, scenario = self.loop, self.log, self.sensor, self.scenario
        plan = loop.plan
        reason = self.failure or terminated_reason(self.end, log, scenario)
        sim_time = log.last("t")
        times = log.array("t")
        cross = log.array("cross_track_m")
        tracking = CrossTrack.of(times, cross)
        settling = settling_time(times, cross)
        front = log.array("range_front_m")
        perception = loop.stats.summary() if sensor is not None else {}
        distance = self._distance
        summary: dict[str, Any] = {
            "scenario": scenario.name,
            "mode": scenario.mode,
            "completed": reason is None,
            "terminated_reason": reason,
            "end_reason": self.end.reason if reason is None and self.end else "terminated",
            "cross_track_rms_m": tracking.rms_m,
            "cross_track_max_m": tracking.max_m,
            # After the first SETTLE_S seconds, when the start offset has been corrected.
            "cross_track_rms_after_5s_m": tracking.rms_after_m,
            "cross_track_max_after_5s_m": tracking.max_after_m,
            "final_cross_track_m": tracking.final_m,
            # Until the cross-track error stays within SETTLED_BAND_M, and the tuning metric.
            "settling_time_s": settling,
            "tracking_cost_m": tracking_cost(tracking.rms_after_m, settling),
            "heading_rms_deg": math.degrees(rms(log.array("heading_err_rad")) or 0.0),
            # Without perception the estimate metrics are present and null.
            "localisation_rms_m": perception.get("localisation_rms_m"),
            "localisation_heading_rms_deg": perception.get("localisation_heading_rms_deg"),
            "mean_speed_mps": distance / sim_time if sim_time > 0 else 0.0,
            "distance_m": distance,
            "sim_time_s": sim_time,
            "wall_time_s": wall,
            "real_time_factor": sim_time / wall if wall > 0 else None,
            "tracker_reinits": perception.get("tracker_reinits"),
            "frames_without_fix": perception.get("frames_without_fix"),
            # Relocalisations from vision alone after the first fix, and the longest time the
            # controller went without a trusted fix (the start station counts as one at t = 0).
            "relocalisations": perception.get("relocalisations"),
            "longest_without_fix_s": longest_without_fix(log),
            "first_fix_s": perception.get("first_fix_s"),
            "seed": scenario.seed,
            "sensor": sensor,
            # The physics profile the run used (agvsim.timing) and its MuJoCo step (the fast
            # profile's sharp turns take its finer step, fine_step_s).
            "timing_profile": plan.profile.name,
            "physics_step_s": plan.physics_step_s,
            "localisation_max_m": perception.get("localisation_max_m"),
            "beacon_pixel_rms_px": perception.get("beacon_pixel_rms_px"),
            "frames": perception.get("frames"),
            "protective_stops": self._protective_stops,
            "localisation_lost_stops": self._localisation_stops,
            "frames_dropped": perception.get("frames_dropped"),
            "min_front_range_m": float(np.min(front)) if np.isfinite(front).any() else None,
            "control_ticks": len(log),
            "mujoco_warnings": loop.mujoco_warnings(),
            "faults": fault_report(scenario.faults, log, loop.stats.log),
            "randomisation": None if loop.draw is None else describe(loop.draw, scenario),
            "versions": versions(),
        }
        return RunResult(
            summary=summary,
            trajectory=log,
            beacons=loop.info.beacons,
            frames=loop.stats.log,
            scenario=plan.scenario,
        )


def law_failed(summary: dict[str, Any]) -> bool:
    """Whether the run's steering law ended it (:meth:`RunRecorder.fail`): it is incomplete."""
    return str(summary.get("terminated_reason") or "").startswith("control.law ")


def terminated_reason(end: End | None, log: ColumnLog, scenario: Scenario) -> str | None:
    """``summary.json``'s ``terminated_reason``: why a run did not complete, or None.

    A run completes at the goal or when its time is up, unless the AGV was still stopped for
    lost localisation at the end.
    """
    if end is not None and end.reason == "collision":
        return f"collision with {end.detail}"
    if end is not None and end.reason == "left_corridor":
        return "left the corridor"
    if log.last("status") == "localisation_lost":
        return (
            f"localisation lost: no vision fix for {log.last('fix_age_s'):.2f} s (more than "
            f"control.localisation_timeout_s = {scenario.control.localisation_timeout_s:g} s); "
            "the AGV stopped safely and was still waiting at the end of the run"
        )
    return None


def write_run_files(result: RunResult, scenario: Scenario, tmp: Path) -> None:
    """Writes a run's files into the (temporary) directory ``tmp``; ``summary.json`` last."""
    result.trajectory.to_csv(tmp / "trajectory.csv")
    if len(result.frames):
        result.frames.to_csv(tmp / "frames.csv")
    # The scenario as run: its timing profile resolved for the run's sensor (agvsim.timing), and
    # the odometry's gauge as identified for it (agvsim.plant.identify): the run's plan's.
    resolved = result.scenario or plan_run(scenario, result.summary["sensor"]).scenario
    (tmp / "scenario.resolved.yaml").write_text(dump_scenario(resolved), encoding="utf-8")
    from agvsim.viz.plotting import plot_trajectory

    plot_trajectory(scenario, result, tmp / "trajectory.png")
    # summary.json last: its presence marks a complete directory.
    text = json.dumps(result.summary, indent=2) + "\n"
    (tmp / "summary.json").write_text(text, encoding="utf-8")
