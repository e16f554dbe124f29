"""``agvsim tune``: grid studies, refused inputs and studies, progress, a PostgreSQL study."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import pwd
import re
import shutil
import struct
import subprocess
import sys
import tempfile
import termios
from pathlib import Path

import pytest

from agvsim.cli import main
from agvsim.tools.tune import METRICS, run_tune

from .conftest import REPO, SCENARIOS

optuna = pytest.importorskip("optuna")

SCENARIO = str(SCENARIOS / "paper_corridor.yaml")
STUDY = "agvsim-paper_corridor"
SHORT = ["--set", "duration_s=6"]  # the default metric scores the run after its first 5 s


def _tune(out: Path, *extra: str) -> list[str]:
    return ["tune", SCENARIO, "--out", str(out), *SHORT, *extra]


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# --- item 2: a grid study that is exhausted ends cleanly ------------------------------------------


def test_an_exhausted_grid_study_ends_with_best_json_and_resumes(tmp_path, capsys):
    args = _tune(tmp_path, "--sampler", "grid", "--grid-points", "2", "--trials", "6")
    assert main(args) == 0
    best = json.loads((tmp_path / "best.json").read_text())
    assert best["trials"] == best["complete"] == best["grid_size"] == 4
    assert "the grid is exhausted" in capsys.readouterr().out
    study = optuna.load_study(study_name=STUDY, storage=_journal(tmp_path))
    points = {(t.params["control.K1"], t.params["control.K2"]) for t in study.trials}
    assert points == {(k1, k2) for k1 in (0.0, 20.0) for k2 in (0.0, 40.0)}
    # Re-running on the same --out (even asking for more trials) finds the grid done.
    assert main([*args[:-1], "10"]) == 0
    assert json.loads((tmp_path / "best.json").read_text()) == best
    assert len(optuna.load_study(study_name=STUDY, storage=_journal(tmp_path)).trials) == 4


def _journal(out: Path):
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    return JournalStorage(JournalFileBackend(str(out / "study.journal")))


# --- item 5: a different study in the same place is refused ---------------------------------------


def test_a_study_of_another_metric_or_range_is_refused_in_the_same_out(tmp_path, capsys):
    assert main(_tune(tmp_path, "--trials", "2")) == 0
    before = (tmp_path / "best.json").read_text()
    capsys.readouterr()
    # Another metric.
    assert main(_tune(tmp_path, "--trials", "3", "--metric", "localisation_rms_m")) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"{tmp_path}: --out: holds a different study" in line
    assert "--metric tracking_cost_m, not --metric localisation_rms_m" in line
    # A narrower range of K1.
    assert (
        main(
            _tune(
                tmp_path, "--trials", "3", "--param", "control.K1=2:5", "--param", "control.K2=0:40"
            )
        )
        == 2
    )
    line = _one_line(capsys.readouterr().err)
    assert "--param control.K1=0:20 control.K2=0:40, not --param control.K1=2:5" in line
    # Other --set values (the resolved scenario differs).
    assert main([*_tune(tmp_path, "--trials", "3"), "--set", "control.K1=3"]) == 2
    assert "another scenario or other --set values" in _one_line(capsys.readouterr().err)
    # Nothing ran and nothing was overwritten; the same study still continues.
    assert (tmp_path / "best.json").read_text() == before
    assert len(optuna.load_study(study_name=STUDY, storage=_journal(tmp_path)).trials) == 2
    assert main(_tune(tmp_path, "--trials", "3")) == 0
    assert json.loads((tmp_path / "best.json").read_text())["trials"] == 3


# --- item 7: an unknown metric is refused before any trial runs -----------------------------------


def test_an_unknown_metric_is_refused_up_front_naming_the_valid_ones(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(_tune(out, "--trials", "3", "--metric", "cross_track_rm")) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("agvsim: --metric: cross_track_rm: unknown metric; expected one of ")
    assert all(m in line for m in METRICS)
    assert not out.exists()  # refused before the study was created or any run started
    # A perception metric with no sensor is null in every run: refused too.
    assert (
        main(_tune(out, "--trials", "3", "--metric", "localisation_rms_m", "--sensor", "none")) == 2
    )
    assert "without a sensor" in _one_line(capsys.readouterr().err)
    assert not out.exists()


def test_every_tunable_metric_is_a_number_in_a_run_s_summary(tmp_path):
    from agvsim.scenario import load_scenario
    from agvsim.tools.runner import run_scenario

    summary = run_scenario(load_scenario(SCENARIO, ["duration_s=6"]), sensor="analytic").summary
    assert {m: type(summary.get(m)).__name__ for m in METRICS} == {
        m: type(summary[m]).__name__ for m in METRICS if isinstance(summary[m], int | float)
    }


# --- item 4: a storage whose driver is not installed ----------------------------------------------


def test_a_postgresql_storage_without_its_driver_names_the_extra(tmp_path, capsys, monkeypatch):
    # The driver is installed here (the 'postgres' extra); None in sys.modules makes its import
    # fail as it does where it is not.
    monkeypatch.setitem(sys.modules, "psycopg", None)
    url = "postgresql://agvsim:secret@127.0.0.1:1/agvsim"
    assert main(_tune(tmp_path, "--trials", "1", "--storage", url)) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("agvsim: --storage: postgresql://agvsim:***@127.0.0.1:1/agvsim: ")
    assert "the database driver 'psycopg' is not installed" in line
    assert "pip install 'agvsim[postgres]'" in line and "secret" not in line


def test_a_storage_with_a_driver_that_is_not_installed_names_it(tmp_path, capsys):
    assert main(_tune(tmp_path, "--trials", "1", "--storage", "postgresql+pg8000://h/db")) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--storage: postgresql+pg8000://h/db: the database driver 'pg8000' is not installed" in (
        line
    )


def test_a_storage_that_cannot_be_reached_or_parsed_is_bad_input(tmp_path, capsys):
    missing = tmp_path / "no such dir" / "study.db"
    assert main(_tune(tmp_path, "--trials", "1", "--storage", f"sqlite:///{missing}")) == 2
    assert "--storage: sqlite:///" in _one_line(capsys.readouterr().err)
    assert main(_tune(tmp_path, "--trials", "1", "--storage", "not a url")) == 2
    assert "--storage: not a url: not a database URL" in _one_line(capsys.readouterr().err)


# --- item 9: a progress bar on a terminal, quiet otherwise ----------------------------------------


@pytest.mark.slow  # a study, ~8 s
def test_progress_shows_trials_and_the_best_value_and_is_quiet_off_a_terminal(tmp_path, capsys):
    run_tune(SCENARIO, tmp_path / "a", trials=2, overrides=["duration_s=6"], progress=True)
    err = capsys.readouterr().err
    assert re.search(r"tune: 100%.*\| 2/2 .*best tracking_cost_m = \d", err), err
    # On a pipe (as here), the command shows nothing.
    assert main(_tune(tmp_path / "b", "--trials", "2")) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.slow  # a study in a pseudo-terminal, ~10 s
def test_the_command_shows_its_progress_on_a_terminal(tmp_path):
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # 120 columns
    proc = subprocess.Popen(
        [sys.executable, "-m", "agvsim", *_tune(tmp_path, "--trials", "2")],
        stdout=subprocess.DEVNULL,
        stderr=slave,
        cwd=REPO,
    )
    os.close(slave)
    seen = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not chunk:
            break
        seen += chunk
    os.close(master)
    assert proc.wait(timeout=120) == 0
    text = seen.decode(errors="replace")
    assert "2/2" in text and "best tracking_cost_m = " in text, text


# --- item 13: a study shared through a real PostgreSQL server -------------------------------------


def _pg_bindir() -> Path | None:
    """Where initdb and pg_ctl are: on PATH, or Debian's /usr/lib/postgresql/<version>/bin."""
    found = shutil.which("initdb")
    if found and shutil.which("pg_ctl"):
        return Path(found).parent

    def version(bindir: Path) -> int:
        return int(bindir.parent.name) if bindir.parent.name.isdigit() else 0

    for bindir in sorted(Path("/usr/lib/postgresql").glob("*/bin"), key=version, reverse=True):
        if (bindir / "initdb").exists() and (bindir / "pg_ctl").exists():
            return bindir
    return None


