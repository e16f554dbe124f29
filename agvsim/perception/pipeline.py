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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agvsim.perception.geometry import CameraMount, LandmarkMap, wrap
from agvsim.perception.localiser import Localiser, PoseEstimate, PoseFilter
from agvsim.perception.recogniser import Candidate, Recogniser
from agvsim.perception.rectify import pixels_to_plane
from agvsim.perception.relocalise import GroupSearch, distance_tolerance, plane_points
from agvsim.perception.tracker import ColourParticleFilter


@dataclass(frozen=True)
class TrackerSettings:
    """Settings of the perception stack (from the scenario's perception section)."""

    particles: int = 200
    valid_zone_rad: float = math.radians(60.0)
    track_groups: int = 2
    likelihood_lambda: float = 20.0
    position_noise_px: float = 1.5
    velocity_noise_px: float = 0.5
    pixel_std_px: float = 0.4
    fusion: bool = True
    effective_gauge_m: float = 1.9
    relocalise_after_frames: int = 5
    random_walk_m: float = 0.01
    random_walk_rad: float = math.radians(0.5)
    slip_noise: float = 0.5


@dataclass(frozen=True)
class TrackedBeacon:
    """A beacon measured in this frame.

    Attributes:
        id: map id.
        uv: (2,) measured pixel (the validated centroid).
        uv_filter: (2,) the particle filter's posterior mean, or None (analytic sensor).
        reinitialised: the filter was (re)started from the recogniser this frame.
    """

    id: int
    uv: np.ndarray
    uv_filter: np.ndarray | None
    reinitialised: bool


