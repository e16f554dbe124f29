"""RL baseline smoke test: a few thousand PPO steps, then PPO against the PID."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from agvsim.rl import main


def test_ppo_trains_and_is_compared_with_the_pid(tmp_path, capsys):
    assert main(["train", "--timesteps", "2048", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "ppo_corridor.zip").stat().st_size > 0
    assert (tmp_path / "train.json").exists()
    model = str(tmp_path / "ppo_corridor.zip")
    args = ["evaluate", "--model", model, "--seeds", "1", "--scenario", "paper_corridor",
            "--set", "duration_s=4", "--out", str(tmp_path)]  # fmt: skip
    assert main(args) == 0
    rows = (tmp_path / "comparison.csv").read_text().splitlines()
    assert rows[0].startswith("scenario,seed,controller,completed")
    assert {r.split(",")[2] for r in rows[1:]} == {"ppo", "pid"}
    table = (tmp_path / "comparison.md").read_text()
    assert "| paper_corridor | PID | 1/1 |" in table and "| paper_corridor | PPO |" in table
    assert "cross-track RMS" in capsys.readouterr().out
