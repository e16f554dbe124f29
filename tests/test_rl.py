"""RL baseline smoke test: a few thousand PPO steps, then PPO against the PID."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from agvsim.rl import main


def test_ppo_trains_and_is_compared_with_the_pid(tmp_path, capsys):
    import tempfile
    from pathlib import Path

    scratch = set(Path(tempfile.gettempdir()).glob("SB3-*"))
    assert main(["train", "--timesteps", "2048", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "ppo_corridor.zip").stat().st_size > 0
    assert (tmp_path / "train.json").exists()
    # The training log is in the output directory, not a new /tmp/SB3-* folder.
    assert "time/total_timesteps" in (tmp_path / "progress.csv").read_text().splitlines()[0]
    assert set(Path(tempfile.gettempdir()).glob("SB3-*")) == scratch
    model = str(tmp_path / "ppo_corridor.zip")
    args = ["evaluate", "--model", model, "--seeds", "1", "--scenario", "paper_corridor",
            "--set", "duration_s=4", "--out", str(tmp_path)]  # fmt: skip
    assert main(args) == 0
    rows = (tmp_path / "comparison.csv").read_text().splitlines()
    # Both controllers ran the scenario as overridden: 4 s, not the env's registered limit.
    header = rows[0].split(",")
    sim_time = [float(r.split(",")[header.index("sim_time_s")]) for r in rows[1:]]
    assert all(t <= 4.0 + 1e-6 for t in sim_time), sim_time
    assert rows[0].startswith("scenario,seed,controller,completed")
    assert {r.split(",")[2] for r in rows[1:]} == {"ppo", "pid"}
    table = (tmp_path / "comparison.md").read_text()
    assert "| paper_corridor | PID | 1/1 |" in table and "| paper_corridor | PPO |" in table
    assert "cross-track RMS" in capsys.readouterr().out


def test_training_shows_progress_and_every_option_has_help(tmp_path, capsys):
    import argparse

    from agvsim.rl import build_parser, train

    train(tmp_path, timesteps=1024, progress=True)
    err = capsys.readouterr().err
    assert "PPO" in err and "1024/1024" in err
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, parser in sub.choices.items():
        for action in parser._actions:
            if action.dest != "help":
                assert action.help, f"{name} {action.option_strings} has no help"
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    assert "(default: 150000)" in capsys.readouterr().out
