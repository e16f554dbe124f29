"""Sweeps on the local pool and on Ray, resuming, failures, and Optuna tuning."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from agvsim.cli import main
from agvsim.tools.sweep import (
    TIMING_METRICS,
    colour_limits,
    heatmap_figure,
    label_colour,
    read_results,
    run_sweep,
)

from .conftest import SCENARIOS, ray_home

SCENARIO = str(SCENARIOS / "paper_corridor.yaml")
SHORT = ["duration_s=3"]


def _comparable(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_METRICS} for r in rows]


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    args = [
        "sweep",
        SCENARIO,
        "--grid",
        "control.K1=3,6",
        "--grid",
        "control.K2=5,10",
        "--workers",
        "2",
        "--out",
        str(out),
        "--set",
        SHORT[0],
    ]
    assert main(args) == 0
    return out


def test_grid_gives_one_row_per_point_with_its_parameters(local_sweep):
    rows = read_results(local_sweep / "results.csv")
    assert len(rows) == 4
    assert [(r["control.K1"], r["control.K2"]) for r in rows] == [
        ("3", "5"),
        ("3", "10"),
        ("6", "5"),
        ("6", "10"),
    ]
    assert all(r["status"] == "ok" and r["seed"] == "7" for r in rows)
    assert len({r["cross_track_rms_m"] for r in rows}) == 4  # the gains made a difference
    assert (local_sweep / "heatmap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_same_seeds_same_metrics_whatever_the_worker_count(local_sweep, tmp_path):
    rows = run_sweep(
        SCENARIO,
        ["control.K1=3,6", "control.K2=5,10"],
        tmp_path / "one",
        overrides=SHORT,
        workers=1,
        progress=False,
    )
    assert _comparable(read_results(tmp_path / "one" / "results.csv")) == _comparable(
        read_results(local_sweep / "results.csv")
    )
    assert len(rows) == 4


@pytest.mark.slow  # starts Ray
def test_ray_backend_gives_the_same_results(local_sweep, tmp_path, monkeypatch):
    pytest.importorskip("ray")
    monkeypatch.setenv("HOME", str(ray_home(tmp_path / "home")))
    run_sweep(
        SCENARIO,
        ["control.K1=3,6", "control.K2=5,10"],
        tmp_path / "ray",
        overrides=SHORT,
        workers=2,
        backend_name="ray",
        progress=False,
    )
    assert _comparable(read_results(tmp_path / "ray" / "results.csv")) == _comparable(
        read_results(local_sweep / "results.csv")
    )


def test_seeds_repeat_each_point(tmp_path):
    rows = run_sweep(
        SCENARIO, ["control.K2=5,10"], tmp_path, overrides=SHORT, seeds=2, progress=False
    )
    assert [(r["control.K2"], r["seed"]) for r in rows] == [(5, 7), (5, 8), (10, 7), (10, 8)]


class _Killed(BaseException):
    """A hard kill in the middle of a run: nothing in the sweep handles it."""


@pytest.mark.parametrize("stop", ["ctrl_c", "kill"])
def test_interrupted_sweep_resumes_and_skips_what_is_done(tmp_path, monkeypatch, stop):
    # The sweep stops during its second batch of two runs (a worker's share is cut in two), at
    # the same point every time (in-process, one worker): on Ctrl-C it writes what it has;
    # killed, results.csv holds the rows appended as each batch finished. Either way the same
    # sweep again runs only the other two.
    import agvsim.tools.runner

    real = agvsim.tools.runner.run_batch
    ran: list[list[float]] = []
    interrupt = {"ctrl_c": KeyboardInterrupt, "kill": _Killed}[stop]

    def stop_during_the_second_batch(scenarios, **kwargs):
        ran.append([s.control.K1 for s in scenarios])
        if interrupt is not None and len(ran) == 2:
            raise interrupt
        return real(scenarios, **kwargs)

    monkeypatch.setattr(agvsim.tools.runner, "run_batch", stop_during_the_second_batch)
    out = tmp_path / "resume"
    grid = ["control.K1=2:8:4"]
    with pytest.raises(interrupt) as stopped:
        run_sweep(SCENARIO, grid, out, overrides=["duration_s=2"], workers=1, progress=False)
    if stop == "ctrl_c":
        assert "2 of 4 runs kept" in str(stopped.value)
    first = read_results(out / "results.csv")
    assert [(r["point"], r["status"]) for r in first] == [("0", "ok"), ("1", "ok")]
    assert ran == [[2.0, 4.0], [6.0, 8.0]]
    ran.clear()
    interrupt = None
    rows = run_sweep(SCENARIO, grid, out, overrides=["duration_s=2"], workers=1, progress=False)
    assert ran == [[6.0], [8.0]]  # the two that had not finished, and only they
    assert [int(r["point"]) for r in rows] == [0, 1, 2, 3]
    assert all(r["status"] == "ok" for r in rows)
    again = read_results(out / "results.csv")
    assert [r["point"] for r in again] == ["0", "1", "2", "3"]
    assert again[:2] == first  # the first runs' rows as they were, wall time and all


def test_a_failing_point_is_recorded_and_the_sweep_goes_on(tmp_path, capsys, monkeypatch):
    # Every input that can fail is refused before the sweep starts; a run failing mid-way
    # (here: a simulated crash for K1 = 7 at its fifth tick, in-process with one worker, in the
    # same batch as K1 = 6) is recorded, and the other run of its batch goes on.
    import agvsim.loop

    real = agvsim.loop.Loop.decide

    def crash_for_k1_7(self, *args):
        if self.scenario.control.K1 == 7 and self.ticks == 5:
            raise RuntimeError("simulated crash in the decision")
        return real(self, *args)

    # A tick's decision, alone or in a batch (a batch observes its runs at once).
    monkeypatch.setattr(agvsim.loop.Loop, "decide", crash_for_k1_7)
    args = [
        "sweep",
        SCENARIO,
        "--grid",
        "control.K1=6,7",
        "--out",
        str(tmp_path),
        "--set",
        "duration_s=2",
        "--workers",
        "1",
    ]
    assert main(args) == 0
    rows = read_results(tmp_path / "results.csv")
    assert [r["status"] for r in rows] == ["ok", "error"]
    assert "decision" in rows[1]["error"] and rows[1]["cross_track_rms_m"] == ""
    assert "1 failed" in capsys.readouterr().out


def test_a_row_of_a_batched_sweep_is_agvsim_run_of_its_point_and_seed(tmp_path):
    # The batch of a worker's share is a set of single runs: the row for (K1, K2, seed) is
    # `agvsim run --set control.K1=... --set control.K2=... --seed ...`'s summary.
    rows = run_sweep(
        SCENARIO,
        ["control.K1=3,6", "control.K2=5"],
        tmp_path / "sweep",
        overrides=SHORT,
        seeds=2,
        workers=1,
        progress=False,
    )
    row = rows[3]
    assert (row["control.K1"], row["seed"]) == (6, 8)
    out = tmp_path / "run"
    args = ["run", SCENARIO, "--sensor", "analytic", "--out", str(out), "--seed", "8"]
    args += ["--set", SHORT[0], "--set", "control.K1=6", "--set", "control.K2=5"]
    assert main(args) == 0
    from agvsim.tools.sweep import _flatten

    summary = json.loads((out / "summary.json").read_text())
    expected = {}
    for k, v in summary.items():
        if k not in ("versions", "mujoco_warnings", *TIMING_METRICS):
            expected.update(_flatten(k, v))
    assert {k: row[k] for k in expected} == expected
    assert row["localisation_rms_m"] > 0


def test_bad_grid_is_bad_input(tmp_path, capsys):
    assert main(["sweep", SCENARIO, "--grid", "control.K1", "--out", str(tmp_path)]) == 2
    assert main(["sweep", SCENARIO, "--grid", "control.K9=1,2", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--grid" in err and "control.K9" in err
    assert not (tmp_path / "results.csv").exists()


@pytest.mark.slow  # a study on 2 spawned workers, ~15 s
def test_tune_writes_its_study_and_the_best_gains(tmp_path, capsys):
    pytest.importorskip("optuna")
    args = [
        "tune",
        SCENARIO,
        "--trials",
        "4",
        "--workers",
        "2",
        "--out",
        str(tmp_path),
        "--set",
        "duration_s=6",
    ]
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

    run_sweep(
        SCENARIO,
        ["control.K2=5,10"],
        tmp_path,
        overrides=["duration_s=1"],
        rerun=True,
        progress=False,
    )
    files = sorted((tmp_path / "recordings").glob("*.rrd"))
    assert [f.name for f in files] == ["point0000_seed7.rrd", "point0001_seed7.rrd"]
    ids = {RrdReader(f).recordings()[0].recording_id for f in files}
    assert ids == {"sweep-paper_corridor-0-7", "sweep-paper_corridor-1-7"}


@pytest.mark.slow  # a study in an RDB, ~10 s
def test_tune_takes_an_rdb_storage_url(tmp_path):
    pytest.importorskip("optuna")
    url = f"sqlite:///{tmp_path / 'study.db'}"
    args = [
        "tune",
        SCENARIO,
        "--trials",
        "2",
        "--storage",
        url,
        "--out",
        str(tmp_path),
        "--set",
        "duration_s=6",
        "--sampler",
        "grid",
        "--grid-points",
        "2",
    ]
    assert main(args) == 0
    assert (tmp_path / "study.db").stat().st_size > 0
    assert not (tmp_path / "study.journal").exists()
    assert json.loads((tmp_path / "best.json").read_text())["storage"] == url


def test_sweeps_draw_each_run_s_world_from_its_seed(tmp_path):
    args = [
        "sweep",
        str(SCENARIOS / "robustness.yaml"),
        "--grid",
        "control.K1=6",
        "--seeds",
        "2",
        "--set",
        "duration_s=1",
        "--set",
        "randomisation={light_scale: [0.5, 1.5]}",
        "--set",
        "faults=[{kind: latency_spike, onset_s: 0.2, duration_s: 0.4}]",
        "--workers",
        "1",
    ]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    a, b = (read_results(tmp_path / d / "results.csv") for d in "ab")
    scales = [float(r["randomisation.light_scale"]) for r in a]
    assert scales[0] != scales[1] and all(0.5 <= x <= 1.5 for x in scales)
    assert scales == [float(r["randomisation.light_scale"]) for r in b]
    assert all(r["faults[0].kind"] == "latency_spike" for r in a)


@pytest.fixture
def sweep_process():
    """Starts ``python -m agvsim sweep`` in its own process group; kills the group at the end."""
    procs: list[subprocess.Popen] = []

    def start(cmd: list[str], sigint_ignored: bool = False) -> subprocess.Popen:
        # sigint_ignored: started as a script's background command (``agvsim sweep … &`` in a
        # shell without job control), which inherits SIGINT ignored.
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
            if sigint_ignored
            else None,
        )
        procs.append(proc)
        return proc

    yield start
    for proc in procs:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the sweep and any worker it left
        except ProcessLookupError:
            pass
        proc.communicate()


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.parametrize("to", ["group", "parent"])
def test_ctrl_c_stops_the_sweep_keeps_what_finished_and_the_rerun_does_the_rest(
    tmp_path, sweep_process, to
):
    # "group": Ctrl-C on a terminal (the sweep and its workers get SIGINT); "parent": `kill -INT`
    # or a scheduler's `timeout -s INT` (the sweep alone gets it).
    out = tmp_path / "ctrl_c"
    cmd = [
        sys.executable,
        "-m",
        "agvsim",
        "sweep",
        SCENARIO,
        "--grid",
        "control.K1=2:8:4",
        "--set",
        "duration_s=30",
        "--workers",
        "2",
        "--out",
        str(out),
    ]
    # "parent" as a scheduler or a script would: started in the background, SIGINT ignored.
    proc = sweep_process(cmd, sigint_ignored=to == "parent")
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and not read_results(out / "results.csv"):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    seen = read_results(out / "results.csv")
    assert seen, "no run finished in time"
    if to == "group":
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=15)  # a bound, not a timing assertion
    assert proc.returncode == 130, err
    kept = read_results(out / "results.csv")
    assert len(seen) <= len(kept) < 4  # every run that had finished, and it did stop early
    assert {r["point"] for r in seen} <= {r["point"] for r in kept}
    lines = [line for line in err.splitlines() if "kept" in line]
    assert len(lines) == 1, err
    assert "agvsim: interrupted" not in err, err  # one line, not two
    assert "Traceback" not in err and "Warning" not in err, err  # no noise from stopped workers
    assert f"{len(kept)} of 4 runs kept" in lines[0] and "same command again" in lines[0]
    # The workers went with it (none left running a simulation in the background).
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and _group_alive(proc.pid):
        time.sleep(0.1)
    assert not _group_alive(proc.pid)
    if to == "parent":
        return  # resuming is the same either way
    # Re-running resumes: the kept runs are not run again.
    rerun = sweep_process(cmd)
    _, err = rerun.communicate(timeout=300)
    assert rerun.returncode == 0, err
    rows = read_results(out / "results.csv")
    assert [r["point"] for r in rows] == ["0", "1", "2", "3"]
    assert all(r["status"] == "ok" for r in rows)
    for old in kept:  # even the wall time is the first sweep's
        new = next(r for r in rows if r["point"] == old["point"])
        assert new["wall_time_s"] == old["wall_time_s"]


def test_progress_shows_on_a_terminal_and_not_in_a_pipe(tmp_path, monkeypatch, capsys):
    import fcntl
    import pty
    import struct
    import termios

    args = [SCENARIO, ["control.K2=5,10"]]
    kwargs = {"overrides": ["duration_s=1"], "workers": 1}
    run_sweep(*args, tmp_path / "pipe", **kwargs)  # stderr is pytest's capture: not a TTY
    assert "2/2" not in capsys.readouterr().err
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))  # 80 x 24
    with os.fdopen(slave, "w") as tty:
        monkeypatch.setattr(sys, "stderr", tty)
        run_sweep(*args, tmp_path / "tty", **kwargs)
    monkeypatch.undo()
    shown = b""
    while True:  # the slave is closed: read what the bar wrote until the pty runs dry
        try:
            chunk = os.read(master, 4096)
        except OSError:
            break
        if not chunk:
            break
        shown += chunk
    os.close(master)
    assert b"2/2" in shown and b"run/s" in shown


# 5 x 4 gains with one point far out (41 cm) and one failed point.
HEAT_GRIDS = [("control.K1", [2, 4, 6, 8, 10]), ("control.K2", [5, 10, 15, 20])]
HEAT_ROWS = [
    {
        "point": p,
        "seed": 7,
        "status": "error" if p == 7 else "ok",
        "cross_track_rms_m": "" if p == 7 else (0.41 if p == 3 else 0.02 + 0.002 * p),
    }
    for p in range(20)
]


@pytest.fixture
def heat_figure():
    import matplotlib.pyplot as plt

    fig = heatmap_figure(
        HEAT_GRIDS, HEAT_ROWS, "paper_corridor (paper_corridor.yaml)", "cross_track_rms_m"
    )
    yield fig
    plt.close(fig)


def _cell_labels(fig):
    return {t.get_text(): t.get_color() for t in fig.axes[0].texts}


def test_heatmap_scale_ignores_one_outlier_and_marks_it(heat_figure):
    fig = heat_figure
    low, high = fig.axes[0].images[0].get_clim()
    assert (low, high) == pytest.approx((2.0, 5.8))  # the other 18 cells span the colours
    labels = _cell_labels(fig)
    assert "41.0▲" in labels and "failed" in labels and len(labels) == 20
    assert colour_limits(np.linspace(1.0, 5.0, 20)) == (1.0, 5.0)  # nothing to clip: all of it


def test_heatmap_labels_contrast_with_their_cells_and_the_title_names_metric_scenario(heat_figure):
    fig = heat_figure
    labels = _cell_labels(fig)
    assert labels["2.0"] == "black"  # the lowest: yellow in viridis_r
    assert labels["5.8"] == "white" and labels["41.0▲"] == "white"  # dark purple
    assert labels["failed"] == "black"  # light grey
    assert label_colour((1.0, 1.0, 0.0, 1.0)) == "black"
    assert label_colour((0.27, 0.0, 0.33, 1.0)) == "white"
    title = fig.axes[0].get_title()
    assert "Cross-track RMS (cm)" in title and "paper_corridor" in title
