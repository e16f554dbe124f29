"""Metrics of a run, in one place.

RMS and maximum errors, the settled (after 5 s) tracking errors, perception scored against the
ground truth frame by frame, and each fault's window.

Used by the runner (``summary.json``), the envs (their observations), ``agvsim.tools.rl`` (the
PPO-vs-PID comparison) and the sweeps (through the summaries).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from agvsim.control.path import wrap_angle
from agvsim.records import FRAME_COLUMNS, ColumnLog

if TYPE_CHECKING:
    from agvsim.perception.records import PerceptionOutput
    from agvsim.scenario import Fault

# Seconds after which the start offset counts as corrected, for the settled cross-track metrics.
SETTLE_S = 5.0
# A fault counts as recovered from once the AGV has moved again and the on-board estimate and the
# path error have stayed within these bounds for RECOVERED_HOLD_S.
RECOVERED_LOCALISATION_M = 0.10
RECOVERED_CROSS_TRACK_M = 0.10
RECOVERED_HOLD_S = 1.0
STOP_STATUSES = ("localisation_lost",)
_EPS = 1e-9
# The tuning metric (`tracking_cost`): a run has settled once its cross-track error stays within
# SETTLED_BAND_M to its end, and each second it takes to settle costs as much as
# SETTLING_COST_M_PER_S of settled cross-track RMS (0.1 mm per second).
SETTLED_BAND_M = 0.01
SETTLING_COST_M_PER_S = 1e-4
# What `agvsim tune` minimises and `agvsim sweep`'s heatmap shows unless told otherwise.
DEFAULT_METRIC = "tracking_cost_m"


def rms(values: np.ndarray | Sequence[float]) -> float | None:
    """Root mean square (None for no values)."""
    a = np.asarray(values, dtype=np.float64)
    return float(np.sqrt(np.mean(a**2))) if a.size else None


def max_abs(values: np.ndarray | Sequence[float]) -> float | None:
    """Largest absolute value (None for no values)."""
    a = np.asarray(values, dtype=np.float64)
    return float(np.max(np.abs(a))) if a.size else None


@dataclass(frozen=True)
class CrossTrack:
    """Cross-track tracking metrics of a run (m; None where there are no ticks to score).

    Attributes:
        rms_m, max_m: over the whole run.
        rms_after_m, max_after_m: from :data:`SETTLE_S` on (the start offset corrected).
        final_m: at the last tick.
    """

    rms_m: float | None
    max_m: float | None
    rms_after_m: float | None
    max_after_m: float | None
    final_m: float | None

    @classmethod
    def of(cls, times: np.ndarray, cross: np.ndarray, settle_s: float = SETTLE_S) -> CrossTrack:
        """The metrics of per-tick ``times`` (s) and cross-track errors ``cross`` (m)."""
        settled = cross[times >= settle_s]
        return cls(
            rms(cross),
            max_abs(cross),
            rms(settled),
            max_abs(settled),
            float(cross[-1]) if cross.size else None,
        )


def settling_time(times: np.ndarray, cross: np.ndarray, band_m: float = SETTLED_BAND_M) -> float:
    """Seconds until the cross-track error stays within ``band_m`` to the end of the run.

    A run that never settles (its last tick outside the band) counts its whole length; an empty
    run 0.

    Args:
        times: per-tick times (s), from the start of the run.
        cross: per-tick cross-track errors (m).
        band_m: the band (m), :data:`SETTLED_BAND_M` by default.
    """
    if times.size == 0:
        return 0.0
    outside = np.flatnonzero(np.abs(cross) > band_m)
    if outside.size == 0:
        return float(times[0])
    last = int(outside[-1])
    return float(times[last + 1] if last + 1 < times.size else times[-1])


def tracking_cost(rms_after_m: float | None, settling_s: float) -> float | None:
    """The default tuning metric (m): settled tracking plus how long the start offset took.

    ``cross_track_rms_after_5s_m + SETTLING_COST_M_PER_S * settling_time_s``. The whole-run RMS
    cannot rank gains on a start offset: its recovery, paced by the turn-rate bound, dominates it
    and is nearly the same for every sensible pair of gains (docs/tuning.md has the figures and
    the K1 x K2 landscapes of both).

    Args:
        rms_after_m: the cross-track RMS after :data:`SETTLE_S` (None: the run ended before).
        settling_s: :func:`settling_time`.
    """
    if rms_after_m is None:
        return None
    return rms_after_m + SETTLING_COST_M_PER_S * settling_s


def localisation_errors(trajectory: ColumnLog) -> np.ndarray:
    """Per tick, distance of the on-board estimate from the truth (NaN while there is none)."""
    x, y = trajectory.values("x"), trajectory.values("y")
    xe, ye = trajectory.values("x_est"), trajectory.values("y_est")
    return np.array(
        [
            math.nan if a is None else math.hypot(a - b, c - d)
            for a, b, c, d in zip(xe, x, ye, y, strict=True)
        ]
    )


def longest_without_fix(trajectory: ColumnLog) -> float | None:
    """The largest fix age any tick saw (None without perception)."""
    ages = [a for a in trajectory.values("fix_age_s") if a is not None]
    return float(max(ages)) if ages else None


@functools.lru_cache(maxsize=1024)
def _ids_label(ids: tuple[int, ...]) -> str:
    """Ids as ``frames.csv`` writes them: space-separated (a frame's are mostly the last's)."""
    return " ".join(map(str, ids))


@dataclass(slots=True)
class FrameScore:
    """What scoring reads of a frame's perception (:meth:`PerceptionStats.add`).

    Made from its output (:meth:`of`) or, for a frame the rows' kernel fixed without one, from
    the kernel's arrays (:func:`agvsim.loop.perceive_frames`).

    Attributes:
        candidates: the detections.
        ids: the beacons measured (map ids).
        groups: the landmark groups tracked.
        fix: the fix's (x, y, yaw), or None.
        estimate: the estimate's (x, y, yaw) after the frame, or None.
        reinits: tracker re-initialisations in the frame.
        pixel_errors: each measured beacon's distance from its true pixel (the imaged ones).
    """

    candidates: int
    ids: tuple[int, ...]
    groups: tuple[int, ...]
    fix: list[float] | None
    estimate: list[float] | None
    reinits: int
    pixel_errors: list[float]

    @classmethod
    def of(cls, out: PerceptionOutput, truth_uv: Sequence[Sequence[float] | None]) -> FrameScore:
        """A frame's score from its output and each beacon id's true pixel (None: not imaged)."""
        measured = [(b.id, b.uv.tolist()) for b in out.beacons]
        return cls(
            len(out.candidates),
            tuple([bid for bid, _ in measured]),
            tuple(out.groups),
            None if out.fix is None else out.fix.pose.tolist(),
            None if out.estimate is None else out.estimate.pose.tolist(),
            out.reinits,
            pixel_errors(measured, truth_uv),
        )


def pixel_errors(
    measured: Sequence[tuple[int, Sequence[float]]], truth_uv: Sequence[Sequence[float] | None]
) -> list[float]:
    """Each measured (beacon id, pixel)'s distance from the beacon's true pixel, where imaged."""
    errors = []
    for bid, (u, v) in measured:
        gt = truth_uv[bid]
        if gt is not None:
            errors.append(math.hypot(u - gt[0], v - gt[1]))
    return errors


@dataclass
class PerceptionStats:
    """Per-frame diagnostics of perception against ground truth, accumulated over a run.

    ``log`` holds one record per camera frame in :data:`FRAME_COLUMNS` order (``frames.csv``).
    """

    frames: int = 0
    frames_without_fix: int = 0
    frames_dropped: int = 0
    reinits: int = 0
    relocalisations: int = 0
    first_fix_s: float | None = None
    pixel_errors: list[float] = field(default_factory=list)
    position_errors: list[float] = field(default_factory=list)
    heading_errors: list[float] = field(default_factory=list)
    log: ColumnLog = field(default_factory=lambda: ColumnLog(FRAME_COLUMNS))

    def add(
        self,
        frame: FrameScore,
        truth_t_s: float,
        truth_pose: tuple[float, float, float],
        relocalised: bool,
    ) -> None:
        """Scores one frame against the ground truth at its exposure.

        Args:
            frame: what perception reported of it, with its beacons' pixel errors.
            truth_t_s: the exposure time.
            truth_pose: (x, y, yaw) of the AGV at the exposure.
            relocalised: the frame relocalised the AGV (a search fix after the first fix).
        """
        self.frames += 1
        self.reinits += frame.reinits
        self.relocalisations += relocalised
        if frame.fix is None:
            self.frames_without_fix += 1
        elif self.first_fix_s is None:
            self.first_fix_s = truth_t_s
        errors = frame.pixel_errors
        self.pixel_errors += errors
        pos = head = None
        est = frame.estimate or (None, None, None)
        if frame.estimate is not None:
            pos = math.hypot(est[0] - truth_pose[0], est[1] - truth_pose[1])
            head = wrap_angle(est[2] - truth_pose[2])
            self.position_errors.append(pos)
            self.heading_errors.append(head)
        self.log.append(
            (
                round(truth_t_s, 9),
                frame.candidates,
                len(frame.ids),
                _ids_label(frame.ids),
                _ids_label(frame.groups),
                int(frame.fix is not None),
                *(frame.fix or (None, None, None)),
                *est,
                pos,
                head,
                max(errors) if errors else None,
                frame.reinits,
                int(relocalised),
            )
        )

    def summary(self) -> dict[str, float | int | None]:
        """The run's perception metrics for ``summary.json``."""
        heading = rms(self.heading_errors)
        return {
            "localisation_rms_m": rms(self.position_errors),
            "localisation_max_m": max(self.position_errors) if self.position_errors else None,
            "localisation_heading_rms_deg": None if heading is None else math.degrees(heading),
            "beacon_pixel_rms_px": rms(self.pixel_errors),
            "tracker_reinits": self.reinits,
            "relocalisations": self.relocalisations,
            "first_fix_s": self.first_fix_s,
            "frames": self.frames,
            "frames_without_fix": self.frames_without_fix,
            "frames_dropped": self.frames_dropped,
        }


