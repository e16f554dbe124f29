"""Localisation from vision alone: which landmark group is in view, found by search.

The normal path associates detections with beacons by where the prediction puts them in the
image. That needs a prediction good to a few pixels: at the first frame, after a wrong fix or
a kidnap it is not, and every correct fix would then be rejected as implausible. The search
here needs no pixel prediction, only a rough idea of where the AGV is:

1. every detection goes onto the ceiling plane (camera frame, metres), with its uncertainty
   there from the pixel noise through the lens (the Jacobian of
   :func:`agvsim.perception.backend.level_plane_points`, which the localiser uses too);
2. a *group observation* is a detection of colour 0 and one of colour 1 at the mapped
   separation (within the noise);
3. each group observation, taken for each map group near the prior, gives a pose hypothesis
   (eq. 6); the hypothesis is scored by how many detections land on a beacon of their colour
   in the world (inliers), then by its distance from the prior;
4. the best hypothesis is refitted from all its inliers.

Groups are identical, so the search can only tell them apart by the prior: the nearest
consistent group wins, and a prior off by more than half the group spacing along the path picks
the wrong one. That is the physical limit of identical landmark groups, not of the search.
Pure NumPy, never MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agvsim.control.path import wrap_angle
from agvsim.perception.backend import (
    NOISE_SIGMAS,
    distance_tolerance,
    eq6,
    lens_array,
    level_plane_points,
)
from agvsim.perception.geometry import CameraMount, LandmarkMap

# A detection mapped into the world lands on a beacon within this much (plus 4 σ).
MATCH_TOL_M = 0.05
# A hypothesis' distance from the prior: position plus this much per radian of yaw.
YAW_WEIGHT_M_PER_RAD = 0.3


@dataclass(frozen=True)
class Association:
    """Detections matched to map beacons by the search.

    Attributes:
        beacon_ids: the map ids matched, one per used detection.
        detections: the index of each matched detection in the input.
        pose: (3,) the hypothesis pose the match was made under (before the refit).
    """

    beacon_ids: tuple[int, ...]
    detections: tuple[int, ...]
    pose: np.ndarray


class GroupSearch:
    """Finds the landmark group(s) in view from detections and a rough prior.

    Args:
        landmarks: the beacon map.
        mount: the camera mounting (calibrated lens).
        pixel_std_px: assumed pixel noise of a detection.
    """

    def __init__(self, landmarks: LandmarkMap, mount: CameraMount, pixel_std_px: float) -> None:
        self.mount = mount
        self.pixel_std_px = pixel_std_px
        self._lens = lens_array(mount.lens)
        self._xyz = landmarks.xyz()
        self._colour = np.array([b.colour for b in landmarks.beacons], dtype=int)
        groups = [landmarks.group(g) for g in range(landmarks.n_groups)]
        # Only complete two-colour groups can be found.
        self._groups = [g for g in groups if len(g) == 2 and {b.colour for b in g} == {0, 1}]
        self._centres = np.array([np.mean([b.xyz[:2] for b in g], axis=0) for g in self._groups])
        self._centres = self._centres.reshape(-1, 2)
        # The distance between neighbouring groups (0 for one group).
        d = np.linalg.norm(self._centres[:, None] - self._centres[None], axis=2)
        np.fill_diagonal(d, np.inf)
        self._spacing_m = float(d.min()) if len(d) > 1 else 0.0

    def _plane(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) plane points of pixels (NaN where a ray misses the plane) and their 1 σ (m).

        σ is the pixel noise times the larger singular value of the Jacobian (NaN where it is
        not finite: the SVD does not take NaN).
        """
        uv = np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 2)
        heights = np.full(len(uv), float(self._xyz[:, 2].mean()) - self.mount.height_m)
        plane, jac = level_plane_points(self.mount, self._lens, uv, heights)
        sigma = np.full(len(uv), np.nan)
        ok = np.isfinite(jac).all(axis=1)
        norm = np.linalg.norm(jac[ok].reshape(-1, 2, 2), ord=2, axis=(1, 2))
        sigma[ok] = self.pixel_std_px * norm
        return plane, sigma

    def group_observations(self, colours: np.ndarray, uv: np.ndarray) -> list[tuple[int, int]]:
        """Pairs (i, j) of detections, colour 0 then colour 1, at a mapped group separation."""
        if not self._groups or len(uv) < 2:
            return []
        return self._pairs(colours, *self._plane(uv))

    def _pairs(
        self, colours: np.ndarray, plane: np.ndarray, sigma: np.ndarray
    ) -> list[tuple[int, int]]:
        ok = np.isfinite(plane).all(axis=1)
        seps = np.unique(
            np.round([np.linalg.norm(g[1].xyz[:2] - g[0].xyz[:2]) for g in self._groups], 6)
        )
        pairs = []
        for i in np.flatnonzero(ok & (colours == 0)):
            for j in np.flatnonzero(ok & (colours == 1)):
                d = float(np.linalg.norm(plane[i] - plane[j]))
                tol = distance_tolerance(seps, sigma[i], sigma[j])
                if np.any(np.abs(d - seps) <= tol):
                    pairs.append((int(i), int(j)))
        return pairs

    def search(
        self, colours: np.ndarray, uv: np.ndarray, prior: np.ndarray, prior_std_m: float
    ) -> Association | None:
        """The best-supported association near the prior.

        Args:
            colours: (N,) int colour class of each detection.
            uv: (N, 2) their pixels.
            prior: (3,) where the AGV is believed to be (x, y, yaw).
            prior_std_m: 1 σ of the prior's position.

        Returns:
            The association with the most inliers (at least one full group), the nearest to the
            prior among equals (position, plus :data:`YAW_WEIGHT_M_PER_RAD` per radian of yaw);
            None when no group observation fits a group within reach (one group spacing plus
            3 σ of the prior, in position).
        """
        colours = np.asarray(colours, dtype=int)
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        if not self._groups or len(uv) < 2:
            return None
        plane, sigma = self._plane(uv)
        pairs = self._pairs(colours, plane, sigma)
        if not pairs:
            return None
        finite = np.isfinite(plane).all(axis=1)
        spacing = self._spacing_m
        reach = spacing + 3.0 * prior_std_m + 0.1
        # The camera is within the view radius of the groups it sees; the groups worth trying
        # are those within that plus the reach of the prior's camera position.
        cam_xy = self.mount.camera_pose(prior)[1][:2]
        view = float(np.nanmax(np.linalg.norm(plane[finite], axis=1))) if finite.any() else 0.0
        near = np.flatnonzero(
            np.linalg.norm(self._centres - cam_xy, axis=1) <= view + reach + spacing
        )
        local = np.flatnonzero(
            np.linalg.norm(self._xyz[:, :2] - cam_xy, axis=1) <= 2.0 * view + reach + spacing
        )
        best: Association | None = None
        best_key: tuple[int, float] | None = None
        for i, j in pairs:
            for g in near:
                b0, b1 = self._groups[g]
                x0, y0, theta = eq6(*b0.xyz[:2], *b1.xyz[:2], *plane[i], *plane[j])
                pose = self.mount.body_from_camera_xy(np.array([x0, y0]), theta)
                dxy = float(np.hypot(*(pose[:2] - prior[:2])))
                if dxy > reach:
                    continue
                dist = dxy + YAW_WEIGHT_M_PER_RAD * abs(wrap_angle(float(pose[2] - prior[2])))
                ids, dets = self._inliers(x0, y0, theta, plane, sigma, colours, finite, local)
                if b0.id not in ids or b1.id not in ids:
                    continue
                key = (len(ids), -dist)
                if best_key is None or key > best_key:
                    best_key = key
                    best = Association(tuple(ids), tuple(dets), pose)
        return best

    def _inliers(
        self,
        x0: float,
        y0: float,
        theta: float,
        plane: np.ndarray,
        sigma: np.ndarray,
        colours: np.ndarray,
        finite: np.ndarray,
        local: np.ndarray,
    ) -> tuple[list[int], list[int]]:
        """Detections that land on a beacon of their colour under a camera pose (one each)."""
        c, s = math.cos(theta), math.sin(theta)
        world = np.stack(
            [x0 + c * plane[:, 0] - s * plane[:, 1], y0 + s * plane[:, 0] + c * plane[:, 1]], axis=1
        )
        taken: dict[int, tuple[float, int]] = {}
        for k in np.flatnonzero(finite):
            same = local[self._colour[local] == colours[k]]
            if not same.size:
                continue
            d = np.linalg.norm(self._xyz[same, :2] - world[k], axis=1)
            m = int(np.argmin(d))
            if d[m] <= MATCH_TOL_M + NOISE_SIGMAS * sigma[k]:
                bid = int(same[m])
                if bid not in taken or d[m] < taken[bid][0]:
                    taken[bid] = (float(d[m]), int(k))
        ids = sorted(taken)
        return ids, [taken[b][1] for b in ids]
