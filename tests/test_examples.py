"""The snippets of the README and the docs live in examples/ and run as they are, from anywhere."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
EXAMPLES = REPO / "examples"


def _run(cmd: list[str], cwd: Path, timeout: float = 300, **env: str):
    """Runs an example as a user would: the venv's `agvsim` and `python` first on PATH."""
    full_env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    full_env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{full_env.get('PATH', '')}"
    full_env["MUJOCO_GL"] = "egl"
    full_env.update(env)
    proc = subprocess.run(
        cmd, cwd=cwd, env=full_env, capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc


def test_every_example_is_named_in_the_readme():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    examples = sorted(p.name for p in EXAMPLES.iterdir() if p.suffix in (".py", ".sh", ".yaml"))
    assert len(examples) >= 4
    assert [name for name in examples if f"examples/{name}" not in readme] == []


@pytest.mark.slow  # a subprocess with spawned workers
def test_gymnasium_example_runs_as_a_script(tmp_path: Path):
    # The vector env spawns its workers: without the __main__ guard each re-runs the script.
    proc = _run([sys.executable, str(EXAMPLES / "gymnasium_envs.py")], tmp_path)
    lines = proc.stdout.splitlines()
    (state,) = [line for line in lines if line.startswith("Corridor-v0 state: (5,)")]
    # Each reward term by name with its value, all five of them (termination included).
    terms = re.findall(r"(\w+) (-?\d+\.\d+)", state.split(" = ", 1)[1])
    assert [name for name, _ in terms] == [
        "progress",
        "cross_track",
        "heading",
        "smoothness",
        "termination",
    ], state
    assert "Corridor-v0 image: (72, 90, 3) render: (576, 720, 3)" in lines
    assert any(line.startswith("GainTuning-v0 reward: -") for line in lines), proc.stdout
    assert "AsyncVectorEnv: (2, 5) (2,)" in lines
    assert "make_vec: (32, 5) (32,)" in lines
    assert "make_vec GainTuning-v0: GainTuningVectorEnv" in lines


@pytest.mark.slow  # two subprocess runs
def test_faults_example_validates_and_scores_each_fault(tmp_path: Path):
    scenario = str(EXAMPLES / "faults.yaml")
    proc = _run(["agvsim", "validate", scenario], tmp_path)
    assert proc.stdout.strip().endswith(": ok")
    _run(["agvsim", "run", scenario, "--sensor", "analytic", "--out", "out"], tmp_path)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["completed"] is True
    occluded, dimmed = summary["faults"]
    assert (occluded["kind"], dimmed["kind"]) == ("beacon_occluded", "lighting_dim")
    # The dark panel hides beacon 5 from the sensor for the whole window.
    assert occluded["frames_in_window"] == 75
    assert occluded["beacon_measured_frames_in_window"] == 0
    assert dimmed["magnitude"] == 0.3


@pytest.mark.slow
def test_tuning_example_sweeps_tunes_and_runs(tmp_path: Path):
    # Scaled down through the script's knobs; its defaults are the docs' numbers.
    knobs = {"K1": "2:10:2", "K2": "4,12", "SEEDS": "1", "TRIALS": "3", "DURATION": "6"}
    proc = _run(["bash", str(EXAMPLES / "tuning.sh")], tmp_path, **knobs)
    with (tmp_path / "runs/sweep/results.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert {(float(r["control.K1"]), float(r["control.K2"])) for r in rows} == {
        (2.0, 4.0),
        (2.0, 12.0),
        (10.0, 4.0),
        (10.0, 12.0),
    }
    best = json.loads((tmp_path / "runs/tune/best.json").read_text())
    assert best["complete"] == 3 and set(best["best_params"]) == {"control.K1", "control.K2"}
    assert (tmp_path / "runs/best/run.rrd").stat().st_size > 0
    summary = json.loads((tmp_path / "runs/best/summary.json").read_text())
    assert summary["sensor"] == "rendered" and summary["sim_time_s"] == pytest.approx(6.0)
    assert "runs/best: completed" in proc.stdout


@pytest.mark.slow
def test_rl_example_trains_and_compares_with_the_pid(tmp_path: Path):
    _run(["bash", str(EXAMPLES / "rl_baseline.sh")], tmp_path, TIMESTEPS="256", SEEDS="1")
    assert (tmp_path / "runs/rl/ppo_corridor.zip").stat().st_size > 0
    with (tmp_path / "runs/rl/comparison.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["controller"] for r in rows} == {"pid", "ppo"}
    assert len(rows) == 2 * len({r["scenario"] for r in rows})


def _readme_commands(text: str) -> list[str]:
    """The shell commands in the README's code blocks, continuation lines joined."""
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    joined = "\n".join(blocks).replace("\\\n", " ")
    return [line.split("#")[0].strip() for line in joined.splitlines() if line.strip()]


def _guide(*pages: str) -> str:
    """The README and the documentation pages that took over its guide sections."""
    files = [REPO / "README.md", *(REPO / "docs" / p for p in pages)]
    return "\n".join(f.read_text(encoding="utf-8") for f in files)


def test_the_readme_s_runs_have_their_own_out_and_leave_make_run_s_alone():
    readme = _guide("getting-started.md", "sweeps.md", "watching.md")
    runs = [
        c for c in _readme_commands(readme) if c.startswith("agvsim run ") and "--help" not in c
    ]
    assert len(runs) >= 5, runs
    assert [c for c in runs if "--out" not in c] == []
    assert [c for c in runs if "--out runs/paper_corridor" in c] == []


def test_the_readme_names_every_reward_term_and_how_to_pick_an_engine():
    from agvsim.envs.corridor_task import REWARD_WEIGHTS

    readme = _guide("envs.md")
    sentence = readme[readme.index('info["reward_terms"]') :].split(") and sum", 1)[0]
    names = [k.replace("_", "-") for k in REWARD_WEIGHTS]
    assert len(names) == 5 and [n for n in names if n not in sentence] == [], sentence
    assert 'engine="loops"' in readme and "`agvsim.envs.gain_tuning.GainTuningVectorEnv`" in readme
    assert 'gym.make_vec("AgvSim/Corridor-v0", num_envs=32)' in (
        EXAMPLES / "gymnasium_envs.py"
    ).read_text(encoding="utf-8")


def test_the_tuning_example_runs_the_readme_s_recommended_gains():
    readme = _guide("sweeps.md")
    script = (EXAMPLES / "tuning.sh").read_text(encoding="utf-8")
    gains = re.search(r"--set control\.K1=(\S+) --set control\.K2=(\S+) --rerun save", readme)
    assert gains and f"--set control.K1={gains[1]} --set control.K2={gains[2]}" in script
    # They are the best trial of the README's tune command (docs/tuning.md).
    figures = json.loads((REPO / "docs/tuning/metric_discrimination.json").read_text())
    best = figures["tracking_cost_m"]["best"]["gains"]
    assert (float(gains[1]), float(gains[2])) == pytest.approx((best["K1"], best["K2"]), abs=0.01)
