"""Fish-eye lens models: camera-frame bearings <-> image pixels.

Camera frame (OpenCV): x right (along u), y down (along v), z out of the lens. A bearing at
off-axis angle θ = atan2(√(x²+y²), z) (atan2, so the 185° lens sees past 90°) and azimuth
φ = atan2(y, x) lands at u = cx + r(θ)·cos φ, v = cy + r(θ)·sin φ. Pure NumPy, never MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

LENS_MODELS = ("equidistant", "equisolid", "stereographic", "orthographic", "kannala_brandt")

# Relative slack at the FOV edge, so a bearing exactly at fov/2 survives float round-off.
_EDGE_TOL = 1e-12
_NEWTON_TOL = 1e-12
_NEWTON_MAX_ITER = 100  # bisection alone reaches 1e-12 rad in ~41 halvings

FloatArray = NDArray[np.float64]
# Kannala-Brandt coefficients (k1, k2, k3, k4).
KbCoeffs = tuple[float, float, float, float]


# The five models' radial maps at unit focal length, ρ(θ) = r/f, its slope and its inverse, one
# table for the lens here (NumPy, over arrays) and the compiled kernels
# (:mod:`agvsim.perception.backend` compiles these functions with numba, over floats): the same
# IEEE operations in the same order either way (NumPy's float64 sin, tan, arcsin and arctan are
# libm's, as numba's are). ``lens`` holds the model's place in LENS_MODELS at _KIND and
# Kannala-Brandt's k1..k4 from _K on: the kernels' lens array (backend.lens_array), or
# ``Lens._coeffs``; θ and ρ are floats or float64 arrays.
_KIND, _K = 0, 8


def unit_radius(lens: Any, t: Any) -> Any:
    """ρ(θ) = r(θ)/f for θ in [0, fov/2]."""
    kind = lens[_KIND]
    if kind == 0.0:
        return t  # eq. 1: r = f·θ
    if kind == 1.0:
        return 2.0 * np.sin(t / 2.0)
    if kind == 2.0:
        return 2.0 * np.tan(t / 2.0)
    if kind == 3.0:
        return np.sin(t)
    k1, k2, k3, k4 = lens[_K], lens[_K + 1], lens[_K + 2], lens[_K + 3]
    t2 = t * t
    return t * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))


def unit_slope(lens: Any, t: Any) -> Any:
    """dρ/dθ for θ in [0, fov/2]."""
    kind = lens[_KIND]
    if kind == 0.0:
        return 1.0
    if kind == 1.0:
        return np.cos(t / 2.0)
    if kind == 2.0:
        c = np.cos(t / 2.0)
        return 1.0 / (c * c)
    if kind == 3.0:
        return np.cos(t)
    k1, k2, k3, k4 = lens[_K], lens[_K + 1], lens[_K + 2], lens[_K + 3]
    t2 = t * t
    return 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))


def unit_theta(lens: Any, rho: Any) -> Any:
    """θ(ρ) of the closed-form models, for ρ in [0, ρ(fov/2)] (Kannala-Brandt's is Newton's)."""
    kind = lens[_KIND]
    if kind == 0.0:
        return rho
    if kind == 1.0:
        return 2.0 * np.arcsin(np.minimum(rho / 2.0, 1.0))
    if kind == 2.0:
        return 2.0 * np.arctan(rho / 2.0)
    return np.arcsin(np.minimum(rho, 1.0))


def _as_points(a: ArrayLike, dim: int, name: str) -> tuple[FloatArray, bool]:
    """Returns `a` as an (N, dim) float64 array and whether it was a single (dim,) point."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim not in (1, 2) or arr.shape[-1] != dim:
        raise ValueError(f"{name} must have shape ({dim},) or (N, {dim}), got {arr.shape}")
    return np.atleast_2d(arr), arr.ndim == 1


