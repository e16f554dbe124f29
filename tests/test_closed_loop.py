"""The closed loop on the real physics: the paper's experiment, corners, stops, loop analysis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agvsim.cli import main
from agvsim.control.analysis import analyse
from agvsim.scenario import incremental_gains, load_scenario
from agvsim.tools.analyze import lateral_model
from agvsim.tools.runner import run_scenario

from .conftest import SCENARIOS

SENSORS = [
    pytest.param("analytic", id="analytic"),
    pytest.param("rendered", id="rendered", marks=pytest.mark.slow),
]


def _run(name: str, sensor: str, *overrides: str):
    scenario = load_scenario(SCENARIOS / f"{name}.yaml", list(overrides))
    return run_scenario(scenario, sensor=sensor)


def _col(result, name: str) -> np.ndarray:
    return result.trajectory.array(name)


# The controller alone (eq. 7-9, signs, saturation) is the unit tier's: tests/unit/test_pid.py.


# --- scenarios ----------------------------------------------------------------------------------


@pytest.mark.parametrize("sensor", SENSORS)
def test_paper_corridor(sensor):
    s = _run("paper_corridor", sensor).summary
    assert s["completed"] and s["end_reason"] == "goal_reached"
    assert s["cross_track_rms_after_5s_m"] <= 0.03
    assert s["cross_track_max_after_5s_m"] <= 0.05
    assert s["localisation_rms_m"] <= 0.02
    assert s["distance_m"] > 20.0


@pytest.mark.parametrize("sensor", SENSORS)
def test_fig13_pair(sensor):
    angle_only = _run("paper_fig13_angle_only", sensor).summary
    both = _run("paper_fig13_angle_position", sensor).summary
    assert abs(angle_only["final_cross_track_m"]) >= 0.15  # at least half of the 0.3 m remains
    assert abs(both["final_cross_track_m"]) <= 0.03


@pytest.mark.parametrize("sensor", SENSORS)
@pytest.mark.parametrize(
    ("name", "side"),
    [pytest.param("l_turn", 1.0, id="l_turn"), pytest.param("right_turn", -1.0, id="right_turn")],
)
def test_corner(sensor, name, side):
    result = _run(name, sensor)
    s = result.summary
    assert s["completed"] and s["end_reason"] == "goal_reached"
    assert s["cross_track_max_m"] <= 0.10
    # Went round the corner and along the second leg (+y for the left turn, -y for the right).
    assert side * _col(result, "y")[-1] > 2.5
    assert "turning" in set(result.trajectory.values("status"))


@pytest.mark.parametrize("sensor", SENSORS)
def test_s_bends_are_driven_through(sensor):
    result = _run("s_bends", sensor)
    s = result.summary
    assert s["completed"] and s["end_reason"] == "goal_reached"
    # Bends under 20° are not spot turns: the AGV keeps moving and follows each segment in turn.
    assert "turning" not in set(result.trajectory.values("status"))
    assert s["cross_track_rms_after_5s_m"] <= 0.06
    assert s["cross_track_max_after_5s_m"] <= 0.15
    assert _col(result, "y")[-1] > 0.8  # on the last leg, which ends 1 m left


@pytest.mark.slow
def test_long_corridor():
    s = _run("long_corridor", "analytic").summary
    assert s["completed"] and s["end_reason"] == "goal_reached"
    assert s["distance_m"] > 55.0
    assert s["cross_track_rms_after_5s_m"] <= 0.02


@pytest.mark.parametrize("sensor", SENSORS)
def test_obstacle_stop(sensor):
    result = _run("obstacle_stop", sensor)
    s = result.summary
    assert s["completed"] and s["end_reason"] == "goal_reached"  # never touched the box
    t, speed, front = _col(result, "t"), _col(result, "speed_mps"), _col(result, "range_front_m")
    box = t < 14.0
    assert np.nanmin(front[box]) >= 0.2  # clearance from the front sensor (the AGV's nose)
    stopped = box & (speed < 0.01) & (t > 2.0)
    assert stopped.sum() > 50  # it waited in front of the box
    assert np.max(speed[t > 16.0]) > 0.4  # and went on once the box was gone
    assert s["protective_stops"] == 1


@pytest.mark.parametrize("sensor", SENSORS)
def test_semi_automatic_stops_and_resumes_on_schedule(sensor):
    result = _run("semi_automatic", sensor)
    t, speed = _col(result, "t"), _col(result, "speed_mps")
    status = result.trajectory.values("status")
    assert all(st == "operator_stop" for st, tt in zip(status, t, strict=True) if 6.0 <= tt < 10.0)
    assert np.all(np.abs(speed[(t > 7.0) & (t < 10.0)]) < 0.01)
    assert np.all(speed[(t > 4.0) & (t < 6.0)] > 0.55)
    assert np.all(speed[(t > 11.5) & (t < 14.0)] > 0.55)
    assert np.all(np.abs(speed[(t > 15.5) & (t < 20.0)] - 0.4) < 0.02)
    assert result.summary["completed"]


@pytest.mark.slow
def test_rendered_closed_loop_is_byte_identical(tmp_path):
    outs = []
    for name in ("a", "b"):
        args = [
            "run",
            str(SCENARIOS / "paper_corridor.yaml"),
            "--set",
            "duration_s=4",
            "--out",
            str(tmp_path / name),
        ]
        assert main(args) == 0
        outs.append((tmp_path / name / "trajectory.csv").read_bytes())
    assert outs[0] == outs[1]


# --- loop analysis ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "k1, k2", [(6.0, 10.0), (3.0, 4.0), (0.0, 10.0), (1.0, 40.0)], ids=lambda v: f"{v:g}"
)
def test_stability_map_agrees_with_closed_loop_runs(k1, k2):
    # 25 s: what is checked is 15-25 s after the start (and that the run got there).
    scenario = load_scenario(
        SCENARIOS / "paper_corridor.yaml",
        [f"control.K1={k1}", f"control.K2={k2}", "duration_s=25"],
    )
    g = incremental_gains(scenario.control.pid)
    predicted = analyse(lateral_model(scenario), k1, k2, (g.a, g.b, g.c)).stable
    result = run_scenario(scenario, sensor="analytic")
    t, cross = _col(result, "t"), np.abs(_col(result, "cross_track_m"))
    late = cross[(t > 15.0) & (t < 25.0)]
    if predicted:
        assert result.summary["completed"]
        assert late.max() < 0.03
    else:
        assert not result.summary["completed"] or late.max() > 0.10 or cross.max() > 0.6


@pytest.mark.slow  # the K1 x K2 map, ~20 s
def test_analyze_command_prints_margins_and_writes_the_map(tmp_path, capsys):
    assert main(["analyze", str(SCENARIOS / "paper_corridor.yaml"), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "phase margin" in out and "closed-loop poles" in out and "stable" in out
    png = tmp_path / "k1_k2_map.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert math.isfinite(float(out.split("phase margin ")[1].split("°")[0]))
