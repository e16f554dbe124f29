"""What a new user met (issue 31, items 7-11): the run line, --rerun spawn, wording, bare names."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from agvsim.cli import main

from .conftest import REPO, SCENARIOS, assert_bad_input

PAPER = str(SCENARIOS / "paper_corridor.yaml")
DEMO = str(SCENARIOS / "manual_demo.yaml")


# --- item 7: the run line prints the whole-run and the after-5 s cross-track RMS, labelled --------


def test_the_run_line_labels_the_whole_run_and_the_settled_cross_track_rms(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", PAPER, "--sensor", "analytic", "--set", "duration_s=7", "--out", str(out)]
    assert main(args) == 0
    line = capsys.readouterr().out.strip()
    s = json.loads((out / "summary.json").read_text())
    whole, after = s["cross_track_rms_m"], s["cross_track_rms_after_5s_m"]
    assert after < whole / 5  # the start offset dominates the whole run: both are worth seeing
    assert f"cross-track RMS {whole:.4f} m (whole run; after 5 s {after:.4f} m)" in line, line


# --- item 8: --rerun spawn without a display says so before the run -------------------------------


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display check is Linux's")
def test_rerun_spawn_without_a_display_says_so_at_once_and_the_run_goes_ahead(tmp_path):
    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    args = ["run", DEMO, "--sensor", "analytic", "--set", "duration_s=900", "--rerun", "spawn"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "agvsim", *args, "--out", str(out)],
        cwd=REPO,
        env={**env, "MUJOCO_GL": "egl"},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        first = proc.stderr.readline()
        # Said while the run is still going: its files are not written yet.
        running = proc.poll() is None and not out.exists()
        time.sleep(0.5)
        assert list(tmp_path.glob(".run.partial-*")), "the run did not go ahead"
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.communicate(timeout=60)
    assert "no display" in first and "the run goes ahead without a viewer" in first, first
    assert running


# --- item 9 is in tests/test_budget.py; item 10: each message names what was given, and where -----


def test_a_nan_is_named_as_not_a_number(capsys):
    line = assert_bad_input(["validate", DEMO, "--set", "control.K1=.nan"], capsys)
    assert "control.K1: got NaN, which is not a number; expected a number ≤ 100" in line, line
    assert "should be" not in line


def test_an_out_of_range_value_is_named_with_the_option_that_gave_it(tmp_path, capsys):
    line = assert_bad_input(["run", DEMO, "--seed", "-1", "--sensor", "none"], capsys)
    assert f"{DEMO} (with --seed -1): seed: got -1; expected a number ≥ 0" in line, line
    grid = ["sweep", PAPER, "--grid", "control.K1=-1,2", "--out", str(tmp_path / "s")]
    line = assert_bad_input(grid, capsys)
    assert f"{PAPER} (with --grid control.K1=-1): control.K1: got -1" in line, line
    line = assert_bad_input(["validate", DEMO, "--set", "control.K2=-3"], capsys)
    assert f"{DEMO} (with --set control.K2=-3): control.K2: got -3" in line, line
    tune = ["tune", PAPER, "--trials", "1", "--param", "control.K1=-1:3", "--out", str(tmp_path)]
    line = assert_bad_input(tune, capsys)
    assert "(with --param control.K1=-1:3): control.K1: got -1.0" in line, line


def test_an_env_s_overrides_are_named_as_overrides():
    import gymnasium as gym

    import agvsim  # noqa: F401
    from agvsim.errors import InputError

    with pytest.raises(InputError) as e:
        gym.make("AgvSim/Corridor-v0", overrides=["control.K1=-2"])
    assert "(with overrides=['control.K1=-2']): control.K1: got -2" in str(e.value)
    assert "--set" not in str(e.value)


def test_a_study_of_another_sampler_does_not_name_grid_points_none(tmp_path, capsys):
    pytest.importorskip("optuna")
    base = ["tune", PAPER, "--set", "duration_s=6", "--out", str(tmp_path)]
    assert main([*base, "--trials", "1"]) == 0
    capsys.readouterr()
    line = assert_bad_input([*base, "--trials", "2", "--sampler", "grid"], capsys)
    assert "--sampler tpe, not --sampler grid" in line and "None" not in line, line


def test_validate_prefixes_its_lines_like_every_command(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("control: {K1: -1}\n")
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"agvsim: {bad}: control.K1: got -1"), err


# --- item 11: a shipped scenario by its bare name ------------------------------------------------


def test_a_shipped_scenario_is_found_by_its_bare_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # not the repository: only the shipped copy has that name
    assert main(["validate", "paper_corridor", "l_turn.yaml"]) == 0
    assert capsys.readouterr().out.splitlines() == ["paper_corridor: ok", "l_turn.yaml: ok"]
    line = assert_bad_input(["validate", "paper_coridor"], capsys)
    assert "paper_coridor: file not found (nor a shipped scenario: " in line
    assert "paper_corridor, " in line and "l_turn, " in line
