"""The analytic sensor over rows: N sensors' constants as arrays with an env axis, and its kernels.

One implementation for one env and for N (the pattern of
:class:`agvsim.perception.onboard_core.OnboardCore`): each
:class:`agvsim.plant.sensing.AnalyticSensor` is a row of a :class:`SensorRows`; a single run's
sensor holds rows of one, a batch (:mod:`agvsim.envs.batched`) one of N rows that its envs'
sensors are moved onto. A frame of M rows goes:

1. per env, in Python (:meth:`AnalyticSensor.prepare`): its draws from its own generator (the
   pixel noise's standard normals, the miss draws, the false positives), the frame's image
   noise and the beacons' brightness test, and, for the rare worlds that need it (a distractor
   fault, obstacles or people, a beacon a fault takes away, a plane across the corridor), the
   projection with occlusion rays (:meth:`agvsim.plant.detector.TargetProjector.project`);
2. :func:`capture_rows`: the camera frames of all rows at once (two stacked ``matmul``), then one
   compiled call that projects the beacons through each row's lens (:func:`project_points`) and
   tests each line of sight against the corridor's static geoms (:func:`rays_needed`); a row
   whose line of sight may be blocked goes back to step 1's projection with rays;
3. one compiled call (:func:`_detections`) that applies the misses, the pixel noise, the
   brightness and the valid zone, the blob areas and the false positives, and writes the
   detections of every row in CSR form (beacons by id, distractors, false positives: the order
   perception gets them); the centroid noise of a noisy image is drawn per env afterwards (its
   size is the count of points in view) and added by a last compiled call.

The kernels (numba, ``@njit(cache=True)``, never ``fastmath``) loop over rows; a row's numbers
never depend on the others or on N, and they are those of the NumPy and plain-float Python they
replace (the same IEEE operations in the same order; NumPy's float64 ``arctan2``, ``hypot``,
``sin``, ``cos``, ``tan``, ``arcsin`` are libm's, as numba's ``math`` functions are, and
CPython's ``math.hypot``, which is not libm's, is :func:`agvsim.perception.backend.hypot`; the
``matmul`` stays NumPy's, whose stacked form is its 2-D form slice by slice).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from agvsim.perception.backend import _CX, _CY, _F, _T_EDGE, _THREE, _unit_radius, lens_array
from agvsim.perception.backend import _theta as radius_to_theta
from agvsim.perception.backend import hypot as cpython_hypot
from agvsim.perception.lens import Lens
from agvsim.plant.camera import CV_FROM_MJ

__all__ = [
    "FALSE_POSITIVE_AREA_PX",
    "Frames",
    "SensorRows",
    "capture_rows",
    "project_points",
    "rays_needed",
]

# A lens row: the perception back end's (backend.lens_array: the model, the principal point,
# the focal length, the edges, the coefficients), read by its kernels.
LENS_WIDTH = _THREE + 1
# A row of SensorRows.f: the lens, then the sensor's numbers.
_ZONE_RAD, _ZONE_PX, _NEAR_R2, _SD, _MISS = range(LENS_WIDTH, LENS_WIDTH + 5)
_GRID_R0, _GRID_C0, _GRID_LAST_I, _GRID_LAST_J, _GRID_STEP = range(LENS_WIDTH + 5, LENS_WIDTH + 10)
_BOX, _TARGETS = LENS_WIDTH + 10, LENS_WIDTH + 16  # (lo, hi) of the corridor, of the beacons
_F_WIDTH = LENS_WIDTH + 22
# The area (px²) the analytic sensors give a false detection (no blob to measure).
FALSE_POSITIVE_AREA_PX = 10.0
# Slack on the box tests (m) and the stop short of the target: agvsim.plant.detector's.
_BOX_TOL = 1e-9
_TOP_SLACK = 1e-7


@njit(cache=True)
def project_points(b: np.ndarray, lens: np.ndarray, uv: np.ndarray, ok: np.ndarray) -> None:
    """Pixels of camera-frame points: (K, 3) ``b`` → (K, 2) ``uv`` (NaN outside) and ``ok``.

    :meth:`agvsim.perception.lens.Lens.project`'s arithmetic less its checks (no target sits
    at the lens centre): θ = atan2(√(x²+y²), z), r = f ρ(θ) up to the field's edge (NaN past
    it), u = cx + r cos φ, v = cy + r sin φ.
    """
    cx, cy, focal, edge = lens[_CX], lens[_CY], lens[_F], lens[_T_EDGE]
    for k in range(b.shape[0]):
        x, y, z = b[k, 0], b[k, 1], b[k, 2]
        theta = math.atan2(math.hypot(x, y), z)  # in [0, π]
        r = focal * _unit_radius(lens, theta) if theta <= edge else math.nan
        phi = math.atan2(y, x)
        uv[k, 0] = cx + r * math.cos(phi)
        uv[k, 1] = cy + r * math.sin(phi)
        ok[k] = r == r


# --- lines of sight -------------------------------------------------------------------------


@njit(cache=True)
def rays_needed(
    origin: np.ndarray,
    points: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    boxes: np.ndarray,
    n_boxes: int,
    out: np.ndarray,
) -> bool:
    """Which lines of sight from ``origin`` some box may block; whether any may.

    The boxes ((G, 6): low and high corners) that meet the box holding ``origin`` and the
    targets' box ``lo``-``hi`` (:meth:`agvsim.plant.detector.TargetProjector.occluders`), then a
    slab test of each segment against them
    (:func:`agvsim.plant.detector.segments_meet_boxes`): the segments stop short of their
    points by a fraction ``_TOP_SLACK``; boxes grow by ``_BOX_TOL``.

    Args:
        origin: (3,) the lens centre.
        points: (K, 3) the targets.
        lo: (3,) the low corner of a box holding all of ``points``.
        hi: (3,) its high corner.
        boxes: (G, 6) the candidate occluders' boxes.
        n_boxes: how many of ``boxes`` to read.
        out: (K,) bool, written: whether each target's line of sight may be blocked.
    """
    t = _BOX_TOL
    ox, oy, oz = origin[0], origin[1], origin[2]
    x0, y0, z0 = min(lo[0], ox) - t, min(lo[1], oy) - t, min(lo[2], oz) - t
    x1, y1 = max(hi[0], ox) + t, max(hi[1], oy) + t
    z1 = max(hi[2], oz) - _TOP_SLACK * max(hi[2] - oz, 0.0) + t
    out[:] = False
    anything = False
    for g in range(n_boxes):
        bx = boxes[g]
        near = bx[0] <= x1 and bx[3] >= x0 and bx[1] <= y1 and bx[4] >= y0
        if not (near and bx[2] <= z1 and bx[5] >= z0):
            continue
        for k in range(points.shape[0]):
            # A box apart from the segment's own box (both grown by the slack) cannot meet it:
            # the slab test below, rounded as it is, finds so too (it is the cheaper test).
            apart = False
            for a in range(3):
                p, q = origin[a], points[k, a]
                if bx[a] - _BOX_TOL > max(p, q) or bx[3 + a] + _BOX_TOL < min(p, q):
                    apart = True
            if apart:
                continue
            t_in, t_out = -math.inf, math.inf
            for a in range(3):
                d = points[k, a] - origin[a]
                blo = bx[a] - _BOX_TOL - origin[a]
                bhi = bx[3 + a] + _BOX_TOL - origin[a]
                if d == 0.0:
                    inside = blo <= 0.0 and bhi >= 0.0
                    a_in, a_out = (-math.inf, math.inf) if inside else (math.inf, -math.inf)
                else:
                    t1, t2 = blo / d, bhi / d
                    a_in, a_out = min(t1, t2), max(t1, t2)
                t_in, t_out = max(t_in, a_in), min(t_out, a_out)
            if t_in <= t_out and t_out >= 0.0 and t_in <= 1.0 - _TOP_SLACK:
                out[k] = True
                anything = True
    return anything


# --- the rows ---------------------------------------------------------------------------------


@njit(cache=True)
def _project_rows(
    idx: np.ndarray,
    b: np.ndarray,
    origin: np.ndarray,
    f: np.ndarray,
    points: np.ndarray,
    boxes: np.ndarray,
    n_boxes: np.ndarray,
    projected: np.ndarray,
    uv: np.ndarray,
    ok: np.ndarray,
    n_targets: np.ndarray,
    ray: np.ndarray,
    need: np.ndarray,
) -> bool:
    """The beacons of each row not ``projected`` in Python, projected (``uv``, ``ok``).

    ``need`` (M,) is written: whether a row's lines of sight need rays (then its projection
    is Python's, :meth:`AnalyticSensor.project_with_rays`); returns whether any does.
    """
    m_rows, n = len(idx), points.shape[1]
    anything = False
    for m in range(m_rows):
        i = idx[m]
        need[m] = False
        if projected[i]:
            continue
        n_targets[i] = n
        row = f[i]
        project_points(b[m], row[:LENS_WIDTH], uv[i, :n], ok[i, :n])
        o = origin[m]
        box = row[_BOX : _BOX + 6]
        t = _BOX_TOL
        # TargetProjector._rays: a camera outside the corridor's open interior needs rays.
        if not (
            box[0] + t < o[0] < box[3] - t
            and box[1] + t < o[1] < box[4] - t
            and box[2] + t < o[2] < box[5] - t
        ):
            need[m] = anything = True
            continue
        lo, hi = row[_TARGETS : _TARGETS + 3], row[_TARGETS + 3 : _TARGETS + 6]
        if rays_needed(o, points[i], lo, hi, boxes[i], n_boxes[i], ray[:n]):
            for k in range(n):
                if ray[k] and ok[i, k]:
                    need[m] = anything = True
    return anything


@njit(cache=True)
def _area_at(f: np.ndarray, grid: np.ndarray, u: float, v: float) -> float:
    """:meth:`agvsim.perception.recogniser.Recogniser.expected_area_at` (NaN: no pixel)."""
    if not (math.isfinite(u) and math.isfinite(v)):
        return math.nan
    step = f[_GRID_STEP]
    i = round((v - f[_GRID_R0]) / step)
    j = round((u - f[_GRID_C0]) / step)
    last_i, last_j = int(f[_GRID_LAST_I]), int(f[_GRID_LAST_J])
    i = 0 if i < 0 else last_i if i > last_i else i
    j = 0 if j < 0 else last_j if j > last_j else j
    return grid[i, j]


@njit(cache=True)
def _detections(
    idx: np.ndarray,
    f: np.ndarray,
    n_beacons: int,
    n_targets: np.ndarray,
    uv: np.ndarray,
    ok: np.ndarray,
    colour: np.ndarray,
    visible: np.ndarray,
    sigma: np.ndarray,
    z: np.ndarray,
    kept: np.ndarray,
    noise: np.ndarray,
    false: np.ndarray,
    n_false: np.ndarray,
    grid: np.ndarray,
):
    """The detections of each row (CSR), and where each takes its centroid noise.

    Per row: the beacons imaged, not missed and bright enough are seen, moved by their pixel
    noise (0 + σ z); those that can land in the zone (r² within the zone's, with a margin) and
    the visible distractors (targets past the beacons) go to the zone test; each in the zone is
    a detection with its blob's area; then the false positives. With image noise, each point in
    view takes a centroid draw (the beacons seen by id, then the visible distractors): the
    detection records the draw's index and the factor σ √(area / π) it scales by.

    Returns:
        offsets (M + 1,), colour (K,), uv (K, 2), area (K,), the centroid draw's index (K,;
        -1: none) and factor (K,), and per row the centroid draws it takes (M,).
    """
    m_rows = len(idx)
    capacity = m_rows * uv.shape[1]
    for m in range(m_rows):
        capacity += n_false[idx[m]]
    offsets = np.zeros(m_rows + 1, np.int64)
    out_colour = np.zeros(capacity, np.int64)
    out_uv = np.zeros((capacity, 2))
    out_area = np.zeros(capacity)
    rim_w = np.full(capacity, -1, np.int64)
    rim_f = np.zeros(capacity)
    n_rim = np.zeros(m_rows, np.int64)
    t_max = uv.shape[1]
    pu, pv = np.zeros(t_max), np.zeros(t_max)
    pt = np.zeros(t_max, np.int64)
    order = np.zeros(t_max, np.int64)  # a point's place among the points in view
    k = 0
    for m in range(m_rows):
        i = idx[m]
        row = f[i]
        cx, cy = row[_CX], row[_CY]
        miss, sd, near_r2 = row[_MISS], row[_SD], row[_NEAR_R2]
        n_points = 0
        seen = 0
        for t in range(n_beacons):
            if ok[i, t] and kept[i, t] >= miss and visible[i, t]:
                order[t] = seen
                seen += 1
                u = uv[i, t, 0] + (0.0 + sd * z[i, t, 0])
                v = uv[i, t, 1] + (0.0 + sd * z[i, t, 1])
                x, y = u - cx, v - cy
                if x * x + y * y <= near_r2:
                    pu[n_points], pv[n_points], pt[n_points] = u, v, t
                    n_points += 1
        in_view = seen
        for t in range(n_beacons, n_targets[i]):
            if visible[i, t]:
                order[t] = in_view
                in_view += 1
                pu[n_points], pv[n_points], pt[n_points] = uv[i, t, 0], uv[i, t, 1], t
                n_points += 1
        noisy = noise[i] > 0
        n_rim[m] = in_view if noisy else 0
        edge, zone = row[_ZONE_PX], row[_ZONE_RAD]
        within = edge * (1.0 - 1e-9)
        for p in range(n_points):
            u, v, t = pu[p], pv[p], pt[p]
            r = cpython_hypot(u - cx, v - cy)  # the plain-float zone test's math.hypot
            if not r < within:  # AnalyticSensor._in_zone
                if not r <= edge * (1.0 + 1e-9):
                    continue  # NaN (outside the image circle) too
                if not radius_to_theta(row, r) <= zone:
                    continue
            area = _area_at(row, grid[i], u, v)
            out_colour[k] = colour[i, t]
            out_uv[k, 0], out_uv[k, 1] = u, v
            out_area[k] = area
            if noisy:
                rim_w[k] = order[t]
                rim_f[k] = sigma[i, t] * math.sqrt(area / math.pi)
            k += 1
        for q in range(n_false[i]):
            r, a = false[i, q, 0], false[i, q, 1]
            out_colour[k] = int(false[i, q, 2])
            out_uv[k, 0], out_uv[k, 1] = cx + r * math.cos(a), cy + r * math.sin(a)
            out_area[k] = FALSE_POSITIVE_AREA_PX
            k += 1
        offsets[m + 1] = k
    return offsets, out_colour, out_uv, out_area, rim_w, rim_f, n_rim


@njit(cache=True)
def _frames(
    idx: np.ndarray,
    project: bool,
    b: np.ndarray,
    origin: np.ndarray,
    f: np.ndarray,
    points: np.ndarray,
    boxes: np.ndarray,
    n_boxes: np.ndarray,
    projected: np.ndarray,
    uv: np.ndarray,
    ok: np.ndarray,
    n_targets: np.ndarray,
    ray: np.ndarray,
    colour: np.ndarray,
    visible: np.ndarray,
    sigma: np.ndarray,
    z: np.ndarray,
    kept: np.ndarray,
    noise: np.ndarray,
    false: np.ndarray,
    n_false: np.ndarray,
    grid: np.ndarray,
):
    """One call for a frame of rows ``idx``: the projection, detections and ground truth.

    :func:`_project_rows` (when ``project``), then :func:`_detections` and the ground truth;
    with ``need`` (M,), whether any row needs rays (its detections then wait for its
    projection with rays and a call without ``project``) and the centroid draws in all.
    """
    m_rows, n = len(idx), points.shape[1]
    need = np.zeros(m_rows, np.bool_)
    anything = False
    if project:
        anything = _project_rows(
            idx, b, origin, f, points, boxes, n_boxes, projected, uv, ok, n_targets, ray, need
        )
    found = _detections(
        idx, f, n, n_targets, uv, ok, colour, visible, sigma, z, kept, noise, false, n_false, grid
    )
    truth_uv = np.empty((m_rows, n, 2))
    imaged = np.empty((m_rows, n), np.bool_)
    for m in range(m_rows):
        truth_uv[m] = uv[idx[m], :n]
        imaged[m] = ok[idx[m], :n]
    return need, anything, found, truth_uv, imaged, found[6].sum()


@njit(cache=True)
def _add_centroid_noise(
    offsets: np.ndarray,
    uv: np.ndarray,
    rim_w: np.ndarray,
    rim_f: np.ndarray,
    rim: np.ndarray,
    n_rim: np.ndarray,
) -> None:
    """Moves each detection by its centroid draw: (u + ru f, v + rv f).

    ``rim`` holds each row's ``n_rim`` draws, the rows in turn.
    """
    at = 0
    for m in range(len(offsets) - 1):
        for k in range(offsets[m], offsets[m + 1]):
            w = rim_w[k]
            if w >= 0:
                fk = rim_f[k]
                uv[k, 0] = uv[k, 0] + rim[at + w, 0] * fk
                uv[k, 1] = uv[k, 1] + rim[at + w, 1] * fk
        at += n_rim[m]


def _grown(a: np.ndarray, axis: int, size: int) -> np.ndarray:
    """``a`` with axis ``axis`` at least ``size`` long (zeros past the old end)."""
    if a.shape[axis] >= size:
        return a
    shape = list(a.shape)
    shape[axis] = size
    out = np.zeros(shape, a.dtype)
    out[tuple(slice(0, s) for s in a.shape)] = a
    return out


class SensorRows:
    """N analytic sensors' constants and one frame's inputs (module docstring).

    Targets are the B beacons, then a frame's imaged distractors (a fault's).

    Attributes:
        sensors: (N,) the sensor of each row (its generator draws the centroid noise).
        f: (N, ·) each row's lens, zone, noise and boxes' numbers.
        points: (N, B, 3) the beacons in the world.
        boxes: (N, G, 6) the static geoms that may block a line of sight; ``n_boxes`` (N,).
        grid: (N, H, W) the blob-area look-up of each row's recogniser.
        projected: (N,) bool, the sensor projects in Python (with occlusion rays) every frame.
        uv, ok: (N, T, 2) and (N, T) the frame's targets' pixels and whether each is imaged.
        n_targets: (N,) the frame's targets.
        colour, visible, sigma: (N, T) each target's colour, brightness test and the σ of its
            centroid noise.
        z, kept: (N, B, 2) and (N, B) the frame's pixel noise and miss draws.
        noise: (N,) the frame's image noise (grey levels, 1 σ).
        false, n_false: (N, F, 3) the frame's false positives (radius, angle, colour), (N,).
    """

    def __init__(self, n: int, n_beacons: int) -> None:
        self.n, self.n_beacons = n, b = n, n_beacons
        self.sensors: list[Any] = [None] * n
        self.f = np.zeros((n, _F_WIDTH))
        self.points = np.zeros((n, b, 3))
        self.boxes = np.zeros((n, 0, 6))
        self.n_boxes = np.zeros(n, np.int64)
        self.grid = np.zeros((n, 1, 1))
        self.projected = np.zeros(n, bool)
        self.uv = np.zeros((n, b, 2))
        self.ok = np.zeros((n, b), bool)
        self.n_targets = np.full(n, b, np.int64)
        self.colour = np.zeros((n, b), np.int64)
        self.visible = np.zeros((n, b), bool)
        self.sigma = np.zeros((n, b))
        self.z = np.zeros((n, b, 2))
        self.kept = np.zeros((n, b))
        self.noise = np.zeros(n)
        self.false = np.zeros((n, 0, 3))
        self.n_false = np.zeros(n, np.int64)
        self._ray = np.zeros(b, bool)

    @property
    def arrays(self) -> tuple[np.ndarray, ...]:
        """What :func:`_frames` reads and writes, in its order (as the arrays are now)."""
        return (
            self.f,
            self.points,
            self.boxes,
            self.n_boxes,
            self.projected,
            self.uv,
            self.ok,
            self.n_targets,
            self._ray,
            self.colour,
            self.visible,
            self.sigma,
            self.z,
            self.kept,
            self.noise,
            self.false,
            self.n_false,
            self.grid,
        )

    def set_row(
        self,
        i: int,
        sensor: Any,
        lens: Lens,
        numbers: tuple[float, float, float, float, float],
        points: np.ndarray,
        colours: list[int],
        corridor: np.ndarray,
        boxes: np.ndarray,
        area_grid: np.ndarray,
        grid_origin: tuple[float, float],
        grid_step: float,
        projected: bool,
    ) -> None:
        """Row ``i``'s constants (its sensor's; see :class:`SensorRows`).

        Args:
            i: the row.
            sensor: its sensor.
            lens: the true lens.
            numbers: (valid zone rad, zone radius px, its squared margin, pixel noise σ, miss
                probability).
            points: (B, 3) the beacons.
            colours: (B,) their colours.
            corridor: (6,) the corridor's box (low, high).
            boxes: (G, 6) the static geoms that may block a line of sight.
            area_grid: (H, W) the blob-area look-up.
            grid_origin: its (row, column) origin in the image.
            grid_step: its step (px).
            projected: the sensor projects in Python every frame.
        """
        self.sensors[i] = sensor
        r = self.f[i]
        r[:LENS_WIDTH] = lens_array(lens)
        r[_ZONE_RAD : _MISS + 1] = numbers
        h, w = area_grid.shape
        r[_GRID_R0], r[_GRID_C0] = grid_origin
        r[_GRID_LAST_I], r[_GRID_LAST_J], r[_GRID_STEP] = h - 1, w - 1, grid_step
        r[_BOX : _BOX + 6] = corridor
        r[_TARGETS : _TARGETS + 3] = points.min(axis=0, initial=np.inf)
        r[_TARGETS + 3 : _TARGETS + 6] = points.max(axis=0, initial=-np.inf)
        self.points[i] = points
        self.colour[i, : self.n_beacons] = colours
        self.boxes = _grown(self.boxes, 1, len(boxes))
        self.boxes[i, : len(boxes)] = boxes
        self.n_boxes[i] = len(boxes)
        self.grid = _grown(_grown(self.grid, 1, h), 2, w)
        self.grid[i, :h, :w] = area_grid
        self.projected[i] = projected
        self.n_targets[i] = self.n_beacons

    def set_false(self, i: int, radius: np.ndarray, angle: np.ndarray, colour: np.ndarray) -> None:
        """Row ``i``'s false positives of this frame."""
        k = len(radius)
        self.false = _grown(self.false, 1, k)
        f = self.false[i]
        f[:k, 0], f[:k, 1], f[:k, 2] = radius, angle, colour
        self.n_false[i] = k

    def set_targets(
        self,
        i: int,
        uv: np.ndarray,
        ok: np.ndarray,
        extra_colour: list[int],
        extra_visible: np.ndarray,
        extra_sigma: np.ndarray,
    ) -> None:
        """Row ``i``'s targets projected in Python: (T, 2) ``uv``, (T,) ``ok`` (T = B + E).

        The E targets past the beacons (imaged distractors) come with their colours, brightness
        tests and centroid σ.
        """
        t = len(uv)
        if t > self.uv.shape[1]:
            self.uv = _grown(self.uv, 1, t)
            self.ok = _grown(self.ok, 1, t)
            self.colour = _grown(self.colour, 1, t)
            self.visible = _grown(self.visible, 1, t)
            self.sigma = _grown(self.sigma, 1, t)
        n = self.n_beacons
        self.uv[i, :t] = uv
        self.ok[i, :t] = ok
        self.colour[i, n:t] = extra_colour
        self.visible[i, n:t] = extra_visible
        self.sigma[i, n:t] = extra_sigma
        self.n_targets[i] = t


