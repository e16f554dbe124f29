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

The same steps 1, 2, 4 and 5 run on the analytic sensor's detections (``process_detections``),
which stand in for the recogniser and need no tracker.

Where the recogniser searches an image, and why the tracker gets the answers a whole-zone search
would give: :mod:`agvsim.perception.search`.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from typing import cast

import numpy as np

from agvsim.control.path import wrap_angle
from agvsim.perception.consistency import consistent_subset
from agvsim.perception.geometry import CameraMount, LandmarkMap
from agvsim.perception.landmark_tables import landmark_tables
from agvsim.perception.localiser import Localiser, Plane, PlaneJacobian
from agvsim.perception.pose_filter import PoseEstimate, PoseFilter
from agvsim.perception.recogniser import Candidate, Recogniser
from agvsim.perception.records import (
    PerceptionOutput,
    PerceptionSettings,
    PerceptionState,
    TrackedBeacon,
)
from agvsim.perception.relocalise import Association, GroupSearch
from agvsim.perception.search import (
    ImageSearch,
    candidate_rows,
    gate_px,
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
        self.localiser = Localiser(mount, settings.pixel_std_px)
        self.rng = rng
        self._filter = PoseFilter(
            start,
            effective_gauge_m=settings.effective_gauge_m,
            slip_noise=settings.slip_noise,
            random_walk_m=settings.random_walk_m,
            random_walk_rad=settings.random_walk_rad,
        )
        self._last = start
        self._last_t = 0.0
        self._filters: dict[int, ColourParticleFilter] = {}
        self._current_group: int | None = None
        # Worked out once (agvsim.perception.landmark_tables); the per-frame code runs on plain
        # floats: the map, its distances and their plain tolerances as nested lists.
        self.tables = t = landmark_tables(landmarks, mount, settings.valid_zone_rad)
        self._xyz, self._xyz_rows = t.xyz, t.xyz.tolist()
        self._members, self._groups_of, self._empty_groups = t.members, t.groups_of, t.empty_groups
        self._centres, self._zone_reach2, self._px_per_m = t.centres, t.zone_reach2, t.px_per_m
        self._d_map_rows, self._plain_tol = t.d_map.tolist(), t.plain_tol.tolist()
        # _view's window: the beacons by x, and a reach along x past which dx² alone exceeds
        # every beacon's zone reach² (a margin for the rounding of x ± reach; inf: all).
        self._x_order = sorted(range(len(self._xyz_rows)), key=lambda i: self._xyz_rows[i][0])
        self._x_sorted = [self._xyz_rows[i][0] for i in self._x_order]
        self._x_reach = math.sqrt(max(t.zone_reach2, default=0.0)) * (1.0 + 1e-6) + 1e-6
        self._search = GroupSearch(landmarks, mount, settings.pixel_std_px)
        # The start station is a prior, not a fix: the first fix comes from the search.
        self._trusted = False
        self._unconfirmed = 0  # frames in a row with a full group in view and no accepted fix
        self.relocalisations = 0
        # The recogniser's regions of interest (ImageSearch): frames since the last whole-zone
        # search, and whether the last frame tracked every wanted beacon without a restart.
        self._since_full = 0
        self._healthy = False
        self.search_counts = {"whole": 0, "roi": 0, "fallback": 0}
        self._hsv_box: tuple | None = None
        self._hsv_buffer = np.zeros((0, 0, 3), np.uint8)

    # --- prediction ----------------------------------------------------------------------------

    def predict(self, odo_left_mps: float, odo_right_mps: float, dt: float) -> None:
        """Propagates the pose with the track encoders' readings over ``dt``."""
        self._filter.predict(odo_left_mps, odo_right_mps, dt)

    @property
    def estimate(self) -> PoseEstimate:
        """The current pose estimate (fused, or the last fix without fusion)."""
        return self._filter.estimate if self.settings.fusion else self._last

    @property
    def trusted(self) -> bool:
        """Whether the estimate is confirmed by vision (not before the first fix, not lost)."""
        return self._trusted

    def displace(self, delta: np.ndarray) -> None:
        """Moves the on-board estimate by ``delta`` (x, y, yaw): the ``estimate_jump`` fault."""
        delta = np.asarray(delta, dtype=np.float64)
        self._filter.displace(delta)
        pose = self._last.pose + delta
        pose[2] = wrap_angle(float(pose[2]))
        self._last = PoseEstimate(pose, self._last.cov, self._last.n_beacons)

    def particles(self) -> dict[int, np.ndarray]:
        """Each active filter's particle positions: beacon id → (N, 2) pixels (copies)."""
        return {bid: pf.particles[:, :2].copy() for bid, pf in self._filters.items()}

    # --- groups --------------------------------------------------------------------------------

    def _choose_groups(
        self, theta: list[float], pose: np.ndarray, near: set[int] | None = None
    ) -> tuple[int, ...]:
        """The groups to track, from each beacon's off-axis angle (inf: not imaged).

        ``near``: the groups of the beacons in the zone (and any empty group), if known
        (:meth:`_view`).
        """
        zone = self.settings.valid_zone_rad
        # A group is in the zone when its worst beacon is (θ is inf, never NaN, off the image):
        # only the groups of beacons in the zone (and any empty group) can be, in order.
        angle = theta.__getitem__
        groups_of, members = self._groups_of, self._members
        if near is None:
            near = set(self._empty_groups)
            for i, t in enumerate(theta):
                if t <= zone:
                    near.update(groups_of[i])
        worst: dict[int, float] = {}
        in_zone = []
        for g in sorted(near):
            w = max(map(angle, members[g]), default=-math.inf)
            if w <= zone:
                worst[g] = w
                in_zone.append(g)
        if not in_zone:
            self._current_group = None
            return ()
        if self._current_group not in in_zone:
            # Switch to the next group along the way: ahead of the AGV and nearest the axis.
            x, y, heading = pose.tolist()
            fx, fy = math.cos(heading), math.sin(heading)
            ox, oy = self.mount.offset_xy_m
            cx, cy = x + fx * ox - fy * oy, y + fy * ox + fx * oy  # the lens (camera_pose)
            centres = self._centres
            ahead_groups = [
                g for g in in_zone if (centres[g][0] - cx) * fx + (centres[g][1] - cy) * fy > -0.5
            ] or in_zone
            self._current_group = min(ahead_groups, key=worst.__getitem__)
        others = sorted((g for g in in_zone if g != self._current_group), key=worst.__getitem__)
        return (self._current_group, *others[: self.settings.track_groups - 1])

    # --- the frame -----------------------------------------------------------------------------

    def _view(
        self, pose: list[float]
    ) -> tuple[list[tuple[float, float, float] | None], list[float], set[int] | None]:
        """Every beacon's camera-frame point and off-axis angle θ for an AGV pose (x, y, yaw).

        θ is inf where the beacon is not imaged or lies beyond its zone radius
        (``_zone_reach2``; its point is then None): outside the valid zone either way, which is
        all that the groups' choice asks of it. The others are
        :meth:`~agvsim.perception.geometry.CameraMount.camera_points`' numbers. Third, the
        groups of the beacons in the zone and any empty group (None for a tilted mount: the
        groups' choice works them out).
        """
        mount = self.mount
        edge, inf = mount.lens.half_fov_rad, math.inf
        if mount.tilt is not None:
            cam: list[tuple[float, float, float] | None] = []
            theta = []
            for a, b, z in mount.camera_points(pose, self._xyz_rows):
                cam.append((a, b, z))
                t = math.atan2(math.hypot(a, b), z)
                theta.append(t if t <= edge else inf)
            return cam, theta, None
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        ox, oy = mount.offset_xy_m
        x0, y0, h = x + c * ox - s * oy, y + s * ox + c * oy, mount.height_m
        n = len(self._xyz_rows)
        cam = [None] * n
        theta = [inf] * n
        zone, groups_of = self.settings.valid_zone_rad, self._groups_of
        near = set(self._empty_groups)
        # Only the beacons within the reach along x can be within their zone radius (the rest
        # keep None and inf, as the test below would give them).
        x_sorted, reach = self._x_sorted, self._x_reach
        window = self._x_order[
            bisect_left(x_sorted, x0 - reach) : bisect_right(x_sorted, x0 + reach)
        ]
        xyz, zone_reach2 = self._xyz_rows, self._zone_reach2
        for i in window:
            px, py, pz = xyz[i]
            dx, dy = px - x0, py - y0
            if dx * dx + dy * dy > zone_reach2[i]:
                continue
            a, b, z = c * dy - s * dx, -c * dx - s * dy, pz - h
            cam[i] = (a, b, z)
            t = math.atan2(math.hypot(a, b), z)
            if t > edge:
                t = inf
            elif t <= zone:
                near.update(groups_of[i])
            theta[i] = t
        return cam, theta, near

    def _pixels(
        self, cam: list[tuple[float, float, float] | None], theta: list[float], ids: list[int]
    ) -> dict[int, tuple[float, float]]:
        """Predicted pixels of beacons ``ids`` from their camera-frame points and off-axis angles.

        The lens' radial map r(θ), then u = cx + r cos φ, v = cy + r sin φ
        (docs/architecture.md#frames), on plain floats:
        :meth:`~agvsim.perception.lens.Lens.project` without recomputing θ.
        """
        lens = self.mount.lens
        out: dict[int, tuple[float, float]] = {}
        for i in ids:
            r = float(lens.theta_to_radius(theta[i]))
            a, b, _ = cast(tuple[float, float, float], cam[i])  # in the zone: worked out
            phi = math.atan2(b, a)
            out[i] = (lens.cx + r * math.cos(phi), lens.cy + r * math.sin(phi))
        return out

    def _gate_terms(self, predicted: PoseEstimate) -> tuple[float, float]:
        """(a, b) of a predicted beacon's pixel gate 3 (a + b r) + 4 px, r px from the centre.

        Its pixel uncertainty: ~f/d px per metre, plus the rotation about the lens centre, plus
        the beacon's own size. 3 σ, never under 6 px (:func:`_gate_px`).
        """
        (c00, _, _), (_, c11, _), (_, _, c22) = predicted.cov.tolist()
        sxy = math.sqrt(max(c00 + c11, 0.0))
        syaw = math.sqrt(max(c22, 0.0))
        return sxy * self._px_per_m, syaw

    def _predicted(self, t_s: float) -> PoseEstimate:
        predicted = self.estimate
        if not self.settings.fusion:
            # Without odometry the last fix is all we have: it gets less certain with time, at
            # up to 1 m/s and 1 rad/s.
            dt = t_s - self._last_t
            grow = np.diag([dt**2, dt**2, dt**2])
            predicted = PoseEstimate(predicted.pose, predicted.cov + grow, predicted.n_beacons)
        return predicted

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
        self,
        hsv: np.ndarray | None,
        candidates: list[Candidate] | ImageSearch,
        predicted: PoseEstimate,
        wanted: list,
        pix: dict[int, tuple[float, float]],
    ) -> tuple[list[TrackedBeacon], int]:
        """Steps 3: the wanted beacons measured (filters validated by the recogniser).

        Args:
            hsv: the frame's HSV image, or None (analytic detections: association only).
            candidates: the analytic sensor's detections, or the image's search.
            predicted: the pose predicted for the exposure.
            wanted: the beacons of the groups tracked.
            pix: their predicted pixels, by beacon id.
        """
        measured: list[TrackedBeacon] = []
        reinits = 0
        lens = self.mount.lens
        gate_a, gate_b = self._gate_terms(predicted)
        if hsv is None and not isinstance(candidates, ImageSearch):
            # Analytic detections: association only, each beacon with the candidates of its
            # colour (in their order: the same nearest, the last of equals).
            by_colour: dict[int, list[tuple]] = {}
            for row in candidate_rows(candidates):
                by_colour.setdefault(row[0], []).append(row)
            cx, cy = lens.cx, lens.cy
            for beacon in wanted:
                u, v = pix[beacon.id]
                gate = gate_px(gate_a, gate_b, math.hypot(u - cx, v - cy))
                rows = by_colour.get(beacon.colour)
                c = nearest_candidate(rows, beacon.colour, u, v, gate) if rows else None
                if c is not None:
                    measured.append(TrackedBeacon(beacon.id, c.uv, None, False))
            return measured, reinits
        if isinstance(candidates, ImageSearch):
            rows_within = candidates.rows_within
        else:
            cands = candidate_rows(candidates)

            def rows_within(u: float, v: float, reach: float) -> list[tuple]:
                return cands

        for beacon in wanted:
            u, v = pix[beacon.id]
            gate = gate_px(gate_a, gate_b, math.hypot(u - lens.cx, v - lens.cy))
            if hsv is None:  # analytic detections: association only
                c = nearest_candidate(rows_within(u, v, gate), beacon.colour, u, v, gate)
                if c is not None:
                    measured.append(TrackedBeacon(beacon.id, c.uv, None, False))
                continue
            pred_uv = np.array(pix[beacon.id])
            radius = float(self.recogniser.expected_radius_px(pred_uv)[0])
            pf = self._filters.get(beacon.id)
            step_uv = None
            if pf is not None:
                step = pf.step(hsv, 1.5 * radius)
                step_uv = step.uv
                # The recogniser validates the filter's estimate.
                check = None
                if not step.collapsed:
                    su, sv = float(step.uv[0]), float(step.uv[1])
                    reach = max(3.0, 1.2 * radius)
                    rows = rows_within(su, sv, reach)
                    check = nearest_candidate(rows, beacon.colour, su, sv, reach)
                if check is not None:
                    measured.append(TrackedBeacon(beacon.id, check.uv, step.uv, False))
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
            measured.append(TrackedBeacon(beacon.id, c.uv, step_uv, True))
        return measured, reinits

    def _relocalise(
        self, hsv: np.ndarray | None, candidates: list[Candidate], predicted: PoseEstimate
    ) -> tuple[PoseEstimate, list[TrackedBeacon], tuple[int, ...]] | None:
        """Step 5: a fix from vision alone, near the prediction; it re-seeds the filters."""
        if not candidates:
            return None
        colours = np.array([c.colour for c in candidates], dtype=int)
        uv = np.array([c.uv for c in candidates], dtype=np.float64)
        searched = self._search_fix(colours, uv, predicted)
        if searched is None:
            return None
        found, fix = searched
        ids = list(found.beacon_ids)
        self._filters.clear()
        self._current_group = None
        measured = []
        for bid, k in zip(ids, found.detections, strict=True):
            if hsv is not None:
                radius = float(self.recogniser.expected_radius_px(uv[k])[0])
                self._new_filter(bid).initialise(hsv, uv[k], 1.5 * radius)
            measured.append(TrackedBeacon(bid, uv[k].copy(), None, hsv is not None))
        groups = tuple(sorted({self.map.beacons[b].group for b in ids}))
        return fix, measured, groups

    def _search_fix(
        self, colours: np.ndarray, uv: np.ndarray, predicted: PoseEstimate
    ) -> tuple[Association, PoseEstimate] | None:
        """The group search near the prediction and its fix (step 5), or None."""
        std = math.sqrt(max(predicted.cov[0, 0] + predicted.cov[1, 1], 0.0))
        found = self._search.search(colours, uv, predicted.pose, std)
        if found is None:
            return None
        fix = self.localiser.locate(self._xyz[list(found.beacon_ids)], uv[list(found.detections)])
        return None if fix is None else (found, fix)

    def relocalisation_fix(
        self, colours: np.ndarray, uv: np.ndarray, predicted: PoseEstimate
    ) -> PoseEstimate | None:
        """Step 5 on detections alone, changing nothing: the fix the group search finds, or None.

        Args:
            colours: (K,) colour class of each detection.
            uv: (K, 2) their pixels.
            predicted: the pose predicted for the exposure.
        """
        if len(uv) < 2:
            return None
        searched = self._search_fix(colours, uv, predicted)
        return None if searched is None else searched[1]

    def full_group_in_view(self, colours: np.ndarray, uv: np.ndarray) -> bool:
        """Whether detections show a full group (a pair at a mapped group separation)."""
        return bool(self._search.group_observations(colours, uv.reshape(-1, 2)))

    def export_state(self) -> PerceptionState:
        """What the analytic path carries to the next frame (:class:`PerceptionState`)."""
        pose, cov = self._filter.state()
        return PerceptionState(pose, cov, self._trusted, self._current_group, self._unconfirmed)

    def _search_rois(
        self,
        search: ImageSearch,
        predicted: PoseEstimate,
        wanted: list,
        pix: dict[int, tuple[float, float]],
    ) -> None:
        """Searches the image where this frame's tracking needs it (module docstring)."""
        self._since_full += 1
        roi_ok = (
            self._healthy
            and self._since_full < self.settings.full_search_every
            and all(b.id in self._filters for b in wanted)
        )
        if roi_ok:
            lens = self.mount.lens
            gate_a, gate_b = self._gate_terms(predicted)
            boxes = []
            for b in wanted:
                u, v = pix[b.id]
                gate = gate_px(gate_a, gate_b, math.hypot(u - lens.cx, v - lens.cy))
                boxes.append(roi_box(self.recogniser, u, v, gate))
            roi_ok = search.search_boxes(boxes, self.settings.roi_max_fraction)
        if not roi_ok:
            search.whole()
            self._since_full = 0

    def _process(
        self, t_s: float, hsv: np.ndarray | None, candidates: list[Candidate] | ImageSearch
    ):
        predicted = self._predicted(t_s)
        fix = None
        measured: list[TrackedBeacon] = []
        reinits = 0
        groups: tuple[int, ...] = ()
        search = candidates if isinstance(candidates, ImageSearch) else None
        if self._trusted:
            fix, measured, reinits, groups, candidates = self._track_frame(
                hsv, candidates, search, predicted
            )
        relocalised = False
        if not self._trusted:
            if search is not None:
                candidates = search.whole()
                self._healthy = False
            found = self._relocalise(hsv, cast(list[Candidate], candidates), predicted)
            if found is not None:
                fix, measured, groups = found
                relocalised = True
                self._trusted = True
                self._unconfirmed = 0
                self.relocalisations += 1
                self._filter.reset(fix)
                self._last, self._last_t = fix, t_s
        if fix is not None and not relocalised:
            self._last, self._last_t = fix, t_s
            if self.settings.fusion:
                self._filter.update(fix)
        if search is not None:
            candidates = search.candidates
            for kind, n in search.counts().items():
                self.search_counts[kind] += n
        estimate = self.estimate if (fix is not None or self.settings.fusion) else None
        return PerceptionOutput(
            t_s=t_s,
            beacons=measured,
            fix=fix,
            estimate=estimate,
            reinits=reinits,
            groups=groups,
            candidates=cast(list[Candidate], candidates),
            relocalised=relocalised,
            trusted=self._trusted,
        )

    def _track_frame(
        self,
        hsv: np.ndarray | None,
        candidates: list[Candidate] | ImageSearch,
        search: ImageSearch | None,
        predicted: PoseEstimate,
    ) -> tuple[PoseEstimate | None, list[TrackedBeacon], int, tuple[int, ...], _Candidates]:
        """Steps 2 to 4 while the estimate is trusted: the groups, the tracked beacons, the fix.

        Returns:
            (fix or None, measured beacons, re-initialisations, groups, candidates: the image's
            whole-zone candidates where no fix was made, else as given).
        """
        # Every beacon's off-axis angle (inf where not imaged) chooses the groups; only the
        # wanted beacons are projected.
        cam, theta, near = self._view(predicted.pose.tolist())
        groups = self._choose_groups(theta, predicted.pose, near)
        wanted = [self.map.beacons[i] for g in groups for i in self._members[g]]
        pix = self._pixels(cam, theta, [b.id for b in wanted])
        wanted_ids = {b.id for b in wanted}
        for bid in [bid for bid in self._filters if bid not in wanted_ids]:
            del self._filters[bid]
        if search is not None:
            self._search_rois(search, predicted, wanted, pix)
        measured, reinits = self._track(hsv, candidates, predicted, wanted, pix)
        fix = self._fix_from(measured, predicted)
        if search is not None:
            self._healthy = fix is not None and not reinits and len(measured) == len(wanted)
            if fix is None:
                candidates = search.whole()
        if fix is not None:
            self._unconfirmed = 0
        elif self._search.group_observations(
            # (a list here: an image's search gave its whole-zone candidates just above)
            np.array([c.colour for c in cast(list[Candidate], candidates)], dtype=int),
            np.array([c.uv for c in cast(list[Candidate], candidates)], dtype=np.float64).reshape(
                -1, 2
            ),
        ):
            # A full group in view and still no fix: the prediction may be what is wrong.
            self._unconfirmed += 1
            if self._unconfirmed >= self.settings.relocalise_after_frames:
                self._trusted = False
        return fix, measured, reinits, groups, candidates

    def _fix_from(
        self, measured: list[TrackedBeacon], predicted: PoseEstimate
    ) -> PoseEstimate | None:
        """Step 4: the fix from the measured beacons that agree with the map, if plausible."""
        keep, plane, jac = self._consistent(measured)
        if len(keep) < 2:
            return None
        xyz = self._xyz_rows
        if len(keep) == len(measured):  # the usual frame: all of them
            fix = self.localiser.locate_on_plane([xyz[m.id] for m in measured], plane, jac)
        else:
            fix = self.localiser.locate_on_plane(
                [xyz[measured[k].id] for k in keep],
                [plane[k] for k in keep],
                [jac[k] for k in keep],
            )
        if fix is not None and not self._plausible(fix, predicted):
            return None  # inconsistent with where we are: a wrong association
        return fix

    def _consistent(self, measured: list[TrackedBeacon]) -> tuple[list[int], Plane, PlaneJacobian]:
        """Drops beacons whose distances on the ceiling to the others disagree with the map.

        A wrong association (a false detection taken for a beacon) shows as pairs whose measured
        distance differs from the mapped one; the beacon in most such pairs goes first.

        Returns:
            The indices into ``measured`` of the beacons kept, and all measured beacons' plane
            coordinates and d(plane)/d(pixel) (:func:`~agvsim.perception.localiser.plane_points`),
            for the localiser.
        """
        ids = [m.id for m in measured]
        n = len(ids)
        if not n:
            return [], [], []
        xyz = self._xyz_rows
        plane, jac = self.localiser.plane_points(
            [xyz[i][2] for i in ids], [m.uv.tolist() for m in measured]
        )
        keep = consistent_subset(
            ids, plane, jac, self._d_map_rows, self._plain_tol, self.settings.pixel_std_px
        )
        return keep, plane, jac

    def _plausible(self, fix: PoseEstimate, predicted: PoseEstimate) -> bool:
        """A fix within 5 cm / 2° of the prediction, or within its 99.9 % ellipsoid."""
        # Plain floats: the same differences, and wrap_angle's % is NumPy's mod.
        (f0, f1, f2), (p0, p1, p2) = fix.pose.tolist(), predicted.pose.tolist()
        r0, r1, r2 = f0 - p0, f1 - p1, wrap_angle(f2 - p2)
        if math.hypot(r0, r1) < 0.05 and abs(r2) < math.radians(2.0):
            return True
        r = np.array([r0, r1, r2])
        s = predicted.cov + fix.cov
        try:
            d2 = float(r @ np.linalg.solve(s, r))
        except np.linalg.LinAlgError:
            return False
        return d2 <= 16.27  # χ²(3) at 99.9 %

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
        return self._process(t_s, hsv, ImageSearch(self.recogniser, hsv))

    def process_detections(self, candidates: list[Candidate], t_s: float) -> PerceptionOutput:
        """One frame of the analytic sensor's detections."""
        return self._process(t_s, None, candidates)
