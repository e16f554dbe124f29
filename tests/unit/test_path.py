"""The path's errors and turn ahead against its geometry."""

from __future__ import annotations

import numpy as np
import pytest

from agvsim.control.path import Polyline, turn_ahead_at

PATHS = {
    "straight": [[0.0, 0.0], [23.0, 0.0]],  # the paper corridor's
    "l_turn": [[0.5, -2.5], [8.0, -2.5], [8.0, 3.0]],  # l_turn.yaml's
    "zigzag": [[0.0, 0.0], [3.0, 1.0], [4.0, -2.0], [7.5, -2.0], [6.0, 2.0]],
}


@pytest.mark.parametrize("name", list(PATHS))
def test_turn_ahead_is_the_change_of_direction_over_the_next_metre(name):
    path = Polyline(PATHS[name])
    for s in np.linspace(-1.0, path.length_m + 1.0, 301).tolist():
        ahead = path.direction_at(s + 1.0) - path.direction_at(s)
        expected = float(np.angle(np.exp(1j * ahead)))  # wrapped another way
        turn = turn_ahead_at(path.table, path.length_m, s, 1.0)
        assert turn == pytest.approx(expected, abs=1e-12)
        assert -np.pi < turn <= np.pi


def test_errors_of_the_l_turn_against_its_geometry():
    path = Polyline(PATHS["l_turn"])
    s, r, theta = path.errors_many(np.array([[4.0, -2.3, 0.1], [8.2, 1.0, 1.5], [9.0, -3.0, 0.0]]))
    assert s[0] == pytest.approx(3.5) and r[0] == pytest.approx(0.2)
    assert theta[0] == pytest.approx(0.1)
    assert s[1] == pytest.approx(7.5 + 3.5) and r[1] == pytest.approx(-0.2)
    assert theta[1] == pytest.approx(1.5 - np.pi / 2)
    # Past the corner's outside: the distance to the vertex, on the right.
    assert s[2] == pytest.approx(7.5) and r[2] == pytest.approx(-np.hypot(1.0, 0.5))
    assert turn_ahead_at(path.table, path.length_m, 7.0, 1.0) == pytest.approx(np.pi / 2)
    assert turn_ahead_at(path.table, path.length_m, 9.0, 1.0) == 0.0
    # One pose alone: the same numbers as its row.
    e = path.errors(4.0, -2.3, 0.1)
    assert (e.s_m, e.cross_track_m, e.heading_err_rad) == (s[0], r[0], theta[0])