@dataclass(frozen=True)
class Frames:
    """The detections of M rows' frames (CSR) and their ground truth.

    Attributes:
        offsets: (M + 1,) row m's detections are ``offsets[m]:offsets[m + 1]``.
        colour: (K,) each detection's colour class.
        uv: (K, 2) its centroid (px).
        area: (K,) its blob's area (px²; the expected area is the same).
        truth_uv: (M, B, 2) each beacon's true pixel (NaN outside the field of view).
        imaged: (M, B) bool, whether each beacon is imaged (in view, not hidden, not taken away).
    """

    offsets: np.ndarray
    colour: np.ndarray
    uv: np.ndarray
    area: np.ndarray
    truth_uv: np.ndarray
    imaged: np.ndarray


def capture_rows(
    rows: SensorRows, idx: np.ndarray, cam_xmat: np.ndarray, cam_xpos: np.ndarray
) -> Frames:
    """The frames of rows ``idx`` (M,), prepared (:meth:`AnalyticSensor.prepare`).

    Args:
        rows: the rows.
        idx: (M,) int64 the rows with a frame.
        cam_xmat: (M, 9) each row's camera orientation (MuJoCo's ``cam_xmat``).
        cam_xpos: (M, 3) its position.
    """
    # camera_pose's rotations and TargetProjector.project's camera-frame points, stacked.
    rot = np.matmul(cam_xmat.reshape(-1, 3, 3), CV_FROM_MJ)
    b = np.matmul(rows.points[idx] - cam_xpos[:, None, :], rot)
    need, anything, found, truth_uv, imaged, rims = _frames(idx, True, b, cam_xpos, *rows.arrays)
    if anything:
        for m in np.flatnonzero(need).tolist():
            rows.sensors[int(idx[m])].project_with_rays(rot[m], cam_xpos[m])
        _, _, found, truth_uv, imaged, rims = _frames(idx, False, b, cam_xpos, *rows.arrays)
    offsets, colour, uv, area, rim_w, rim_f, n_rim = found
    if rims:
        # The centroid noise, one draw per point in view, from each env's own generator.
        sensors = rows.sensors
        draws = [
            sensors[i].rng.normal(0.0, 1.0, (c, 2))
            for i, c in zip(idx.tolist(), n_rim.tolist(), strict=True)
            if c
        ]
        rim = draws[0] if len(draws) == 1 else np.concatenate(draws)
        _add_centroid_noise(offsets, uv, rim_w, rim_f, rim, n_rim)
    k = int(offsets[-1])
    return Frames(offsets, colour[:k], uv[:k], area[:k], truth_uv, imaged)
