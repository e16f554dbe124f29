"""Rectification of the fish-eye image (the paper's distortion correction, §3).

Two views through look-up tables built once (``cv2.remap`` per frame), and point rectification:

- a perspective (pinhole) view looking along any direction of the camera frame;
- a metric ceiling-plane view: pixels on a grid in metres on a plane parallel to the image plane
  at a given height above the lens (the ceiling, where the beacons are);
- :func:`pixels_to_plane`: fish-eye pixels to metres on that plane, for the localiser.

Coordinates on the plane are in the camera frame (docs/architecture.md#frames): X along the
image's u axis, Y along its v axis, Z up out of the lens. Seen from below, the ceiling view is the
mirror image of a map. Pure NumPy/OpenCV, never MuJoCo.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from agvsim.perception.lens import Lens


def pixels_to_plane(
    lens: Lens, pixels: np.ndarray, plane_height_m: float | np.ndarray
) -> np.ndarray:
    """Intersects the rays of fish-eye pixels with the plane Z = ``plane_height_m``.

    Args:
        lens: the lens model.
        pixels: (N, 2) or (2,) float64 (u, v).
        plane_height_m: height of the plane above the lens centre (> 0); or (N,), one per pixel.

    Returns:
        (N, 2) or (2,) float64 (X, Y) in metres, camera frame; NaN for rays that do not reach the
        plane (θ ≥ 90°) or pixels outside the image circle.
    """
    b = lens.unproject(pixels)
    z = b[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(z > 1e-9, plane_height_m / z, np.nan)
    return b[..., :2] * scale[..., None]


def plane_to_pixels(lens: Lens, points_m: np.ndarray, plane_height_m: float) -> np.ndarray:
    """Projects (X, Y) points on the plane Z = ``plane_height_m`` into the fish-eye image.

    Args:
        lens: the lens model.
        points_m: (N, 2) float64 metres in the camera frame.
        plane_height_m: height of the plane above the lens centre.

    Returns:
        (N, 2) float64 pixels (NaN outside the field of view).
    """
    p = np.asarray(points_m, dtype=np.float64)
    z = np.full((*p.shape[:-1], 1), float(plane_height_m))
    return lens.project(np.concatenate([p, z], axis=-1))


@dataclass(frozen=True)
class Rectifier:
    """A look-up-table view of the fish-eye image; :meth:`apply` remaps a frame.

    Attributes:
        map_x, map_y: (H, W) float32 source coordinates in the fish-eye image (-1: no source).
        metres_per_px: for ceiling views, the grid step on the plane; None for perspective views.
        plane_height_m: for ceiling views, the plane height above the lens; else None.
        origin_m: for ceiling views, plane (X, Y) of output pixel (0, 0); else None.
    """

    map_x: np.ndarray
    map_y: np.ndarray
    metres_per_px: float | None = None
    plane_height_m: float | None = None
    origin_m: tuple[float, float] | None = None

    @functools.cached_property
    def _fixed_maps(self) -> tuple[np.ndarray, np.ndarray]:
        # Fixed-point maps remap about three times faster than float ones (1/32 px steps).
        return cv2.convertMaps(self.map_x, self.map_y, cv2.CV_16SC2)

    def apply(self, image: np.ndarray) -> np.ndarray:
        """Remaps a fish-eye image (any dtype/channels cv2 supports) into this view, bilinearly."""
        map1, map2 = self._fixed_maps
        return cv2.remap(image, map1, map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def _maps_from_bearings(
    lens: Lens, bearings: np.ndarray, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    px = lens.project(bearings.reshape(-1, 3))
    px = np.where(np.isfinite(px), px, -1.0).astype(np.float32)
    return px[:, 0].reshape(shape), px[:, 1].reshape(shape)


def perspective_view(
    lens: Lens,
    *,
    width: int = 640,
    height: int = 480,
    fov_deg: float = 120.0,
    cam_from_view: np.ndarray | None = None,
) -> Rectifier:
    """A pinhole view of the fish-eye image.

    Args:
        lens: the fish-eye lens.
        width: output width in pixels.
        height: output height in pixels.
        fov_deg: horizontal field of view of the virtual pinhole (< 180°).
        cam_from_view: (3, 3) rotation from the view's OpenCV frame to the camera frame; identity
            looks straight up along the optical axis.
    """
    if not 0.0 < fov_deg < 179.0:
        raise ValueError("a perspective view needs 0 < fov_deg < 179")
    f = (width / 2.0) / np.tan(np.radians(fov_deg) / 2.0)
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    rays = np.stack(
        [(u - (width - 1) / 2.0) / f, (v - (height - 1) / 2.0) / f, np.ones_like(u)], -1
    )
    r = np.eye(3) if cam_from_view is None else np.asarray(cam_from_view, dtype=np.float64)
    return Rectifier(*_maps_from_bearings(lens, rays @ r.T, (height, width)))


def ceiling_view(
    lens: Lens,
    *,
    plane_height_m: float,
    metres_per_px: float = 0.01,
    width: int = 480,
    height: int = 480,
) -> Rectifier:
    """A metric view of the plane Z = ``plane_height_m`` (the ceiling) above the lens.

    Output pixel (col, row) shows the plane point ``origin + (col, row) * metres_per_px``, where the
    origin is chosen so that the point above the lens (X = Y = 0) is at the image centre.
    """
    if plane_height_m <= 0 or metres_per_px <= 0:
        raise ValueError("plane_height_m and metres_per_px must be positive")
    origin = (-(width - 1) / 2.0 * metres_per_px, -(height - 1) / 2.0 * metres_per_px)
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    pts = np.stack(
        [
            origin[0] + u * metres_per_px,
            origin[1] + v * metres_per_px,
            np.full_like(u, plane_height_m),
        ],
        axis=-1,
    )
    return Rectifier(
        *_maps_from_bearings(lens, pts, (height, width)),
        metres_per_px=metres_per_px,
        plane_height_m=plane_height_m,
        origin_m=origin,
    )
