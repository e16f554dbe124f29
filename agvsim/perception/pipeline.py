"""The perception stack of one camera: recogniser, trackers, landmark groups, localisation, fusion.

Per frame (paper Fig. 9 and §5.1):

1. predict the pose at the exposure (odometry through the EKF, or the last fix);
2. choose the landmark groups to track: keep the current group until one of its beacons leaves
   the valid zone near the rim, then switch to the next group along the way (and track up to
   ``track_groups`` groups at once for a least-squares fix);
3. for each tracked beacon, step its colour particle filter and let the recogniser validate the
   estimate; on disagreement or collapse, re-initialise the filter from the recogniser's
   candidate nearest the beacon's predicted pixel (the paper's "improved" filter);
4. localise from the validated beacons (eq. 6 for two, a rigid fit for more) and fuse;
5. relocalise from vision alone (:mod:`agvsim.perception.relocalise`) when the estimate is not
   trusted: before the first fix, and once ``relocalise_after_frames`` frames in a row have
   shown a full group (two detections at the mapped separation) without a fix being accepted
   (fixes that disagree with the prediction, or a prediction so wrong that nothing associates).
   The search takes the group nearest the prediction that explains the detections, and its fix
   re-seeds the EKF and the particle filters.

The same steps 1, 2, 4 and 5 run on the analytic sensor's detections (:func:`process_rows`),
which stand in for the recogniser and need no tracker.

Steps 2 and 4, and the analytic detections' association, are compiled kernels
(:mod:`agvsim.perception.backend`), the same for a single run and every env of a batch. The
stack's state between frames (the EKF, the last fix, whether it is trusted, the frames
unconfirmed, the current group) is a row of an on-board core
(:mod:`agvsim.perception.onboard_core`), moved with the EKF onto a batch's. While the estimate
is trusted, the analytic frames of a tick run steps 1 to 4 and the link's send in one compiled
call over their rows (:mod:`agvsim.perception.frame_rows`; a single run's frame is its one
row); Python handles the rows without a fix (the full-group count, step 5), the untrusted ones,
a tilted mount's and the rendered sensor's frames.

Where the recogniser searches an image, and why the tracker gets the answers a whole-zone search
would give: :mod:`agvsim.perception.search`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from agvsim.control.path import wrap_angle
from agvsim.perception.backend import BackEnd, associate, level_plane_points, select
from agvsim.perception.backend import fix as fix_kernel
from agvsim.perception.frame_rows import FIXED, NO_FIX, DetectionRows, TrackRows, prediction
from agvsim.perception.geometry import CameraMount, LandmarkMap
from agvsim.perception.onboard_core import (
    CURRENT,
    FUSION,
    LAST_POSE,
    TRUSTED,
    UNCONFIRMED,
)
from agvsim.perception.pose_filter import PoseEstimate, PoseFilter
from agvsim.perception.recogniser import Candidate, Recogniser
from agvsim.perception.records import (
    PerceptionOutput,
    PerceptionSettings,
    TrackedBeacon,
)
from agvsim.perception.relocalise import GroupSearch
from agvsim.perception.search import (
    ImageSearch,
    nearest_candidate,
    roi_box,
)
from agvsim.perception.tracker import ColourParticleFilter

# A frame's candidates: the analytic sensor's list, or the image's search.
_Candidates = list[Candidate] | ImageSearch


class Perception:
    """Landmark tracking and localisation for one camera.

    Args:
        landmarks: the beacon map.
        mount: the camera's mounting (with the calibrated lens).
        recogniser: the colour recogniser for the map's colours.
        settings: tracker settings.
        start: where the AGV knows it starts, with its uncertainty.
        rng: generator for the particle filters.

    Attributes:
        pose_filter: the EKF (a row of an on-board core: :mod:`agvsim.perception.onboard_core`).
    """

    def __init__(
        self,
        landmarks: LandmarkMap,
        mount: CameraMount,
        recogniser: Recogniser,
        settings: PerceptionSettings,
        start: PoseEstimate,
        rng: np.random.Generator,
    ) -> None:
        self.map = landmarks
        self.mount = mount
        self.recogniser = recogniser
        self.settings = settings
        self.rng = rng
        self.pose_filter = PoseFilter(
            start,
            effective_gauge_m=settings.effective_gauge_m,
            slip_noise=settings.slip_noise,
            random_walk_m=settings.random_walk_m,
            random_walk_rad=settings.random_walk_rad,
        )
        core, row = self.pose_filter.core, self.pose_filter.row
        core.set_last(row, start.pose, start.cov, start.n_beacons, 0.0)
        core.ps[row, FUSION] = settings.fusion
        self._filters: dict[int, ColourParticleFilter] = {}
        # Worked out once, as the compiled back end's arrays.
        self.backend = BackEnd(
            landmarks, mount, settings.valid_zone_rad, settings.pixel_std_px, settings.track_groups
        )
        self._search = GroupSearch(landmarks, mount, settings.pixel_std_px)
        # The start station is a prior, not a fix: the first fix comes from the search. (The
        # row starts untrusted, with no frame unconfirmed, no group.)
        # The recogniser's regions of interest (ImageSearch): frames since the last whole-zone
        # search, and whether the last frame tracked every wanted beacon without a restart.
        self._since_full = 0
        self._healthy = False
        self._hsv_box: tuple | None = None
        self._hsv_buffer = np.zeros((0, 0, 3), np.uint8)

    # --- the state between frames: a row of the on-board core ----------------------------------

    @property
    def _ps(self) -> np.ndarray:
        """This stack's row of the core's perception state (a view: TRUSTED, CURRENT, ...)."""
        return self.pose_filter.core.ps[self.pose_filter.row]

    # --- the estimate ----------------------------------------------------------------------------

    @property
    def estimate(self) -> PoseEstimate:
        """The current pose estimate (fused, or the last fix without fusion)."""
        if self.settings.fusion:
            return self.pose_filter.estimate
        pose, cov, n, _ = self.pose_filter.core.last(self.pose_filter.row)
        return PoseEstimate(pose, cov, n)

    def estimate_pose(self) -> list[float]:
        """:attr:`estimate`'s (x, y, yaw), read off the core row (no arrays made: scoring's)."""
        core, row = self.pose_filter.core, self.pose_filter.row
        if not self.settings.fusion:
            return core.pf[row, LAST_POSE : LAST_POSE + 3].tolist()
        pose = core.ekf[row, 0:3].tolist()
        pose[2] = wrap_angle(pose[2])
        return pose

    def displace(self, delta: np.ndarray) -> None:
        """Moves the on-board estimate by ``delta`` (x, y, yaw): the ``estimate_jump`` fault."""
        delta = np.asarray(delta, dtype=np.float64)
        self.pose_filter.displace(delta)
        core, row = self.pose_filter.core, self.pose_filter.row
        pose, cov, n, t_last = core.last(row)
        pose += delta
        pose[2] = wrap_angle(float(pose[2]))
        core.set_last(row, pose, cov, n, t_last)

    def particles(self) -> dict[int, np.ndarray]:
        """Each active filter's particle positions: beacon id → (N, 2) pixels (copies)."""
        return {bid: pf.particles[:, :2].copy() for bid, pf in self._filters.items()}

    def _predicted(self, t_s: float) -> PoseEstimate:
        """Step 1 (:func:`agvsim.perception.frame_rows.prediction`, the rows' kernel's)."""
        pose, cov, core = np.empty(3), np.empty((3, 3)), self.pose_filter.core
        prediction(core.ekf, core.pf, core.ps, self.pose_filter.row, t_s, pose, cov)
        return PoseEstimate(pose, cov, 0)

    def _new_filter(self, bid: int) -> ColourParticleFilter:
        pf = ColourParticleFilter(
            self.settings.particles,
            self.rng,
            position_noise_px=self.settings.position_noise_px,
            velocity_noise_px=self.settings.velocity_noise_px,
            likelihood_lambda=self.settings.likelihood_lambda,
        )
        self._filters[bid] = pf
        return pf

    def _track(
        self, candidates: _Candidates, wanted: list, pix: np.ndarray, gates: np.ndarray
    ) -> tuple[list[TrackedBeacon], int]:
        """Step 3: the wanted beacons measured (filters validated by the recogniser).

        Args:
            candidates: the image's search, or the analytic sensor's detections (a tilted
                mount's: the rows' kernel takes the level ones; association only).
            wanted: the beacons of the groups tracked.
            pix: (W, 2) their predicted pixels (:func:`agvsim.perception.backend.select`).
            gates: (W,) their gates (px).
        """
        measured: list[TrackedBeacon] = []
        reinits = 0
        if not isinstance(candidates, ImageSearch):
            # Analytic detections: association only (backend.associate).
            colours, uv = _detections(candidates)
            wanted_colours = self.backend.colours[[b.id for b in wanted]]
            matched = associate(colours, uv, wanted_colours, pix, gates).tolist()
            for beacon, k in zip(wanted, matched, strict=True):
                if k >= 0:
                    measured.append(TrackedBeacon(beacon.id, candidates[k].uv))
            return measured, reinits
        hsv, rows_within = candidates.hsv, candidates.rows_within
        for beacon, (u, v), gate in zip(wanted, pix.tolist(), gates.tolist(), strict=True):
            radius = self.recogniser.expected_radius_at(u, v)
            pf = self._filters.get(beacon.id)
            if pf is not None:
                step = pf.step(hsv, 1.5 * radius)
                # The recogniser validates the filter's estimate.
                check = None
                if step is not None:
                    su, sv = float(step[0]), float(step[1])
                    reach = max(3.0, 1.2 * radius)
                    rows = rows_within(su, sv, reach)
                    check = nearest_candidate(rows, beacon.colour, su, sv, reach)
                if check is not None:
                    measured.append(TrackedBeacon(beacon.id, check.uv))
                    continue
            # No filter yet, or it disagrees with the recogniser / collapsed: (re)initialise it
            # from the candidate nearest the beacon's predicted pixel.
            c = nearest_candidate(rows_within(u, v, gate), beacon.colour, u, v, gate)
            if c is None:
                continue  # not seen (occluded, missing): the filter waits for the recogniser
            if pf is None:
                pf = self._new_filter(beacon.id)
            else:
                reinits += 1
            pf.initialise(hsv, c.uv, 1.5 * radius)
            measured.append(TrackedBeacon(beacon.id, c.uv))
        return measured, reinits

    def _relocalise(
        self, candidates: _Candidates, predicted: PoseEstimate
    ) -> tuple[PoseEstimate, list[TrackedBeacon], tuple[int, ...]] | None:
        """Step 5: a fix from vision alone (in an image's whole zone); it re-seeds the filters."""
        search = None
        if isinstance(candidates, ImageSearch):
            search, candidates = candidates, candidates.whole()
            self._healthy = False
        if not candidates:
            return None
        colours, uv = _detections(candidates)
        std = math.sqrt(max(predicted.cov[0, 0] + predicted.cov[1, 1], 0.0))
        found = self._search.search(colours, uv, predicted.pose, std)
        if found is None:
            return None
        ids = list(found.beacon_ids)
        fix = self.backend.locate(self.backend.xyz[ids], uv[list(found.detections)])
        if fix is None:
            return None
        self._filters.clear()
        self._ps[CURRENT] = -1
        measured = []
        for bid, k in zip(ids, found.detections, strict=True):
            if search is not None:
                radius = self.recogniser.expected_radius_at(*uv[k].tolist())
                self._new_filter(bid).initialise(search.hsv, uv[k], 1.5 * radius)
            measured.append(TrackedBeacon(bid, uv[k].copy()))
        groups = tuple(sorted({self.map.beacons[b].group for b in ids}))
        return fix, measured, groups

    def _search_rois(
        self, search: ImageSearch, wanted: list, pix: np.ndarray, gates: np.ndarray
    ) -> None:
        """Searches the image where this frame's tracking needs it (module docstring)."""
        self._since_full += 1
        roi_ok = (
            self._healthy
            and self._since_full < self.settings.full_search_every
            and all(b.id in self._filters for b in wanted)
        )
        if roi_ok:
            boxes = [
                roi_box(self.recogniser, u, v, gate)
                for (u, v), gate in zip(pix.tolist(), gates.tolist(), strict=True)
            ]
            roi_ok = search.search_boxes(boxes, self.settings.roi_max_fraction)
        if not roi_ok:
            search.whole()
            self._since_full = 0

    def _process(
        self,
        t_s: float,
        candidates: _Candidates,
        tracked: tuple[list[TrackedBeacon], tuple[int, ...]] | None = None,
    ) -> PerceptionOutput:
        """Steps 1 to 5 of a frame, the fusion, and the frame's output.

        Args:
            t_s: the exposure time.
            candidates: the image's search, or the analytic sensor's detections.
            tracked: steps 2 to 4 made already and no fix (a frame of the rows' kernel): the
                beacons measured and the groups tracked.
        """
        predicted, ps = self._predicted(t_s), self._ps
        fix: PoseEstimate | None = None
        measured: list[TrackedBeacon] = []
        reinits, groups = 0, cast(tuple[int, ...], ())
        if tracked is not None:
            measured, groups = tracked
            self._count_unconfirmed(candidates)
        elif ps[TRUSTED]:
            fix, measured, reinits, groups = self._track_frame(candidates, predicted)
        relocalised = False
        if not ps[TRUSTED]:  # (now)
            found = self._relocalise(candidates, predicted)
            if found is not None:
                fix, measured, groups = found
                relocalised = True
                ps[TRUSTED], ps[UNCONFIRMED] = 1, 0
                self.pose_filter.reset(fix)
        if fix is not None:
            core, row = self.pose_filter.core, self.pose_filter.row
            core.set_last(row, fix.pose, fix.cov, fix.n_beacons, t_s)
            if self.settings.fusion and not relocalised:
                self.pose_filter.update(fix)
        if isinstance(candidates, ImageSearch):
            candidates = candidates.candidates
        estimate = self.estimate if (fix is not None or self.settings.fusion) else None
        return PerceptionOutput(
            t_s=t_s,
            beacons=measured,
            fix=fix,
            estimate=estimate,
            reinits=reinits,
            groups=groups,
            candidates=candidates,
            relocalised=relocalised,
        )

    def _track_frame(
        self, candidates: _Candidates, predicted: PoseEstimate
    ) -> tuple[PoseEstimate | None, list[TrackedBeacon], int, tuple[int, ...]]:
        """Steps 2 to 4 while the estimate is trusted: the groups, the tracked beacons, the fix.

        Returns:
            (fix or None, measured beacons, re-initialisations, groups).
        """
        # The groups, the wanted beacons' pixels and gates (backend.select).
        ps = self._ps
        current = int(ps[CURRENT])
        args = (predicted.pose, predicted.cov, current, *self.backend.select_args)
        ps[CURRENT], chosen, ids, pix, gates = select(*args)
        groups = tuple(chosen.tolist())
        beacons = self.map.beacons
        wanted = [beacons[i] for i in ids.tolist()]
        wanted_ids = {b.id for b in wanted}
        for bid in [bid for bid in self._filters if bid not in wanted_ids]:
            del self._filters[bid]
        search = candidates if isinstance(candidates, ImageSearch) else None
        if search is not None:
            self._search_rois(search, wanted, pix, gates)
        measured, reinits = self._track(candidates, wanted, pix, gates)
        fix = self._fix_from(measured, predicted)
        if search is not None:
            self._healthy = fix is not None and not reinits and len(measured) == len(wanted)
        if fix is not None:
            ps[UNCONFIRMED] = 0
        else:
            self._count_unconfirmed(candidates)
        return fix, measured, reinits, groups

    def _count_unconfirmed(self, candidates: _Candidates) -> None:
        """A trusted frame without a fix: a full group in view (its whole zone) counts to step 5."""
        if isinstance(candidates, ImageSearch):
            candidates = candidates.whole()
        if self._search.group_observations(*_detections(candidates)):
            # A full group in view and still no fix: the prediction may be what is wrong.
            ps = self._ps
            ps[UNCONFIRMED] += 1
            if ps[UNCONFIRMED] >= self.settings.relocalise_after_frames:
                ps[TRUSTED] = 0

    def _fix_from(
        self, measured: list[TrackedBeacon], predicted: PoseEstimate
    ) -> PoseEstimate | None:
        """Step 4: the fix from the measured beacons that agree with the map, if plausible.

        :func:`agvsim.perception.backend.fix`.
        """
        if len(measured) < 2:
            return None
        ids = np.array([m.id for m in measured], dtype=np.int64)
        uv = np.array([m.uv for m in measured], dtype=np.float64).reshape(-1, 2)
        b = self.backend
        plane, jac = level_plane_points(self.mount, b.lens, uv, b.heights[ids])
        n, pose, cov = fix_kernel(ids, plane, jac, predicted.pose, predicted.cov, *b.fix_args)
        return PoseEstimate(pose, cov, n) if n else None

    def process_image(
        self, image: np.ndarray, t_s: float, box: tuple[int, int, int, int] | None = None
    ) -> PerceptionOutput:
        """One rendered frame.

        Args:
            image: (H, W, 3) uint8 RGB.
            t_s: exposure time.
            box: (row0, row1, col0, col1) of the image that holds the picture (a ``zone``
                render: black around it); None: the whole image.
        """
        if box is not None:
            # The part outside the box stays zero: one buffer for every frame of this box.
            if self._hsv_box != (box, image.shape):
                self._hsv_box, self._hsv_buffer = (box, image.shape), np.zeros_like(image)
            hsv = self.recogniser.hsv(image, box, self._hsv_buffer)
        else:
            hsv = self.recogniser.hsv(image)
        return self._process(t_s, ImageSearch(self.recogniser, hsv))

    def _row_output(
        self, t_s: float, candidates: list[Candidate], rows: TrackRows, m: int
    ) -> PerceptionOutput:
        """Row m of the rows' kernel: its fix's output, else the full-group count and step 5."""
        measured = [TrackedBeacon(bid, candidates[k].uv) for bid, k in rows.measured(m)]
        if rows.status(m) != FIXED:
            return self._process(t_s, candidates, (measured, rows.chosen(m)))
        pose, cov, n = rows.fix(m)
        return PerceptionOutput(
            t_s=t_s,
            beacons=measured,
            fix=PoseEstimate(pose, cov, n),
            estimate=self.estimate,
            reinits=0,
            groups=rows.chosen(m),
            candidates=candidates,
            relocalised=False,
        )

    def send(self, out: PerceptionOutput, extra_delay_s: float) -> None:
        """A frame's result onto the serial link of this stack's core row (if it has an estimate).

        :func:`agvsim.perception.onboard_core.send`: the pose, the beacons measured, whether the
        frame gave a fix.
        """
        est = out.estimate
        if est is not None:
            core, row = self.pose_filter.core, self.pose_filter.row
            core.send(row, out.t_s, extra_delay_s, est.pose, len(out.beacons), out.fix is not None)


