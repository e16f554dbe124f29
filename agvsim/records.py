"""Typed records that pass between the loop, the metrics and the tools (no MuJoCo, no plotting).

- :data:`Status` — what the on-board mode logic did at a tick; :data:`EndReason` and :class:`End`
  — why a run ends (decided once, by :class:`agvsim.loop.Loop`);
- :class:`ColumnLog` — named columns appended one record at a time, read as arrays, written to
  CSV only at the edge (:meth:`ColumnLog.to_csv`); :data:`TRAJECTORY_COLUMNS` (``trajectory.csv``)
  and :data:`FRAME_COLUMNS` (``frames.csv``) are their contracts;
- :class:`InstalledBeacon` — a landmark disc as the world has it (the on-board map is
  :class:`agvsim.perception.geometry.LandmarkMap`, what the AGV believes);
- :class:`RunResult` — what a run produced.

Both the runner and the plots import from here, so neither imports the other.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from agvsim import constants as names

if TYPE_CHECKING:
    from agvsim.perception.recogniser import Candidate
    from agvsim.perception.records import PerceptionOutput
    from agvsim.scenario import Scenario

Status = Literal[
    "start",
    "manual",
    "following",
    "turning",
    "protective_stop",
    "operator_stop",
    "waiting_for_fix",
    "localisation_lost",
    "goal",
    "external",
]
"""What the mode logic did at a tick (``external``: a command given to :meth:`Loop.tick`)."""

EndReason = Literal["collision", "left_corridor", "goal_reached", "duration"]
"""Why a run ends: the AGV touched a wall or an obstacle, left the corridor, stopped at the end
of its path (or, driven from outside, came within :data:`agvsim.loop.GOAL_TOLERANCE_M` of it),
or the scenario's duration ran out."""


@dataclass(frozen=True)
class End:
    """The end of a run, decided at the tick it happens.

    Attributes:
        reason: why.
        detail: what was touched (``collision``), else empty.
    """

    reason: EndReason
    detail: str = ""

    @property
    def terminal(self) -> bool:
        """An end of the task itself (collision, left the corridor, goal), not the time limit."""
        return self.reason != "duration"


@dataclass(frozen=True)
class InstalledBeacon:
    """One landmark disc as installed in the world (:func:`agvsim.scenario.landmark_layout`).

    Attributes:
        id: index along the path, from 0.
        group: the group (pair) it belongs to.
        colour: the colour's name (``landmarks.colours``).
        colour_index: its place in ``landmarks.colours`` (the recogniser's colour order).
        rgb: the disc's colour, each channel in [0, 1].
        world_xyz: the centre of its lower face in the world, m.
        geom: its geom id in the compiled model; -1 before the world is compiled
            (:func:`agvsim.plant.world.build_model` resolves it once).
    """

    id: int
    group: int
    colour: str
    colour_index: int
    rgb: tuple[float, float, float]
    world_xyz: tuple[float, float, float]
    geom: int = -1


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

FRAME_COLUMNS = (
    "t",
    "n_candidates",
    "n_beacons",
    "beacon_ids",
    "groups",
    "fix",
    "x_fix",
    "y_fix",
    "yaw_fix",
    "x_est",
    "y_est",
    "yaw_est",
    "position_err_m",
    "heading_err_rad",
    "pixel_err_max_px",
    "reinits",
    "relocalised",
)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    return repr(float(value)) if isinstance(value, float) else str(value)


