"""The planned path: a 2-D polyline in the world frame, and errors against it.

Signs (docs/architecture.md#frames): the cross-track error r > 0 when the AGV is left of the path;
the heading error θ > 0 when the AGV points left of the path direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np
from numba import njit


@dataclass(frozen=True)
class PathErrors:
    """Errors of a pose against the path.

    Attributes:
        s_m: arc length of the closest path point.
        cross_track_m: signed lateral distance, > 0 left of the path.
        heading_err_rad: yaw minus the path direction at ``s_m``, wrapped to (-π, π].
    """

    s_m: float
    cross_track_m: float
    heading_err_rad: float


@overload
def wrap_angle(angle: float) -> float: ...
@overload
def wrap_angle(angle: np.ndarray) -> np.ndarray: ...
def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wraps angles to (-π, π]: a float to a float, an array elementwise."""
    if isinstance(angle, float):  # a scalar on plain floats (Python's % is NumPy's mod)
        return math.pi - (math.pi - angle) % (2.0 * math.pi)
    return np.pi - np.mod(np.pi - np.asarray(angle), 2.0 * np.pi)


class Polyline:
    """A polyline path with arc-length parametrisation.

    Args:
        waypoints: (N, 2) float64, N ≥ 2, consecutive points distinct.
    """

    def __init__(self, waypoints: np.ndarray | list[list[float]]) -> None:
        pts = np.asarray(waypoints, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError("a path needs at least two (x, y) waypoints")
        seg = np.diff(pts, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        if np.any(lengths <= 1e-9):
            raise ValueError("consecutive path waypoints must differ")
        self.waypoints = pts
        self._dir = seg / lengths[:, None]
        self._s0 = np.concatenate([[0.0], np.cumsum(lengths)])
        self.length_m = float(self._s0[-1])
        yaw = [float(np.arctan2(dy, dx)) for dx, dy in self._dir]
        # Per segment: start, direction, length, arc length at its start and yaw; as an (S, 7)
        # table for the kernels (pose_errors), and on plain floats for the navigator.
        self.table = np.column_stack([pts[:-1], self._dir, lengths, self._s0[:-1], yaw])
        self._rows = self.table.tolist()

    @property
    def n_segments(self) -> int:
        """Number of straight segments."""
        return len(self._rows)

    def segment(self, i: int) -> tuple[np.ndarray, np.ndarray, float, float]:
        """Segment ``i``: its start (2,), unit direction (2,), length (m) and yaw (rad)."""
        return self.waypoints[i], self._dir[i], self._rows[i][4], self._rows[i][6]

    def segment_length(self, i: int) -> float:
        """Segment ``i``'s length (m): :meth:`segment`'s third item."""
        return self._rows[i][4]

    def turn_after(self, i: int) -> float:
        """The turn (rad, wrapped to (−π, π]) from segment ``i`` to the next; 0 after the last."""
        if i + 1 >= len(self._rows):
            return 0.0
        return float(wrap_angle(self._rows[i + 1][6] - self._rows[i][6]))

    def segment_errors(self, x: float, y: float, yaw: float, i: int) -> tuple[float, float, float]:
        """(along, cross-track, heading error) of the pose against segment ``i``'s line.

        Not clamped to the segment: the navigator follows one segment until its end.
        """
        ax, ay, dx, dy, _, _, direction = self._rows[i]
        rx, ry = x - ax, y - ay
        return rx * dx + ry * dy, dx * ry - dy * rx, float(wrap_angle(float(yaw) - direction))

    def point_at(self, s_m: float) -> np.ndarray:
        """Point at arc length ``s_m`` (clamped to the path): (2,) float64."""
        s = min(max(float(s_m), 0.0), self.length_m)
        i = segment_at(self.table, self.length_m, s)
        return self.waypoints[i] + self._dir[i] * (s - self._s0[i])

    def direction_at(self, s_m: float) -> float:
        """Path direction (yaw, rad) at arc length ``s_m`` (clamped to the path)."""
        return self._rows[segment_at(self.table, self.length_m, float(s_m))][6]

    def errors(self, x: float, y: float, yaw: float) -> PathErrors:
        """Cross-track and heading error of the pose (x, y, yaw) against the closest path point."""
        s, r, theta = pose_errors(self.table, x, y, yaw)
        return PathErrors(s_m=s, cross_track_m=r, heading_err_rad=theta)

    def errors_many(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`errors` of N poses at once (the same kernel, row by row).

        Args:
            poses: (N, 3) float64, (x, y, yaw) per row.

        Returns:
            (s, cross-track, heading error), each (N,) float64.
        """
        s, r, theta = _errors_rows(self.table, np.asarray(poses, np.float64))
        return s, r, theta


# The kernels (numba, never ``fastmath``) on a path's table (:attr:`Polyline.table`): the
# plain-float Python's operations in the same order, ``%`` with Python's semantics, libm's hypot.


@njit(cache=True)
def wrap(angle: float) -> float:
    """:func:`wrap_angle` on a float, compiled: (-π, π] (Python's % semantics)."""
    return math.pi - (math.pi - angle) % (2.0 * math.pi)


@njit(cache=True)
def segment_at(table: np.ndarray, length_m: float, s_m: float) -> int:
    """The segment at arc length ``s_m`` (clamped to the path; a vertex starts the next)."""
    s = 0.0 if s_m < 0.0 else s_m  # NaN stays NaN, and ends on the last segment (as bisect)
    s = length_m if s > length_m else s
    i = 0
    while i + 1 < len(table) and not s < table[i + 1, 5]:
        i += 1
    return i


@njit(cache=True)
def turn_ahead_at(table: np.ndarray, length_m: float, s_m: float, ahead_m: float) -> float:
    """The turn of the path (rad, wrapped to (−π, π]) from ``s_m`` to ``ahead_m`` further."""
    turn = table[segment_at(table, length_m, s_m + ahead_m), 6]
    turn -= table[segment_at(table, length_m, s_m), 6]
    return wrap(turn)


@njit(cache=True)
def pose_errors(table: np.ndarray, x: float, y: float, yaw: float) -> tuple[float, float, float]:
    """:meth:`Polyline.errors` of the pose (x, y, yaw): (s, r, θ)."""
    best, best_d, best_t, qx, qy = 0, math.inf, 0.0, 0.0, 0.0
    for i in range(len(table)):
        ax, ay, dx, dy, length = table[i, 0], table[i, 1], table[i, 2], table[i, 3], table[i, 4]
        t = (x - ax) * dx + (y - ay) * dy
        if t < 0.0:
            t = 0.0
        if t > length:
            t = length
        px, py = ax + dx * t, ay + dy * t
        d = math.hypot(x - px, y - py)
        if i == 0 or d < best_d:  # the first of equal distances
            best, best_d, best_t, qx, qy = i, d, t, px, py
    ax, ay, dx, dy, length, s0, path_yaw = table[best]
    # 2-D cross product dir × rel: positive when the point is to the left of the direction.
    r = dx * (y - qy) - dy * (x - qx)
    if (best_t <= 0.0 and best > 0) or (best_t >= length and best < len(table) - 1):
        # Nearest to a corner vertex: the error is the distance to it (with the side's sign),
        # not the offset from the segment's extension.
        r = math.copysign(best_d, r if r != 0.0 else 1.0)
    return s0 + best_t, r, wrap(yaw - path_yaw)


@njit(cache=True)
def _errors_rows(table: np.ndarray, poses: np.ndarray) -> np.ndarray:
    out = np.empty((3, len(poses)))
    for k in range(len(poses)):
        out[0, k], out[1, k], out[2, k] = pose_errors(table, poses[k, 0], poses[k, 1], poses[k, 2])
    return out
