"""Sweeps on the local pool and on Ray, resuming, failures, and Optuna tuning."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from agvsim.cli import main
from agvsim.sweep import TIMING_METRICS, read_results, run_sweep

from .conftest import SCENARIOS

SCENARIO = str(SCENARIOS / "paper_corridor.yaml")
SHORT = ["duration_s=3"]


def _comparable(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_METRICS} for r in rows]


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    args = ["sweep", SCENARIO, "--grid", "control.K1=3,6", "--grid", "control.K2=5,10",
            "--workers", "2", "--out", str(out), "--set", SHORT[0]]  # fmt: skip
    assert main(args) == 0
    return out


def test_grid_gives_one_row_per_point_with_its_parameters(local_sweep):
    rows = read_results(local_sweep / "results.csv")
    assert len(rows) == 4
    assert [(r["control.K1"], r["control.K2"]) for r in rows] == [
        ("3", "5"), ("3", "10"), ("6", "5"), ("6", "10"),
    ]  # fmt: skip
    assert all(r["status"] == "ok" and r["seed"] == "7" for r in rows)
    assert len({r["cross_track_rms_m"] for r in rows}) == 4  # the gains made a difference
    assert (local_sweep / "heatmap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_same_seeds_same_metrics_whatever_the_worker_count(local_sweep, tmp_path):
    rows = run_sweep(SCENARIO, ["control.K1=3,6", "control.K2=5,10"], tmp_path / "one",
                     overrides=SHORT, workers=1, progress=False)  # fmt: skip
    assert _comparable(read_results(tmp_path / "one" / "results.csv")) == _comparable(
        read_results(local_sweep / "results.csv")
    )
    assert len(rows) == 4


def test_ray_backend_gives_the_same_results(local_sweep, tmp_path):
    pytest.importorskip("ray")
    run_sweep(SCENARIO, ["control.K1=3,6", "control.K2=5,10"], tmp_path / "ray", overrides=SHORT,
              workers=2, backend_name="ray", progress=False)  # fmt: skip
    assert _comparable(read_results(tmp_path / "ray" / "results.csv")) == _comparable(
        read_results(local_sweep / "results.csv")
    )


def test_seeds_repeat_each_point(tmp_path):
    rows = run_sweep(SCENARIO, ["control.K2=5,10"], tmp_path, overrides=SHORT, seeds=2,
                     progress=False)  # fmt: skip
    assert [(r["control.K2"], r["seed"]) for r in rows] == [(5, 7), (5, 8), (10, 7), (10, 8)]


def test_interrupted_sweep_resumes_and_skips_what_is_done(tmp_path):
    out = tmp_path / "resume"
    cmd = [sys.executable, "-m", "agvsim", "sweep", SCENARIO, "--grid", "control.K1=2:8:4",
           "--set", "duration_s=6", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(read_results(out / "results.csv")) < 1:
        time.sleep(0.2)
    proc.kill()
    proc.wait()
    first = read_results(out / "results.csv")
    assert 1 <= len(first) < 4  # interrupted part-way
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    rows = read_results(out / "results.csv")
    assert [r["point"] for r in rows] == ["0", "1", "2", "3"]
    for old in first:  # not run again: even the wall time is the first run's
        assert (
            next(r for r in rows if r["point"] == old["point"])["wall_time_s"] == old["wall_time_s"]
        )


def test_a_failing_point_is_recorded_and_the_sweep_goes_on(tmp_path, capsys, monkeypatch):
    # Every input that can fail is refused before the sweep starts; a run failing mid-way
    # (here: a simulated crash for K1 = 7, in-process with one worker) is recorded.
    import agvsim.runner

    real = agvsim.runner.run_scenario

    def crash_for_k1_7(scenario, **kwargs):
        if scenario.control.K1 == 7:
            raise RuntimeError("simulated crash in faults")
        return real(scenario, **kwargs)

    monkeypatch.setattr(agvsim.runner, "run_scenario", crash_for_k1_7)
    args = ["sweep", SCENARIO, "--grid", "control.K1=6,7", "--out", str(tmp_path),
            "--set", "duration_s=2", "--workers", "1"]  # fmt: skip
    assert main(args) == 0
    rows = read_results(tmp_path / "results.csv")
    assert [r["status"] for r in rows] == ["ok", "error"]
    assert "faults" in rows[1]["error"] and rows[1]["cross_track_rms_m"] == ""
    assert "1 failed" in capsys.readouterr().out


def test_bad_grid_is_bad_input(tmp_path, capsys):
    assert main(["sweep", SCENARIO, "--grid", "control.K1", "--out", str(tmp_path)]) == 2
    assert main(["sweep", SCENARIO, "--grid", "control.K9=1,2", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--grid" in err and "control.K9" in err
    assert not (tmp_path / "results.csv").exists()


def test_tune_writes_its_study_and_the_best_gains(tmp_path, capsys):
    pytest.importorskip("optuna")
    args = ["tune", SCENARIO, "--trials", "4", "--workers", "2", "--out", str(tmp_path),
            "--set", "duration_s=4"]  # fmt: skip
    assert main(args) == 0
    best = json.loads((tmp_path / "best.json").read_text())
    assert set(best["best_params"]) == {"control.K1", "control.K2"}
    assert 0 <= best["best_params"]["control.K1"] <= 20
    assert best["trials"] == 4 and best["complete"] >= 1
    assert (tmp_path / "study.journal").stat().st_size > 0
    assert (tmp_path / "history.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = capsys.readouterr().out
    assert "best of" in out and "agvsim run" in out
    # Re-running continues the same study rather than starting over.
    assert main([*args[:3], "6", *args[4:]]) == 0
    assert json.loads((tmp_path / "best.json").read_text())["trials"] == 6
    with open(tmp_path / "study.journal") as f:
        assert sum(1 for _ in f) > 10


def test_sweep_saves_one_recording_per_run_with_its_own_id(tmp_path):
    from rerun.chunk import RrdReader

    run_sweep(SCENARIO, ["control.K2=5,10"], tmp_path, overrides=["duration_s=1"], rerun=True,
              progress=False)  # fmt: skip
    files = sorted((tmp_path / "recordings").glob("*.rrd"))
    assert [f.name for f in files] == ["point0000_seed7.rrd", "point0001_seed7.rrd"]
    ids = {RrdReader(f).recordings()[0].recording_id for f in files}
    assert ids == {"sweep-paper_corridor-0-7", "sweep-paper_corridor-1-7"}


def test_tune_takes_an_rdb_storage_url(tmp_path):
    pytest.importorskip("optuna")
    url = f"sqlite:///{tmp_path / 'study.db'}"
    args = ["tune", SCENARIO, "--trials", "2", "--storage", url, "--out", str(tmp_path),
            "--set", "duration_s=2", "--sampler", "grid", "--grid-points", "2"]  # fmt: skip
    assert main(args) == 0
    assert (tmp_path / "study.db").stat().st_size > 0
    assert not (tmp_path / "study.journal").exists()
    assert json.loads((tmp_path / "best.json").read_text())["storage"] == url


def test_sweeps_draw_each_run_s_world_from_its_seed(tmp_path):
    args = ["sweep", str(SCENARIOS / "robustness.yaml"), "--grid", "control.K1=6", "--seeds", "2",
            "--set", "duration_s=1", "--set", "randomisation={light_scale: [0.5, 1.5]}",
            "--set", "faults=[{kind: latency_spike, onset_s: 0.2, duration_s: 0.4}]",
            "--workers", "1"]  # fmt: skip
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    a, b = (read_results(tmp_path / d / "results.csv") for d in "ab")
    scales = [float(r["randomisation.light_scale"]) for r in a]
    assert scales[0] != scales[1] and all(0.5 <= x <= 1.5 for x in scales)
    assert scales == [float(r["randomisation.light_scale"]) for r in b]
    assert all(r["faults[0].kind"] == "latency_spike" for r in a)
