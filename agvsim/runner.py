"""Running a scenario and writing its output directory (DESIGN §6).

:func:`run_scenario` steps the loop and collects one row per control tick; :func:`write_run_files`
writes ``summary.json``, ``trajectory.csv``, ``frames.csv``, ``scenario.resolved.yaml`` and
``trajectory.png`` into the temporary directory that :func:`agvsim.outputs.atomic_output_dir`
turns into ``--out`` only once everything is written.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from agvsim import constants as names
from agvsim.errors import InputError
from agvsim.faults import fault_report
from agvsim.loop import FRAME_COLUMNS, Loop, Tick
from agvsim.randomisation import describe
from agvsim.scenario import Scenario, dump_scenario

TRAJECTORY_COLUMNS = (
    "t",
    "x",
    "y",
    "yaw",
    "x_est",
    "y_est",
    "yaw_est",
    "cross_track_m",
    "heading_err_rad",
    "v_left_cmd",
    "v_right_cmd",
    "n_beacons_tracked",
    # Beyond the contract: what the physics and the on-board sensors saw.
    "v_left_track",
    "v_right_track",
    "speed_mps",
    "yaw_rate_rps",
    "odom_left_mps",
    "odom_right_mps",
    *(f"{s}_m" for s in names.RANGE_SENSORS),
    "status",
    "fix_age_s",
    "faults",
    "relocalised",
)
_STATUS_COL = TRAJECTORY_COLUMNS.index("status")  # where the mode logic's status is in a row
# Seconds after which the start offset counts as corrected, for the settled cross-track metrics.
SETTLE_S = 5.0
RUN_MARKER_FILES = ("summary.json", "scenario.resolved.yaml")


class Observer(Protocol):
    """Sees every tick of a run; closed at its end."""

    def __call__(self, tick: Tick) -> None: ...

    def close(self) -> None: ...


@dataclass
class RunResult:
    """What a run produced.

    Attributes:
        summary: the ``summary.json`` mapping.
        rows: one list per control tick, in :data:`TRAJECTORY_COLUMNS` order (None = empty cell).
        beacons: the world's beacons (for plots).
        frame_rows: one row per camera frame in :data:`agvsim.loop.FRAME_COLUMNS` order.
    """

    summary: dict[str, Any]
    rows: list[list[Any]] = field(default_factory=list)
    beacons: list[dict[str, Any]] = field(default_factory=list)
    frame_rows: list[list[Any]] = field(default_factory=list)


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


def _rms(values: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(values**2))) if values.size else None


def run_scenario(
    scenario: Scenario,
    *,
    sensor: str | None = "rendered",
    source: str = "scenario",
    progress: bool = False,
    observers: list[Callable[[Loop], Observer]] | None = None,
) -> RunResult:
    """Runs a scenario to its end (or until the AGV hits something).

    Args:
        scenario: a validated scenario.
        sensor: ``"rendered"``, ``"analytic"``, or None to run the physics alone.
        source: the scenario's file name, for error messages.
        progress: show a progress bar (on a terminal).
        observers: factories, each given the loop, of callables that see every tick and are
            closed at the end (the Rerun recorder, the video writer).

    Raises:
        InputError: when the scenario asks for what this version cannot simulate yet.
    """
    if scenario.mode != "manual" and sensor is None:
        raise InputError(
            source, "--sensor", f"mode '{scenario.mode}' navigates by the camera: it needs a sensor"
        )
    from tqdm import tqdm

    wall_start = time.perf_counter()
    loop = Loop(scenario, sensor, np.random.default_rng(scenario.seed))
    watchers: list[Observer] = []
    n_ticks = round(scenario.duration_s / loop.period)
    rows: list[list[Any]] = []
    terminated_reason: str | None = None
    end_reason = "duration"
    protective_stops = 0
    localisation_stops = 0
    previous_status = ""
    distance = 0.0
    prev_xy: tuple[float, float] | None = None
    try:
        watchers = [make(loop) for make in observers or []]
        with tqdm(total=n_ticks, disable=not progress, unit="tick", desc=scenario.name) as bar:
            for k in range(n_ticks + 1):
                tick = loop.tick()
                for watch in watchers:
                    watch(tick)
                s, e = tick.state, tick.estimate
                if prev_xy is not None:
                    distance += math.hypot(s.x_m - prev_xy[0], s.y_m - prev_xy[1])
                prev_xy = (s.x_m, s.y_m)
                rows.append(
                    [
                        round(k * loop.period, 9), s.x_m, s.y_m, s.yaw_rad,
                        *((None,) * 3 if e is None else (float(e[0]), float(e[1]), float(e[2]))),
                        tick.errors.cross_track_m, tick.errors.heading_err_rad,
                        *tick.command, tick.n_beacons,
                        s.track_left_mps, s.track_right_mps, s.speed_mps, s.yaw_rate_rps,
                        *tick.odometry, *(float(r) for r in tick.ranges), tick.status,
                        tick.fix_age_s, tick.faults, int(tick.relocalised),
                    ]
                )  # fmt: skip
                if tick.status != previous_status:
                    protective_stops += tick.status == "protective_stop"
                    localisation_stops += tick.status == "localisation_lost"
                previous_status = tick.status
                contact = loop.sim.blocking_contact()
                if contact is not None:
                    terminated_reason = f"collision with {contact}"
                    break
                if tick.status == "goal" and abs(s.speed_mps) < 0.005:
                    end_reason = "goal_reached"
                    break
                if k == n_ticks:
                    break
                bar.update(1)
            bar.total = bar.n  # a run that ends early (at the goal, say) ends its bar at 100 %
            bar.refresh()
    finally:
        for watch in watchers:
            watch.close()
        loop.close()

    wall = time.perf_counter() - wall_start
    if terminated_reason is None and rows[-1][_STATUS_COL] == "localisation_lost":
        age = rows[-1][TRAJECTORY_COLUMNS.index("fix_age_s")]
        terminated_reason = (
            f"localisation lost: no vision fix for {age:.2f} s (more than "
            f"control.localisation_timeout_s = {scenario.control.localisation_timeout_s:g} s); "
            "the AGV stopped safely and was still waiting at the end of the run"
        )
    sim_time = rows[-1][0]
    col = TRAJECTORY_COLUMNS.index
    cross = np.array([r[col("cross_track_m")] for r in rows])
    heading = np.array([r[col("heading_err_rad")] for r in rows])
    times = np.array([r[col("t")] for r in rows])
    settled = cross[times >= SETTLE_S]
    front = np.array([r[col("range_front_m")] for r in rows])
    perception = loop.stats.summary() if sensor is not None else {}
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "mode": scenario.mode,
        "completed": terminated_reason is None,
        "terminated_reason": terminated_reason,
        "end_reason": end_reason if terminated_reason is None else "terminated",
        "cross_track_rms_m": _rms(cross),
        "cross_track_max_m": float(np.max(np.abs(cross))),
        # After the first SETTLE_S seconds, when the start offset has been corrected.
        "cross_track_rms_after_5s_m": _rms(settled),
        "cross_track_max_after_5s_m": float(np.max(np.abs(settled))) if settled.size else None,
        "final_cross_track_m": float(cross[-1]),
        "heading_rms_deg": math.degrees(_rms(heading) or 0.0),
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
        "longest_without_fix_s": _longest_without_fix(rows),
        "first_fix_s": perception.get("first_fix_s"),
        "seed": scenario.seed,
        "sensor": sensor,
        "localisation_max_m": perception.get("localisation_max_m"),
        "beacon_pixel_rms_px": perception.get("beacon_pixel_rms_px"),
        "frames": perception.get("frames"),
        "protective_stops": protective_stops,
        "localisation_lost_stops": localisation_stops,
        "frames_dropped": perception.get("frames_dropped"),
        "min_front_range_m": float(np.min(front)) if np.isfinite(front).any() else None,
        "control_ticks": len(rows),
        "mujoco_warnings": loop.sim.warnings(),
        "faults": fault_report(
            scenario.faults,
            times,
            cross,
            _localisation_errors(rows),
            [r[_STATUS_COL] for r in rows],
            loop.stats.rows,
            FRAME_COLUMNS,
        ),
        "randomisation": None if loop.draw is None else describe(loop.draw, scenario),
        "versions": versions(),
    }
    return RunResult(
        summary=summary, rows=rows, beacons=loop.sim.info.beacons, frame_rows=loop.stats.rows
    )


def _longest_without_fix(rows: list[list[Any]]) -> float | None:
    """The largest fix age any tick saw (None without perception)."""
    col = TRAJECTORY_COLUMNS.index("fix_age_s")
    ages = [r[col] for r in rows if r[col] is not None]
    return float(max(ages)) if ages else None


def _localisation_errors(rows: list[list[Any]]) -> np.ndarray:
    """Per tick, distance of the on-board estimate from the truth (NaN while there is none)."""
    col = TRAJECTORY_COLUMNS.index
    x, y, xe, ye = col("x"), col("y"), col("x_est"), col("y_est")
    return np.array(
        [math.nan if r[xe] is None else math.hypot(r[xe] - r[x], r[ye] - r[y]) for r in rows]
    )


def _cell(value: Any) -> str:
    if value is None:
        return ""
    return repr(float(value)) if isinstance(value, float) else str(value)


def write_run_files(result: RunResult, scenario: Scenario, tmp: Path) -> None:
    """Writes a run's files into the (temporary) directory ``tmp``; ``summary.json`` last."""
    with open(tmp / "trajectory.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(TRAJECTORY_COLUMNS)
        writer.writerows([_cell(v) for v in row] for row in result.rows)
    if result.frame_rows:
        with open(tmp / "frames.csv", "w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(FRAME_COLUMNS)
            writer.writerows([_cell(v) for v in row] for row in result.frame_rows)
    (tmp / "scenario.resolved.yaml").write_text(dump_scenario(scenario), encoding="utf-8")
    from agvsim.plotting import plot_trajectory

    plot_trajectory(scenario, result, tmp / "trajectory.png")
    # summary.json last: its presence marks a complete directory.
    text = json.dumps(result.summary, indent=2) + "\n"
    (tmp / "summary.json").write_text(text, encoding="utf-8")
