"""The planned path: a 2-D polyline in the world frame, and errors against it.

Signs (docs/architecture.md#frames): the cross-track error r > 0 when the AGV is left of the path;
the heading error θ > 0 when the AGV points left of the path direction.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import overload

import numpy as np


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
        self._seg_len = lengths
        self._dir = seg / lengths[:, None]
        self._s0 = np.concatenate([[0.0], np.cumsum(lengths)])
        self.length_m = float(self._s0[-1])
        # Per segment, on plain floats for :meth:`errors`: start, direction, length, arc length
        # at its start and its yaw.
        self._rows = [
            (
                *pts[i].tolist(),
                *self._dir[i].tolist(),
                float(lengths[i]),
                float(self._s0[i]),
                float(np.arctan2(self._dir[i, 1], self._dir[i, 0])),
            )
            for i in range(len(seg))
        ]
        # The same per segment as arrays, for the N-pose forms (:meth:`errors_many`).
        self._yaw = np.array([row[6] for row in self._rows])
        self._s0_list = self._s0.tolist()

    @property
    def n_segments(self) -> int:
        """Number of straight segments."""
        return len(self._rows)

    def segment(self, i: int) -> tuple[np.ndarray, np.ndarray, float, float]:
        """Segment ``i``: its start (2,), unit direction (2,), length (m) and yaw (rad)."""
        return self.waypoints[i], self._dir[i], float(self._seg_len[i]), self._rows[i][6]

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

    def _segment_at(self, s_m: float) -> int:
        """The segment at arc length ``s_m`` (clamped to the path; a vertex starts the next)."""
        s = min(max(float(s_m), 0.0), self.length_m)
        return min(max(bisect.bisect_right(self._s0_list, s) - 1, 0), len(self._rows) - 1)

    def point_at(self, s_m: float) -> np.ndarray:
        """Point at arc length ``s_m`` (clamped to the path): (2,) float64."""
        s = min(max(float(s_m), 0.0), self.length_m)
        i = self._segment_at(s)
        return self.waypoints[i] + self._dir[i] * (s - self._s0[i])

    def direction_at(self, s_m: float) -> float:
        """Path direction (yaw, rad) at arc length ``s_m`` (clamped to the path)."""
        return self._rows[self._segment_at(s_m)][6]

    def turn_ahead(self, s_m: float, ahead_m: float = 1.0) -> float:
        """The turn of the path (rad, wrapped to (−π, π]) from ``s_m`` to ``ahead_m`` further."""
        return wrap_angle(self.direction_at(s_m + ahead_m) - self.direction_at(s_m))

    def turn_ahead_many(self, s_m: np.ndarray, ahead_m: float = 1.0) -> np.ndarray:
        """:meth:`turn_ahead` of (N,) arc lengths, bit for bit: (N,) float64."""
        return wrap_angle(self._directions(s_m + ahead_m) - self._directions(s_m))

    def _directions(self, s_m: np.ndarray) -> np.ndarray:
        s = np.minimum(np.maximum(s_m, 0.0), self.length_m)
        i = np.searchsorted(self._s0, s, side="right") - 1
        return self._yaw[np.minimum(np.maximum(i, 0), len(self._rows) - 1)]

    def errors(self, x: float, y: float, yaw: float) -> PathErrors:
        """Cross-track and heading error of the pose (x, y, yaw) against the closest path point."""
        # A loop over the few segments; distances with NumPy's (the C library's) hypot, whose
        # every element agrees with errors_many's array hypot (math.hypot may differ from it in
        # the last bit, and the closest of two nearly equal distances decides the segment).
        best = None
        best_d = math.inf
        last = len(self._rows) - 1
        for i, (ax, ay, dx, dy, length, s0, path_yaw) in enumerate(self._rows):
            t = min(max((x - ax) * dx + (y - ay) * dy, 0.0), length)
            qx, qy = ax + dx * t, ay + dy * t
            d = np.hypot(x - qx, y - qy)
            if d < best_d or best is None:
                best, best_d = (i, t, qx, qy, dx, dy, length, s0, path_yaw), d
        assert best is not None  # a polyline has at least one segment
        i, t, qx, qy, dx, dy, length, s0, path_yaw = best
        # 2-D cross product dir × rel: positive when the point is to the left of the direction.
        r = dx * (y - qy) - dy * (x - qx)
        if (t <= 0.0 and i > 0) or (t >= length and i < last):
            # Nearest to a corner vertex: the error is the distance to it (with the side's sign),
            # not the offset from the segment's extension.
            r = math.copysign(float(best_d), r if r != 0.0 else 1.0)
        return PathErrors(
            s_m=s0 + t, cross_track_m=r, heading_err_rad=wrap_angle(float(yaw) - path_yaw)
        )

    def errors_many(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`errors` of N poses at once.

        The same IEEE operations in the same order, so each row is bit-identical to
        :meth:`errors` of that pose.

        Args:
            poses: (N, 3) float64, (x, y, yaw) per row.

        Returns:
            (s, cross-track, heading error), each (N,) float64.
        """
        x, y, yaw = poses[:, 0:1], poses[:, 1:2], poses[:, 2]  # (N, 1): against (S,) segments
        a, d, length = self.waypoints[:-1], self._dir, self._seg_len
        t = np.minimum(np.maximum((x - a[:, 0]) * d[:, 0] + (y - a[:, 1]) * d[:, 1], 0.0), length)
        ex, ey = x - (a[:, 0] + d[:, 0] * t), y - (a[:, 1] + d[:, 1] * t)
        dist = np.hypot(ex, ey)
        i = np.argmin(dist, axis=1)  # the first of equal distances, as the loop of errors()
        rows = np.arange(len(i))
        ti, di = t[rows, i], dist[rows, i]
        r = d[i, 0] * ey[rows, i] - d[i, 1] * ex[rows, i]
        corner = ((ti <= 0.0) & (i > 0)) | ((ti >= length[i]) & (i < len(self._rows) - 1))
        r = np.where(corner, np.copysign(di, np.where(r != 0.0, r, 1.0)), r)
        return self._s0[i] + ti, r, wrap_angle(yaw - self._yaw[i])
