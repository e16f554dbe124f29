"""The reality gap in the drive and the links (``reality.drive``).

What happens to a track-speed command between the on-board computer and the track, to a track's
motion between the track and the encoder reading, and to a frame's time stamp.

- **serial link**: the command travels as an integer multiple of ``link_speed_step_mps``
  (rounded to the nearest; e.g. a motor controller's 8-bit speed byte);
- **dead band**: the motor controller moves nothing for a command below ``dead_band_mps``
  (breakaway friction; above it the speed follows the command);
- **encoders**: the track's travel is counted in whole counts (``encoder_counts_per_m``); a
  period's reading is the counts gained over the period, over its length;
- **frame clock**: the on-board computer stamps each frame within ± half ``frame_time_jitter_ms``
  of its exposure (uniform; a PC timer's granularity).

Off (the defaults) every method returns what it was given, and nothing is drawn.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from agvsim.scenario import DriveLinkConfig


class DriveLink:
    """Command quantisation, motor dead band, encoder counting and frame-stamp jitter.

    Args:
        config: the ``reality.drive`` section.
        period_s: the control period (the encoders' reading interval).
        rng: generator for the stamp jitter (None when there is none).
    """

    def __init__(
        self, config: DriveLinkConfig, period_s: float, rng: np.random.Generator | None
    ) -> None:
        self.config = config
        self.period = period_s
        self._rng = rng
        self._travel = [0.0, 0.0]  # each track's true travel as read, m
        self._counts = [0, 0]
        # Whether command() and encoders() give back what they are given (the link is off).
        self.passes_commands = config.link_speed_step_mps <= 0.0 and config.dead_band_mps <= 0.0
        self.passes_encoders = config.encoder_counts_per_m is None

    def command(self, left_mps: float, right_mps: float) -> tuple[float, float]:
        """The track speeds the motor controller acts on for an on-board command."""
        step, band = self.config.link_speed_step_mps, self.config.dead_band_mps
        out = []
        for v in (left_mps, right_mps):
            if step > 0.0:
                v = step * math.floor(v / step + 0.5)
            if abs(v) < band:
                v = 0.0
            out.append(v)
        return out[0], out[1]

    def encoders(self, left_mps: float, right_mps: float) -> tuple[float, float]:
        """The encoder readings (m/s) of a period in which the tracks read these speeds."""
        cpm = self.config.encoder_counts_per_m
        if cpm is None:
            return left_mps, right_mps
        out = []
        for i, v in enumerate((left_mps, right_mps)):
            self._travel[i] += v * self.period
            counts = math.floor(self._travel[i] * cpm)
            out.append((counts - self._counts[i]) / cpm / self.period)
            self._counts[i] = counts
        return out[0], out[1]

    def stamped(self, capture: Any) -> Any:
        """A :class:`~agvsim.records.Capture` with its measurement's stamp jittered."""
        if self.config.frame_time_jitter_ms <= 0.0 or self._rng is None:
            return capture
        m = capture.measurement
        return dataclasses.replace(
            capture, measurement=dataclasses.replace(m, t_s=self.stamp(m.t_s))
        )

    def stamp(self, t_s: float) -> float:
        """The time stamp the on-board computer gives a frame exposed at ``t_s``."""
        j = self.config.frame_time_jitter_ms
        if j <= 0.0 or self._rng is None:
            return t_s
        return t_s + (float(self._rng.random()) - 0.5) * j * 1e-3
