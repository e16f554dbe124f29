"""Colour recogniser: finds the beacons anywhere in the fish-eye image from colour alone.

HSV thresholds on each beacon colour's hue (OpenCV's 0–179 hue circle, with a saturation and a
value floor), connected components, then rejection of what cannot be a ceiling disc: blobs
outside the valid zone near the rim, blobs that are not compact, and blobs whose area is far from
what a disc of the known diameter on the ceiling plane would cover at that pixel. The last test
is what rejects a red fire-hydrant cabinet on the wall: near the horizon a ceiling disc is a few
pixels, the cabinet hundreds.
(A group is acquired from nothing by :mod:`agvsim.perception.relocalise`, which pairs the
colours at the mapped separation.)

:meth:`Recogniser.detect` searches the whole valid zone; :meth:`Recogniser.detect_in` only boxes
of it (regions of interest around tracked beacons). A blob that touches a box's side inside the
zone is left out there (it is cut): it is found whole by a box that holds it, or by the whole-zone
search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

from agvsim.perception.lens import Lens
from agvsim.perception.rectify import pixels_to_plane, plane_to_pixels

_GRID = 4  # px, step of the expected-area look-up grid
_VALUE_MIN = 40  # the value floor (dark surfaces; value_min, the analytic sensor's too)
_SIZE_RATIO = (0.3, 3.0)  # the accepted range of a blob's measured / expected area
_U8 = NDArray[np.uint8]


@dataclass(frozen=True)
class Candidate:
    """A blob that may be a beacon.

    Attributes:
        colour: colour class (index into the recogniser's colours).
        uv: (2,) float64 centroid in pixels.
        area_px: blob area.
        expected_area_px: area a beacon disc would have at ``uv``.
    """

    colour: int
    uv: np.ndarray
    area_px: float
    expected_area_px: float


def rgb_to_hue(rgb: tuple[float, float, float]) -> int:
    """OpenCV hue (0–179) of a linear RGB colour in [0, 1]."""
    px = np.clip(np.asarray(rgb) * 255.0, 0, 255).astype(np.uint8).reshape(1, 1, 3)
    return int(cv2.cvtColor(px, cv2.COLOR_RGB2HSV)[0, 0, 0])


# Recogniser._geometry_tables by (lens, zone, plane height, disc radius), a few at most.
_GEOMETRY_TABLES: dict[tuple, tuple] = {}


def _zone_pixels(lens: Lens, valid_zone_rad: float) -> np.ndarray:
    """(H, W) bool: the pixels whose off-axis angle θ(r) is within the valid zone.

    θ(r) increases, so θ ≤ zone exactly when r ≤ r(zone); radii within a relative 1e-9 of r(zone)
    are settled by θ itself (as the analytic sensor does), and a zone as wide as the field of
    view by θ everywhere (NaN, outside the image circle, is out).
    """
    if not valid_zone_rad < lens.half_fov_rad:
        r = np.hypot(np.arange(lens.width) - lens.cx, (np.arange(lens.height) - lens.cy)[:, None])
        return np.nan_to_num(lens.radius_to_theta(r), nan=9.0) <= valid_zone_rad
    edge = float(lens.theta_to_radius(valid_zone_rad))
    # Only the square around the zone's circle (a pixel further along a row or a column is
    # further in radius too).
    reach = edge * (1.0 + 1e-9) + 1.0
    r0, r1 = max(math.floor(lens.cy - reach), 0), min(math.ceil(lens.cy + reach) + 1, lens.height)
    c0, c1 = max(math.floor(lens.cx - reach), 0), min(math.ceil(lens.cx + reach) + 1, lens.width)
    zone = np.zeros((lens.height, lens.width), bool)
    if r0 >= r1 or c0 >= c1:
        return zone
    r = np.hypot(np.arange(c0, c1) - lens.cx, (np.arange(r0, r1) - lens.cy)[:, None])
    inside = r < edge * (1.0 - 1e-9)
    near = ~inside & (r <= edge * (1.0 + 1e-9))
    if near.any():
        inside[near] = np.nan_to_num(lens.radius_to_theta(r[near]), nan=9.0) <= valid_zone_rad
    zone[r0:r1, c0:c1] = inside
    return zone


class Recogniser:
    """Finds beacon candidates of each colour.

    Args:
        colours_rgb: the beacon colours (class order).
        lens: the lens model.
        plane_height_m: height of the beacons' faces above the lens.
        disc_diameter_m: beacon diameter.
        valid_zone_rad: largest off-axis angle at which beacons are used.
        hue_tolerance: accepted hue difference (OpenCV units, 2° each).
        saturation_min: the floor that rejects white and grey surfaces.
    """

    def __init__(
        self,
        colours_rgb: list[tuple[float, float, float]],
        lens: Lens,
        *,
        plane_height_m: float,
        disc_diameter_m: float,
        valid_zone_rad: float,
        hue_tolerance: int = 12,
        saturation_min: int = 90,
    ) -> None:
        self.lens = lens
        self.plane_height_m = plane_height_m
        self.disc_radius_m = disc_diameter_m / 2.0
        self.valid_zone_rad = valid_zone_rad
        self.hues = [rgb_to_hue(c) for c in colours_rgb]
        idx = np.arange(256)
        self._hue_luts = []
        for hue in self.hues:
            d = np.abs((idx - hue + 90) % 180 - 90)
            self._hue_luts.append(
                np.where((d <= hue_tolerance) & (idx < 180), 255, 0).astype(np.uint8)
            )
        self._sat_min = saturation_min
        self.value_min = _VALUE_MIN
        # The zone's mask and the area look-up depend on the geometry alone: built once per
        # process for each (read-only, shared by the recognisers of that geometry).
        key = (lens, float(valid_zone_rad), float(plane_height_m), self.disc_radius_m)
        tables = _GEOMETRY_TABLES.get(key)
        if tables is None:
            if len(_GEOMETRY_TABLES) >= 8:
                _GEOMETRY_TABLES.pop(next(iter(_GEOMETRY_TABLES)))
            tables = _GEOMETRY_TABLES[key] = self._geometry_tables()
        (
            self._box,
            self._zone_crop,
            self._area_grid,
            self._area_rows,
            self._grid_origin,
            self._grid_last,
        ) = tables

    def _geometry_tables(self) -> tuple:
        """The zone's box, its mask over the box, and the expected-area look-up (``__init__``)."""
        zone = _zone_pixels(self.lens, self.valid_zone_rad)
        rows, cols = np.flatnonzero(zone.any(axis=1)), np.flatnonzero(zone.any(axis=0))
        # Masks and components are computed on the valid zone's bounding box only.
        box = (
            (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)
            if rows.size
            else (0, 0, 0, 0)
        )
        r0, r1, c0, c1 = box
        zone_crop = np.where(zone[r0:r1, c0:c1], np.uint8(255), np.uint8(0))
        # Expected beacon area on a coarse grid over the zone (it varies slowly): a look-up.
        gv, gu = np.mgrid[r0 : r1 + _GRID : _GRID, c0 : c1 + _GRID : _GRID]
        grid = np.stack([gu.ravel(), gv.ravel()], axis=1).astype(np.float64)
        area_grid = self._expected_area_exact(grid).reshape(gu.shape)
        for a in (zone_crop, area_grid):
            a.setflags(write=False)
        # The look-up's origin and last row and column, for expected_area_at.
        last = (area_grid.shape[0] - 1, area_grid.shape[1] - 1)
        return box, zone_crop, area_grid, area_grid.tolist(), (float(r0), float(c0)), last

    # --- geometry -----------------------------------------------------------------------------

    def expected_area_px(self, uv: np.ndarray) -> np.ndarray:
        """Area (px²) of a beacon disc imaged at pixels ``uv`` ((N, 2) → (N,)), in the zone."""
        uv = np.atleast_2d(np.asarray(uv, dtype=np.float64))
        return np.array([self.expected_area_at(u, v) for u, v in uv.tolist()]).reshape(len(uv))

    def expected_area_at(self, u: float, v: float) -> float:
        """:meth:`expected_area_px` of one pixel (u, v), on plain floats (NaN: no pixel)."""
        if not (math.isfinite(u) and math.isfinite(v)):
            return math.nan
        r0, c0 = self._grid_origin
        last_i, last_j = self._grid_last
        i = round((v - r0) / _GRID)
        j = round((u - c0) / _GRID)
        i = 0 if i < 0 else last_i if i > last_i else i
        j = 0 if j < 0 else last_j if j > last_j else j
        return self._area_rows[i][j]

    def _expected_area_exact(self, uv: np.ndarray) -> np.ndarray:
        h = self.plane_height_m
        p = pixels_to_plane(self.lens, uv, h)
        e = 0.01
        px = plane_to_pixels(self.lens, p + np.array([e, 0.0]), h) - uv
        py = plane_to_pixels(self.lens, p + np.array([0.0, e]), h) - uv
        det = np.abs(px[:, 0] * py[:, 1] - px[:, 1] * py[:, 0]) / (e * e)  # px² per m²
        return np.pi * self.disc_radius_m**2 * det

    def expected_radius_at(self, u: float, v: float) -> float:
        """Radius (px) of a disc with the beacon's area at pixel (u, v) (0: no pixel)."""
        area = self.expected_area_at(u, v)
        return math.sqrt(area / math.pi) if math.isfinite(area) else 0.0

    # --- detection ------------------------------------------------------------------------------

    @staticmethod
    def hsv(
        image: np.ndarray,
        box: tuple[int, int, int, int] | None = None,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """RGB (H, W, 3) uint8 to OpenCV HSV.

        Args:
            image: the RGB image.
            box: (row0, row1, col0, col1): convert only there, zeros (black) elsewhere — the
                part of a ``zone`` render that holds the picture; None: the whole image.
            out: with ``box``, an (H, W, 3) uint8 array, zero outside ``box``, to write into
                (a buffer kept from frame to frame); None: a new array.
        """
        if box is None:
            return cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
        r0, r1, c0, c1 = box
        if out is None:
            out = np.zeros_like(image)
        out[r0:r1, c0:c1] = cv2.cvtColor(image[r0:r1, c0:c1], cv2.COLOR_RGB2HSV)
        return out

    @property
    def zone_box(self) -> tuple[int, int, int, int]:
        """(row0, row1, col0, col1) of the valid zone's bounding box."""
        return self._box

    def colour_mask(
        self, hsv: np.ndarray, colour: int, box: tuple[int, int, int, int]
    ) -> np.ndarray:
        """Mask (255) of the colour's pixels inside the valid zone: (h, w) uint8 over ``box``.

        ``box`` (row0, row1, col0, col1) lies inside the zone's bounding box (:attr:`zone_box`).
        """
        r0, r1, c0, c1 = box
        h, s, v = cv2.split(hsv[r0:r1, c0:c1])
        # (uint8 images: OpenCV's stubs type them as any integer or floating array)
        mask = cast(_U8, cv2.LUT(h, self._hue_luts[colour]))
        mask &= cast(_U8, cv2.threshold(s, self._sat_min - 1, 255, cv2.THRESH_BINARY)[1])
        mask &= cast(_U8, cv2.threshold(v, self.value_min - 1, 255, cv2.THRESH_BINARY)[1])
        z0, _, zc0, _ = self._box
        return mask & self._zone_crop[r0 - z0 : r1 - z0, c0 - zc0 : c1 - zc0]

    def detect(self, hsv: np.ndarray) -> list[Candidate]:
        """Beacon candidates in the whole image (``hsv`` from :meth:`hsv`)."""
        out: list[Candidate] = []
        for colour in range(len(self.hues)):
            self._detect_box(hsv, colour, self._box, out)
        return out

    def detect_in(
        self, hsv: np.ndarray, boxes: list[tuple[int, int, int, int]]
    ) -> tuple[list[Candidate], bool]:
        """Beacon candidates in regions of interest only.

        Args:
            hsv: the HSV image (:meth:`hsv`).
            boxes: (row0, row1, col0, col1) each; clipped to the valid zone's bounding box, and
                should not overlap (a blob in two boxes would be found twice).

        Returns:
            The candidates, colour by colour and box by box, and whether some blob (2 px or more)
            of a beacon colour was cut: a blob that touches a box's side (other than the zone
            box's own) is cut by it and left out.
        """
        z0, z1, zc0, zc1 = self._box
        clipped = []
        for r0, r1, c0, c1 in boxes:
            b = (max(r0, z0), min(r1, z1), max(c0, zc0), min(c1, zc1))
            if b[1] > b[0] and b[3] > b[2]:
                clipped.append(b)
        out: list[Candidate] = []
        cut = False
        for colour in range(len(self.hues)):
            for b in clipped:
                cut |= self._detect_box(hsv, colour, b, out)
        return out, cut

    def _detect_box(
        self, hsv: np.ndarray, colour: int, box: tuple[int, int, int, int], out: list[Candidate]
    ) -> bool:
        """Appends the candidates of ``colour`` in ``box`` to ``out``.

        Returns:
            Whether a blob of 2 px or more was cut by a side of ``box`` inside the zone's box.
        """
        mask = self.colour_mask(hsv, colour, box)
        n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if n <= 1:
            return False
        r0, r1, c0, c1 = box
        stats, centroids = stats[1:], centroids[1:] + (c0, r0)
        keep = stats[:, cv2.CC_STAT_AREA] >= 2
        cut = False
        if box != self._box:
            # Blobs cut by a side of the box that lies inside the zone's box are not whole.
            z0, z1, zc0, zc1 = self._box
            x, y = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
            w, h = stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]
            whole = (c0 == zc0) | (x > 0)
            whole &= (r0 == z0) | (y > 0)
            whole &= (c1 == zc1) | (x + w < c1 - c0)
            whole &= (r1 == z1) | (y + h < r1 - r0)
            cut = bool((keep & ~whole).any())
            keep &= whole
        stats, centroids = stats[keep], centroids[keep]
        if len(stats) == 0:
            return cut
        expected = self.expected_area_px(centroids)
        for (_x, _y, w, h, area), uv, exp in zip(stats, centroids, expected, strict=True):
            ratio = area / max(exp, 1e-9)
            fill = area / float(w * h)
            aspect = max(w, h) / max(min(w, h), 1)
            if not (_SIZE_RATIO[0] <= ratio <= _SIZE_RATIO[1]):
                continue
            if fill < 0.45 or aspect > 3.0:
                continue
            out.append(Candidate(colour, uv.astype(np.float64), float(area), float(exp)))
        return cut
