"""What perception is set with and what it reports.

Its settings, a measured beacon and a frame's output (:class:`agvsim.perception.pipeline.
Perception` works with them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agvsim.perception.pose_filter import PoseEstimate
from agvsim.perception.recogniser import Candidate


@dataclass(frozen=True)
class PerceptionSettings:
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
    full_search_every: int = 10
    roi_max_fraction: float = 0.5


@dataclass(frozen=True)
class TrackedBeacon:
    """A beacon measured in this frame.

    Attributes:
        id: map id.
        uv: (2,) measured pixel (the validated centroid).
    """

    id: int
    uv: np.ndarray


@dataclass(frozen=True)
class PerceptionOutput:
    """What perception reports for one frame.

    Attributes:
        t_s: exposure time.
        beacons: the beacons measured.
        fix: the vision fix, or None.
        estimate: the fused pose after this frame (the fix itself without fusion), or None.
        reinits: tracker re-initialisations in this frame.
        groups: the landmark groups tracked.
        candidates: the recogniser's (or analytic sensor's) detections.
        relocalised: this frame's fix came from the search (vision alone) and re-seeded the
            estimate; the first fix of a run counts too.
    """

    t_s: float
    beacons: list[TrackedBeacon]
    fix: PoseEstimate | None
    estimate: PoseEstimate | None
    reinits: int
    groups: tuple[int, ...]
    candidates: list[Candidate] = field(default_factory=list)
    relocalised: bool = False