@dataclass(frozen=True)
class Lens:
    """A radial fish-eye lens; use `make_lens` to build one.

    Its model's radial map r(θ) = f·ρ(θ) (:func:`unit_radius`):

    - ``equidistant`` (f-θ): r = f·θ;
    - ``equisolid`` (equisolid-angle): r = 2f·sin(θ/2);
    - ``stereographic``: r = 2f·tan(θ/2); r is infinite at θ = 180°, hence fov < 360°;
    - ``orthographic``: r = f·sin θ; it folds back past 90°, so fov ≤ 180°;
    - ``kannala_brandt`` (polynomial): r = f·(θ + k1θ³ + k2θ⁵ + k3θ⁷ + k4θ⁹), which must be
      strictly increasing on [0, fov/2].

    Attributes:
        width: Image width in pixels.
        height: Image height in pixels.
        cx: Principal point u coordinate in pixels.
        cy: Principal point v coordinate in pixels.
        focal_px: Focal length f in pixels per radian (the scale of r(θ)).
        fov_deg: Full field of view in degrees; bearings beyond fov/2 off-axis are not imaged.
        model: One of `LENS_MODELS`.
        k: Kannala-Brandt's coefficients (k1, k2, k3, k4); zeros for the other models.
    """

    width: int
    height: int
    cx: float
    cy: float
    focal_px: float
    fov_deg: float
    model: str = "equidistant"
    k: KbCoeffs = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.model not in LENS_MODELS:
            raise ValueError(f"unknown lens model {self.model!r}; expected one of {LENS_MODELS}")
        if self.model != "kannala_brandt" and any(c != 0 for c in self.k):
            raise ValueError(
                f"kb_coeffs only apply to the kannala_brandt model, not {self.model!r}"
            )
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v <= 0:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        for name in ("cx", "cy", "focal_px", "fov_deg"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v!r}")
            object.__setattr__(self, name, v)  # plain floats keep to_dict JSON-clean
        if self.focal_px <= 0:
            raise ValueError(f"focal_px must be positive, got {self.focal_px}")
        # Where r(θ) stops being increasing or finite.
        max_fov_deg = 180.0 if self.model == "orthographic" else 360.0
        if not 0 < self.fov_deg <= max_fov_deg:
            raise ValueError(
                f"fov_deg must be in (0, {max_fov_deg:g}] for the {self.model} model, "
                f"got {self.fov_deg}"
            )
        if self.model == "stereographic" and self.fov_deg >= 360:
            raise ValueError("fov_deg must be < 360 for the stereographic model (r(180°) = ∞)")
        k = tuple(float(c) for c in self.k)
        if len(k) != 4 or not all(map(math.isfinite, k)):
            raise ValueError(f"k must be 4 finite coefficients (k1..k4), got {self.k!r}")
        object.__setattr__(self, "k", k)
        if self.model == "kannala_brandt":
            self._check_increasing()

    def _check_increasing(self) -> None:
        # Newton needs dr/dθ > 0 on the whole FOV. The slope is a quartic in s = θ²: test it on a
        # dense grid plus at the real parts of its roots (where a dip below zero would be).
        t_max = self.half_fov_rad
        k1, k2, k3, k4 = self.k
        # A leading coefficient near the smallest double overflows np.roots' companion matrix:
        # no warning for it (its LinAlgError is the caller's refusal of the coefficients).
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            s = np.roots([9 * k4, 7 * k3, 5 * k2, 3 * k1, 1.0]).real
        s = s[(s >= 0) & (s <= t_max**2)]
        t = np.concatenate([np.linspace(0.0, t_max, 1025), np.sqrt(s)])
        if np.any(unit_slope(self._coeffs, t) <= 0):
            raise ValueError(
                f"Kannala-Brandt r(θ) with k={self.k} is not strictly increasing up to "
                f"θ = {self.fov_deg / 2:g}°"
            )

    # Worked out once per lens (it is frozen): the per-frame code reads them for every point.
    @cached_property
    def _coeffs(self) -> tuple[float, ...]:
        """The formulas' ``lens``: the model's place and k1..k4 where the kernel array has them."""
        return (float(LENS_MODELS.index(self.model)), *[math.nan] * (_K - 1), *self.k)

    @cached_property
    def half_fov_rad(self) -> float:
        """Largest imaged off-axis angle θ, in radians (fov/2)."""
        return math.radians(self.fov_deg) / 2

    @cached_property
    def max_radius_px(self) -> float:
        """Radius in pixels of the image circle, r(fov/2)."""
        return float(self.focal_px * unit_radius(self._coeffs, np.array(self.half_fov_rad)))

    @cached_property
    def _theta_edge(self) -> float:
        return self.half_fov_rad * (1 + _EDGE_TOL)

    @cached_property
    def _radius_edge(self) -> float:
        return self.max_radius_px * (1 + _EDGE_TOL)

    def _unit_theta(self, rho: FloatArray) -> FloatArray:
        if self.model != "kannala_brandt":
            return unit_theta(self._coeffs, rho)
        # Newton, safeguarded by a bisection bracket on [0, fov/2] where ρ(θ) is monotone, so a
        # step that leaves the bracket falls back to the midpoint and convergence is guaranteed.
        lo = np.zeros_like(rho)
        hi = np.full_like(rho, self.half_fov_rad)
        t = np.clip(rho, lo, hi)  # equidistant first guess
        for _ in range(_NEWTON_MAX_ITER):
            err = unit_radius(self._coeffs, t) - rho
            lo, hi = np.where(err < 0, t, lo), np.where(err > 0, t, hi)
            t_new = t - err / unit_slope(self._coeffs, t)
            t_new = np.where((t_new >= lo) & (t_new <= hi), t_new, 0.5 * (lo + hi))
            done = np.all(np.abs(t_new - t) <= _NEWTON_TOL)
            t = t_new
            if done:
                break
        return t

    # The radial maps run per frame on a few points: the masking is skipped when every point is
    # in range (the result is the same).
    def theta_to_radius(self, theta: ArrayLike) -> FloatArray:
        """Radial mapping r(θ).

        Args:
            theta: Off-axis angles in radians, any shape, or one float.

        Returns:
            Radii in pixels, same shape as `theta` (a float for a float); NaN where θ lies
            outside [0, fov/2].
        """
        if type(theta) is float:  # one angle (a zone's edge): plain floats, math's sin and tan
            if not 0.0 <= theta <= self._theta_edge:
                return math.nan
            return self.focal_px * float(unit_radius(self._coeffs, theta))
        t = np.asarray(theta, dtype=np.float64)
        ok = (t >= 0) & (t <= self._theta_edge)
        if ok.all():
            return self.focal_px * unit_radius(self._coeffs, t)
        return np.where(ok, self.focal_px * unit_radius(self._coeffs, np.where(ok, t, 0.0)), np.nan)

    def radius_to_theta(self, r: ArrayLike) -> FloatArray:
        """Inverse radial mapping θ(r).

        Args:
            r: Radii in pixels from the principal point, any shape.

        Returns:
            Off-axis angles in radians, same shape as `r`; NaN where r
            lies outside [0, max_radius_px].
        """
        r = np.asarray(r, dtype=np.float64)
        ok = (r >= 0) & (r <= self._radius_edge)
        every = ok.all()
        # Within the edge's slack r is clipped to the image circle.
        rho = np.minimum(r if every else np.where(ok, r, 0.0), self.max_radius_px)
        theta = self._unit_theta(rho / self.focal_px)
        return theta if every else np.where(ok, theta, np.nan)

    def project(self, bearings: ArrayLike) -> FloatArray:
        """Projects camera-frame bearings to pixels.

        Args:
            bearings: (N, 3) or (3,) float directions in the camera frame; need not be unit.

        Returns:
            (N, 2) or (2,) float64 pixels (u, v). Rows for bearings beyond fov/2 off-axis, zero
            bearings and non-finite bearings are NaN.
        """
        b, single = _as_points(bearings, 3, "bearings")
        x, y, z = b.T
        rho = np.hypot(x, y)
        theta = np.arctan2(rho, z)
        some = (rho > 0) | (z != 0)
        if not some.all():
            # A zero vector has no direction: NaN, rather than atan2(0, 0) = 0 (the optical axis).
            theta = np.where(some, theta, np.nan)
        r, phi = self.theta_to_radius(theta), np.arctan2(y, x)
        px = np.empty((len(b), 2))
        px[:, 0] = self.cx + r * np.cos(phi)
        px[:, 1] = self.cy + r * np.sin(phi)
        return px[0] if single else px

    def unproject(self, pixels: ArrayLike) -> FloatArray:
        """Back-projects pixels to unit bearings.

        Args:
            pixels: (N, 2) or (2,) float pixel coordinates (u, v).

        Returns:
            (N, 3) or (3,) float64 unit bearings in the camera frame. Rows for pixels farther than
            max_radius_px from the principal point (outside the image circle) are NaN.
        """
        p, single = _as_points(pixels, 2, "pixels")
        du, dv = p[:, 0] - self.cx, p[:, 1] - self.cy
        theta = self.radius_to_theta(np.hypot(du, dv))
        phi = np.arctan2(dv, du)
        s = np.sin(theta)
        b = np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=-1)
        return b[0] if single else b

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description of the lens (as written to frame.json)."""
        return {
            "model": self.model,
            "focal_px": self.focal_px,
            "center_px": [self.cx, self.cy],
            "fov_deg": self.fov_deg,
            "width": self.width,
            "height": self.height,
            **({"kb_coeffs": list(self.k)} if self.model == "kannala_brandt" else {}),
        }


def make_lens(
    model: str = "equidistant",
    *,
    width: int = 720,
    height: int = 576,
    focal_px: float | None = None,
    center_px: tuple[float, float] | None = None,
    fov_deg: float = 185.0,
    kb_coeffs: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
) -> Lens:
    """Builds a lens model.

    Args:
        model: One of `LENS_MODELS`.
        width: Image width in pixels.
        height: Image height in pixels.
        focal_px: Focal length in pixels; None picks the one whose FOV circle exactly spans the
            image height, r(fov/2) = height/2.
        center_px: Principal point (cx, cy); None means (width/2, height/2).
        fov_deg: Full field of view in degrees (at most 180 for "orthographic").
        kb_coeffs: (k1, k2, k3, k4), only for "kannala_brandt".

    Returns:
        The lens (frozen).

    Raises:
        ValueError: On an unknown model name or invalid parameters.
    """
    if center_px is None:
        center_px = (width / 2, height / 2)
    if len(center_px) != 2:
        raise ValueError(f"center_px must be (cx, cy), got {center_px!r}")
    # Build at unit focal first when none is given: r(fov/2) then scales linearly with f.
    focal = 1.0 if focal_px is None else focal_px
    lens = Lens(width, height, *center_px, focal, fov_deg, model, kb_coeffs)
    if focal_px is None:
        lens = replace(lens, focal_px=(height / 2) / lens.max_radius_px)
    return lens
