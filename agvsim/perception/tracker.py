"""Colour-histogram particle filter for one beacon (Pérez et al. 2002; the paper's §4, Fig. 9).

State in image coordinates with a constant-velocity model: (u, v, du, dv) in pixels and pixels per
frame. The likelihood of a particle compares the HSV histogram of a disc around it (Epanechnikov
kernel) with the reference histogram taken at initialisation, through the Bhattacharyya distance:
w = exp(−λ d²), d² = 1 − Σ √(h·q). Resampling is systematic and draws from the filter's own
``numpy.random.Generator`` (filterpy's resamplers use the global RNG and break on weights that
sum to slightly under one). Steps 1–4 of the paper's algorithm are marked below.
"""

from __future__ import annotations

import functools

import numpy as np

HS_BINS = 8
V_BINS = 8
N_BINS = HS_BINS * HS_BINS + V_BINS
# Pixels below this saturation or value have an unreliable hue: they go to the value bins.
_SAT_FLOOR = 50
_VAL_FLOOR = 40
# Below this best likelihood the filter has lost its target (collapsed).
_MIN_LIKELIHOOD = 1e-3


def hsv_bins(hsv: np.ndarray) -> np.ndarray:
    """Histogram bin of every pixel of an OpenCV HSV image: (H, W) int32 in [0, N_BINS)."""
    h = hsv[..., 0].astype(np.int32)
    s = hsv[..., 1].astype(np.int32)
    v = hsv[..., 2].astype(np.int32)
    colourful = (s >= _SAT_FLOOR) & (v >= _VAL_FLOOR)
    hs = (h * HS_BINS // 180) * HS_BINS + (s * HS_BINS // 256)
    return np.where(colourful, hs, HS_BINS * HS_BINS + v * V_BINS // 256)


@functools.lru_cache(maxsize=256)
def _kernel(radius_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixel offsets inside a disc of the radius and their Epanechnikov weights (summing to 1)."""
    r = max(radius_px, 1.5)
    n = int(np.ceil(r))
    dy, dx = np.mgrid[-n : n + 1, -n : n + 1]
    d2 = (dx * dx + dy * dy) / (r * r)
    inside = d2 < 1.0
    offsets = np.stack([dx[inside], dy[inside]], axis=1)
    weights = 1.0 - d2[inside]  # Epanechnikov
    return offsets, weights / weights.sum()


@functools.lru_cache(maxsize=256)
def _tiled_weights(radius_px: float, n: int) -> np.ndarray:
    """The kernel's weights repeated for ``n`` particles: (n · K,) float64, read-only."""
    out = np.tile(_kernel(radius_px)[1], n)
    out.flags.writeable = False
    return out


class ColourParticleFilter:
    """Particle filter tracking one colour blob in image coordinates.

    Args:
        n_particles: number of particles (default about 200 in the scenario).
        rng: the filter's generator.
        position_noise_px: standard deviation of the position diffusion per frame.
        velocity_noise_px: standard deviation of the velocity diffusion per frame.
        likelihood_lambda: λ in w = exp(−λ d²).
    """

    def __init__(
        self,
        n_particles: int,
        rng: np.random.Generator,
        *,
        position_noise_px: float = 1.5,
        velocity_noise_px: float = 0.5,
        likelihood_lambda: float = 20.0,
    ) -> None:
        self.n = n_particles
        self.rng = rng
        self.position_noise_px = position_noise_px
        self.velocity_noise_px = velocity_noise_px
        self.lam = likelihood_lambda
        self.particles = np.zeros((n_particles, 4))
        self.reference: np.ndarray = np.zeros(N_BINS)
        self.radius_px = 3.0

    # --- histograms ---------------------------------------------------------------------------

    def _kernel_bins(
        self, bins: np.ndarray, origin: tuple[int, int], uv: np.ndarray, offsets: np.ndarray
    ) -> np.ndarray:
        """(N, K) bins of ``bins`` (an ROI at ``origin``) under the kernel of each position."""
        h, w = bins.shape
        col = np.rint(uv[:, 0]).astype(np.intp) - origin[0]
        row = np.rint(uv[:, 1]).astype(np.intp) - origin[1]
        reach = int(np.abs(offsets).max())
        if (
            col.min() - reach < 0
            or col.max() + reach >= w
            or row.min() - reach < 0
            or row.max() + reach >= h
        ):
            # At the image's border the ROI is cut: the kernel's pixels clipped to it.
            cols = np.clip(col[:, None] + offsets[None, :, 0], 0, w - 1)
            rows = np.clip(row[:, None] + offsets[None, :, 1], 0, h - 1)
            return bins[rows, cols]
        flat = offsets[:, 1] * w + offsets[:, 0]
        return bins.ravel()[(row * w + col)[:, None] + flat[None, :]]

    def _rho(self, hsv: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """Bhattacharyya coefficient Σ √(h·q) of each particle's histogram with the reference.

        One pass over the particles' ROI, no loop over particles: each particle's kernel pixels
        are gathered at once ((N, K) bins), and only the reference's non-empty bins are counted
        (the others add nothing to Σ √(h·q)); each counted bin sums the same weights in the same
        order as the reference's histogram (:meth:`initialise`).

        Args:
            hsv: the frame's HSV image.
            uv: (N, 2) particle positions.

        Returns:
            (N,) float64.
        """
        radius = round(self.radius_px, 1)
        offsets, _ = _kernel(radius)
        n = len(uv)
        nonzero = np.flatnonzero(self.reference > 0.0)
        k = len(nonzero)
        if k == 0 or n == 0:
            return np.zeros(n)
        bins, origin = self._roi(hsv, uv)
        lut = np.full(N_BINS, k, np.intp)
        lut[nonzero] = np.arange(k)
        # The ROI's bins, the reference's empty ones pooled as k.
        b = self._kernel_bins(lut[bins], origin, uv, offsets)
        idx = (np.arange(n)[:, None] * (k + 1) + b).ravel()
        hist = np.bincount(idx, weights=_tiled_weights(radius, n), minlength=n * (k + 1))
        hist = hist.reshape(n, k + 1)[:, :k]
        return np.sqrt(hist * self.reference[nonzero]).sum(axis=1)

    def _roi(self, hsv: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, tuple[int, int]]:
        pad = int(np.ceil(self.radius_px)) + 2
        x0 = max(int(np.floor(uv[:, 0].min())) - pad, 0)
        y0 = max(int(np.floor(uv[:, 1].min())) - pad, 0)
        x1 = min(int(np.ceil(uv[:, 0].max())) + pad + 1, hsv.shape[1])
        y1 = min(int(np.ceil(uv[:, 1].max())) + pad + 1, hsv.shape[0])
        if x1 <= x0 or y1 <= y0:
            return np.zeros((1, 1), np.int32), (0, 0)
        return hsv_bins(hsv[y0:y1, x0:x1]), (x0, y0)

    # --- the algorithm ----------------------------------------------------------------------------

    def initialise(self, hsv: np.ndarray, uv: np.ndarray, radius_px: float) -> None:
        """Step 1: particles around ``uv`` and the reference histogram taken there."""
        self.radius_px = float(radius_px)
        spread = max(0.3 * radius_px, 0.5)
        self.particles[:, :2] = uv + self.rng.normal(0.0, spread, (self.n, 2))
        self.particles[:, 2:] = 0.0
        centre = np.asarray(uv, dtype=np.float64).reshape(1, 2)
        offsets, weights = _kernel(round(self.radius_px, 1))
        b = self._kernel_bins(*self._roi(hsv, centre), centre, offsets)[0]
        self.reference = np.bincount(b, weights=weights, minlength=N_BINS)

    def step(self, hsv: np.ndarray, radius_px: float) -> np.ndarray | None:
        """Steps 2–4 on a new frame: propagate, weigh, output, resample.

        Returns:
            (2,) the posterior mean position; None when the filter has collapsed (every weight
            near zero or not finite: it has lost the target).
        """
        self.radius_px = float(radius_px)
        p = self.particles
        # 2a) propagation: constant velocity plus diffusion
        p[:, :2] += p[:, 2:] + self.rng.normal(0.0, self.position_noise_px, (self.n, 2))
        p[:, 2:] += self.rng.normal(0.0, self.velocity_noise_px, (self.n, 2))
        # 2b) weights from the Bhattacharyya distance of the colour histograms (once per
        # particle set, on the particles' ROI)
        rho = self._rho(hsv, p[:, :2])
        likelihood = np.exp(-self.lam * (1.0 - rho))
        best = float(np.max(likelihood)) if likelihood.size else 0.0
        total = float(likelihood.sum())
        if not np.isfinite(total) or total <= 0.0 or best < _MIN_LIKELIHOOD:
            return None
        # 2c) normalisation; 3) output: the posterior mean
        w = likelihood / total
        uv = w @ p[:, :2]
        # 4) systematic resampling with the filter's generator
        self.particles = p[systematic_resample(w, self.rng)]
        return uv


def systematic_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling: the indices of the particles that survive, as many as weights.

    One uniform draw u from ``rng`` places N evenly spaced positions (u + k) / N, k = 0..N-1, on
    the weights' cumulative sum; particle i is kept once for each position in its interval. It
    is unbiased (particle i is kept N w_i times on average) and its count never differs from
    N w_i by one or more.

    Args:
        weights: (N,) normalised weights (sum 1).
        rng: the generator of the one draw.

    Returns:
        (N,) int indices into the particles, in increasing order.
    """
    n = len(weights)
    cdf = np.cumsum(weights)
    cdf[-1] = 1.0  # rounding must not let a position fall past the last particle
    positions = (rng.random() + np.arange(n)) / n
    return np.searchsorted(cdf, positions)
