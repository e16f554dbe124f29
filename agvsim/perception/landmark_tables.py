"""What perception works out once from its map and mount, for every frame to read.

:class:`LandmarkTables` holds the map's positions, its groups (members, the groups of each
beacon, their centres), the mapped distances between beacons with their tolerance without pixel
noise, each beacon's valid-zone reach on its plane, and the gate's pixels per metre on the
ceiling. :class:`~agvsim.perception.backend.BackEnd` turns them into its kernels' arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agvsim.perception.backend import distance_tolerance
from agvsim.perception.geometry import CameraMount, LandmarkMap

__all__ = ["LandmarkTables", "landmark_tables"]


@dataclass(frozen=True)
class LandmarkTables:
    """The map's tables (:func:`landmark_tables`).

    Attributes:
        xyz: (B, 3) the beacons' positions.
        members: each group's beacon ids.
        groups_of: each beacon's groups.
        centres: each group's centre (x, y) (NaN for an empty group).
        d_map: (B, B) mapped distances between beacons on the ceiling (m).
        plain_tol: (B, B) their tolerances without pixel noise.
        zone_reach2: per beacon, the square of the horizontal distance from the lens beyond
            which it lies outside the valid zone (inf where that is not known: a tilted mount,
            a zone of 90° or more, a beacon not above the lens).
        px_per_m: the gate's pixels per metre on the ceiling (focal length over the mean
            depth of the beacons above the lens, at least 0.3 m).
    """

    xyz: np.ndarray
    members: list[list[int]]
    groups_of: list[list[int]]
    centres: list[tuple[float, float]]
    d_map: np.ndarray
    plain_tol: np.ndarray
    zone_reach2: list[float]
    px_per_m: float


def landmark_tables(
    landmarks: LandmarkMap, mount: CameraMount, valid_zone_rad: float
) -> LandmarkTables:
    """The tables of ``landmarks`` seen through ``mount`` with this valid zone."""
    xyz = landmarks.xyz()
    members = [[b.id for b in landmarks.group(g)] for g in range(landmarks.n_groups)]
    groups_of: list[list[int]] = [[] for _ in landmarks.beacons]
    for g, m in enumerate(members):
        for i in m:
            groups_of[i].append(g)
    centres = [
        tuple(np.mean([b.xyz[:2] for b in landmarks.group(g)], axis=0).tolist())
        if members[g]
        else (math.nan, math.nan)
        for g in range(landmarks.n_groups)
    ]
    xy = xyz[:, :2]
    d_map = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    no_noise = np.zeros(())
    # A beacon whose horizontal distance from the lens exceeds its plane's zone radius
    # h·tan(zone) (with a relative 1e-6 to spare) lies outside the valid zone. Only for a level
    # mount, a zone short of 90° and beacons above the lens; the others get an infinite radius.
    zone = valid_zone_rad
    reach = []
    for z in xyz[:, 2].tolist():
        h = z - mount.height_m
        if mount.tilt is None and 0.0 < zone < math.pi / 2 and h > 0.0:
            reach.append((h * math.tan(zone) * (1.0 + 1e-6) + 1e-6) ** 2)
        else:
            reach.append(math.inf)
    depth = xyz[:, 2].mean() if len(xyz) else 0.0
    return LandmarkTables(
        xyz=xyz,
        members=members,
        groups_of=groups_of,
        centres=centres,
        d_map=d_map,
        plain_tol=distance_tolerance(d_map, no_noise, no_noise),
        zone_reach2=reach,
        px_per_m=mount.lens.focal_px / max(depth - mount.height_m, 0.3),
    )
