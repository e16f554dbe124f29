"""The command line as a new user finds it (issue 16): viewers that cannot be reached, output
directories, YAML 1.1 surprises, progress bars, help and ``--version``."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

import agvsim
from agvsim.cli import build_parser, main
from agvsim.scenario import load_scenario
from agvsim.tools.analyze import lateral_model, write_map
from agvsim.tools.runner import run_scenario

from .conftest import SCENARIOS, assert_bad_input, write_yaml

MANUAL = {"mode": "manual", "manual": {"schedule": [{"t_s": 0, "left_mps": 0.1, "right_mps": 0.1}]}}
DEMO = str(SCENARIOS / "manual_demo.yaml")
# A second of physics alone: the quickest complete run.
QUICK = ["--sensor", "none", "--set", "duration_s=1"]
RUN_FILES = {"summary.json", "trajectory.csv", "scenario.resolved.yaml", "trajectory.png"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _agvsim(args: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    """The command in its own process; the timeout is what shows that it does not hang."""
    return subprocess.run(
        [sys.executable, "-m", "agvsim", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


# --- item 1: a viewer that cannot be reached --------------------------------------------------


def _assert_ran_without_viewer(proc: subprocess.CompletedProcess, out: Path, needle: str) -> None:
    # Exit 1: the run completed and its files are written, but the viewer asked for was not there.
    assert proc.returncode == 1, proc.stderr
    assert RUN_FILES <= {p.name for p in out.iterdir()}
    assert json.loads((out / "summary.json").read_text())["completed"]
    assert not list(out.parent.glob(".*partial*"))
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert needle in lines[0] and str(out) in lines[0]
    assert "completed" in proc.stdout


def test_rerun_connect_with_nothing_listening_finishes_and_writes_the_run(tmp_path):
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    out = tmp_path / "run"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = _agvsim(["run", DEMO, *QUICK, "--rerun-connect", url, "--out", str(out)], tmp_path, env)
    _assert_ran_without_viewer(proc, out, f"no Rerun viewer is listening at {url}")


def test_rerun_spawn_without_a_display_finishes_and_writes_the_run(tmp_path):
    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    # The viewer executable that comes with rerun-sdk is on PATH, as in an activated venv.
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["MUJOCO_GL"] = "egl"
    proc = _agvsim(["run", DEMO, *QUICK, "--rerun", "spawn", "--out", str(out)], tmp_path, env)
    if sys.platform.startswith("linux"):
        _assert_ran_without_viewer(proc, out, "no display")


def test_a_bad_viewer_url_is_bad_input(tmp_path, capsys):
    args = ["run", DEMO, *QUICK, "--rerun-connect", "localhost:9876", "--out", str(tmp_path / "o")]
    assert_bad_input(args, capsys, "--rerun-connect", "rerun+http://")
    assert not (tmp_path / "o").exists()


# --- item 4: output paths that cannot be written ------------------------------------------------


def test_an_out_below_a_file_is_bad_input(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    out = str(tmp_path / "afile" / "sub")
    line = assert_bad_input(["run", DEMO, *QUICK, "--out", out], capsys)
    assert all(
        n in line
        for n in (
            out,
            "--out",
            "is a file",
        )
    ), line
    line = assert_bad_input(["schema", "--out", f"{out}/x.json"], capsys)
    assert all(
        n in line
        for n in (
            "--out",
            "is a file",
        )
    ), line


@pytest.mark.skipif(not Path("/proc/self").exists(), reason="needs /proc")
def test_an_out_that_cannot_be_created_is_bad_input(capsys):
    line = assert_bad_input(["run", DEMO, *QUICK, "--out", "/proc/foo"], capsys)
    assert all(
        n in line
        for n in (
            "/proc/foo",
            "--out",
        )
    ), line
    line = assert_bad_input(["schema", "--out", "/proc/foo/x.json"], capsys)
    assert all(
        n in line
        for n in (
            "/proc/foo/x.json",
            "--out",
        )
    ), line


def test_schema_out_a_directory_is_bad_input_and_missing_parents_are_created(tmp_path, capsys):
    assert_bad_input(
        ["schema", "--out", str(tmp_path)], capsys, str(tmp_path), "--out", "directory"
    )
    target = tmp_path / "missing" / "x.json"
    assert main(["schema", "--out", str(target)]) == 0
    assert json.loads(target.read_text())["title"] == "Scenario"


# --- item 6: YAML 1.1 base-60 numbers ---------------------------------------------------------


def test_set_refuses_a_base_60_number(capsys):
    line = assert_bad_input(["validate", DEMO, "--set", "control.K1=1:5"], capsys)
    assert all(
        n in line
        for n in (
            "control.K1",
            "base-60",
        )
    ), line


def test_a_scenario_file_refuses_a_base_60_number(tmp_path, capsys):
    path = tmp_path / "s.yaml"
    path.write_text("mode: manual\ncontrol:\n  K2: 2:30\n", encoding="utf-8")
    line = assert_bad_input(["validate", str(path)], capsys)
    assert all(
        n in line
        for n in (
            str(path),
            "control.K2",
            "base-60",
        )
    ), line


def test_a_quoted_colon_is_still_a_string(tmp_path):
    path = write_yaml(tmp_path / "s.yaml", {**MANUAL, "name": "12:30"})
    assert load_scenario(path).name == "12:30"


@pytest.mark.parametrize("grid", ["control.K1=1:5", "control.K1=1:5,2"])
def test_grid_refuses_a_base_60_number(grid, tmp_path, capsys):
    out = tmp_path / "sweep"
    assert_bad_input(
        ["sweep", DEMO, "--grid", grid, "--out", str(out)], capsys, "--grid", "control.K1"
    )
    assert not out.exists()


# --- item 7: keys given twice -----------------------------------------------------------------


def test_a_duplicate_yaml_key_is_refused(tmp_path, capsys):
    path = tmp_path / "s.yaml"
    path.write_text("mode: manual\ncontrol:\n  K1: 1.0\n  K2: 3.0\n  K1: 2.0\n", encoding="utf-8")
    line = assert_bad_input(["validate", str(path)], capsys)
    assert all(
        n in line
        for n in (
            str(path),
            "control.K1",
            "duplicate key",
            "3",
            "5",
        )
    ), line


def test_a_duplicate_top_level_key_is_refused(tmp_path, capsys):
    path = tmp_path / "s.yaml"
    path.write_text("mode: automatic\nmode: manual\n", encoding="utf-8")
    line = assert_bad_input(["validate", str(path)], capsys)
    assert all(
        n in line
        for n in (
            "mode",
            "duplicate key",
        )
    ), line


def test_a_duplicate_grid_key_is_refused(tmp_path, capsys):
    out = tmp_path / "sweep"
    args = ["sweep", DEMO, "--grid", "control.K1=1,2", "--grid", "control.K1=3", "--out", str(out)]
    assert_bad_input(args, capsys, "--grid", "control.K1", "twice")
    assert not out.exists()


# --- item 8: one rule for output directories --------------------------------------------------


@pytest.fixture
def foreign(tmp_path) -> Path:
    """A non-empty directory that no agvsim command wrote."""
    d = tmp_path / "mine"
    d.mkdir()
    (d / "notes.txt").write_text("keep me")
    return d


def _assert_untouched(d: Path) -> None:
    assert sorted(p.name for p in d.iterdir()) == ["notes.txt"]
    assert (d / "notes.txt").read_text() == "keep me"


@pytest.mark.parametrize(
    "args",
    [
        ["run", DEMO, *QUICK],
        ["render", DEMO],
        ["calibrate", str(SCENARIOS / "calibration.yaml")],
        ["analyze", str(SCENARIOS / "paper_corridor.yaml")],
        ["sweep", DEMO, "--grid", "control.K1=1,2", "--sensor", "none", "--set", "duration_s=1"],
        ["tune", DEMO, "--trials", "1", "--sensor", "none", "--set", "duration_s=1"],
    ],
    ids=lambda a: a[0],
)
def test_every_command_refuses_a_directory_that_is_not_its_output(args, foreign, capsys):
    code = main([*args, "--out", str(foreign)])
    out, err = capsys.readouterr()
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1
    assert str(foreign) in err and "--out" in err and f"agvsim {args[0]}" in err
    # Refused before the work: nothing computed was printed, nothing was written.
    assert "views used" not in out and "closed loop" not in out and "best" not in out
    _assert_untouched(foreign)


def test_a_run_does_not_replace_another_commands_output(tmp_path, capsys):
    out = tmp_path / "frame"
    assert main(["render", DEMO, "--out", str(out)]) == 0
    assert_bad_input(["run", DEMO, *QUICK, "--out", str(out)], capsys, "agvsim run", "summary.json")
    assert (out / "frame.json").exists()


def test_replacing_earlier_output_says_so(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", DEMO, *QUICK, "--out", str(out)]) == 0
    assert "replaced" not in capsys.readouterr().out
    assert main(["run", DEMO, *QUICK, "--out", str(out)]) == 0
    assert f"{out} (replaced the earlier output)" in capsys.readouterr().out


def test_the_default_run_directory_is_runs_scenario_and_is_replaced(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", DEMO, *QUICK]) == 0
    assert (tmp_path / "runs" / "manual_demo" / "summary.json").exists()
    capsys.readouterr()
    assert main(["run", DEMO, *QUICK]) == 0
    assert "runs/manual_demo (replaced the earlier output)" in capsys.readouterr().out


def test_sweep_still_resumes_into_its_own_output(tmp_path, capsys):
    out = tmp_path / "sweep"
    args = ["sweep", DEMO, "--grid", "control.K1=1,2", *QUICK, "--out", str(out)]
    assert main(args) == 0
    assert main(args) == 0
    assert "2 runs, 0 failed" in capsys.readouterr().out


@pytest.mark.slow  # the K1 x K2 map
def test_analyze_writes_its_directory_whole(tmp_path, capsys):
    out = tmp_path / "analysis"
    scenario = str(SCENARIOS / "paper_corridor.yaml")
    assert main(["analyze", scenario, "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["k1_k2_map.png", "report.txt"]
    assert "closed loop" in (out / "report.txt").read_text()
    assert main(["analyze", scenario, "--out", str(out)]) == 0
    assert "replaced the earlier output" in capsys.readouterr().out


# --- item 9: progress ---------------------------------------------------------------------------


@pytest.mark.slow  # the K1 x K2 map
def test_analyze_shows_progress_over_the_map(tmp_path, capsys):
    scenario = load_scenario(SCENARIOS / "paper_corridor.yaml")
    write_map(scenario, lateral_model(scenario), tmp_path / "map.png", progress=True)
    err = capsys.readouterr().err
    assert "K1 x K2 map" in err and "41/41" in err


def test_the_run_bar_ends_at_100_percent_when_the_goal_comes_early(capsys):
    scenario = load_scenario(SCENARIOS / "l_turn.yaml")
    result = run_scenario(scenario, sensor="analytic", progress=True)
    assert result.summary["end_reason"] == "goal_reached"
    assert result.summary["sim_time_s"] < scenario.duration_s - 1.0
    last = capsys.readouterr().err.replace("\r", "\n").strip().splitlines()[-1]
    assert "100%" in last, last


# --- item 11: version, help, render at any time -------------------------------------------------


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"agvsim {agvsim.__version__}"


@pytest.mark.parametrize(
    ("command", "default"),
    [
        ("run", "(default: off)"),
        ("render", "(default: 0.0)"),
        ("sweep", "(default: local)"),
        ("analyze", None),
        ("calibrate", None),
        ("validate", None),
        ("schema", None),
    ],
)
def test_subcommand_help_shows_the_defaults(command, default):
    parser = build_parser()
    sub = parser._subparsers._group_actions[0].choices[command]
    text = sub.format_help()
    if default:
        assert default in text, text
    assert "(default: None)" not in text


def test_render_drives_an_automatic_scenario_to_the_time(tmp_path, capsys):
    out = tmp_path / "frame"
    args = ["render", str(SCENARIOS / "l_turn.yaml"), "--time", "2", "--sensor", "analytic"]
    assert main([*args, "--out", str(out)]) == 0
    info = json.loads((out / "frame.json").read_text())
    assert info["t_s"] == pytest.approx(2.0, abs=0.051)
    start = load_scenario(SCENARIOS / "l_turn.yaml").agv.start
    # The camera has moved along the path (+x) from the start, about 2 s at up to 0.6 m/s.
    moved = info["world_from_camera"][0][3] - start.x_m
    assert 0.3 < moved < 1.6, moved


def test_render_of_a_navigating_mode_needs_a_sensor(tmp_path, capsys):
    from agvsim.errors import InputError
    from agvsim.tools.snapshot import render_snapshot

    with pytest.raises(InputError, match="--sensor"):
        render_snapshot(load_scenario(SCENARIOS / "l_turn.yaml"), tmp_path / "o", sensor=None)


def test_every_option_of_every_subcommand_has_help():
    import argparse

    from agvsim.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    missing = [
        f"{name} {action.option_strings or action.dest}"
        for name, parser in sub.choices.items()
        for action in parser._actions
        if action.dest != "help" and not action.help
    ]
    assert not missing
