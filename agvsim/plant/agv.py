"""The AGV's drive and on-board sensors, simulated around the MuJoCo model.

NumPy (and one compiled kernel, the range readings of many envs): the drive turns commanded
track speeds into actual track speeds (which the simulation writes into the track geoms' surface
velocity); the sensors turn true quantities into readings.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from agvsim.scenario import MotorConfig, OdometryConfig, RangeSensorConfig


def _clip_float(x: float, lo: float, hi: float) -> float:
    """min(max(x, lo), hi) for floats, NaN passing through (as np.minimum/np.maximum)."""
    if lo > x:
        return lo
    if hi < x:
        return hi
    return x


def _clip_array(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The same clip over arrays (np.clip's Python wrapper costs more than the clipping)."""
    return np.minimum(np.maximum(x, lo), hi)


def lag_blocks(
    v: Any, target: Any, alpha: Any, max_dv: Any, blocks: int, n: int
) -> tuple[Any, list[Any]]:
    """The drive law: ``blocks`` blocks of ``n`` steps of the lag with its acceleration limit.

    Each step dv = clip(alpha (target - v), -max_dv, max_dv), v += dv (the exact discretisation
    of the first-order lag, :class:`TrackDrive`). The one implementation of the law: on floats
    (one track of one run) or on arrays (the tracks of N runs, :class:`agvsim.plant.physics.
    PhysicsBatch`), the same operations in the same order, so the values agree bit for bit.

    Args:
        v: the track speeds now, m/s: a float, or an array.
        target: the clipped commands, as ``v``.
        alpha: the lag's step gain, 1 - e^(-dt/τ) (broadcast against ``v``).
        max_dv: the most a step may change the speed, m/s.
        blocks: how many blocks.
        n: the steps of a block.

    Returns:
        The speeds after the last step, and per block the mean speed over its ``n`` steps (each
        step's speed after it).
    """
    clip: Callable[[Any, Any, Any], Any] = _clip_float if isinstance(v, float) else _clip_array
    lo = -max_dv
    means = []
    for _ in range(blocks):
        total = 0.0
        for _ in range(n):
            v = v + clip(alpha * (target - v), lo, max_dv)
            total = total + v
        means.append(total / n)
    return v, means


class TrackDrive:
    """Motor model between commanded and actual track speeds (left, right).

    Each track follows its command through a first-order lag with time constant τ, and its
    acceleration is limited to ``max_accel_mps2``; the command is first clipped to the track-speed
    limit. Exact discretisation of the lag over one step ``dt``: v += (1 - e^(-dt/τ)) (v_cmd - v)
    (:func:`lag_blocks`, the law's one implementation).

    The speeds live in :attr:`speeds`, a (2,) array that a physics batch may point at its row of
    an (N, 2) array (:class:`agvsim.plant.physics.PhysicsBatch` advances N drives at once).

    Args:
        config: the motor section of the scenario.
        dt: the drive's step (s): the physics step or a whole fraction of it.
        speed_limit_mps: saturation of the commanded speed.
    """

    def __init__(self, config: MotorConfig, dt: float, speed_limit_mps: float) -> None:
        tau = config.time_constant_s
        self.alpha = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)
        self.max_dv = config.max_accel_mps2 * dt
        self.limit = speed_limit_mps
        self.speeds = np.zeros(2)

    @property
    def left_mps(self) -> float:
        """The left track's actual speed, m/s."""
        return float(self.speeds[0])

    @property
    def right_mps(self) -> float:
        """The right track's actual speed, m/s."""
        return float(self.speeds[1])

    def reset(self) -> None:
        """Stops both tracks."""
        self.speeds[:] = 0.0

    def step(self, left_cmd_mps: float, right_cmd_mps: float) -> tuple[float, float]:
        """Advances one step.

        Args:
            left_cmd_mps: commanded left track speed.
            right_cmd_mps: commanded right track speed.

        Returns:
            The actual (left, right) track speeds after the step, m/s.
        """
        self.advance(left_cmd_mps, right_cmd_mps, 1)
        return self.left_mps, self.right_mps

    def advance(self, left_cmd_mps: float, right_cmd_mps: float, n: int) -> tuple[float, float]:
        """Advances ``n`` steps under one command.

        Returns:
            The mean (left, right) track speeds over the ``n`` steps (each step's speed after
            it), m/s: the constant speeds that move each track as far as the exact lag did.
        """
        return self.advance_in_blocks(left_cmd_mps, right_cmd_mps, 1, n)[0]

    def advance_in_blocks(
        self, left_cmd_mps: float, right_cmd_mps: float, blocks: int, n: int
    ) -> list[tuple[float, float]]:
        """Advances ``blocks`` blocks of ``n`` steps each under one command.

        Returns:
            Per block, the mean (left, right) track speeds over its ``n`` steps (each step's
            speed after it), m/s: what :meth:`advance` returns for each block in turn.
        """
        alpha, max_dv, limit = self.alpha, self.max_dv, self.limit
        left, right = self.speeds.tolist()
        left, means_left = lag_blocks(
            left, _clip_float(float(left_cmd_mps), -limit, limit), alpha, max_dv, blocks, n
        )
        right, means_right = lag_blocks(
            right, _clip_float(float(right_cmd_mps), -limit, limit), alpha, max_dv, blocks, n
        )
        self.speeds[0], self.speeds[1] = left, right
        return list(zip(means_left, means_right, strict=True))


