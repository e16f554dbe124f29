"""The on-board computer of N AGVs at once, on the analytic sensor's detections.

:class:`OnboardBatch` is :class:`agvsim.onboard.OnboardComputer` (with the analytic path of
:class:`agvsim.perception.pipeline.Perception`) over N envs in NumPy, for the batched
``Corridor-v0`` (:mod:`agvsim.envs.batched`): per frame the prediction, the landmark groups, the
association in the gates, the consistency check, the fix and its plausibility, the EKF; the
serial link's delay, dead reckoning to the tick and the localisation timeout. The kernels are
:mod:`agvsim.perception.batched`, tested against the scalar algorithms row for row.

Two rare steps run the scalar code, row by row: the relocalisation search (before an episode's
first fix, which the envs' scalar warm-up makes, and after the estimate stops being trusted) and
the full-group test of a frame that made no fix (:meth:`Perception.relocalisation_fix`,
:meth:`Perception.full_group_in_view`). An episode starts on the scalar computer
(:func:`agvsim.envs.common.start_episode`) and goes on here from its exported state
(:meth:`OnboardBatch.load`).
"""

from __future__ import annotations

import math

import numpy as np

from agvsim.onboard import OnboardState
from agvsim.perception.batched import (
    BatchPoseFilter,
    consistent_mask,
    locate_batch,
    plane_points_batch,
    plausible_batch,
    propagate_batch,
)
from agvsim.perception.pipeline import Perception
from agvsim.perception.pose_filter import PoseEstimate
from agvsim.scenario import Scenario

__all__ = ["OnboardBatch"]

_INF = math.inf


