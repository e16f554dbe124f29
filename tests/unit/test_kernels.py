"""The compiled kernels' plain-float helpers against the Python they stand for, bit for bit."""

from __future__ import annotations

import math

import numpy as np

from agvsim.control.path import wrap_angle
from agvsim.perception.backend import hypot
from agvsim.perception.onboard_core import wrap


def test_hypot_is_pythons_math_hypot_to_the_bit():
    rng = np.random.default_rng(0)
    pairs = rng.normal(0.0, 100.0, (20000, 2))
    pairs[:2000] *= 1e-6
    pairs[2000:3000, 1] = 0.0
    edge = [(0.0, 0.0), (-0.0, 2.0), (3.0, 4.0), (1e-310, 1e-310), (1e300, 1e300)]
    for x, y in pairs.tolist() + edge:
        assert hypot(x, y) == math.hypot(x, y), (x, y)
    assert math.isnan(hypot(math.nan, 1.0)) and hypot(math.inf, math.nan) == math.inf
    # libm's differs now and then: the reason the back end carries CPython's own.
    assert any(float(np.hypot(x, y)) != math.hypot(x, y) for x, y in pairs.tolist())


def test_wrap_is_wrap_angle_to_the_bit():
    rng = np.random.default_rng(1)
    for a in [*rng.normal(0.0, 20.0, 20000).tolist(), math.pi, -math.pi, 0.0, -0.0, 7 * math.pi]:
        assert wrap(a) == wrap_angle(a), a
