"""Steering laws (issue 30): every built-in law and a user law in the closed loop, bad laws.

The default law's outputs are the golden digests' (tests/test_golden_runs.py): they did not
change when the law became a choice.
"""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from agvsim.control.laws import LawInput, Lqr, PurePursuit, Stanley, lqr_model
from agvsim.control.path import Polyline
from agvsim.scenario import BUILTIN_LAWS, load_scenario
from agvsim.tools.runner import law_failed, run_batch, run_scenario

from .conftest import REPO, SCENARIOS, assert_bad_input
from .test_run_batch import _same_run

LAWS = sorted(BUILTIN_LAWS)
CORRIDOR = str(SCENARIOS / "paper_corridor.yaml")


def _input(cross: float, heading: float, speed: float = 0.6, room: float = 1.0) -> LawInput:
    return LawInput(
        t_s=0.0,
        pose=np.array([1.0, cross, heading]),
        covariance=None,
        path=Polyline([[0.0, 0.0], [10.0, 0.0]]),
        segment=0,
        along_m=1.0,
        cross_track_m=cross,
        heading_err_rad=heading,
        speed_mps=speed,
        base_speed_mps=speed,
        control_period_s=0.04,
        delay_s=0.08,
        gauge_m=0.9,
        steer_room_mps=room,
    )


@pytest.mark.parametrize("law", [PurePursuit(), Stanley(), Lqr()], ids=type)
def test_each_law_steers_back_towards_the_path(law) -> None:
    # Left of the path and parallel to it: turn right (u < 0); pointing left on it: the same.
    assert law.steer(_input(0.3, 0.0)) < 0.0
    law.reset()
    assert law.steer(_input(0.0, 0.2)) < 0.0
    law.reset()
    assert law.steer(_input(-0.3, 0.0)) > 0.0


def test_the_lqr_closes_a_stable_loop_on_its_model_with_the_delay() -> None:
    from agvsim.control.laws import lqr_gain

    a, b = lqr_model(0.6, 0.9, 0.04, 2)
    k = lqr_gain(0.6, 0.9, 0.04, 2, 10.0, 1.0, 1.0)
    assert a.shape == (4, 4) and k.shape == (1, 4)
    assert np.max(np.abs(np.linalg.eigvals(a - b @ k))) < 1.0
    # Without feedback the model is marginally stable (a double integrator): not a given.
    assert np.max(np.abs(np.linalg.eigvals(a))) == pytest.approx(1.0)


@pytest.mark.parametrize("sensor", ["analytic", "rendered"])
@pytest.mark.parametrize("scenario", ["paper_corridor.yaml", "l_turn.yaml"])
@pytest.mark.parametrize("law", LAWS)
def test_each_law_completes_the_corridor_and_the_l_turn(law: str, scenario: str, sensor) -> None:
    s = load_scenario(SCENARIOS / scenario, [f"control.law={law}"])
    summary = run_scenario(s, sensor=sensor).summary
    assert summary["completed"], summary["terminated_reason"]
    assert summary["end_reason"] == "goal_reached"
    assert summary["cross_track_max_after_5s_m"] < 0.1


def test_a_batch_of_every_law_is_their_single_runs() -> None:
    scenarios = [
        load_scenario(SCENARIOS / name, [f"control.law={law}", "duration_s=8", f"seed={k}"])
        for k, (law, name) in enumerate(
            (law, name) for law in LAWS for name in ("paper_corridor.yaml", "l_turn.yaml")
        )
    ]
    batched = run_batch(scenarios, sensor="analytic", threads=2)
    for scenario, result in zip(scenarios, batched, strict=True):
        _same_run(result, run_scenario(scenario, sensor="analytic"))


def test_the_laws_differ() -> None:
    """The law named is the law run: four laws, four different trajectories."""
    runs = [
        run_scenario(
            load_scenario(CORRIDOR, [f"control.law={law}", "duration_s=4"]), sensor="analytic"
        )
        for law in LAWS
    ]
    finals = {r.trajectory.last("cross_track_m") for r in runs}
    assert len(finals) == len(LAWS)


def test_a_user_law_from_outside_the_package_runs(monkeypatch, tmp_path: Path, capsys) -> None:
    from agvsim.cli import main

    monkeypatch.syspath_prepend(str(REPO / "examples"))
    out = tmp_path / "run"
    law = "control.law=my_controller:ProportionalLaw"
    code = main(["run", CORRIDOR, "--sensor", "analytic", "--set", law, "--out", str(out)])
    assert code == 0, capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["completed"] and summary["end_reason"] == "goal_reached"
    assert summary["cross_track_rms_after_5s_m"] < 0.02
    assert "my_controller:ProportionalLaw" in (out / "scenario.resolved.yaml").read_text()