def fault_report(
    faults: list[Fault], trajectory: ColumnLog, frames: ColumnLog
) -> list[dict[str, Any]]:
    """What each fault did, from a run's per-tick and per-frame logs.

    Args:
        faults: the run's faults.
        trajectory: the per-tick log (:data:`agvsim.records.TRAJECTORY_COLUMNS`).
        frames: the per-frame log (:data:`agvsim.records.FRAME_COLUMNS`).

    Returns:
        One mapping per fault for ``summary.json``: the fault, the frames in its window (how many,
        how many without a fix, tracker re-initialisations, in how many the fault's beacon was
        measured, the worst pixel error of a measured beacon), the worst localisation and
        cross-track errors from its onset until recovery (or the run's end), whether the AGV
        stopped for lost localisation, ``recovery_time_s`` after its end (None: not within
        the run), the relocalisations from its onset until recovery and the time from its
        onset to the first of them (None: none).
    """
    if not faults:
        return []
    times = trajectory.array("t")
    cross_track = trajectory.array("cross_track_m")
    localisation_error = localisation_errors(trajectory)
    f_t = frames.array("t")
    f_fix = frames.array("fix")
    f_reinit = frames.array("reinits")
    f_reloc = frames.array("relocalised")
    f_ids = [set(ids.split()) for ids in frames.values("beacon_ids")]
    f_pixel = frames.array("pixel_err_max_px")
    stopped = np.array([s in STOP_STATUSES for s in trajectory.values("status")])
    good = (
        (np.nan_to_num(localisation_error, nan=np.inf) <= RECOVERED_LOCALISATION_M)
        & (np.abs(cross_track) <= RECOVERED_CROSS_TRACK_M)
        & ~stopped
    )
    dt = float(times[1] - times[0]) if times.size > 1 else 0.04
    hold = max(1, round(RECOVERED_HOLD_S / dt))
    out = []
    for fault in faults:
        end = fault.end_s
        recovery = None
        after = np.flatnonzero(times >= end - _EPS)
        run = 0
        for k in after:
            run = run + 1 if good[k] else 0
            if run >= hold:
                recovery = max(0.0, float(times[k - hold + 1]) - end)
                break
        stop_at = end + recovery if recovery is not None else np.inf
        span = (times >= fault.onset_s - _EPS) & (times <= stop_at + _EPS)
        in_window = (f_t >= fault.onset_s - _EPS) & (f_t < end - _EPS)
        since_onset = (f_t >= fault.onset_s - _EPS) & (f_t <= stop_at + _EPS)
        relocs = f_t[since_onset & (f_reloc > 0)]
        loc = localisation_error[span]
        loc = loc[np.isfinite(loc)]
        pixel = f_pixel[in_window]
        pixel = pixel[np.isfinite(pixel)]
        seen = None
        if fault.beacon_id is not None:
            bid = str(fault.beacon_id)
            seen = sum(bid in ids for ids, w in zip(f_ids, in_window, strict=True) if w)
        out.append(
            {
                "kind": fault.kind,
                "onset_s": fault.onset_s,
                "duration_s": fault.duration_s,
                "beacon_id": fault.beacon_id,
                "magnitude": fault.strength(),
                "frames_in_window": int(in_window.sum()),
                "frames_without_fix_in_window": int((f_fix[in_window] == 0).sum()),
                "tracker_reinits_in_window": int(f_reinit[in_window].sum()),
                "beacon_measured_frames_in_window": seen,
                "beacon_pixel_err_max_px_in_window": float(pixel.max()) if pixel.size else None,
                "max_localisation_error_m": float(loc.max()) if loc.size else None,
                "max_cross_track_m": float(np.abs(cross_track[span]).max()) if span.any() else None,
                "stopped_for_localisation": bool(stopped[span].any()),
                "recovery_time_s": recovery,
                "relocalisations": int(relocs.size),
                "relocalised_after_s": float(relocs[0] - fault.onset_s) if relocs.size else None,
            }
        )
    return out