@dataclass(slots=True)
class RowFix:
    """A frame the rows' kernel fixed, as scoring reads it (its output not built).

    Attributes:
        measured: the beacons measured: (map id, detection in the frame), in the wanted order.
        pose: the fix's (x, y, yaw).
        groups: the groups tracked.
    """

    measured: list[tuple[int, int]]
    pose: list[float]
    groups: tuple[int, ...]


def process_rows(
    stacks: Sequence[Perception],
    frames: DetectionRows,
    t_s: Sequence[float],
    delays: Sequence[float] | None,
    outputs: bool,
    fixes: dict[int, RowFix] | None = None,
) -> tuple[list[PerceptionOutput | None], dict[int, Exception]]:
    """The analytic sensor's frames of M stacks: a batch's tick, or a single run's frame.

    The trusted rows of a level mount go through one compiled call per core and tables
    (:func:`agvsim.perception.frame_rows.track_rows`); the others, and the rows it gives no
    fix, through Python (module docstring).

    Args:
        stacks: the M stacks (their rows may share a core: a batch's).
        frames: row m the detections of ``stacks[m]`` (their candidates are made only where
            Python needs them: :meth:`~agvsim.perception.frame_rows.DetectionRows.candidates`).
        t_s: each frame's exposure time.
        delays: each result's extra delay on the stack's serial link; None: nothing is sent (a
            stack without an on-board computer).
        outputs: build each frame's output (a single run's ``Tick``); else the rows the kernel
            fixed get None.
        fixes: where given (and ``outputs`` False), each row the kernel fixed gets its
            :class:`RowFix` here, by its index: what scoring reads of it.

    Returns:
        (outputs, errors): each frame's output, or None (the kernel's fix, ``outputs`` False;
        or the frame failed), and what each failed frame raised, by its index (a fix that met
        a singular innovation covariance: :class:`numpy.linalg.LinAlgError`). A stack whose
        frame failed is in a state of its own, as a single run that raised; the others are not
        touched by it.
    """
    results: list[PerceptionOutput | None] = [None] * len(stacks)
    errors: dict[int, Exception] = {}
    calls: dict[tuple[int, str], list[int]] = {}
    for m, st in enumerate(stacks):
        if st._ps[TRUSTED] and st.backend.level:
            calls.setdefault((id(st.pose_filter.core), st.backend.key), []).append(m)
            continue
        try:
            out = results[m] = st._process(t_s[m], frames.candidates(m))
        except Exception as e:  # this frame's failure, not its batch's
            errors[m] = e
            continue
        if delays is not None:
            st.send(out, delays[m])
    for members in calls.values():
        first = stacks[members[0]]
        rows = TrackRows(first.backend, len(members))
        rows.run(
            first.pose_filter.core,
            first.backend,
            np.array([stacks[m].pose_filter.row for m in members], np.int64),
            np.array(members, np.int64),
            np.array([t_s[m] for m in members], np.float64),
            np.array([delays[m] for m in members] if delays is not None else [0.0] * len(members)),
            frames,
            delays is not None,
        )
        # The rows the kernel fixed are done (their output made if asked for); the others go on.
        fixed = (rows.info[:, 0] == FIXED).tolist()
        if fixes is not None and not outputs:
            for j in [j for j, f in enumerate(fixed) if f]:
                fixes[members[j]] = RowFix(
                    rows.measured(j), rows.fixes[j, :3].tolist(), rows.chosen(j)
                )
        todo = range(len(members)) if outputs else [j for j, f in enumerate(fixed) if not f]
        for j in map(int, todo):
            m = members[j]
            st, status = stacks[m], rows.status(j)
            if status not in (FIXED, NO_FIX):  # SINGULAR: the EKF's update met a singular S
                errors[m] = np.linalg.LinAlgError("singular innovation covariance")
                continue
            out = results[m] = st._row_output(t_s[m], frames.candidates(m), rows, j)
            if status == NO_FIX and delays is not None:
                st.send(out, delays[m])
    return results, errors


def _detections(candidates: list[Candidate]) -> tuple[np.ndarray, np.ndarray]:
    """(K,) colours and (K, 2) pixels of a frame's candidates."""
    colours = np.array([c.colour for c in candidates], dtype=np.int64)
    uv = np.array([c.uv for c in candidates], dtype=np.float64).reshape(-1, 2)
    return colours, uv
