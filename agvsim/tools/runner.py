"""Running a scenario and writing its output directory (docs/architecture.md#outputs).

:func:`run_scenario` steps the loop and logs each control tick (a columnar log);
:func:`write_run_files` writes ``summary.json``, ``trajectory.csv``, ``frames.csv``,
``scenario.resolved.yaml`` and ``trajectory.png`` into the temporary directory that
:func:`agvsim.outputs.atomic_output_dir` turns into ``--out`` only once everything is written.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol

import numpy as np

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
    "RunResult",
    "run_scenario",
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
    if scenario.mode != "manual" and sensor is None:
        raise InputError(
            source, "--sensor", f"mode '{scenario.mode}' navigates by the camera: it needs a sensor"
        )
    from tqdm import tqdm

    wall_start = time.perf_counter()
    # The run resolved once (an 'auto' gauge that cannot be identified is bad input).
    plan = plan_run(scenario, sensor, source)
    loop = Loop(plan, sensor, np.random.default_rng(scenario.seed))
    watchers: list[Observer] = []
    log = ColumnLog(TRAJECTORY_COLUMNS)
    end: End | None = None
    protective_stops = 0
    localisation_stops = 0
    previous_status = ""
    distance = 0.0
    prev_xy: tuple[float, float] | None = None
    try:
        watchers = [make(loop.info) for make in observers or []]
        with tqdm(total=loop.n_ticks, disable=not progress, unit="tick", desc=scenario.name) as bar:
            k = 0
            while end is None:
                tick = loop.tick()
                for watch in watchers:
                    watch(tick)
                s, e = tick.state, tick.estimate
                if prev_xy is not None:
                    distance += math.hypot(s.x_m - prev_xy[0], s.y_m - prev_xy[1])
                prev_xy = (s.x_m, s.y_m)
                log.append(
                    (
                        round(k * loop.period, 9),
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
                if tick.status != previous_status:
                    protective_stops += tick.status == "protective_stop"
                    localisation_stops += tick.status == "localisation_lost"
                previous_status = tick.status
                end = tick.end
                if end is None:
                    bar.update(1)
                k += 1
            bar.total = bar.n  # a run that ends early (at the goal, say) ends its bar at 100 %
            bar.refresh()
    finally:
        for watch in watchers:
            watch.close()
        loop.close()

    wall = time.perf_counter() - wall_start
    reason = terminated_reason(end, log, scenario)
    sim_time = log.last("t")
    times = log.array("t")
    cross = log.array("cross_track_m")
    tracking = CrossTrack.of(times, cross)
    settling = settling_time(times, cross)
    front = log.array("range_front_m")
    perception = loop.stats.summary() if sensor is not None else {}
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "mode": scenario.mode,
        "completed": reason is None,
        "terminated_reason": reason,
        "end_reason": end.reason if reason is None else "terminated",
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
        "protective_stops": protective_stops,
        "localisation_lost_stops": localisation_stops,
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
