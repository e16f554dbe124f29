"""`agvsim run` writes the output directory (docs/architecture.md#outputs), deterministically."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import time

import numpy as np
import pytest

from agvsim.cli import main
from agvsim.plant.identify import resolve_gauge
from agvsim.scenario import load_scenario
from agvsim.timing import resolve_profile
from agvsim.tools.runner import TRAJECTORY_COLUMNS, run_scenario

from .conftest import REPO, SCENARIOS

SUMMARY_KEYS = {
    "completed",
    "terminated_reason",
    "cross_track_rms_m",
    "cross_track_max_m",
    "heading_rms_deg",
    "localisation_rms_m",
    "localisation_heading_rms_deg",
    "mean_speed_mps",
    "distance_m",
    "sim_time_s",
    "wall_time_s",
    "real_time_factor",
    "tracker_reinits",
    "frames_without_fix",
    "seed",
    "sensor",
    "versions",
}
CONTRACT_COLUMNS = [
    "t",
    "x",
    "y",
    "yaw",
    "x_est",
    "y_est",
    "yaw_est",
    "cross_track_m",
    "heading_err_rad",
    "v_left_cmd",
    "v_right_cmd",
    "n_beacons_tracked",
]


@pytest.fixture(scope="module")
def demo_timed(tmp_path_factory):
    """The demo's output directory and the wall time of the whole command around it (s)."""
    out = tmp_path_factory.mktemp("runs") / "demo"
    args = ["run", str(SCENARIOS / "manual_demo.yaml"), "--sensor", "analytic", "--out", str(out)]
    start = time.perf_counter()
    assert main(args) == 0
    return out, time.perf_counter() - start


@pytest.fixture(scope="module")
def demo_run(demo_timed):
    return demo_timed[0]


def _scheduled_distance(scenario) -> float:
    """What the manual schedule drives: the integral of its centre speed (left + right) / 2."""
    rows = scenario.manual.schedule
    ends = [r.t_s for r in rows[1:]] + [scenario.duration_s]
    spans = zip(rows, ends, strict=True)
    return sum((e - r.t_s) * 0.5 * (r.left_mps + r.right_mps) for r, e in spans)