class ColumnLog:
    """A table kept as columns: one record appended at a time, each column read as an array.

    Values are kept as given (floats, ints, strings, None for an empty cell), so the CSV is
    exactly what was logged; :meth:`array` gives a column as an ndarray. Appending keeps the
    record as it is (once a tick, so it must cost little); the columns are brought up to date
    when one is read.

    Args:
        columns: the column names, in the CSV's order.
    """

    def __init__(self, columns: Sequence[str]) -> None:
        self.columns = tuple(columns)
        self._index = {c: i for i, c in enumerate(self.columns)}
        self._records: list[tuple[Any, ...]] = []
        self._columns: list[list[Any]] = [[] for _ in self.columns]
        self._in_columns = 0  # records already in self._columns

    def append(self, values: Sequence[Any]) -> None:
        """Adds one record: a value per column, in column order."""
        if len(values) != len(self.columns):
            raise ValueError(f"{len(values)} values for {len(self.columns)} columns")
        self._records.append(tuple(values))

    def _column(self, name: str) -> list[Any]:
        new = self._records[self._in_columns :]
        if new:
            for column, values in zip(self._columns, zip(*new, strict=True), strict=True):
                column.extend(values)
            self._in_columns = len(self._records)
        return self._columns[self._index[name]]

    def __len__(self) -> int:
        return len(self._records)

    def values(self, name: str) -> list[Any]:
        """A column's values as logged (a read-only view by convention: do not modify)."""
        return self._column(name)

    def array(self, name: str) -> np.ndarray:
        """A numeric column as float64 (an empty cell is NaN)."""
        return np.array([np.nan if v is None else v for v in self._column(name)], dtype=np.float64)

    def last(self, name: str) -> Any:
        """The last record's value in a column."""
        return self._records[-1][self._index[name]]

    def rows(self) -> Iterator[tuple[Any, ...]]:
        """The records as tuples in column order (for checks; the log itself is columnar)."""
        return iter(self._records)

    def to_csv(self, path: str | Path) -> None:
        """Writes the table with a header (floats as ``repr``, None as an empty cell)."""
        with open(path, "w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(self.columns)
            writer.writerows([_cell(v) for v in row] for row in self.rows())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ColumnLog):
            return NotImplemented
        return self.columns == other.columns and self._records == other._records

    __hash__ = None  # type: ignore[assignment]


@dataclass
class RunResult:
    """What a run produced.

    Attributes:
        summary: the ``summary.json`` mapping.
        trajectory: one record per control tick (:data:`TRAJECTORY_COLUMNS`, ``trajectory.csv``).
        beacons: the world's beacons (for plots).
        frames: one record per camera frame (:data:`FRAME_COLUMNS`, ``frames.csv``).
        scenario: the scenario as run (:attr:`agvsim.run_plan.RunPlan.scenario`:
            ``scenario.resolved.yaml``), or None where the run was not made here.
    """

    summary: dict[str, Any]
    trajectory: ColumnLog = field(default_factory=lambda: ColumnLog(TRAJECTORY_COLUMNS))
    beacons: list[InstalledBeacon] = field(default_factory=list)
    frames: ColumnLog = field(default_factory=lambda: ColumnLog(FRAME_COLUMNS))
    scenario: Scenario | None = None


@dataclass(frozen=True)
class Measurement:
    """What the camera hands the on-board computer for one frame.

    Attributes:
        t_s: exposure time.
        image: (H, W, 3) uint8 RGB fish-eye image (rendered sensor), or None.
        detections: the beacon detections (analytic sensor), or None.
        box: (row0, row1, col0, col1) of the image that holds the picture (the ``zone`` render:
            black around it); None: the whole image.
    """

    t_s: float
    image: np.ndarray | None = None
    detections: list[Candidate] | None = None
    box: tuple[int, int, int, int] | None = None


@dataclass(frozen=True)
class Capture:
    """One frame from the plant: the measurement, and the ground truth kept apart.

    Attributes:
        measurement: what the vehicle gets.
        truth_uv: per beacon id, the ground-truth pixel or None (not imaged); for scoring only.
    """

    measurement: Measurement
    truth_uv: list[list[float] | None]


@dataclass(frozen=True)
class SensedFrame:
    """One frame through the sensor and perception, with the ground truth to score it.

    Attributes:
        output: what perception reported.
        truth_uv: per beacon id, the ground-truth pixel or None (not imaged).
        image: the fish-eye image (rendered sensor only).
    """

    output: PerceptionOutput
    truth_uv: list[list[float] | None]
    image: np.ndarray | None = None
