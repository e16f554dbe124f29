"""The AGV's drive and on-board sensors, simulated around the MuJoCo model.

Plain NumPy: the drive turns commanded track speeds into actual track speeds (which the simulation
writes into the track geoms' surface velocity); the sensors turn true quantities into readings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agvsim.scenario import MotorConfig, OdometryConfig, RangeSensorConfig


class TrackDrive:
    """Motor model between commanded and actual track speeds (left, right).

    Each track follows its command through a first-order lag with time constant τ, and its
    acceleration is limited to ``max_accel_mps2``; the command is first clipped to the track-speed
    limit. Exact discretisation of the lag over one step ``dt``: v += (1 - e^(-dt/τ)) (v_cmd - v).

    Args:
        config: the motor section of the scenario.
        dt: the drive's step (s): the physics step or a whole fraction of it.
        speed_limit_mps: saturation of the commanded speed.
    """

    def __init__(self, config: MotorConfig, dt: float, speed_limit_mps: float) -> None:
        tau = config.time_constant_s
        self._alpha = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)
        self._max_dv = config.max_accel_mps2 * dt
        self._limit = speed_limit_mps
        self.left_mps = 0.0
        self.right_mps = 0.0

    def reset(self) -> None:
        """Stops both tracks."""
        self.left_mps = self.right_mps = 0.0

    def step(self, left_cmd_mps: float, right_cmd_mps: float) -> tuple[float, float]:
        """Advances one step (plain floats: this runs 500 times per simulated second).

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
        alpha, max_dv, limit = self._alpha, self._max_dv, self._limit
        left_target = min(max(left_cmd_mps, -limit), limit)
        right_target = min(max(right_cmd_mps, -limit), limit)
        # Each step dv = min(max(alpha (target - v), -max_dv), max_dv), the calls spelt out as
        # comparisons (this loop runs 20 times a tick).
        lo_dv = -max_dv
        left, right = self.left_mps, self.right_mps
        means = []
        for _ in range(blocks):
            sum_left = sum_right = 0.0
            for _ in range(n):
                dv = alpha * (left_target - left)
                if lo_dv > dv:
                    dv = lo_dv
                if max_dv < dv:
                    dv = max_dv
                left = left + dv
                dv = alpha * (right_target - right)
                if lo_dv > dv:
                    dv = lo_dv
                if max_dv < dv:
                    dv = max_dv
                right = right + dv
                sum_left += left
                sum_right += right
            means.append((sum_left / n, sum_right / n))
        self.left_mps, self.right_mps = left, right
        return means


@dataclass(frozen=True)
class OdometryReading:
    """One reading of the track encoders (what the on-board computer sees).

    Attributes:
        left_mps: measured left track speed.
        right_mps: measured right track speed.
    """

    left_mps: float
    right_mps: float


class TrackEncoders:
    """Track encoders: they measure the track's own motion, so ground slip is invisible to them.

    reading = (1 + scale_error) · actual track speed + N(0, σ²).

    Args:
        config: the odometry section of the scenario.
        rng: generator for the noise.
    """

    def __init__(self, config: OdometryConfig, rng: np.random.Generator) -> None:
        self._scale_left = 1.0 + config.scale_error_left
        self._scale_right = 1.0 + config.scale_error_right
        self._sigma = config.noise_std_mps
        self._rng = rng
        self._z = np.empty(2)  # the draws of a reading

    def read(self, left_mps: float, right_mps: float) -> OdometryReading:
        """Reads both encoders from the actual track speeds (m/s)."""
        noise_left = noise_right = 0.0
        if self._sigma > 0:
            # normal(0, σ, 2) as the generator makes it: 0 + σ z (the same draws and values).
            z_left, z_right = self._rng.standard_normal(out=self._z).tolist()
            noise_left, noise_right = 0.0 + self._sigma * z_left, 0.0 + self._sigma * z_right
        return OdometryReading(
            self._scale_left * left_mps + noise_left, self._scale_right * right_mps + noise_right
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
        self._max = config.max_range_m
        self._sigma = config.noise_std_m
        self._rng = rng
        self._z = np.empty(0)  # the draws of a reading

    def read(self, raw: np.ndarray) -> np.ndarray:
        """Turns raw rangefinder values ((K,) float64, -1 = no hit) into readings ((K,) float64)."""
        top, sigma = self._max, self._sigma
        # A handful of values: plain floats. The noise is normal(0, σ) as the generator makes
        # it, 0 + σ z (the same draws and values). The clip is np.clip's for floats, NaN kept:
        # min(max(v, 0), top) with a NaN passing through.
        raw_values = raw.tolist()
        noisy = raw_values
        if sigma > 0:
            if self._z.shape != raw.shape:
                self._z = np.empty(raw.shape)
            z = self._rng.standard_normal(out=self._z).tolist()
            noisy = [r + (0.0 + sigma * w) for r, w in zip(raw_values, z, strict=True)]
        out = []
        for r, v in zip(raw_values, noisy, strict=True):
            if r < 0.0 or r >= top:
                out.append(math.inf)
                continue
            if not v > 0.0 and v == v:
                v = 0.0
            if not v < top and v == v:
                v = top
            out.append(v)
        return np.array(out)