def _server_user() -> str | None:
    """The unprivileged user to run the server as when we are root (initdb refuses root)."""
    if os.geteuid() != 0:
        return None
    for name in ("postgres", "agvsim-pg"):  # Debian's package creates postgres
        try:
            pwd.getpwnam(name)
            return name
        except KeyError:
            pass
    subprocess.run(
        ["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", "agvsim-pg"],
        check=True,
    )
    return "agvsim-pg"


@pytest.fixture(scope="session")
def postgres_server():
    """A private PostgreSQL server on a Unix socket in a temporary directory; always stopped.

    Yields the socket directory. The superuser is ``agvsim`` with trust authentication (only
    the socket, no TCP port).
    """
    pytest.importorskip("psycopg", reason="needs the 'postgres' extra (psycopg 3)")
    bindir = _pg_bindir()
    if bindir is None:
        pytest.skip(
            "PostgreSQL server binaries (initdb, pg_ctl) not found and not installed: "
            "`make test` installs Debian's postgresql package when run as root"
        )
    user = _server_user()
    base = Path(tempfile.mkdtemp(prefix="agvsim-pg-"))
    if user is not None:
        shutil.chown(base, user)

    def as_user(*cmd: str) -> list[str]:
        return list(cmd) if user is None else ["runuser", "-u", user, "--", *cmd]

    data, log = base / "data", base / "server.log"
    pg_ctl = str(bindir / "pg_ctl")
    started = False
    try:
        subprocess.run(
            as_user(
                str(bindir / "initdb"),
                "-D",
                str(data),
                "-U",
                "agvsim",
                "-A",
                "trust",
                "-E",
                "UTF8",
                "--no-sync",
            ),
            check=True,
            cwd=base,
            capture_output=True,
        )
        options = f"-k {base} -c listen_addresses='' -F"
        run = subprocess.run(
            as_user(
                pg_ctl, "-D", str(data), "-l", str(log), "-o", options, "-w", "-t", "60", "start"
            ),
            cwd=base,
            capture_output=True,
            text=True,
        )
        started = run.returncode == 0
        assert started, run.stderr + (log.read_text() if log.exists() else "")
        yield base
    finally:
        if started:
            subprocess.run(
                as_user(pg_ctl, "-D", str(data), "-m", "fast", "-w", "stop"),
                cwd=base,
                capture_output=True,
            )
        shutil.rmtree(base, ignore_errors=True)


