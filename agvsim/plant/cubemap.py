"""The fish-eye camera's cube faces: which pinhole faces cover the lens, and how large.

MuJoCo renders only pinhole cameras (mujoco#1859), so the 185° lens is made of up to five
pinhole faces around the lens centre (the zenith face and four side faces), each cropped
(asymmetric frustum) to the part of it that the lens sees. :func:`layout_for` chooses them for a
lens, a face density and the largest off-axis angle rendered, and lays them out in one atlas;
:class:`agvsim.plant.camera.FisheyeRenderer` draws and remaps them.

Frames: the camera frame is OpenCV's (docs/architecture.md#frames): x along u, y along v, z up out
of the lens.
A face is drawn with an OpenGL camera (x right, y up, looking along -z).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from agvsim.perception.lens import Lens

# Faces: (name, axis the face looks along, "up" of the face image), in the camera frame.
_FACES = (
    ("zenith", (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),
    ("side_px", (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    ("side_nx", (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    ("side_py", (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    ("side_ny", (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
)
NEAR_M = 0.01
FAR_M = 200.0
# Extra face pixels around what the lens needs, for bilinear interpolation at the crop border.
_MARGIN_PX = 2.0


@dataclass(frozen=True)
class Face:
    """One pinhole face of the cube.

    Attributes:
        name: face name.
        gl_from_cam: (3, 3) rotation from the camera frame to the face's OpenGL camera frame.
        tx0, tx1, ty0, ty1: the face's window on its image plane at unit distance (tangents).
        width, height: face size in pixels; pixels are square, ``focal`` per unit tangent.
        x0, y0: position of the face's lower-left corner in the atlas (rows count from the bottom,
            as ``glReadPixels`` returns them).
    """

    name: str
    gl_from_cam: np.ndarray
    tx0: float
    tx1: float
    ty0: float
    ty1: float
    width: int
    height: int
    x0: int
    y0: int


@dataclass(frozen=True)
class CubemapLayout:
    """Faces, atlas size and the fish-eye look-up table (built once per lens).

    Attributes:
        faces: the faces that some fish-eye pixel uses.
        focal: face focal length in pixels per unit tangent.
        atlas_width, atlas_height: size of the offscreen atlas.
        map1, map2: ``cv2.remap`` maps (fixed point, from ``cv2.convertMaps``) from fish-eye pixels
            to atlas pixels; pixels outside the image circle map outside the atlas (black).
        map_x, map_y: the same maps in float32, for nearest-neighbour (id mask) remaps.
        inside: (H, W) bool, pixels inside the image circle (or the rendered cone).
        box: (row0, row1, col0, col1) of the image that the maps cover: the whole image, or
            the rendered cone's bounding box (the maps are then that box's size).
        max_theta: the largest off-axis angle rendered (rad), or None (the whole lens).
    """

    faces: tuple[Face, ...]
    focal: float
    atlas_width: int
    atlas_height: int
    map1: np.ndarray
    map2: np.ndarray
    map_x: np.ndarray
    map_y: np.ndarray
    inside: np.ndarray
    box: tuple[int, int, int, int]
    max_theta: float | None = None

    @property
    def full_box(self) -> bool:
        """Whether the maps cover the whole image."""
        r0, r1, c0, c1 = self.box
        h, w = self.inside.shape
        return (r0, r1, c0, c1) == (0, h, 0, w)


# Per face drawn, llvmpipe pays a fixed cost (a pass over the scene's geoms) that, in pixels, is
# about this many (FisheyeRenderer; docs/architecture.md#field-notes: ~12 µs a geom a view).
_FACE_COST_PX = 40_000


def _gl_from_cam(axis: tuple[float, ...], up: tuple[float, ...]) -> np.ndarray:
    z = -np.asarray(axis)  # OpenGL looks along -z
    y = np.asarray(up)
    x = np.cross(y, z)
    return np.stack([x, y, z])


@functools.lru_cache(maxsize=8)
def layout_for(
    lens: Lens, supersample: float = 1.0, max_theta: float | None = None
) -> CubemapLayout:
    """Builds (and caches) the faces and the look-up table for a lens.

    The face focal length is ``supersample * lens.focal_px``: at 1 the faces sample as densely as
    an equidistant lens does radially (dr/dθ = f); at the face centres a pinhole samples at exactly
    its focal length and more densely elsewhere.

    Args:
        lens: the lens.
        supersample: face focal length relative to the lens's.
        max_theta: None for the whole lens; else only the cone θ ≤ ``max_theta`` (rad) is
            rendered, by one wide zenith face or by the cube faces cropped to the cone, whichever
            draws fewer pixels (each face counted with its fixed cost), and the maps cover the
            cone's bounding box only.
    """
    h, w = lens.height, lens.width
    box = (0, h, 0, w)
    if max_theta is not None:
        vv, uu = np.mgrid[0:h, 0:w]
        theta = lens.radius_to_theta(np.hypot(uu - lens.cx, vv - lens.cy))
        rows, cols = np.nonzero(np.nan_to_num(theta, nan=9.0) <= max_theta)
        if rows.size:
            box = (int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1)
    r0, r1, c0, c1 = box
    v, u = np.mgrid[r0:r1, c0:c1].astype(np.float64)
    h, w = r1 - r0, c1 - c0
    bearings = lens.unproject(np.stack([u.ravel(), v.ravel()], axis=1))
    inside = np.isfinite(bearings[:, 0])
    if max_theta is not None:
        off_axis = np.arctan2(np.hypot(bearings[:, 0], bearings[:, 1]), bearings[:, 2])
        inside &= np.nan_to_num(off_axis, nan=9.0) <= max_theta
    b = bearings[inside]
    focal = supersample * lens.focal_px
    margin = _MARGIN_PX / focal

    # Each bearing goes to the face of its dominant axis (zenith wins ties).
    x, y, z = np.abs(b[:, 0]), np.abs(b[:, 1]), b[:, 2]
    choice = np.where(
        (z >= x) & (z >= y),
        0,
        np.where(x >= y, np.where(b[:, 0] > 0, 1, 2), np.where(b[:, 1] > 0, 3, 4)),
    )
    if max_theta is not None and max_theta < math.radians(80.0) and b.size:
        # One wide zenith face for the whole cone, when it draws fewer pixels than the cube.
        one = np.zeros_like(choice)
        if _pixels_drawn(b, one, focal, margin) <= _pixels_drawn(b, choice, focal, margin):
            choice = one
    faces: list[Face] = []
    tangents: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for k, (name, axis, up) in enumerate(_FACES):
        sel = np.flatnonzero(choice == k)
        if sel.size == 0:
            continue
        r = _gl_from_cam(axis, up)
        d = b[sel] @ r.T
        tx, ty = d[:, 0] / -d[:, 2], d[:, 1] / -d[:, 2]
        tx0, ty0 = tx.min() - margin, ty.min() - margin
        width = math.ceil((tx.max() + margin - tx0) * focal)
        height = math.ceil((ty.max() + margin - ty0) * focal)
        faces.append(
            Face(name, r, tx0, tx0 + width / focal, ty0, ty0 + height / focal, width, height, 0, 0)
        )
        tangents.append((sel, tx, ty))

    # Atlas: the zenith face on the left, the side faces in two columns of two to its right.
    placed = [faces[0]]
    col_x = faces[0].width
    side = faces[1:]
    for i in range(0, len(side), 2):
        pair = side[i : i + 2]
        y = 0
        for f in pair:
            placed.append(Face(**{**f.__dict__, "x0": col_x, "y0": y}))
            y += f.height
        col_x += max(f.width for f in pair)
    atlas_w = col_x
    atlas_h = max(max(f.y0 + f.height for f in placed), placed[0].height)
    lens_h, lens_w = lens.height, lens.width

    map_x = np.full(h * w, -10.0, np.float32)
    map_y = np.full(h * w, -10.0, np.float32)
    idx = np.flatnonzero(inside)
    for f, (sel, tx, ty) in zip(placed, tangents, strict=True):
        # Continuous face coordinates (0 at the face edge) to array indices (pixel centres at +0.5).
        map_x[idx[sel]] = f.x0 + (tx - f.tx0) * focal - 0.5
        map_y[idx[sel]] = f.y0 + (ty - f.ty0) * focal - 0.5
    map_x, map_y = map_x.reshape(h, w), map_y.reshape(h, w)
    map1, map2 = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
    inside_full = np.zeros((lens_h, lens_w), bool)
    inside_full[r0:r1, c0:c1] = inside.reshape(h, w)
    return CubemapLayout(
        faces=tuple(placed),
        focal=focal,
        atlas_width=atlas_w,
        atlas_height=atlas_h,
        map1=map1,
        map2=map2,
        map_x=map_x,
        map_y=map_y,
        inside=inside_full,
        box=box,
        max_theta=max_theta,
    )


def _pixels_drawn(b: np.ndarray, choice: np.ndarray, focal: float, margin: float) -> float:
    """Pixels the faces of ``choice`` would draw for bearings ``b``, plus each face's fixed cost."""
    total = 0.0
    for k, (_, axis, up) in enumerate(_FACES):
        sel = choice == k
        if not sel.any():
            continue
        d = b[sel] @ _gl_from_cam(axis, up).T
        tx, ty = d[:, 0] / -d[:, 2], d[:, 1] / -d[:, 2]
        width = (tx.max() - tx.min() + 2 * margin) * focal
        height = (ty.max() - ty.min() + 2 * margin) * focal
        total += width * height + _FACE_COST_PX
    return total
