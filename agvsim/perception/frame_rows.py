"""One compiled call over the analytic frames of a tick, for every row whose estimate is trusted.

Per row (:class:`agvsim.perception.pipeline.Perception`'s steps 1, 2 and 4 on the analytic
sensor's detections, and what :meth:`agvsim.onboard.OnboardComputer.perceive` sends): the
predicted pose (the EKF's row, or without fusion the last fix with its growth in time) →
:func:`~agvsim.perception.backend.select` → :func:`~agvsim.perception.backend.associate` →
:func:`~agvsim.perception.backend.plane_points` → :func:`~agvsim.perception.backend.fix` → the
EKF's update (fusion) → the serial link's :func:`~agvsim.perception.onboard_core.send`.

A row whose frame gives no fix is left to Python (status :data:`NO_FIX`): whether the frame
showed a full group (the relocalisation's count), a relocalisation, and what goes on the link.
Its state is as the kernel left it: the current group chosen, nothing else changed.

The rows' state is an :class:`~agvsim.perception.onboard_core.OnboardCore`'s; the tables (map,
mount, lens, settings) are one :class:`~agvsim.perception.backend.BackEnd`'s, shared by every
row of a call (a level mount: a tilted mount's frames go through Python). The detections come
in CSR form (:class:`DetectionRows`, as the batch's sensor gives them): frame f's are
``offsets[f]:offsets[f + 1]`` of ``colour`` and ``uv``. The numbers are
those of the Python the kernel replaced, bit for bit (the same kernels, the same order).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from agvsim.control.path import wrap
from agvsim.perception.backend import BackEnd, associate, fix, plane_points, select
from agvsim.perception.onboard_core import (
    CURRENT,
    FUSION,
    LAST_COV,
    LAST_N,
    LAST_POSE,
    LAST_T,
    PF_TWO,
    UNCONFIRMED,
    OnboardCore,
    ekf_update,
    send,
)
from agvsim.perception.recogniser import Candidate

__all__ = ["FIXED", "NO_FIX", "SINGULAR", "DetectionRows", "TrackRows", "prediction", "track_rows"]

# What happened to a row (TrackRows.info[:, 0]).
FIXED, NO_FIX, SINGULAR = 0, 1, 2
# TrackRows.info's columns: the status, the fix's beacons, the wanted beacons, the groups.
_STATUS, _N_FIX, _N_WANTED, _N_GROUPS = 0, 1, 2, 3


@njit(cache=True)
def prediction(ekf, pf, ps, i, t, pose, cov) -> None:
    """Step 1 for row ``i`` at ``t`` into ``pose``, ``cov``: the EKF's, or the last fix's."""
    if ps[i, FUSION] != 0:
        e = ekf[i]
        pose[0], pose[1], pose[2] = e[0], e[1], wrap(e[2])
        for k in range(9):
            cov[k // 3, k % 3] = e[3 + k]
        return
    # The last fix, less certain with time (at up to 1 m/s and 1 rad/s).
    p = pf[i]
    grow = (t - p[LAST_T]) ** p[PF_TWO]
    for k in range(3):
        pose[k] = p[LAST_POSE + k]
    for k in range(9):
        cov[k // 3, k % 3] = p[LAST_COV + k] + (grow if k % 4 == 0 else 0.0)


@njit(cache=True)
def track_rows(
    core, rows, frames, t, delay, offsets, colour, uv, send_link, track_groups, tables, out
):
    """Each of ``rows``'s frame, tracked (module docstring); the link's rings must have room.

    Args:
        core: the core's (ekf, f, s, link, pf, ps).
        rows: (M,) the rows with a frame.
        frames: (M,) int64 its frame in ``offsets``.
        t: (M,) its exposure time.
        delay: (M,) the link's extra delay for its result.
        offsets: (F + 1,) int64 pointers into colour and uv, each frame's detections.
        colour: (K,) int64 the detections' colours.
        uv: (K, 2) their pixels.
        send_link: whether results go onto the link (a stack without a computer sends none).
        track_groups: how many groups at most.
        tables: the back end's (lens, cfg, xyz, reach2, gptr, gmem, bptr, bgrp, centres, d_map,
            plain_tol, colours, heights) (:attr:`BackEnd.tables`).
        out: :class:`TrackRows`'s (info, fixes, wanted, matched, groups), written.
    """
    ekf, f, s, link, pf, ps = core
    lens, cfg, xyz, reach2, gptr, gmem, bptr, bgrp, centres, d_map, plain_tol, bcol, heights = (
        tables
    )
    info, fixes, wanted, matched, groups = out
    pose, cov = np.empty(3), np.empty((3, 3))
    for m in range(len(rows)):
        i, tm = rows[m], t[m]
        prediction(ekf, pf, ps, i, tm, pose, cov)
        # Step 2: the groups, the wanted beacons, their pixels and gates; the association.
        current, chosen, ids, pix, gates = select(
            pose, cov, ps[i, CURRENT], track_groups, lens, cfg, xyz, reach2, gptr, gmem, bptr,
            bgrp, centres,
        )  # fmt: skip
        ps[i, CURRENT] = current
        lo, hi = offsets[frames[m]], offsets[frames[m] + 1]
        found = associate(colour[lo:hi], uv[lo:hi], bcol[ids], pix, gates)
        info[m, _N_WANTED], info[m, _N_GROUPS] = len(ids), len(chosen)
        groups[m, : len(chosen)] = chosen
        wanted[m, : len(ids)], matched[m, : len(ids)] = ids, found
        # Step 4: the fix from the measured beacons.
        seen = found >= 0  # the wanted beacons with a detection, and its pixel
        mids, muv = ids[seen], uv[lo + found[seen]]
        n, fpose, fcov = 0, pose, cov
        if len(mids) >= 2:
            plane, jac = plane_points(lens, muv, heights[mids])
            n, fpose, fcov = fix(mids, plane, jac, pose, cov, cfg, xyz, d_map, plain_tol)
        info[m, _N_FIX] = n
        if n == 0:
            info[m, _STATUS] = NO_FIX
            continue
        for k in range(12):
            v = fpose[k] if k < 3 else fcov[(k - 3) // 3, (k - 3) % 3]
            fixes[m, k] = pf[i, LAST_POSE + k] = v  # LAST_COV follows LAST_POSE
        pf[i, LAST_T], ps[i, LAST_N], ps[i, UNCONFIRMED] = tm, n, 0
        fusion = ps[i, FUSION] != 0
        if fusion and not ekf_update(ekf, s, i, fpose, fcov):
            info[m, _STATUS] = SINGULAR
            continue
        info[m, _STATUS] = FIXED
        if send_link:
            if fusion:
                x, y, yaw = ekf[i, 0], ekf[i, 1], wrap(ekf[i, 2])
            else:
                x, y, yaw = fpose[0], fpose[1], fpose[2]
            send(f, s, link, i, tm, delay[m], x, y, yaw, len(mids), True)


class DetectionRows:
    """M frames' detections in CSR form: row m's are ``offsets[m]:offsets[m + 1]``.

    What the batch's analytic sensor gives (:class:`agvsim.plant.sensor_kernels.Frames` has
    these fields); perception builds a row's :class:`Candidate` list only where Python needs
    it (:meth:`candidates`).

    Args:
        offsets: (M + 1,) int64.
        colour: (K,) int64 each detection's colour class.
        uv: (K, 2) its centroid (px).
        area: (K,) its blob's area (px²; the expected area is the same).
        lists: each row's candidates where they exist already (:meth:`of_candidates`).
    """

    def __init__(
        self,
        offsets: np.ndarray,
        colour: np.ndarray,
        uv: np.ndarray,
        area: np.ndarray,
        lists: Sequence[list[Candidate]] | None = None,
    ) -> None:
        self.offsets, self.colour, self.uv, self.area = offsets, colour, uv, area
        self._lists = lists

    @classmethod
    def of_candidates(cls, frames: Sequence[list[Candidate]]) -> DetectionRows:
        """The rows of frames' candidate lists (kept: :meth:`candidates` gives them back)."""
        offsets = np.zeros(len(frames) + 1, np.int64)
        offsets[1:] = np.cumsum([len(c) for c in frames])
        flat = [c for cs in frames for c in cs]
        colour = np.array([c.colour for c in flat], dtype=np.int64)
        area = np.array([c.area_px for c in flat], dtype=np.float64)
        if not flat:
            return cls(offsets, colour, np.zeros((0, 2)), area, frames)
        uv = np.concatenate([c.uv for c in flat]).astype(np.float64, copy=False).reshape(-1, 2)
        return cls(offsets, colour, uv, area, frames)

    @classmethod
    def concat(cls, parts: Sequence[DetectionRows]) -> DetectionRows:
        """The rows of ``parts``, one after the other."""
        if len(parts) == 1:
            return parts[0]
        bases = np.cumsum([0] + [int(p.offsets[-1]) for p in parts[:-1]]).tolist()
        sizes = [p.offsets[1:] + base for p, base in zip(parts, bases, strict=True)]
        offsets = np.concatenate([np.zeros(1, np.int64), *sizes])
        return cls(
            offsets,
            np.concatenate([p.colour for p in parts]),
            np.concatenate([p.uv for p in parts]).reshape(-1, 2),
            np.concatenate([p.area for p in parts]),
        )

    def candidates(self, m: int) -> list[Candidate]:
        """Row m's detections as perception's candidates (uv: views, (2,))."""
        if self._lists is not None:
            return self._lists[m]
        s, e = int(self.offsets[m]), int(self.offsets[m + 1])
        area, colour = self.area[s:e].tolist(), self.colour[s:e].tolist()
        return [Candidate(c, uv, a, a) for c, uv, a in zip(colour, self.uv[s:e], area, strict=True)]