@pytest.mark.parametrize(
    ("overrides", "field", "needle"),
    [
        (["control.law=nope"], "control.law", "expected one of"),
        (["control.law=no_such_module_here:Law"], "control.law", "cannot import"),
        (["control.law=my_controller:Missing"], "control.law", "has no class 'Missing'"),
        (["control.law=json:JSONDecoder"], "control.law", "not a steering law"),
        (["control.law=broken_law_module:Law"], "control.law", "ZeroDivisionError"),
        (
            ["control.law=my_controller:ProportionalLaw", "control.law_params.k_cross=-1"],
            "control.law_params.k_cross",
            "greater than 0",
        ),
        (
            ["control.law=my_controller:ProportionalLaw", "control.law_params.gain=1"],
            "control.law_params.gain",
            "",
        ),
        (
            ["control.law=pure_pursuit", "control.law_params.lookahead_m=0"],
            "control.law_params.lookahead_m",
            "greater than 0",
        ),
        (["control.law=lqr", "control.law_params.q=1"], "control.law_params.q", "unknown key"),
        (["control.law_params.k=1"], "control.law_params.k", "control.K1"),
    ],
)
def test_a_bad_law_is_bad_input(
    overrides, field: str, needle: str, monkeypatch, tmp_path: Path, capsys
) -> None:
    (tmp_path / "broken_law_module.py").write_text("1 / 0\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.syspath_prepend(str(REPO / "examples"))
    args = ["validate", CORRIDOR]
    for o in overrides:
        args += ["--set", o]
    assert_bad_input(args, capsys, f"{field}: ", needle)


def test_a_law_that_raises_ends_the_run_incomplete(monkeypatch, tmp_path: Path, capsys) -> None:
    from agvsim.cli import main

    (tmp_path / "failing_law.py").write_text(
        textwrap.dedent(
            """
            class Failing:
                def __init__(self, params):
                    self.at_s = params["at_s"]

                def reset(self):
                    pass

                def steer(self, x):
                    if x.t_s >= self.at_s:
                        raise RuntimeError("sensor fusion diverged")
                    return 0.0
            """
        ),
        encoding="utf-8",
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "run"
    sets = ["--set", "control.law=failing_law:Failing", "--set", "control.law_params.at_s=2"]
    code = main(["run", CORRIDOR, "--sensor", "analytic", *sets, "--out", str(out)])
    printed, err = capsys.readouterr()
    assert code == 1
    assert err == ""
    assert len(printed.strip().splitlines()) == 1
    assert "failed at t = 2.00 s: RuntimeError: sensor fusion diverged" in printed
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert law_failed(summary) and not summary["completed"]
    assert summary["sim_time_s"] == pytest.approx(1.96)
    rows = (out / "trajectory.csv").read_text(encoding="utf-8").strip().splitlines()
    assert len(rows) == 1 + summary["control_ticks"] == 1 + 50


def test_a_law_that_steers_nan_ends_the_run(monkeypatch, tmp_path: Path) -> None:
    (tmp_path / "nan_law.py").write_text(
        "class NanLaw:\n"
        "    def __init__(self, params): pass\n"
        "    def reset(self): pass\n"
        "    def steer(self, x): return float('nan')\n",
        encoding="utf-8",
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    s = load_scenario(CORRIDOR, ["control.law=nan_law:NanLaw"])
    summary = run_scenario(s, sensor="analytic").summary
    assert law_failed(summary)
    assert "the steering is nan" in summary["terminated_reason"]
    assert math.isfinite(summary["sim_time_s"])


# --- every tool takes every law -------------------------------------------------------------------


def test_a_sweep_over_a_law_parameter_runs_each_value(tmp_path: Path) -> None:
    import csv

    from agvsim.cli import main

    args = ["sweep", CORRIDOR, "--grid", "control.law_params.lookahead_m=0.5,2.0"]
    args += ["--set", "control.law=pure_pursuit", "--set", "duration_s=6", "--workers", "1"]
    assert main([*args, "--out", str(tmp_path / "sweep")]) == 0
    with open(tmp_path / "sweep" / "results.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert sorted(float(r["control.law_params.lookahead_m"]) for r in rows) == [0.5, 2.0]
    assert len({r["cross_track_rms_m"] for r in rows}) == 2  # the look-ahead made a difference


def test_a_study_tunes_a_law_parameter(tmp_path: Path) -> None:
    pytest.importorskip("optuna")
    from agvsim.cli import main

    args = ["tune", CORRIDOR, "--trials", "2", "--workers", "1", "--out", str(tmp_path)]
    args += ["--param", "control.law_params.q_cross=1:100", "--set", "control.law=lqr"]
    assert main([*args, "--set", "duration_s=6"]) == 0
    best = json.loads((tmp_path / "best.json").read_text(encoding="utf-8"))
    assert set(best["best_params"]) == {"control.law_params.q_cross"}
    assert "--set control.law=lqr" in best["run_best"]


def test_the_budget_runs_with_a_law(tmp_path: Path, capsys) -> None:
    from agvsim.cli import main

    out = tmp_path / "budget"
    args = ["budget", str(SCENARIOS / "paper_realistic.yaml"), "--seeds", "1", "--workers", "1"]
    args += ["--out", str(out), "--set", "duration_s=6", "--set", "control.law=stanley"]
    assert main(args) == 0
    text = (out / "budget.md").read_text(encoding="utf-8")
    assert "| all |" in text


def test_analyze_maps_the_lqr_and_refuses_the_laws_it_does_not_linearise(
    tmp_path: Path, capsys
) -> None:
    from agvsim.cli import main

    out = tmp_path / "lqr"
    assert main(["analyze", CORRIDOR, "--set", "control.law=lqr", "--out", str(out)]) == 0
    report = (out / "report.txt").read_text(encoding="utf-8")
    assert "law: lqr" in report and "closed loop: stable" in report
    assert (out / "q_map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    for law in ("pure_pursuit", "stanley"):
        args = ["analyze", CORRIDOR, "--set", f"control.law={law}", "--out", str(tmp_path / law)]
        assert_bad_input(args, capsys, "control.law: ", f"{law} is not linearised")


def test_the_lqr_analysis_agrees_with_the_lqr_design_model() -> None:
    """Without motor lag the analysed loop's slowest pole is the design model's (zoh vs Euler)."""
    from agvsim.control.analysis import LateralModel, analyse_lqr
    from agvsim.control.laws import lqr_gain

    k = lqr_gain(0.6, 0.9, 0.04, 0, 10.0, 1.0, 1.0)
    a, b = lqr_model(0.6, 0.9, 0.04, 0)
    design = np.max(np.abs(np.linalg.eigvals(a - b @ k)))
    analysed = np.max(np.abs(analyse_lqr(LateralModel(0.6, 0.9, 0.0, 0.04), k).poles))
    assert analysed == pytest.approx(design, abs=0.005)


@pytest.mark.parametrize("law", ["pure_pursuit", "stanley", "lqr"])
def test_gain_tuning_acts_on_the_laws_parameters(law: str) -> None:
    import gymnasium as gym

    from agvsim.scenario import TUNABLE

    env = gym.make("AgvSim/GainTuning-v0", law=law, overrides=["duration_s=8"])
    space = env.action_space
    assert list(space.low) == pytest.approx([t[1] for t in TUNABLE[law]])
    assert list(space.high) == pytest.approx([t[2] for t in TUNABLE[law]])
    finals = []
    for action in (space.low, space.high):
        env.reset(seed=3)
        obs, *_ = env.step(action)
        obs, *_ = env.step(action)
        finals.append(obs.tolist())
    assert finals[0] != finals[1]  # the action is the law's parameters
    vec = gym.make_vec(
        "AgvSim/GainTuning-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        law=law,
        overrides=["duration_s=8"],
    )
    vec.reset(seed=3)
    vec.step(np.stack([space.high, space.low]))
    obs, *_ = vec.step(np.stack([space.high, space.low]))
    assert obs[0].tolist() == finals[1]  # env 0 of the batch is the single env, seeded alike


def test_gain_tuning_takes_the_scenarios_law_and_refuses_others() -> None:
    import gymnasium as gym

    env = gym.make("AgvSim/GainTuning-v0", overrides=["control.law=stanley"])
    assert env.unwrapped.law == "stanley"
    assert env.action_space.high.tolist() == pytest.approx([10.0, 3.0])
    with pytest.raises(ValueError, match="law must be one of"):
        gym.make("AgvSim/GainTuning-v0", law="my_law:Law")