@dataclass(frozen=True)
class PerceptionOutput:
    """What perception reports for one frame.

    Attributes:
        t_s: exposure time.
        beacons: the beacons measured.
        fix: the vision fix, or None.
        estimate: the fused pose after this frame (the fix itself without fusion), or None.
        predicted: the pose predicted for the exposure before this frame's fix.
        reinits: tracker re-initialisations in this frame.
        groups: the landmark groups tracked.
        candidates: the recogniser's (or analytic sensor's) detections.
        relocalised: this frame's fix came from the search (vision alone) and re-seeded the
            estimate; the first fix of a run counts too.
        trusted: the estimate after this frame is confirmed by vision (False before the first
            fix and while relocalising).
    """

    t_s: float
    beacons: list[TrackedBeacon]
    fix: PoseEstimate | None
    estimate: PoseEstimate | None
    predicted: PoseEstimate
    reinits: int
    groups: tuple[int, ...]
    candidates: list[Candidate] = field(default_factory=list)
    relocalised: bool = False
    trusted: bool = True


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
        settings: TrackerSettings,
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
            start, effective_gauge_m=settings.effective_gauge_m, slip_noise=settings.slip_noise,
            random_walk_m=settings.random_walk_m, random_walk_rad=settings.random_walk_rad,
        )  # fmt: skip
        self._last = start
        self._last_t = 0.0
        self._filters: dict[int, ColourParticleFilter] = {}
        self._current_group: int | None = None
        self._xyz = landmarks.xyz()
        self._search = GroupSearch(landmarks, mount, settings.pixel_std_px)
        # The start station is a prior, not a fix: the first fix comes from the search.
        self._trusted = False
        self._unconfirmed = 0  # frames in a row with a full group in view and no accepted fix
        self.total_reinits = 0
        self.relocalisations = 0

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
        pose[2] = wrap(float(pose[2]))
        self._last = PoseEstimate(pose, self._last.cov, self._last.n_beacons)

    def particles(self) -> dict[int, np.ndarray]:
        """Each active filter's particle positions: beacon id → (N, 2) pixels (copies)."""
        return {bid: pf.particles[:, :2].copy() for bid, pf in self._filters.items()}

    # --- groups --------------------------------------------------------------------------------

    def _choose_groups(self, theta: np.ndarray, heading: float) -> tuple[int, ...]:
        zone = self.settings.valid_zone_rad
        groups = range(self.map.n_groups)
        in_zone = [g for g in groups if all(theta[b.id] <= zone for b in self.map.group(g))]
        if not in_zone:
            self._current_group = None
            return ()
        if self._current_group not in in_zone:
            # Switch to the next group along the way: ahead of the AGV and nearest the axis.
            forward = np.array([math.cos(heading), math.sin(heading)])
            centre = self.mount.camera_pose(self.estimate.pose)[1][:2]

            def ahead(g: int) -> float:
                mid = np.mean([b.xyz[:2] for b in self.map.group(g)], axis=0)
                return float((mid - centre) @ forward)

            ahead_groups = [g for g in in_zone if ahead(g) > -0.5] or in_zone
            self._current_group = min(
                ahead_groups, key=lambda g: max(theta[b.id] for b in self.map.group(g))
            )
        others = sorted(
            (g for g in in_zone if g != self._current_group),
            key=lambda g: max(theta[b.id] for b in self.map.group(g)),
        )
        return (self._current_group, *others[: self.settings.track_groups - 1])

    # --- the frame -----------------------------------------------------------------------------

    def _gate_px(self, predicted: PoseEstimate, radius_from_centre_px: float) -> float:
        # Pixel uncertainty of a predicted beacon: ~f/d px per metre, plus the rotation about
        # the lens centre, plus the beacon's own size. 3 σ, never under 6 px.
        f = self.mount.lens.focal_px
        px_per_m = f / max(self._xyz[:, 2].mean() - self.mount.height_m, 0.3)
        sxy = math.sqrt(max(predicted.cov[0, 0] + predicted.cov[1, 1], 0.0))
        syaw = math.sqrt(max(predicted.cov[2, 2], 0.0))
        return max(6.0, 3.0 * (sxy * px_per_m + syaw * radius_from_centre_px) + 4.0)

    def _nearest(self, candidates: list[Candidate], colour: int, uv: np.ndarray, gate: float):
        best, best_d = None, gate
        for c in candidates:
            if c.colour != colour:
                continue
            d = float(np.hypot(*(c.uv - uv)))
            if d <= best_d:
                best, best_d = c, d
        return best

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
            self.settings.particles, self.rng,
            position_noise_px=self.settings.position_noise_px,
            velocity_noise_px=self.settings.velocity_noise_px,
            likelihood_lambda=self.settings.likelihood_lambda,
        )  # fmt: skip
        self._filters[bid] = pf
        return pf

    def _track(
        self,
        hsv: np.ndarray | None,
        candidates: list[Candidate],
        predicted: PoseEstimate,
        wanted: list,
        pix: np.ndarray,
    ) -> tuple[list[TrackedBeacon], int]:
        """Steps 3: the wanted beacons measured (filters validated by the recogniser)."""
        measured: list[TrackedBeacon] = []
        reinits = 0
        lens = self.mount.lens
        for beacon in wanted:
            pred_uv = pix[beacon.id]
            radius = float(self.recogniser.expected_radius_px(pred_uv)[0])
            gate = self._gate_px(predicted, math.hypot(pred_uv[0] - lens.cx, pred_uv[1] - lens.cy))
            if hsv is None:  # analytic detections: association only
                c = self._nearest(candidates, beacon.colour, pred_uv, gate)
                if c is not None:
                    measured.append(TrackedBeacon(beacon.id, c.uv, None, False))
                continue
            pf = self._filters.get(beacon.id)
            step_uv = None
            if pf is not None:
                step = pf.step(hsv, 1.5 * radius)
                step_uv = step.uv
                # The recogniser validates the filter's estimate.
                check = (
                    None
                    if step.collapsed
                    else self._nearest(candidates, beacon.colour, step.uv, max(3.0, 1.2 * radius))
                )
                if check is not None:
                    measured.append(TrackedBeacon(beacon.id, check.uv, step.uv, False))
                    continue
            # No filter yet, or it disagrees with the recogniser / collapsed: (re)initialise it
            # from the candidate nearest the beacon's predicted pixel.
            c = self._nearest(candidates, beacon.colour, pred_uv, gate)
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
        std = math.sqrt(max(predicted.cov[0, 0] + predicted.cov[1, 1], 0.0))
        found = self._search.search(colours, uv, predicted.pose, std)
        if found is None:
            return None
        ids = list(found.beacon_ids)
        fix = self.localiser.locate(self._xyz[ids], uv[list(found.detections)])
        if fix is None:
            return None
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

    def _process(self, t_s: float, hsv: np.ndarray | None, candidates: list[Candidate]):
        predicted = self._predicted(t_s)
        fix = None
        measured: list[TrackedBeacon] = []
        reinits = 0
        groups: tuple[int, ...] = ()
        if self._trusted:
            pix, theta = self.mount.project(predicted.pose, self._xyz)
            theta = np.where(np.isfinite(pix[:, 0]), theta, np.inf)
            groups = self._choose_groups(theta, float(predicted.pose[2]))
            wanted = [b for g in groups for b in self.map.group(g)]
            for bid in list(self._filters):
                if bid not in {b.id for b in wanted}:
                    del self._filters[bid]
            measured, reinits = self._track(hsv, candidates, predicted, wanted, pix)
            consistent = self._consistent(measured)
            if len(consistent) >= 2:
                ids = [m.id for m in consistent]
                fix = self.localiser.locate(self._xyz[ids], np.array([m.uv for m in consistent]))
                if fix is not None and not self._plausible(fix, predicted):
                    fix = None  # inconsistent with where we are: a wrong association
            if fix is not None:
                self._unconfirmed = 0
            elif self._search.group_observations(
                np.array([c.colour for c in candidates], dtype=int),
                np.array([c.uv for c in candidates], dtype=np.float64).reshape(-1, 2),
            ):
                # A full group in view and still no fix: the prediction may be what is wrong.
                self._unconfirmed += 1
                if self._unconfirmed >= self.settings.relocalise_after_frames:
                    self._trusted = False
        relocalised = False
        if not self._trusted:
            found = self._relocalise(hsv, candidates, predicted)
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
        self.total_reinits += reinits
        estimate = self.estimate if (fix is not None or self.settings.fusion) else None
        return PerceptionOutput(
            t_s=t_s, beacons=measured, fix=fix, estimate=estimate, predicted=predicted,
            reinits=reinits, groups=groups, candidates=candidates, relocalised=relocalised,
            trusted=self._trusted,
        )  # fmt: skip

    def _consistent(self, measured: list[TrackedBeacon]) -> list[TrackedBeacon]:
        """Drops beacons whose distances on the ceiling to the others disagree with the map.

        A wrong association (a false detection taken for a beacon) shows as pairs whose measured
        distance differs from the mapped one; the beacon in most such pairs goes first.
        """
        keep = list(measured)
        while len(keep) >= 2:
            ids = [m.id for m in keep]
            heights = self._xyz[ids, 2] - self.mount.height_m
            uv = np.array([m.uv for m in keep])
            plane = pixels_to_plane(self.mount.lens, uv, heights)
            d_meas = np.linalg.norm(plane[:, None] - plane[None], axis=2)
            d_map = np.linalg.norm(
                self._xyz[ids][:, None, :2] - self._xyz[ids][None, :, :2], axis=2
            )
            off = np.abs(d_meas - d_map)
            # The noise term only widens the tolerance: it is worked out (a Jacobian per beacon)
            # only when the plain tolerance finds a disagreement.
            zero = np.zeros(len(keep))
            bad = ~(off <= distance_tolerance(d_map, zero[:, None], zero[None, :]))
            if bad.any():
                _, sigma = plane_points(self.mount, uv, heights, self.settings.pixel_std_px)
                bad = ~(off <= distance_tolerance(d_map, sigma[:, None], sigma[None, :]))
            if not bad.any():  # NaN (off the plane) is bad too
                return keep
            keep.pop(int(np.argmax(bad.sum(axis=1))))
        return keep

    def _plausible(self, fix: PoseEstimate, predicted: PoseEstimate) -> bool:
        """A fix within 5 cm / 2° of the prediction, or within its 99.9 % ellipsoid."""
        r = fix.pose - predicted.pose
        r[2] = wrap(r[2])
        if math.hypot(r[0], r[1]) < 0.05 and abs(r[2]) < math.radians(2.0):
            return True
        s = predicted.cov + fix.cov
        try:
            d2 = float(r @ np.linalg.solve(s, r))
        except np.linalg.LinAlgError:
            return False
        return d2 <= 16.27  # χ²(3) at 99.9 %

    def process_image(self, image: np.ndarray, t_s: float) -> PerceptionOutput:
        """One rendered frame: (H, W, 3) uint8 RGB."""
        hsv = self.recogniser.hsv(image)
        return self._process(t_s, hsv, self.recogniser.detect(hsv))

    def process_detections(self, candidates: list[Candidate], t_s: float) -> PerceptionOutput:
        """One frame of the analytic sensor's detections."""
        return self._process(t_s, None, candidates)