class TrackRows:
    """What :func:`track_rows` reported for M rows (its outputs, made here).

    Attributes:
        info: (M, 4) int64: status (:data:`FIXED`, :data:`NO_FIX`, :data:`SINGULAR`), the fix's
            beacons, the wanted beacons, the groups tracked.
        fixes: (M, 12) the fix's pose and covariance.
        wanted, matched: (M, W) int64 the wanted beacons and their detections (-1: none).
        groups: (M, T) int64 the groups tracked.
    """

    def __init__(self, backend: BackEnd, m: int) -> None:
        w = max(1, backend.track_groups * backend.max_group)
        self.info = np.zeros((m, 4), np.int64)
        self.fixes = np.zeros((m, 12))
        self.wanted = np.zeros((m, w), np.int64)
        self.matched = np.zeros((m, w), np.int64)
        self.groups = np.zeros((m, max(1, backend.track_groups)), np.int64)

    def run(
        self,
        core: OnboardCore,
        backend: BackEnd,
        rows: np.ndarray,
        frames: np.ndarray,
        t: np.ndarray,
        delay: np.ndarray,
        detections: DetectionRows,
        send_link: bool,
    ) -> None:
        """:func:`track_rows` on ``core``'s ``rows``, their ``frames`` of ``detections``."""
        if send_link:
            core.room_on_links(rows)
        track_rows(
            (core.ekf, core.f, core.s, core.link, core.pf, core.ps),
            rows,
            frames,
            t,
            delay,
            detections.offsets,
            detections.colour,
            detections.uv,
            send_link,
            backend.track_groups,
            backend.tables,
            (self.info, self.fixes, self.wanted, self.matched, self.groups),
        )

    def status(self, m: int) -> int:
        """Row m's status."""
        return int(self.info[m, _STATUS])

    def measured(self, m: int) -> list[tuple[int, int]]:
        """Row m's measured beacons: (map id, detection in its frame), in the wanted order."""
        nw = int(self.info[m, _N_WANTED])
        return [
            (bid, k)
            for bid, k in zip(
                self.wanted[m, :nw].tolist(), self.matched[m, :nw].tolist(), strict=True
            )
            if k >= 0
        ]

    def chosen(self, m: int) -> tuple[int, ...]:
        """Row m's groups tracked."""
        return tuple(self.groups[m, : int(self.info[m, _N_GROUPS])].tolist())

    def fix(self, m: int) -> tuple[np.ndarray, np.ndarray, int]:
        """Row m's fix: (3,) pose, (3, 3) covariance, beacons used (copies)."""
        return (
            self.fixes[m, :3].copy(),
            self.fixes[m, 3:].reshape(3, 3).copy(),
            int(self.info[m, _N_FIX]),
        )