@pytest.fixture
def postgres_url(postgres_server, request):
    """A fresh database on the server, as a ``--storage`` URL."""
    import psycopg

    name = re.sub(r"\W", "_", request.node.name)[:50].lower()
    conninfo = f"host={postgres_server} dbname=postgres user=agvsim"
    with psycopg.connect(conninfo, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}"')
        conn.execute(f'CREATE DATABASE "{name}"')
    return f"postgresql://agvsim@/{name}?host={postgres_server}"


@pytest.mark.slow  # a PostgreSQL server, two processes
def test_two_processes_share_one_study_in_postgresql(tmp_path, postgres_url):
    trials = 24  # a process asks 8 at a time (2 workers x 4): room for the one that starts later
    cmd = [
        sys.executable,
        "-m",
        "agvsim",
        "tune",
        SCENARIO,
        "--trials",
        str(trials),
        "--workers",
        "2",
        "--storage",
        postgres_url,
        "--set",
        "duration_s=6",
    ]
    procs = [
        subprocess.Popen(
            [*cmd, "--out", str(tmp_path / name)],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for name in ("a", "b")
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    study = optuna.load_study(study_name=STUDY, storage=postgres_url)
    states = [t.state for t in study.trials]
    # --trials counts the study's trials, whichever process ran them (one more at most when
    # both count at the same instant).
    assert trials <= len(states) <= trials + 1
    assert set(states) == {optuna.trial.TrialState.COMPLETE}
    assert len({t.user_attrs["worker"] for t in study.trials}) == 2  # both processes ran trials
    best = [json.loads((tmp_path / n / "best.json").read_text()) for n in ("a", "b")]
    # The process that finished last saw every trial complete (the other may have written its
    # best.json while a trial of this one still ran: the same count of trials, fewer complete).
    last = max(best, key=lambda b: (b["complete"], b["trials"]))
    assert last["trials"] == len(states)
    assert last["best_value"] == study.best_value
    assert last["best_params"] == study.best_params
    assert all(b["storage"] == postgres_url for b in best)


# --- issue 31, item 6: a default metric that ranks gains -----------------------------------------


def test_settling_time_is_when_the_error_stays_within_the_band():
    import numpy as np

    from agvsim.metrics import settling_time, tracking_cost

    t = np.arange(1, 11) * 1.0
    e = np.array([0.3, 0.2, 0.1, -0.02, 0.005, 0.011, 0.004, 0.0, 0.001, 0.0])
    assert settling_time(t, e) == 7.0  # the last tick outside 1 cm is at 6 s
    assert settling_time(t, np.full(10, 0.05)) == 10.0  # never settles: the whole run
    assert settling_time(t, np.zeros(10)) == 1.0
    assert tracking_cost(0.002, 7.0) == pytest.approx(0.002 + 7 * 1e-4)
    assert tracking_cost(None, 3.0) is None


def test_the_default_metric_ranks_gains_the_whole_run_rms_cannot(tmp_path):
    # The best and the median trial of the README's tune command (docs/tuning.md): the whole-run
    # RMS, dominated by the start offset, barely tells them apart; tracking_cost_m does.
    from agvsim.scenario import load_scenario
    from agvsim.tools.runner import run_scenario

    def summary(k1: float, k2: float) -> dict:
        scenario = load_scenario(SCENARIO, [f"control.K1={k1}", f"control.K2={k2}", "seed=1000"])
        return run_scenario(scenario, sensor="analytic").summary

    best, median = summary(14.2, 26.55), summary(10.36, 11.0)
    assert median["cross_track_rms_m"] / best["cross_track_rms_m"] < 1.1
    assert median["tracking_cost_m"] / best["tracking_cost_m"] > 2.5
    assert best["tracking_cost_m"] == pytest.approx(
        best["cross_track_rms_after_5s_m"] + 1e-4 * best["settling_time_s"]
    )
    # And it is what tune minimises unless told otherwise.
    assert main(_tune(tmp_path, "--trials", "1")) == 0
    assert json.loads((tmp_path / "best.json").read_text())["metric"] == "tracking_cost_m"


def test_a_settled_metric_on_runs_too_short_to_settle_is_refused(tmp_path, capsys):
    args = ["tune", SCENARIO, "--out", str(tmp_path / "t"), "--trials", "1"]
    assert main([*args, "--set", "duration_s=4"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "(with --set duration_s=4): duration_s: 4 s: --metric tracking_cost_m scores" in line
    assert not (tmp_path / "t").exists()
