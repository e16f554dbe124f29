"""The navigator on its own: poses in, track speeds out (simple-pid style)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agvsim.control.navigator import Navigator, NavigatorSettings, OperatorAction
from agvsim.control.path import Polyline
from agvsim.control.pid import IncrementalGains

V = 0.6
STRAIGHT = Polyline([[0.0, 0.0], [10.0, 0.0]])
L_PATH = Polyline([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]])
CLEAR = np.array([math.inf, math.inf, math.inf])


def _navigator(path: Polyline = STRAIGHT, operator=None, **settings) -> Navigator:
    s = NavigatorSettings(
        base_speed_mps=V,
        k1=6.0,
        k2=10.0,
        gains=IncrementalGains.from_pid(0.5, 0.002, 0.0),
        track_speed_limit_mps=1.0,
        **settings,
    )
    return Navigator(path, s, operator)


def test_on_the_path_and_aligned_both_tracks_run_at_the_base_speed():
    nav = _navigator()
    assert nav.command(0.0, np.array([1.0, 0.0, 0.0]), CLEAR) == (V, V)
    assert nav.status == "following"


@pytest.mark.parametrize(("y", "yaw"), [(0.1, 0.0), (0.0, 0.1)])
def test_left_of_the_path_or_pointing_left_it_steers_right(y, yaw):
    left, right = _navigator().command(0.0, np.array([1.0, y, yaw]), CLEAR)
    assert left > V > right
    assert left + right == pytest.approx(2 * V)


def test_it_slows_before_a_corner_turns_on_the_spot_and_follows_the_next_leg():
    nav = _navigator(L_PATH)
    far = nav.command(0.0, np.array([1.0, 0.0, 0.0]), CLEAR)
    near = nav.command(0.04, np.array([4.9, 0.0, 0.0]), CLEAR)
    assert sum(near) < sum(far)  # planned deceleration: sqrt(2 a d) at 0.1 m is under 0.6
    assert nav.command(0.08, np.array([5.0, 0.0, 0.0]), CLEAR) == (0.0, 0.0)
    assert nav.status == "turning"
    left, right = nav.command(0.12, np.array([5.0, 0.0, 0.0]), CLEAR)
    assert left == -right and right > 0  # a left spot turn onto +y
    left, right = nav.command(0.16, np.array([5.0, 0.0, math.pi / 2]), CLEAR)
    assert nav.status == "following" and nav.segment == 1
    assert left == pytest.approx(right)


def test_it_stops_at_the_goal_and_stays_stopped():
    nav = _navigator()
    assert nav.command(0.0, np.array([10.0, 0.0, 0.0]), CLEAR) == (0.0, 0.0)
    assert nav.goal_reached and nav.status == "goal"
    assert nav.command(0.04, np.array([5.0, 0.0, 0.0]), CLEAR) == (0.0, 0.0)


def test_the_operator_stops_resumes_and_sets_the_speed():
    ops = [
        OperatorAction(1.0, "stop"),
        OperatorAction(2.0, "resume"),
        OperatorAction(3.0, "set_speed", 0.4),
    ]
    nav = _navigator(operator=ops)
    pose = np.array([1.0, 0.0, 0.0])
    assert nav.command(0.5, pose, CLEAR) == (V, V)
    assert nav.command(1.0, pose, CLEAR) == (0.0, 0.0) and nav.status == "operator_stop"
    assert nav.command(2.0, pose, CLEAR) == (V, V)
    assert nav.command(3.0, pose, CLEAR) == (0.4, 0.4)


def test_the_protective_stop_holds_until_the_way_is_clear_long_enough():
    nav = _navigator(stop_distance_m=0.5, resume_clearance_m=0.15, resume_s=0.5)
    pose = np.array([1.0, 0.0, 0.0])
    blocked = np.array([0.4, math.inf, math.inf])
    assert nav.command(0.0, pose, blocked) == (0.0, 0.0) and nav.status == "protective_stop"
    # Clear, but within the hysteresis: still stopped.
    assert nav.command(0.1, pose, np.array([0.6, 1.0, 1.0])) == (0.0, 0.0)
    assert nav.command(0.2, pose, CLEAR) == (0.0, 0.0)  # clear since 0.2 s
    assert nav.command(0.6, pose, CLEAR) == (0.0, 0.0)  # 0.4 s < 0.5 s
    assert nav.command(0.7, pose, CLEAR) == (V, V)  # clear for 0.5 s: resumes


@pytest.mark.parametrize(
    ("pose", "localised", "status"),
    [(None, True, "waiting_for_fix"), (np.array([1.0, 0.0, 0.0]), False, "localisation_lost")],
)
def test_without_a_usable_estimate_it_stands_still(pose, localised, status):
    nav = _navigator()
    assert nav.command(0.0, pose, CLEAR, localised=localised) == (0.0, 0.0)
    assert nav.status == status


def test_the_turn_rate_bound_caps_the_track_speed_difference():
    nav = _navigator(max_turn_rate_rps=math.radians(10.0), gauge_m=1.9)
    left, right = nav.command(0.0, np.array([1.0, 0.3, 0.0]), CLEAR)
    assert left - right == pytest.approx(math.radians(10.0) * 1.9)


def test_a_large_error_keeps_both_tracks_within_the_speed_limit():
    nav = _navigator()
    for k in range(50):
        left, right = nav.command(0.04 * k, np.array([1.0, 1.0, 0.0]), CLEAR)
        assert -1.0 <= left <= 1.0 and -1.0 <= right <= 1.0
    assert nav.pid.saturated and (left, right) == pytest.approx((1.0, 0.2))
