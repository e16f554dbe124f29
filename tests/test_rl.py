"""RL baseline smoke test: a few thousand PPO steps, then PPO against the PID."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from agvsim.tools.rl import main


@pytest.mark.slow  # PPO training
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
    args = [
        "evaluate",
        "--model",
        model,
        "--seeds",
        "1",
        "--scenario",
        "paper_corridor",
        "--set",
        "duration_s=4",
        "--out",
        str(tmp_path),
    ]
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


@pytest.mark.slow  # PPO training
def test_training_shows_progress_and_every_option_has_help(tmp_path, capsys):
    import argparse

    from agvsim.tools.rl import build_parser, train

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


@pytest.mark.slow  # PPO rollouts
def test_batched_vec_env_steps_as_make_vec_env_of_corridor_envs(tmp_path):
    """The SB3 adapter over the batched Corridor-v0 (its ``loops`` engine) gives what SB3's own
    DummyVecEnv of Corridor-v0 gives for the same seeds and actions, resets in the step
    included; on the ``batched`` engine the same episodes end at the same steps."""
    import gymnasium as gym
    import numpy as np
    from stable_baselines3.common.env_util import make_vec_env

    from agvsim.tools.rl import batched_vec_env, train

    n, kw = 3, {"max_episode_steps": 40}
    ours = batched_vec_env(n, seed=5, engine="loops", **kw)
    fast = batched_vec_env(n, seed=5, engine="batched", **kw)
    theirs = make_vec_env(lambda: gym.make("AgvSim/Corridor-v0", **kw), n_envs=n, seed=5)
    try:
        a, b = ours.reset(), theirs.reset()
        assert np.array_equal(a, b) and np.array_equal(fast.reset(), b)
        rng = np.random.default_rng(0)
        dones = 0
        for _ in range(100):
            actions = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
            actions[0] = 1.0  # into the wall
            (a, ra, da, ia), (b, rb, db, ib) = ours.step(actions), theirs.step(actions)
            assert np.array_equal(a, b) and np.array_equal(ra, rb) and np.array_equal(da, db)
            _, rf, df, info_fast = fast.step(actions)
            assert np.array_equal(df, db) and np.allclose(rf, rb, atol=0.05)
            assert all(
                ("terminal_observation" in x) == d for x, d in zip(info_fast, df, strict=True)
            )
            for x, y in zip(ia, ib, strict=True):
                assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
                assert ("terminal_observation" in x) == ("terminal_observation" in y)
                if "terminal_observation" in x:
                    assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
                    assert x["episode"]["r"] == pytest.approx(y["episode"]["r"], rel=1e-6)
            dones += int(da.sum())
        assert dones >= n
    finally:
        ours.close()
        fast.close()
        theirs.close()
    info = train(tmp_path, timesteps=1024, envs=2, batched=True, progress=False)
    assert info["batched"] and (tmp_path / "ppo_corridor.zip").stat().st_size > 0