@dataclass(frozen=True)
class OdometryReading:
    """One reading of the track encoders (what the on-board computer sees).

    Attributes:
        left_mps: measured left track speed.
        right_mps: measured right track speed.
    """

    left_mps: float
    right_mps: float


def encoder_reading(scale: Any, speed: Any, sigma: Any, z: Any) -> Any:
    """An encoder reading: (1 + scale_error) · actual track speed + σ z (z standard normal).

    The one formula, on floats (:class:`TrackEncoders`) or arrays (N runs'); the noise is
    normal(0, σ) as the generator makes it, 0 + σ z (the same draws and values).
    """
    return scale * speed + (0.0 + sigma * z)


class TrackEncoders:
    """Track encoders: they measure the track's own motion, so ground slip is invisible to them.

    reading = (1 + scale_error) · actual track speed + N(0, σ²) (:func:`encoder_reading`).

    Args:
        config: the odometry section of the scenario.
        rng: generator for the noise.
    """

    def __init__(self, config: OdometryConfig, rng: np.random.Generator) -> None:
        self.scale = (1.0 + config.scale_error_left, 1.0 + config.scale_error_right)
        self.sigma = config.noise_std_mps
        self._rng = rng
        self._z = np.empty(2)  # the draws of a reading

    def draw(self, out: np.ndarray) -> None:
        """The standard normal draws of one reading into ``out`` ((2,); zeros when σ is 0)."""
        if self.sigma > 0:
            self._rng.standard_normal(out=out)
        else:
            out[:] = 0.0

    def read(self, left_mps: float, right_mps: float) -> OdometryReading:
        """Reads both encoders from the actual track speeds (m/s)."""
        z_left = z_right = 0.0
        if self.sigma > 0:
            z_left, z_right = self._rng.standard_normal(out=self._z).tolist()
        return OdometryReading(
            encoder_reading(self.scale[0], left_mps, self.sigma, z_left),
            encoder_reading(self.scale[1], right_mps, self.sigma, z_right),
        )


class RangeSensors:
    """IR/ultrasound range readings from the MuJoCo rangefinder values.

    A ray with no hit within range reads +inf (REP 117): MuJoCo reports -1 for no hit at all and
    clips a farther hit to the cutoff (the maximum range). Others get white noise and are clipped
    to [0, max range).

    Args:
        config: the range-sensor section of the scenario.
        rng: generator for the noise.
    """

    def __init__(self, config: RangeSensorConfig, rng: np.random.Generator) -> None:
        self.max_m = config.max_range_m
        self.sigma = config.noise_std_m
        self._rng = rng
        self._row = np.zeros(1, np.int64)
        self._numbers = np.array([self.sigma]), np.array([self.max_m])

    def draw(self, out: np.ndarray) -> None:
        """A reading's standard normal draws into ``out`` ((K,), one a sensor; zeros at σ 0)."""
        if self.sigma > 0:
            self._rng.standard_normal(out=out)
        else:
            out[:] = 0.0

    def read(self, raw: np.ndarray) -> np.ndarray:
        """Turns raw rangefinder values ((K,) float64, -1 = no hit) into readings ((K,) float64).

        :func:`read_ranges` of one row (a batch's envs are its rows).
        """
        z = np.empty((1, len(raw)))
        self.draw(z[0])
        out = np.empty((1, len(raw)))
        read_ranges(self._row, raw.reshape(1, -1), z, *self._numbers, out)
        return out[0]


@njit(cache=True)
def read_ranges(
    rows: np.ndarray,
    raw: np.ndarray,
    z: np.ndarray,
    sigma: np.ndarray,
    top: np.ndarray,
    out: np.ndarray,
) -> None:
    """The range readings of M envs (:class:`RangeSensors`), from each env's noise draws.

    Args:
        rows: (M,) int64 the envs.
        raw: (M, K) their rangefinders' values (-1: no hit).
        z: (M, K) their standard normal draws (:meth:`RangeSensors.draw`, each env's own).
        sigma: (N,) each env's noise σ (m).
        top: (N,) each env's maximum range (m).
        out: (M, K) the readings (m; +inf: nothing within range).
    """
    for m in range(len(rows)):
        i = rows[m]
        s, hi = sigma[i], top[i]
        for k in range(raw.shape[1]):
            r = raw[m, k]
            # normal(0, σ) as the generator makes it: 0 + σ z.
            v = r + (0.0 + s * z[m, k]) if s > 0 else r
            if r < 0.0 or r >= hi:
                out[m, k] = math.inf
                continue
            # np.clip's for floats, NaN kept: min(max(v, 0), top) with a NaN passing through.
            if not v > 0.0 and v == v:
                v = 0.0
            if not v < hi and v == v:
                v = hi
            out[m, k] = v
