"""The incremental PID (eq. 7-9) through the one eq. 8: weights, sums, signs, saturation."""

from __future__ import annotations

import pytest

from agvsim.control.pid import IncrementalGains, IncrementalPid


def test_eq_8_weights():
    g = IncrementalGains.from_pid(kp=0.5, ki=0.1, kd=0.2)
    assert (g.a, g.b, g.c) == pytest.approx((0.8, -0.9, 0.2))


def test_the_velocity_form_sums_to_the_positional_pid():
    # Δu(k) = A e(k) + B e(k-1) + C e(k-2) summed over k is Kp e(k) + Ki Σe + Kd (e(k) - e(k-1)).
    kp, ki, kd = 0.5, 0.1, 0.2
    pid = IncrementalPid(IncrementalGains.from_pid(kp, ki, kd), k1=0.0, k2=1.0)
    errors = [0.3, 0.1, -0.2, 0.05, 0.0]
    total, prev = 0.0, 0.0
    for e in errors:
        u = pid.step(0.0, -e, 99.0)  # e(k) = -(K2 r): r = -e gives e
        total += e
        expected_u = kp * e + ki * total + kd * (e - prev)
        prev = e
        assert u == pytest.approx(expected_u, abs=1e-12)


def test_saturation_keeps_u_within_the_room_and_skips_the_integral():
    pid = IncrementalPid(IncrementalGains.from_pid(0.5, 0.1, 0.0), k1=0.0, k2=10.0)
    for _ in range(50):
        assert abs(pid.step(0.0, -1.0, 0.4)) <= 0.4
    assert pid.saturated
    u_saturated = pid.u
    # The error goes away: the controller leaves saturation at once (no wound-up integral).
    pid.step(0.0, 0.0, 0.4)
    assert abs(pid.u) < abs(u_saturated)
    assert not pid.saturated


def test_pid_steers_back_towards_the_path():
    # Signs (docs/architecture.md#frames): r > 0 left of the path, θ > 0 pointing left of it.
    pid = IncrementalPid(IncrementalGains.from_pid(0.5, 0.0, 0.0), k1=6.0, k2=10.0)
    assert pid.step(heading_err_rad=0.0, cross_track_m=0.01, room=0.4) < 0  # left: turn right
    pid.reset()
    assert pid.step(heading_err_rad=-0.02, cross_track_m=0.0, room=0.4) > 0  # pointing right
