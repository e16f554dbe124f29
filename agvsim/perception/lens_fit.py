"""Fish-eye calibration from a planar target of circular dots (paper §3).

The paper calibrates the centre (u0, v0) and the scale of its equidistant lens (eq. 1-3) from 30
circular points of known world coordinates. Here:

1. :func:`detect_dots` finds dark dots in the fish-eye image with sub-pixel centroids;
2. :func:`order_grid` labels them with their grid index: it rectifies the region around the dots
   into a pinhole view with a *nominal* lens, where ``cv2.findCirclesGrid`` orders a symmetric
   grid, and maps the ordered centres back (the nominal lens only has to be close enough for
   the grid finder; the centroids themselves are measured in the fish-eye image);
3. :func:`fit_equidistant` fits u0, v0, f and every target pose by nonlinear least squares
   (initial poses from ``cv2.solvePnP`` on the nominal lens's normalised coordinates).

Pure NumPy/OpenCV/SciPy, never MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.optimize import least_squares

from agvsim.perception.lens import Lens
from agvsim.perception.rectify import perspective_view

# The blob areas a dot may have (px).
_DOT_AREA_PX = (6, 5000)


def detect_dots(image: np.ndarray) -> np.ndarray:
    """Dark, compact blobs and their darkness-weighted sub-pixel centroids.

    A pixel is dark below Otsu's threshold over the pixels brighter than 20.

    Args:
        image: (H, W, 3) uint8 RGB or (H, W) grey fish-eye image.

    Returns:
        (N, 2) float64 centroids (u, v).
    """
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    bright = grey[grey > 20]
    threshold = int(cv2.threshold(bright.reshape(-1, 1), 0, 255, cv2.THRESH_OTSU)[0])
    dark = (grey < threshold).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
    white = float(np.median(grey[grey >= threshold])) if np.any(grey >= threshold) else 255.0
    out = []
    for i in range(1, n):
        x, y, w, h, area = stats[i]
        if not _DOT_AREA_PX[0] <= area <= _DOT_AREA_PX[1]:
            continue
        if area < 0.5 * w * h or max(w, h) > 4 * min(w, h) + 2:
            continue  # not compact: a board edge, a shadow line, the background
        x0, y0 = max(x - 2, 0), max(y - 2, 0)
        x1, y1 = min(x + w + 2, grey.shape[1]), min(y + h + 2, grey.shape[0])
        patch = grey[y0:y1, x0:x1].astype(np.float64)
        own = labels[y0:y1, x0:x1]
        # Darkness weights on the blob and its one-pixel rim (partial pixels at the edge).
        grown = cv2.dilate((own == i).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        if np.any((own > 0) & (own != i) & grown):
            continue  # touches another blob
        weight = np.clip((white - patch) / max(white, 1.0), 0.0, 1.0) * grown
        total = weight.sum()
        if total <= 0:
            continue
        vv, uu = np.mgrid[y0:y1, x0:x1]
        out.append([(weight * uu).sum() / total, (weight * vv).sum() / total])
    return np.array(out, dtype=np.float64).reshape(-1, 2)


# The pinhole view the grid is found in (px, degrees), and how near a dot its centre must map (px).
_VIEW_PX, _VIEW_FOV_DEG, _MATCH_PX = 800, 120.0, 4.0


def order_grid(
    image: np.ndarray, dots: np.ndarray, nominal: Lens, grid: tuple[int, int]
) -> np.ndarray | None:
    """Labels detected dots with their index in a symmetric ``grid`` (columns, rows).

    Returns:
        (cols*rows, 2) float64 fish-eye centroids in ``cv2.findCirclesGrid`` order, or None when
        the grid is not found whole.
    """
    if len(dots) < grid[0] * grid[1]:
        return None
    # Look at the dots' mean bearing through a pinhole view made with the nominal lens.
    axis = nominal.unproject(dots).mean(axis=0)
    axis /= np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, axis)
    x /= np.linalg.norm(x)
    y = np.cross(axis, x)
    cam_from_view = np.stack([x, y, axis], axis=1)
    view = perspective_view(
        nominal, width=_VIEW_PX, height=_VIEW_PX, fov_deg=_VIEW_FOV_DEG, cam_from_view=cam_from_view
    )
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    rect = view.apply(grey)
    params = cv2.SimpleBlobDetector.Params()
    params.filterByArea, params.minArea, params.maxArea = True, 8, 20000
    params.filterByInertia = params.filterByConvexity = False
    detector = cv2.SimpleBlobDetector.create(params)
    found, centres = cv2.findCirclesGrid(
        rect, grid, flags=cv2.CALIB_CB_SYMMETRIC_GRID, blobDetector=detector
    )
    if not found:
        return None
    # Back to fish-eye pixels through the same views, then snap to the measured centroids.
    c = centres.reshape(-1, 2)
    f = (_VIEW_PX / 2.0) / np.tan(np.radians(_VIEW_FOV_DEG) / 2.0)
    rays = np.c_[(c - (_VIEW_PX - 1) / 2.0) / f, np.ones(len(c))] @ cam_from_view.T
    approx = nominal.project(rays)
    d = np.linalg.norm(approx[:, None, :] - dots[None, :, :], axis=2)
    nearest = np.argmin(d, axis=1)
    if np.any(d[np.arange(len(c)), nearest] > _MATCH_PX) or len(set(nearest)) != len(c):
        return None
    return dots[nearest]


@dataclass(frozen=True)
class CalibrationResult:
    """A fitted equidistant lens.

    Attributes:
        u0, v0: principal point (px).
        focal_px: f of r = f·θ (px/rad).
        rms_px: reprojection RMS over all points.
        per_view_rms_px: reprojection RMS per view.
        n_points: points used.
    """

    u0: float
    v0: float
    focal_px: float
    rms_px: float
    per_view_rms_px: list[float]
    n_points: int


def fit_equidistant(views: list[tuple[np.ndarray, np.ndarray]], nominal: Lens) -> CalibrationResult:
    """Fits u0, v0, f and each target pose to observed dot centroids.

    Args:
        views: per view, (pixels (N, 2), target points (N, 3) in the target frame, metres).
        nominal: the starting lens (centre and focal length).

    Returns:
        The fit.
    """
    if not views:
        raise ValueError("no calibration views")
    if nominal.model != "equidistant":
        raise ValueError(f"the fit is of the equidistant model (eq. 1), not of {nominal.model}")
    poses0 = []
    for pixels, points in views:
        b = nominal.unproject(pixels)
        ok = b[:, 2] > 0.2  # solvePnP needs pinhole coordinates: θ < ~78°
        normalised = b[ok, :2] / b[ok, 2:3]
        done, rvec, tvec = cv2.solvePnP(
            points[ok].astype(np.float64),
            normalised,
            np.eye(3),
            None,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )
        if not done:
            raise ValueError("a calibration view has no initial pose")
        poses0.append(np.r_[rvec.ravel(), tvec.ravel()])
    x0 = np.r_[nominal.cx, nominal.cy, nominal.focal_px, np.concatenate(poses0)]

    def residuals(x: np.ndarray) -> np.ndarray:
        u0, v0, f = x[:3]
        res = []
        for k, (pixels, points) in enumerate(views):
            rvec, tvec = x[3 + 6 * k : 6 + 6 * k], x[6 + 6 * k : 9 + 6 * k]
            rot = cv2.Rodrigues(rvec)[0]
            lens = replace(nominal, cx=u0, cy=v0, focal_px=f)  # eq. 1 with these intrinsics
            res.append((lens.project(points @ rot.T + tvec) - pixels).ravel())
        return np.concatenate(res)

    sol = least_squares(residuals, x0, method="lm", xtol=1e-12, ftol=1e-12)
    r = sol.fun.reshape(-1, 2)
    sizes = [len(p) for p, _ in views]
    per_view = [
        float(np.sqrt(np.mean(np.sum(v**2, axis=1)))) for v in np.split(r, np.cumsum(sizes)[:-1])
    ]
    return CalibrationResult(
        u0=float(sol.x[0]),
        v0=float(sol.x[1]),
        focal_px=float(sol.x[2]),
        rms_px=float(np.sqrt(np.mean(np.sum(r**2, axis=1)))),
        per_view_rms_px=per_view,
        n_points=int(sum(sizes)),
    )
