"""How the recogniser searches one frame for the tracker.

Where the recogniser searches an image (:class:`ImageSearch`, for
:class:`agvsim.perception.pipeline.Perception`): every query of the tracker is "the candidate of
this colour nearest this pixel, within d px". While the filters are healthy
(the last frame measured every wanted beacon without a re-initialisation, and the filters are
all there), the recogniser searches only regions of interest that cover each wanted beacon's
association gate with room for its blob; a query that reaches outside them, or a beacon-coloured
blob cut by one of their sides, makes it search the whole zone after all, so the tracker gets the
answers the whole-zone search would give. The whole zone is searched anyway every
``full_search_every`` frames (the reported candidates, and what a viewer shows, are whole then),
whenever a filter was lost or re-initialised, a group is being acquired (a wanted beacon without
a filter), no fix was made (the relocalisation's group count needs every candidate), and while
relocalising.
"""

from __future__ import annotations

import math

import numpy as np

from agvsim.perception.recogniser import Candidate, Recogniser


class ImageSearch:
    """The recogniser's candidates in one frame, searched where they are needed.

    Either the whole valid zone (:meth:`whole`) or regions of interest (:meth:`search_boxes`);
    :meth:`rows_within` answers a query near a pixel, searching the whole zone first when the
    regions do not cover it.

    Args:
        recogniser: the recogniser.
        hsv: the frame's HSV image.
    """

    def __init__(self, recogniser: Recogniser, hsv: np.ndarray) -> None:
        self.recogniser = recogniser
        self.hsv = hsv
        self.candidates: list[Candidate] = []
        self._rows: list[tuple[int, float, float, Candidate]] = []
        self._boxes: list[tuple[int, int, int, int]] | None = None  # None: nothing searched
        self._whole = False

    def whole(self) -> list[Candidate]:
        """The candidates of the whole zone (searched once)."""
        if not self._whole:
            self.candidates = self.recogniser.detect(self.hsv)
            self._rows = candidate_rows(self.candidates)
            self._whole = True
        return self.candidates

    def search_boxes(self, boxes: list[tuple[int, int, int, int]], max_fraction: float) -> bool:
        """Searches regions of interest (merged where they overlap).

        Returns:
            False, having searched nothing, when the merged regions cover more than
            ``max_fraction`` of the zone's bounding box or a beacon-coloured blob is cut by one
            of their sides: the whole zone is to be searched instead.
        """
        z0, z1, zc0, zc1 = self.recogniser.zone_box
        clipped = [
            (max(r0, z0), min(r1, z1), max(c0, zc0), min(c1, zc1)) for r0, r1, c0, c1 in boxes
        ]
        merged = merge_boxes([b for b in clipped if b[1] > b[0] and b[3] > b[2]])
        area = sum((r1 - r0) * (c1 - c0) for r0, r1, c0, c1 in merged)
        if area > max_fraction * (z1 - z0) * (zc1 - zc0):
            return False
        found, cut = self.recogniser.detect_in(self.hsv, merged)
        if cut:
            return False
        self.candidates = found
        self._rows = candidate_rows(found)
        self._boxes = merged
        return True

    def rows_within(self, u: float, v: float, reach: float) -> list[tuple]:
        """(colour, u, v, candidate) rows that answer a query within ``reach`` px of (u, v)."""
        if self._whole:
            return self._rows
        z0, z1, zc0, zc1 = self.recogniser.zone_box
        # The query's square, clipped to the zone's box (nothing is found beyond it), with a
        # pixel to spare, must lie in one searched box.
        q = (
            max(v - reach - 1.0, z0),
            min(v + reach + 1.0, z1),
            max(u - reach - 1.0, zc0),
            min(u + reach + 1.0, zc1),
        )
        if self._boxes is not None and (
            q[0] >= q[1]
            or q[2] >= q[3]
            or any(
                b[0] <= q[0] and q[1] <= b[1] and b[2] <= q[2] and q[3] <= b[3] for b in self._boxes
            )
        ):
            return self._rows
        self.whole()
        return self._rows


def merge_boxes(boxes: list[tuple[int, int, int, int]]) -> list[tuple[int, int, int, int]]:
    """Boxes (row0, row1, col0, col1) with overlapping ones merged into their bounding boxes.

    Pairs are replaced until none overlap; touching boxes are merged too (a blob on their seam
    would be cut).
    """
    out = list(boxes)
    merged = True
    while merged:
        merged = False
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                a, b = out[i], out[j]
                if a[0] <= b[1] and b[0] <= a[1] and a[2] <= b[3] and b[2] <= a[3]:
                    out[i] = (min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3]))
                    del out[j]
                    merged = True
                    break
            if merged:
                break
    return out


def candidate_rows(candidates: list[Candidate]) -> list[tuple[int, float, float, Candidate]]:
    """(colour, u, v, candidate) per candidate: its float64 pixel as plain floats, for the loops."""
    rows = []
    for c in candidates:
        u, v = c.uv.tolist()
        rows.append((c.colour, u, v, c))
    return rows


def nearest_candidate(cands: list[tuple], colour: int, u: float, v: float, gate: float):
    """The candidate of ``colour`` nearest (u, v) within ``gate`` px (the last of equals).

    Args:
        cands: (colour, u, v, candidate) per candidate (:func:`candidate_rows`).
        colour: the beacon colour wanted.
        u: the pixel's column.
        v: its row.
        gate: the largest distance accepted (px).
    """
    best, best_d = None, gate
    for c_colour, cu, cv, c in cands:
        if c_colour != colour:
            continue
        d = math.hypot(cu - u, cv - v)
        if d <= best_d:
            best, best_d = c, d
    return best


def roi_box(recogniser: Recogniser, u: float, v: float, gate: float) -> tuple[int, int, int, int]:
    """The region of interest (row0, row1, col0, col1) of a beacon predicted at (u, v).

    It holds the association gate, the filter's validation disc around its estimate and the
    blob: the gate plus three blob radii plus 3 px around the prediction.
    """
    half = gate + 3.0 * recogniser.expected_radius_at(u, v) + 3.0
    return (
        math.floor(v - half),
        math.ceil(v + half) + 1,
        math.floor(u - half),
        math.ceil(u + half) + 1,
    )