class OnboardBatch:
    """N on-board computers (analytic detections, EKF fusion, external commands).

    Args:
        n: N.
        scenario: the nominal scenario, its odometry gauge resolved.
        perception: one env's perception stack (the map, the mount and the settings, the same
            for every env of the batch).
    """

    def __init__(self, n: int, scenario: Scenario, perception: Perception) -> None:
        self.n = n
        s = perception.settings
        mount = perception.mount
        self.lens = mount.lens
        self.height = mount.height_m
        self.offset = mount.offset_xy_m
        self.zone = s.valid_zone_rad
        self.track_groups = s.track_groups
        self.pixel_std = s.pixel_std_px
        self.relocalise_after = s.relocalise_after_frames
        tables = perception.tables  # the map's, as the scalar perception reads them
        self.xyz = tables.xyz
        self.members = np.array(tables.members, int)  # (G, M): batchable() checks the sizes
        self.colours = np.array([b.colour for b in perception.map.beacons], int)
        self.centres = np.array(tables.centres)
        self.d_map, self.plain_tol, self.px_per_m = tables.d_map, tables.plain_tol, tables.px_per_m
        self.filter = BatchPoseFilter(
            n,
            effective_gauge_m=s.effective_gauge_m,
            slip_noise=s.slip_noise,
            random_walk_m=s.random_walk_m,
            random_walk_rad=s.random_walk_rad,
        )
        t = scenario.timing
        self.period = t.control_period_s
        self.camera_period = scenario.camera_period_s
        self.delay = t.perception_latency_frames * self.camera_period + t.serial_delay_s
        self.timeout = scenario.control.localisation_timeout_s
        self.gauge = scenario.perception.effective_gauge_m
        # The serial link: L slots of results in flight (delivery time inf: empty).
        slots = math.ceil((self.delay + 1e-9) / self.camera_period) + 2
        self.flight_at = np.full((n, slots), _INF)
        self.flight_exposed = np.zeros((n, slots))
        self.flight_pose = np.zeros((n, slots, 3))
        self.flight_fix = np.zeros((n, slots), bool)
        self.delivered = np.zeros(n, bool)
        self.delivered_exposed = np.zeros(n)
        self.delivered_pose = np.zeros((n, 3))
        self.last_fix_exposed = np.zeros(n)
        # Dead reckoning: the last M encoder readings, oldest first (time read -inf: none).
        m = math.ceil((self.delay + 2.0 * self.camera_period) / self.period) + 3
        self.odo_t = np.full((n, m), -_INF)
        self.odo = np.zeros((n, m, 2))
        self.last_odometry = np.zeros((n, 2))
        self.trusted = np.zeros(n, bool)
        self.current = np.full(n, -1)
        self.unconfirmed = np.zeros(n, int)
        self.next_frame = np.zeros(n)
        # The scalar steps' perception: its map, mount and group search are every env's.
        self.perception = perception
        self.relocalisations = 0

    # --- an env's episode, from the scalar computer ----------------------------------------------

    def load(self, i: int, state: OnboardState, next_frame_s: float) -> None:
        """Env ``i`` goes on from a scalar computer's exported state."""
        p = state.perception
        self.filter.reset(np.array([i]), p.pose[None], p.cov[None])
        self.trusted[i] = p.trusted
        self.current[i] = -1 if p.current_group is None else p.current_group
        self.unconfirmed[i] = p.unconfirmed
        flight = state.in_flight[-self.flight_at.shape[1] :]
        self.flight_at[i] = _INF
        for k, (at, exposed, pose, fix) in enumerate(flight):
            self.flight_at[i, k], self.flight_exposed[i, k] = at, exposed
            self.flight_pose[i, k], self.flight_fix[i, k] = pose, fix
        self.delivered[i] = state.delivered is not None
        if state.delivered is not None:
            self.delivered_exposed[i], self.delivered_pose[i] = state.delivered
        self.last_fix_exposed[i] = state.last_fix_exposed
        m = self.odo_t.shape[1]
        readings = state.odometry[-m:]
        self.odo_t[i] = -_INF
        for k, (t_read, left, right) in enumerate(readings, start=m - len(readings)):
            self.odo_t[i, k] = t_read
            self.odo[i, k] = (left, right)
        self.last_odometry[i] = state.last_odometry
        self.next_frame[i] = next_frame_s

    # --- per tick -------------------------------------------------------------------------------

    def frames_due(self, rows: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(N,) bool: the envs of ``rows`` (bool) with a camera frame at their tick ``t``."""
        due = rows & (t + 1e-9 >= self.next_frame)
        self.next_frame[due] += self.camera_period
        return due

    def perceive(
        self,
        due: np.ndarray,
        t: np.ndarray,
        uv: np.ndarray,
        colours: np.ndarray,
        ok: np.ndarray,
    ) -> np.ndarray:
        """Perception on the frames of ``due`` and their results onto the serial link.

        Args:
            due: (N,) bool, the envs with a frame.
            t: (N,) exposure times.
            uv: (N, C, 2) the candidates' pixels.
            colours: (N, C) their colours.
            ok: (N, C) bool, whether a candidate is there.

        Returns:
            (N,) bool: the frames that made a vision fix.
        """
        f = self.filter
        pred_pose, pred_cov = f.estimate()
        fix_pose, fix_cov, fixed = self._track(
            due & self.trusted, pred_pose, pred_cov, uv, colours, ok
        )
        fixed &= f.update(fixed, fix_pose, fix_cov)  # (a singular innovation: no update)
        self.unconfirmed[fixed] = 0
        for i in np.flatnonzero(due & self.trusted & ~fixed).tolist():
            # A full group in view and still no fix: the prediction may be what is wrong.
            sel = ok[i]
            if self.perception.full_group_in_view(colours[i][sel], uv[i][sel]):
                self.unconfirmed[i] += 1
                if self.unconfirmed[i] >= self.relocalise_after:
                    self.trusted[i] = False
        for i in np.flatnonzero(due & ~self.trusted).tolist():
            sel = ok[i]
            predicted = PoseEstimate(pred_pose[i], pred_cov[i], 0)
            fix = self.perception.relocalisation_fix(colours[i][sel], uv[i][sel], predicted)
            if fix is None:
                continue
            f.reset(np.array([i]), fix.pose[None], fix.cov[None])
            self.trusted[i], self.unconfirmed[i], self.current[i] = True, 0, -1
            fixed[i] = True
            self.relocalisations += 1
        # Onto the serial link (in order; a constant delay keeps it so): the EKF's estimate.
        pose, _ = f.estimate()
        slot = np.argmax(self.flight_at == _INF, axis=1)
        rows = np.flatnonzero(due)
        k = slot[rows]
        self.flight_at[rows, k] = t[rows] + self.delay
        self.flight_exposed[rows, k] = t[rows]
        self.flight_pose[rows, k] = pose[rows]
        self.flight_fix[rows, k] = fixed[rows]
        return fixed

    def _groups(self, rows: np.ndarray, pose: np.ndarray, theta: np.ndarray) -> tuple:
        """The groups each env of ``rows`` tracks: (N, T) group ids and (N, T) bool."""
        worst = theta[:, self.members].max(axis=2)  # (N, G); inf: a beacon not imaged
        in_zone = worst <= self.zone
        any_in = in_zone.any(axis=1)
        n, g = worst.shape
        cur = self.current
        held = (cur >= 0) & in_zone[np.arange(n), np.maximum(cur, 0)]
        # Switch to the next group along the way: ahead of the AGV and nearest the axis.
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        ox, oy = self.offset
        lx, ly = pose[:, 0] + c * ox - s * oy, pose[:, 1] + s * ox + c * oy
        ahead = (self.centres[None, :, 0] - lx[:, None]) * c[:, None] + (
            self.centres[None, :, 1] - ly[:, None]
        ) * s[:, None] > -0.5
        pool = in_zone & ahead
        pool = np.where(pool.any(axis=1)[:, None], pool, in_zone)
        new = np.argmin(np.where(pool, worst, _INF), axis=1)
        cur = np.where(held, cur, new)
        cur = np.where(any_in, cur, -1)
        self.current = np.where(rows, cur, self.current)
        key = np.where(in_zone & (np.arange(g)[None] != cur[:, None]), worst, _INF)
        others = np.argsort(key, axis=1, kind="stable")[:, : self.track_groups - 1]
        valid_others = np.isfinite(np.take_along_axis(key, others, axis=1))
        groups = np.concatenate([np.maximum(cur, 0)[:, None], others], axis=1)
        valid = np.concatenate([any_in[:, None], valid_others & any_in[:, None]], axis=1)
        return groups, valid

    def _track(
        self,
        rows: np.ndarray,
        pred_pose: np.ndarray,
        pred_cov: np.ndarray,
        uv: np.ndarray,
        colours: np.ndarray,
        ok: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Steps 2 to 4 for the trusted envs with a frame: (N, 3) fixes, (N, 3, 3), (N,) bool."""
        lens, n = self.lens, self.n
        # Every beacon in the predicted camera frame (CameraMount.camera_points, level mount).
        x, y, yaw = pred_pose[:, 0:1], pred_pose[:, 1:2], pred_pose[:, 2:3]
        c, s = np.cos(yaw), np.sin(yaw)
        ox, oy = self.offset
        dx = self.xyz[None, :, 0] - (x + c * ox - s * oy)
        dy = self.xyz[None, :, 1] - (y + s * ox + c * oy)
        a, b = c * dy - s * dx, -c * dx - s * dy
        theta = np.arctan2(np.hypot(a, b), self.xyz[None, :, 2] - self.height)
        theta = np.where(theta <= lens.half_fov_rad, theta, _INF)
        groups, valid = self._groups(rows, pred_pose, theta)
        m = self.members.shape[1]
        wanted = self.members[groups].reshape(n, -1)  # (N, W) beacon ids, in tracking order
        wanted_ok = np.repeat(valid, m, axis=1) & rows[:, None]
        th = np.where(wanted_ok, np.take_along_axis(theta, wanted, axis=1), 0.0)
        r = lens.theta_to_radius(th)
        phi = np.arctan2(
            np.take_along_axis(b, wanted, axis=1), np.take_along_axis(a, wanted, axis=1)
        )
        pu, pv = lens.cx + r * np.cos(phi), lens.cy + r * np.sin(phi)
        # The gates (Perception._gate_terms, search.gate_px), then the nearest candidate of the
        # beacon's colour within its gate, the last of equals.
        sxy = np.sqrt(np.maximum(pred_cov[:, 0, 0] + pred_cov[:, 1, 1], 0.0)) * self.px_per_m
        syaw = np.sqrt(np.maximum(pred_cov[:, 2, 2], 0.0))
        gate = np.maximum(
            6.0, 3.0 * (sxy[:, None] + syaw[:, None] * np.hypot(pu - lens.cx, pv - lens.cy)) + 4.0
        )
        d = np.hypot(uv[:, None, :, 0] - pu[..., None], uv[:, None, :, 1] - pv[..., None])
        good = ok[:, None, :] & (colours[:, None, :] == self.colours[wanted][..., None])
        good &= (d <= gate[..., None]) & wanted_ok[..., None]
        d = np.where(good, d, _INF)
        last = d.shape[2] - 1 - np.argmin(d[..., ::-1], axis=2)
        matched = good.any(axis=2)
        measured = np.take_along_axis(uv, last.reshape(n, -1, 1), axis=1)
        measured = np.where(matched[..., None], measured, np.nan)
        heights = self.xyz[wanted, 2] - self.height
        plane, jac = plane_points_batch(lens, measured, heights)
        keep = consistent_mask(
            wanted, matched, plane, jac, self.d_map, self.plain_tol, self.pixel_std
        )
        pose, cov, _, located = locate_batch(
            self.xyz[wanted, :2], plane, jac, keep, self.offset, self.pixel_std
        )
        fixed = rows & located
        if fixed.any():
            fixed &= plausible_batch(pose, cov, pred_pose, pred_cov)
        return pose, cov, fixed

    def decide(self, rows: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The serial link's deliveries at ``t``, the estimate carried to it, the timeout.

        Args:
            rows: (N,) bool, the envs ticking.
            t: (N,) their tick times.

        Returns:
            (N, 3) estimates, (N,) bool whether one has been delivered, (N,) bool whether the
            localisation timeout holds the AGV (status ``localisation_lost``).
        """
        due = (self.flight_at <= (t + 1e-9)[:, None]) & rows[:, None]
        any_due = due.any(axis=1)
        if any_due.any():
            # The last delivered wins (the link keeps the order: the latest exposure).
            exposed = np.where(due, self.flight_exposed, -_INF)
            k = np.argmax(exposed, axis=1)
            r = np.flatnonzero(any_due)
            self.delivered[r] = True
            self.delivered_exposed[r] = self.flight_exposed[r, k[r]]
            self.delivered_pose[r] = self.flight_pose[r, k[r]]
            fix_exposed = np.where(due & self.flight_fix, self.flight_exposed, -_INF).max(axis=1)
            self.last_fix_exposed = np.maximum(self.last_fix_exposed, fix_exposed)
            self.flight_at[due] = _INF
        est = self.delivered_pose.copy()
        later = self.odo_t > self.delivered_exposed[:, None] + 1e-9
        for j in range(self.odo_t.shape[1]):
            use = later[:, j]
            if use.any():
                moved = propagate_batch(
                    est, self.odo[:, j, 0], self.odo[:, j, 1], self.period, self.gauge
                )
                est = np.where(use[:, None], moved, est)
        lost = t - self.last_fix_exposed > self.timeout + 1e-9
        return est, self.delivered.copy(), lost

    def odometry(self, rows: np.ndarray, t_read: np.ndarray, encoders: np.ndarray) -> None:
        """The encoders' readings of the period ending at ``t_read`` (the envs of ``rows``)."""
        r = np.flatnonzero(rows)
        self.odo_t[r, :-1] = self.odo_t[r, 1:]
        self.odo[r, :-1] = self.odo[r, 1:]
        self.odo_t[r, -1] = t_read[r]
        self.odo[r, -1] = encoders[r]
        self.last_odometry[r] = encoders[r]
        # Every row: those not ticking are reloaded before they tick again.
        self.filter.predict(encoders[:, 0], encoders[:, 1], self.period)