def test_output_directory_is_complete(demo_run):
    assert sorted(p.name for p in demo_run.iterdir()) == [
        "frames.csv",
        "scenario.resolved.yaml",
        "summary.json",
        "trajectory.csv",
        "trajectory.png",
    ]
    with open(demo_run / "frames.csv", newline="") as f:
        frames = list(csv.DictReader(f))
    assert len(frames) == 501 and all(r["fix"] == "1" for r in frames)
    assert max(float(r["position_err_m"]) for r in frames) < 0.03
    assert not list(demo_run.parent.glob(".*partial*"))
    assert (demo_run / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_summary_has_the_contract_fields(demo_timed):
    demo_run, command_wall_s = demo_timed
    s = json.loads((demo_run / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(s)
    assert s["completed"] is True and s["terminated_reason"] is None
    assert s["sensor"] == "analytic"
    assert s["timing_profile"] == "fast" and s["physics_step_s"] == 0.008  # auto, analytic
    assert 0 < s["localisation_rms_m"] < 0.02
    assert 0 < s["localisation_heading_rms_deg"] < 0.5
    assert s["frames"] == 501 and s["frames_without_fix"] == 0
    assert s["sim_time_s"] == pytest.approx(20.0)
    # The run's wall time is part of the command's, measured here around it.
    assert 0 < s["wall_time_s"] <= command_wall_s
    assert s["real_time_factor"] >= s["sim_time_s"] / command_wall_s
    # The distance is what the schedule drives (10.8 m), less the drive's lag at the start and
    # the stop, and no shorter than the straight line from the start to the end.
    scheduled = _scheduled_distance(load_scenario(SCENARIOS / "manual_demo.yaml"))
    assert scheduled == pytest.approx(10.8)
    assert s["distance_m"] == pytest.approx(scheduled, rel=0.02)
    with open(demo_run / "trajectory.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    start, end = (np.array([float(r["x"]), float(r["y"])]) for r in (rows[0], rows[-1]))
    assert np.hypot(*(end - start)) <= s["distance_m"] <= 1.01 * np.hypot(*(end - start))
    assert s["mean_speed_mps"] == pytest.approx(scheduled / 20.0, rel=0.02)
    assert set(s["versions"]) == {"agvsim", "mujoco", "numpy", "opencv", "gymnasium"}
    assert s["mujoco_warnings"] == {}


def test_real_time_factor_is_simulated_time_over_the_wall_time_of_the_run(tmp_path):
    # Bounds on the run's wall time measured independently: outside run_scenario, and inside it
    # from the first tick an observer sees to its close (both within the run's own timing).
    class Clock:
        first_tick = closed = 0.0

        def __call__(self, tick):
            Clock.first_tick = Clock.first_tick or time.perf_counter()

        def close(self):
            Clock.closed = time.perf_counter()

    scenario = load_scenario(SCENARIOS / "manual_demo.yaml", ["duration_s=2"])
    before = time.perf_counter()
    s = run_scenario(scenario, sensor=None, observers=[lambda info: Clock()]).summary
    outside = time.perf_counter() - before
    inside = Clock.closed - Clock.first_tick
    assert 0 < inside <= s["wall_time_s"] <= outside
    assert s["sim_time_s"] == pytest.approx(2.0)
    assert s["sim_time_s"] / outside <= s["real_time_factor"] <= s["sim_time_s"] / inside


def test_trajectory_has_one_row_per_control_tick_with_estimates(demo_run):
    with open(demo_run / "trajectory.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[: len(CONTRACT_COLUMNS)] == CONTRACT_COLUMNS
    assert list(rows[0]) == list(TRAJECTORY_COLUMNS)
    assert len(rows) == round(20.0 / 0.04) + 1
    assert float(rows[1]["t"]) - float(rows[0]["t"]) == pytest.approx(0.04)
    assert float(rows[-1]["x"]) > 9.0
    # The first estimate arrives one frame (the perception latency) after the first exposure.
    assert rows[0]["x_est"] == "" and rows[1]["x_est"] != ""
    for r in rows[1:]:
        assert abs(float(r["x_est"]) - float(r["x"])) < 0.03
        assert abs(float(r["y_est"]) - float(r["y"])) < 0.03
        assert int(r["n_beacons_tracked"]) >= 2


def test_physics_only_run_leaves_the_estimates_empty(tmp_path):
    out = tmp_path / "physics"
    args = [
        "run",
        str(SCENARIOS / "manual_demo.yaml"),
        "--sensor",
        "none",
        "--set",
        "duration_s=2",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    s = json.loads((out / "summary.json").read_text())
    for key in (
        "localisation_rms_m",
        "localisation_heading_rms_deg",
        "tracker_reinits",
        "frames_without_fix",
    ):
        assert s[key] is None
    with open(out / "trajectory.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert all(
        r["x_est"] == r["y_est"] == r["yaw_est"] == r["n_beacons_tracked"] == "" for r in rows
    )


def test_resolved_scenario_reproduces_the_run(demo_run, tmp_path):
    resolved = load_scenario(demo_run / "scenario.resolved.yaml")
    # The file is the scenario as run: its timing profile resolved for the analytic sensor and
    # the odometry's gauge identified for it (agvsim.plant.identify).
    as_run = resolve_gauge(
        resolve_profile(load_scenario(SCENARIOS / "manual_demo.yaml"), "analytic")
    )
    assert resolved == as_run
    assert isinstance(resolved.perception.effective_gauge_m, float)
    assert resolved.timing.profile == "fast" and resolved.timing.physics_step_s == 0.008
    again = tmp_path / "again"
    args = ["run", str(demo_run / "scenario.resolved.yaml"), "--sensor", "analytic"]
    assert main([*args, "--out", str(again)]) == 0
    assert (again / "trajectory.csv").read_bytes() == (demo_run / "trajectory.csv").read_bytes()


def test_same_seed_gives_byte_identical_trajectory(tmp_path):
    scenario = str(SCENARIOS / "manual_demo.yaml")
    outs = []
    for name, seed in (("a", 7), ("b", 7), ("c", 8)):
        assert (
            main(
                [
                    "run",
                    scenario,
                    "--seed",
                    str(seed),
                    "--set",
                    "duration_s=4",
                    "--sensor",
                    "analytic",
                    "--out",
                    str(tmp_path / name),
                ]
            )
            == 0
        )
        outs.append((tmp_path / name / "trajectory.csv").read_bytes())
    assert outs[0] == outs[1]
    assert outs[0] != outs[2]  # the odometry and range noise follow the seed


def test_rerun_replaces_a_previous_run(demo_run, tmp_path):
    out = tmp_path / "r"
    scenario = str(SCENARIOS / "manual_demo.yaml")
    assert (
        main(["run", scenario, "--set", "duration_s=1", "--sensor", "none", "--out", str(out)]) == 0
    )
    assert (
        main(["run", scenario, "--set", "duration_s=2", "--sensor", "none", "--out", str(out)]) == 0
    )
    assert json.loads((out / "summary.json").read_text())["sim_time_s"] == pytest.approx(2.0)


@pytest.mark.slow  # two runs in fresh interpreters, ~15 s
def test_console_script_and_module_both_run(tmp_path):
    agvsim = REPO / ".venv" / "bin" / "agvsim"
    exe = [str(agvsim)] if agvsim.exists() else [sys.executable, "-m", "agvsim"]
    for cmd in (exe, [sys.executable, "-m", "agvsim"]):
        proc = subprocess.run(
            [
                *cmd,
                "run",
                str(SCENARIOS / "manual_demo.yaml"),
                "--set",
                "duration_s=0.4",
                "--out",
                str(tmp_path / "o"),
            ],
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 0, proc.stderr
        assert "completed" in proc.stdout
        assert proc.stderr == ""  # no progress bar when not on a terminal
