"""Trials that a stopped process left running: found, failed and asked again.

A trial is RUNNING from ``study.ask()`` until it is told. When the process that asked it dies
(kill -9, a lost machine) it stays RUNNING for ever, and a resumed study would count it toward
``--trials`` and never run it. Two ways find such trials:

- **Optuna's heartbeat** (RDB storages): every process records a heartbeat of its running trials
  each :data:`HEARTBEAT_S`; ``optuna.storages.fail_stale_trials`` fails those without one for
  :data:`GRACE_S`, and the storage's ``RetryHeartbeatStaleTrialCallback`` (the
  ``RetryFailedTrialCallback`` of older Optuna) queues a WAITING copy with the same parameters,
  which the next ``study.ask()`` takes. This finds trials of processes on any machine.
- **The worker's process** (any storage, the journal file included, which has no heartbeat in
  Optuna): each trial records ``worker`` = ``host:pid``; a RUNNING trial of this host whose process
  is gone is failed at once and queued again by the same callback. A trial that records no worker
  (its process died between asking it and recording itself) counts as stale once it has run for
  :data:`GRACE_S`.

The journal file is locked with ``flock`` (:class:`FlockLock`), which the kernel releases when
its holder dies: Optuna's default symlink lock, left behind by a killed process, makes the next
process wait 30 s and then break it.

A trial failed this way is not counted toward ``--trials`` (its retry is): :func:`retried`.
"""

from __future__ import annotations

import contextlib
import copy
import datetime
import fcntl
import os
import socket
import threading
import warnings
from collections.abc import Iterator
from typing import Any

from agvsim.outputs import process_gone

HEARTBEAT_S = 10  # how often a running trial's heartbeat is recorded (RDB storages)
GRACE_S = 60  # a trial without a heartbeat for this long is stale


@contextlib.contextmanager
def quiet_experimental() -> Iterator[None]:
    """Silences Optuna's experimental-feature and heartbeat-with-ask warnings."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def retry_callback(optuna: Any) -> Any:
    """Optuna's callback that queues a stale trial again with the same parameters."""
    storages = optuna.storages
    cls = getattr(storages, "RetryHeartbeatStaleTrialCallback", None)
    if cls is None:  # Optuna < 4.9
        cls = storages.RetryFailedTrialCallback
    with quiet_experimental():
        return cls()


def retried(study: Any, optuna: Any) -> set[int]:
    """Numbers of the failed trials that have been queued again (not counted in ``--trials``)."""
    out: set[int] = set()
    for t in study.get_trials(deepcopy=False):
        history = t.system_attrs.get("retry_history")
        if history:
            out.add(int(history[-1]))
    return out


def counted(optuna: Any, study: Any, states: tuple[Any, ...]) -> int:
    """The trials in ``states``, less the failed ones queued again (their retries count)."""
    gone = retried(study, optuna)
    fail = optuna.trial.TrialState.FAIL
    trials = study.get_trials(deepcopy=False, states=states)
    return sum(not (t.state == fail and t.number in gone) for t in trials)


def recover_stale_trials(optuna: Any, study: Any) -> list[int]:
    """Fails the trials left running by stopped processes and queues their parameters again.

    Returns:
        The numbers of the trials recovered now, in order.
    """
    before = retried(study, optuna)
    with quiet_experimental():
        optuna.storages.fail_stale_trials(study)  # heartbeat storages: any machine
    state = optuna.trial.TrialState
    storage = study._storage
    callback = retry_callback(optuna)
    host = socket.gethostname()
    now = datetime.datetime.now()
    for trial in study.get_trials(deepcopy=False, states=(state.RUNNING,)):
        who, _, pid = str(trial.user_attrs.get("worker", "")).rpartition(":")
        if not who:  # never recorded itself: stale once it is older than the grace period
            start = trial.datetime_start
            if start is None or (now - start).total_seconds() < GRACE_S:
                continue
        elif who != host or not pid.isdigit() or int(pid) == os.getpid():
            continue
        elif not process_gone(int(pid)):
            continue
        try:
            failed = storage.set_trial_state_values(trial._trial_id, state=state.FAIL)
        except optuna.exceptions.UpdateFinishedTrialError:
            continue  # another process recovered it first
        if failed:
            with quiet_experimental():
                callback(study, copy.deepcopy(storage.get_trial(trial._trial_id)))
    return sorted(retried(study, optuna) - before)


def requeue(optuna: Any, study: Any, trials: list[Any]) -> None:
    """Fails ``trials`` (asked, not told: an interrupt) and queues their parameters again."""
    state = optuna.trial.TrialState
    storage = study._storage
    callback = retry_callback(optuna)
    for trial in trials:
        study.tell(trial, state=state.FAIL)
        with quiet_experimental():
            callback(study, copy.deepcopy(storage.get_trial(trial._trial_id)))


@contextlib.contextmanager
def heartbeats(study: Any, trials: list[Any]) -> Iterator[None]:
    """Records the heartbeat of ``trials`` while the block runs (storages that have one)."""
    storage = study._storage
    if not (hasattr(storage, "record_heartbeat") and storage.get_heartbeat_interval()):
        yield
        return
    stop = threading.Event()

    def beat() -> None:
        while True:
            for trial in trials:
                with contextlib.suppress(Exception):  # a told trial, a busy server: next time
                    storage.record_heartbeat(trial._trial_id)
            if stop.wait(storage.get_heartbeat_interval()):
                return

    thread = threading.Thread(target=beat, daemon=True, name="agvsim-heartbeat")
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


class FlockLock:
    """The journal's lock as an ``flock`` on ``<journal>.flock``: released when its holder dies.

    It has the methods of Optuna's ``BaseJournalFileLock`` (``acquire``, ``release``). Processes
    on one machine, and on NFS mounts that support ``flock``, exclude each other with it.
    """

    def __init__(self, journal: str) -> None:
        self._path = journal + ".flock"
        self._fd: int | None = None

    def acquire(self) -> bool:
        """Blocks until this process holds the lock."""
        fd = os.open(self._path, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX)
        self._fd = fd
        return True

    def release(self) -> None:
        """Lets the lock go."""
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None
