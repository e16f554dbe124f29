"""What a crash leaves: kill -9 of tune, torn journals and results.csv files, SIGTERM, partials.

The kill -9 tests kill real process groups once they have written progress; the torn-file tests
cut real files at real byte offsets.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agvsim.cli import main
from agvsim.tools.sweep import read_results

from .conftest import REPO, SCENARIOS

SCENARIO = str(SCENARIOS / "paper_corridor.yaml")
STUDY = "agvsim-paper_corridor"


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _agvsim(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "agvsim", *args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, workers included
        **kw,
    )


def _trials(out: Path):
    optuna = pytest.importorskip("optuna")
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    storage = JournalStorage(JournalFileBackend(str(out / "study.journal")))
    return optuna.load_study(study_name=STUDY, storage=storage).trials


def _states(out: Path) -> list[str]:
    """The trials' states; a running trial counts once it has recorded its worker and params."""
    try:
        trials = _trials(out)
    except Exception:  # not created yet
        return []
    return [
        "ASKING" if t.state.name == "RUNNING" and not (t.params and t.user_attrs) else t.state.name
        for t in trials
    ]


# --- item 1: tune after kill -9 -------------------------------------------------------------------


@pytest.mark.slow
def test_tune_resumed_after_kill_9_finishes_every_trial_and_leaves_none_running(tmp_path, capsys):
    pytest.importorskip("optuna")
    out = tmp_path / "tune"
    # Twelve trials: tune asks TRIALS_PER_WORKER (4) a worker at a time, so the first round's
    # eight complete together and the second round's four are the ones running at the kill.
    args = ["tune", SCENARIO, "--trials", "12", "--workers", "2", "--set", "duration_s=6"]
    proc = _agvsim(*args, "--out", str(out))
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline:
            states = _states(out)
            if states.count("COMPLETE") >= 2 and "RUNNING" in states and "ASKING" not in states:
                break
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        else:
            pytest.fail("the study never had a trial running after two completed")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    running = [t.number for t in _trials(out) if t.state.name == "RUNNING"]
    assert running, "kill -9 left no trial running: nothing to recover"
    assert main([*args, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    recovered = [line for line in captured.err.splitlines() if "recovered trial" in line]
    assert len(recovered) == 1, captured.err
    assert all(f"#{n}" in recovered[0] for n in running), recovered[0]
    trials = _trials(out)
    assert [t for t in trials if t.state.name == "RUNNING"] == []
    assert sum(t.state.name == "COMPLETE" for t in trials) == 12
    assert json.loads((out / "best.json").read_text())["complete"] == 12
    assert "best of 12 completed trials" in captured.out
    # The stale trials' parameters were run again.
    params = {n: trials[n].params for n in running}
    retries = [t for t in trials if t.system_attrs.get("failed_trial") in params]
    assert sorted(t.system_attrs["failed_trial"] for t in retries) == sorted(running)
    assert all(t.params == params[t.system_attrs["failed_trial"]] for t in retries)


# --- item 2: a torn or damaged journal ------------------------------------------------------------


def _tuned(out: Path, trials: int) -> None:
    proc = _agvsim(
        "tune", SCENARIO, "--trials", str(trials), "--set", "duration_s=6", "--out", str(out)
    )
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err


def test_a_torn_last_journal_record_is_dropped_and_the_study_goes_on(tmp_path, capsys):
    pytest.importorskip("optuna")
    out = tmp_path / "tune"
    _tuned(out, 2)
    journal = out / "study.journal"
    data = journal.read_bytes()
    last = data.rstrip(b"\n").rfind(b"\n") + 1
    cut = last + (len(data) - last) // 2  # half-way through the last record
    os.truncate(journal, cut)
    args = ["tune", SCENARIO, "--trials", "3", "--set", "duration_s=6", "--out", str(out)]
    assert main(args) == 0
    err = capsys.readouterr().err
    notice = [line for line in err.splitlines() if "torn" in line]
    lineno = data[:last].count(b"\n") + 1
    assert len(notice) == 1 and f"{journal}: line {lineno}: dropped a torn" in notice[0], err
    assert "Traceback" not in err
    # The file is whole again: every line a record, and the study reads back with 3 trials done.
    assert all(json.loads(line) for line in journal.read_bytes().splitlines())
    assert sum(t.state.name == "COMPLETE" for t in _trials(out)) == 3


@pytest.mark.parametrize("damage", ["garbage", "cut_mid_file", "binary"])
def test_a_journal_damaged_elsewhere_is_bad_input_naming_the_line_and_is_not_written(
    tmp_path, capsys, damage
):
    pytest.importorskip("optuna")
    out = tmp_path / "tune"
    assert (
        main(["tune", SCENARIO, "--trials", "1", "--set", "duration_s=6", "--out", str(out)]) == 0
    )
    journal = out / "study.journal"
    lines = journal.read_bytes().splitlines(keepends=True)
    assert len(lines) > 3
    if damage == "garbage":
        lines[2] = b"this is not json\n"
    elif damage == "cut_mid_file":
        lines[2] = lines[2][: len(lines[2]) // 2] + b"\n"
    else:
        lines[2] = b"\x00\xff\xfe\x9c binary\n"
    journal.write_bytes(b"".join(lines))
    before = journal.read_bytes()
    args = ["tune", SCENARIO, "--trials", "2", "--set", "duration_s=6", "--out", str(out)]
    assert main(args) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"agvsim: {journal}: line 3: damaged"), line
    assert journal.read_bytes() == before


# --- item 3: a torn or damaged results.csv --------------------------------------------------------

SWEEP = ["sweep", SCENARIO, "--grid", "control.K1=2,4,6", "--set", "duration_s=1", "--workers", "1"]


def test_a_torn_last_results_row_is_run_again(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main([*SWEEP, "--out", str(out)]) == 0
    capsys.readouterr()
    results = out / "results.csv"
    whole = read_results(results)
    data = results.read_bytes()
    last = data.rstrip(b"\n").rfind(b"\n") + 1
    os.truncate(results, last + (len(data) - last) // 3)  # a third of the last row written
    assert main([*SWEEP, "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert sum("torn" in line for line in err.splitlines()) == 1, err
    assert f"{results}: line 4: dropped a torn last row" in err
    rows = read_results(results)
    assert [r["point"] for r in rows] == ["0", "1", "2"]
    assert all(r["status"] == "ok" and r["cross_track_rms_m"] for r in rows)
    assert rows[2]["cross_track_rms_m"] == whole[2]["cross_track_rms_m"]  # the run again


@pytest.mark.parametrize("damage", ["garbage", "no_header", "binary"])
def test_a_results_csv_damaged_elsewhere_is_bad_input_naming_the_row(tmp_path, capsys, damage):
    out = tmp_path / "sweep"
    assert main([*SWEEP, "--out", str(out)]) == 0
    capsys.readouterr()
    results = out / "results.csv"
    lines = results.read_bytes().splitlines(keepends=True)
    if damage == "garbage":
        lines[2], row = b"garbage\n", 3
    elif damage == "no_header":
        lines, row = lines[1:], 1
    else:
        lines[1], row = b"0,0,\x00\x00\xff,ok\n", 2
    results.write_bytes(b"".join(lines))
    before = results.read_bytes()
    assert main([*SWEEP, "--out", str(out)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"agvsim: {results}: row {row}: damaged"), line
    assert results.read_bytes() == before


# --- item 4: SIGTERM, partial folders left by a dead process, a storage that is down ----------

DEMO = str(SCENARIOS / "manual_demo.yaml")


def test_sigterm_stops_a_run_and_cleans_up_like_ctrl_c(tmp_path):
    out = tmp_path / "run"
    proc = _agvsim(
        "run", DEMO, "--sensor", "analytic", "--set", "duration_s=900", "--out", str(out)
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(tmp_path.glob(".run.partial-*")):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    assert list(tmp_path.glob(".run.partial-*")), "the run never started writing"
    time.sleep(1.0)  # well into the run
    os.killpg(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # neither the partial folder nor an --out


def test_an_interrupt_a_library_wrapped_still_ends_with_130(monkeypatch, capsys):
    """A SIGTERM whose handler ran inside numba's boxing comes back as a SystemError: still 130."""
    from agvsim import commands

    def interrupted_inside_a_kernel(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as e:
            raise SystemError("CPUDispatcher returned a result with an exception set") from e

    monkeypatch.setattr(commands, "cmd_schema", interrupted_inside_a_kernel)
    assert main(["schema"]) == 130
    assert capsys.readouterr().err.strip() == "agvsim: interrupted"


def test_partial_folders_whose_process_is_gone_are_removed_on_start(tmp_path, capsys):
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f".run.partial-{dead.pid}"
    (stale / "sub").mkdir(parents=True)
    (stale / "sub" / "summary.json").write_text("{}")
    live = tmp_path / ".run.partial-1"  # pid 1 is always there: not ours to remove
    live.mkdir()
    out = tmp_path / "run"
    assert main(["run", DEMO, "--sensor", "none", "--set", "duration_s=1", "--out", str(out)]) == 0
    assert not stale.exists() and live.exists() and (out / "summary.json").exists()


@pytest.mark.parametrize(
    "url", ["postgresql://agvsim@127.0.0.1:1/agvsim", "mysql://agvsim@127.0.0.1:1/agvsim"]
)
def test_a_storage_that_cannot_be_reached_leaves_no_out_behind(tmp_path, capsys, url):
    pytest.importorskip("optuna")
    out = tmp_path / "tune"
    args = ["tune", SCENARIO, "--trials", "1", "--set", "duration_s=6", "--storage", url]
    assert main([*args, "--out", str(out)]) == 2
    assert "--storage" in _one_line(capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_an_rdb_study_recovers_a_stale_trial_of_another_machine_by_its_heartbeat(
    tmp_path, capsys, monkeypatch
):
    # Optuna's own mechanism: a trial whose heartbeat stopped (a process on another machine that
    # died) is failed after the grace period and queued again by RetryHeartbeatStaleTrialCallback.
    optuna = pytest.importorskip("optuna")
    import agvsim.tools.tune as tune

    monkeypatch.setattr(tune, "HEARTBEAT_S", 1)
    monkeypatch.setattr(tune, "GRACE_S", 1)
    url = f"sqlite:///{tmp_path / 'study.db'}"
    args = ["tune", SCENARIO, "--set", "duration_s=6", "--storage", url, "--out", str(tmp_path)]
    assert main([*args, "--trials", "1"]) == 0
    storage = tune.open_storage(optuna, url, tmp_path)
    study = optuna.load_study(study_name=STUDY, storage=storage)
    dists = {
        "control.K1": optuna.distributions.FloatDistribution(0, 20),
        "control.K2": optuna.distributions.FloatDistribution(0, 40),
    }
    with tune.quiet_experimental():
        lost = study.ask(dists)
    lost.set_user_attr("worker", "another-machine:4242")  # not this host: no pid to check
    storage.record_heartbeat(lost._trial_id)
    time.sleep(2.5)  # past the grace period
    capsys.readouterr()
    assert main([*args, "--trials", "3"]) == 0
    err = capsys.readouterr().err
    assert f"recovered trial #{lost.number}," in err, err
    trials = optuna.load_study(study_name=STUDY, storage=storage).trials
    assert sum(t.state.name == "COMPLETE" for t in trials) == 3
    assert [t.state.name for t in trials if t.number == lost.number] == ["FAIL"]
    (retry,) = [t for t in trials if t.system_attrs.get("failed_trial") == lost.number]
    assert retry.params == lost.params and retry.state.name == "COMPLETE"
