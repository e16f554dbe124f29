"""``agvsim tune``: Optuna search over controller gains (extra ``tune``), on the sweep backends.

The study is stored as an Optuna journal file in the output directory (``study.journal``; safe for
several processes), or in an RDB server with ``--storage URL`` (several machines; PostgreSQL needs
the extra ``postgres``). Trials are asked a batch at a time (TPE with Optuna's constant liar, which
it recommends for parallel asks), each run over ``--seeds`` seeds on the local pool or Ray, and
told the mean of the metric as soon as its seeds are in. With the analytic sensor a batch is
:data:`TRIALS_PER_WORKER` trials a worker, and each worker runs its share of their runs as one batch
of single runs (:func:`agvsim.tools.sweep.run_tasks`); with the rendered sensor or on Ray it is
``--workers`` trials, one run per task; a run that fails (or does not
complete) fails its trial. ``--trials`` counts the trials of the whole study, whichever process
ran them, so several processes or machines sharing a study share its budget. A grid study ends
when every point of its grid is evaluated. The best gains go to ``best.json`` and the
optimisation history to ``history.png``.

A study records what it optimises (the resolved scenario, the parameters and their ranges, the
metric, the sampler, seeds and sensor); continuing it with a different one is refused. The
default metric is ``tracking_cost_m`` (:func:`agvsim.metrics.tracking_cost`).

A crash does not cost trials: a resumed study fails the trials that a stopped process left
running and runs their parameters again (:mod:`agvsim.tools.tune_recovery`), and a journal with a
torn last record is cut back to its last whole one (:mod:`agvsim.tools.integrity`).
"""

from __future__ import annotations

import json
import math
import os
import shlex
import socket
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agvsim.errors import InputError
from agvsim.metrics import DEFAULT_METRIC
from agvsim.tools.integrity import check_journal
from agvsim.tools.sweep import Task, backend, batches, flat, physics_threads, run_task, run_tasks
from agvsim.tools.tune_recovery import (
    GRACE_S,
    HEARTBEAT_S,
    FlockLock,
    counted,
    heartbeats,
    quiet_experimental,
    recover_stale_trials,
    requeue,
    retry_callback,
)

DEFAULT_PARAMS = ("control.K1=0:20", "control.K2=0:40")
# Analytic trials asked at a time, per worker (each worker's runs are then one batch).
TRIALS_PER_WORKER = 4
# How long a process that ran no trial of a shared study waits for the others' trials (s).
OTHERS_WAIT_S = 600.0
# summary.json numbers that make sense to minimise.
METRICS = (
    DEFAULT_METRIC,  # tracking_cost_m: settled tracking plus settling (agvsim.metrics)
    "cross_track_rms_m",
    "cross_track_max_m",
    "cross_track_rms_after_5s_m",
    "cross_track_max_after_5s_m",
    "settling_time_s",
    "heading_rms_deg",
    "localisation_rms_m",
    "localisation_max_m",
    "localisation_heading_rms_deg",
    "beacon_pixel_rms_px",
    "tracker_reinits",
    "relocalisations",
    "frames_without_fix",
    "frames_dropped",
    "first_fix_s",
    "longest_without_fix_s",
    "protective_stops",
    "localisation_lost_stops",
    "sim_time_s",
)
# Of those, the ones perception reports: null in every run without a sensor.
PERCEPTION_METRICS = (
    "localisation_rms_m",
    "localisation_max_m",
    "localisation_heading_rms_deg",
    "beacon_pixel_rms_px",
    "tracker_reinits",
    "relocalisations",
    "frames_without_fix",
    "frames_dropped",
    "first_fix_s",
)
SPEC_ATTR = "agvsim"  # the study's user attribute that records what it optimises


def _optuna():
    try:
        import optuna
    except ImportError:
        raise InputError(
            "tune", "optuna", "needs the 'tune' extra: pip install 'agvsim[tune]'"
        ) from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def parse_param(spec: str) -> tuple[str, float, float]:
    """``key.path=low:high`` → (key, low, high)."""
    key, sep, raw = spec.partition("=")
    parts = raw.split(":")
    try:
        if not sep or not key.strip() or len(parts) != 2:
            raise ValueError
        low, high = float(parts[0]), float(parts[1])
    except ValueError:
        raise InputError("--param", spec, "expected key.path=low:high") from None
    if not low < high:
        raise InputError("--param", spec, "low must be below high")
    return key.strip(), low, high


def check_metric(metric: str, sensor: str | None) -> None:
    """Refuses a metric that no run reports (before any trial runs).

    Raises:
        InputError: naming ``--metric`` and the valid ones.
    """
    if metric not in METRICS:
        raise InputError(
            "--metric", metric, f"unknown metric; expected one of {', '.join(METRICS)}"
        )
    if sensor is None and metric in PERCEPTION_METRICS:
        raise InputError(
            "--metric", metric, "is null in every run without a sensor (--sensor none)"
        )


def shown_url(url: str) -> str:
    """The storage URL without its password (for messages and ``best.json``)."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(url)
    except ArgumentError:
        return url
    return url if parsed.password is None else parsed.render_as_string(hide_password=True)


def open_storage(optuna: Any, storage: str | None, out: Path) -> Any:
    """The journal file in ``out``, or the RDB storage at ``storage``.

    Raises:
        InputError: naming ``--storage`` when its URL is malformed, its database driver is not
            installed (with the extra to install), or its server cannot be reached.
    """
    if storage is None:
        return _open_journal(optuna, out / "study.journal")
    from sqlalchemy.exc import ArgumentError, IntegrityError, OperationalError, ProgrammingError

    shown = shown_url(storage)
    try:
        for attempt in range(4):
            try:
                return _rdb_storage(optuna, storage)
            except (IntegrityError, ProgrammingError):
                # Two processes creating the tables of an empty database at once: one of them
                # finds a table or type the other has just made. Again, it finds them all.
                time.sleep(0.2 * (attempt + 1))
        return _rdb_storage(optuna, storage)
    except ImportError as e:  # optuna re-raises the driver's ImportError as its cause
        cause = e.__cause__ if isinstance(e.__cause__, ImportError) else e
        driver = f"the database driver '{cause.name}'" if cause.name else "its database driver"
        raise InputError(
            "--storage",
            shown,
            f"{driver} is not installed; for postgresql:// URLs install the 'postgres' extra: "
            "pip install 'agvsim[postgres]'",
        ) from None
    except ArgumentError as e:
        raise InputError("--storage", shown, f"not a database URL ({e})") from None
    except OperationalError as e:
        reason = str(e.orig).strip().splitlines()[0] if e.orig is not None else str(e)
        raise InputError("--storage", shown, f"cannot open the database: {reason}") from None


def _rdb_storage(optuna: Any, url: str) -> Any:
    """An RDB storage with Optuna's heartbeat: trials of a stopped process are queued again."""
    with quiet_experimental():
        return optuna.storages.RDBStorage(
            url,
            heartbeat_interval=HEARTBEAT_S,
            grace_period=GRACE_S,
            heartbeat_stale_trial_callback=retry_callback(optuna),
        )


def _open_journal(optuna: Any, path: Path) -> Any:
    """The journal storage of ``path``, checked first (a torn last record is dropped).

    Raises:
        InputError: naming the file (and the line) when it is damaged; it is not written to.
    """
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    check_journal(path)
    try:
        return JournalStorage(JournalFileBackend(str(path), lock_obj=FlockLock(str(path))))
    except Exception as e:  # a record that is JSON but not a valid operation: bad input
        raise InputError(
            str(path), "", f"damaged: cannot replay the study ({type(e).__name__}: {e})"
        ) from None


def _grid_sampler(optuna: Any, search: dict[str, list[float]], seed: int) -> Any:
    class Grid(optuna.samplers.GridSampler):
        """Optuna's grid sampler, minus its ``study.stop()``.

        ``study.stop()`` only works inside ``study.optimize``: our ask-and-tell loop ends the
        study when the grid is exhausted.
        """

        def after_trial(self, study: Any, trial: Any, state: Any, values: Any) -> None:
            pass

    return Grid(search, seed=seed)


def _check_spec(study: Any, spec: dict[str, Any], source: str, field: str) -> None:
    """Records what a new study optimises; refuses to continue one that optimises another."""
    held = study.user_attrs.get(SPEC_ATTR)
    place = "another --out" if field == "--out" else "another database in --storage"
    if held is None:
        if study.trials:
            raise InputError(
                source,
                field,
                f"holds a study ({study.study_name}) that does not record what it optimises "
                f"(an older agvsim); use {place}",
            )
        study.set_user_attr(SPEC_ATTR, spec)
        return
    if held == spec:
        return

    def text(key: str, value: Any) -> str:
        if key == "params":
            return "--param " + " ".join(f"{k}={lo:g}:{hi:g}" for k, lo, hi in value)
        return f"--{key.replace('_', '-')} {value}"

    diffs = [
        "another scenario or other --set values"
        if k == "scenario"
        else f"{text(k, held.get(k))}, not {text(k, spec[k])}"
        for k in spec
        # A tpe study has no --grid-points: the sampler's difference says it all.
        if held.get(k) != spec[k] and not (k == "grid_points" and None in (held.get(k), spec[k]))
    ]
    raise InputError(
        source,
        field,
        f"holds a different study, {study.study_name}, made with {'; '.join(diffs)}; use {place}",
    )


def run_tune(
    scenario_path: str,
    out: Path,
    *,
    trials: int,
    params: list[str] | None = None,
    overrides: list[str] | None = None,
    sampler: str = "tpe",
    grid_points: int = 5,
    seeds: int = 1,
    workers: int = 1,
    sensor: str | None = "analytic",
    backend_name: str = "local",
    address: str | None = None,
    storage: str | None = None,
    metric: str | None = None,
    progress: bool | None = None,
) -> dict[str, Any]:
    """Runs (or continues) a study; returns the best trial as ``best.json`` has it.

    Args:
        scenario_path: the scenario YAML file; it names the study (``agvsim-<file stem>``).
        out: the output directory: ``best.json``, ``history.png`` and, without ``storage``, the
            study journal ``study.journal`` (running again continues its study).
        trials: trials in the study in all, whichever process ran them; at least 1 (a grid study
            also ends when its grid is exhausted).
        params: the fields to tune and their ranges, each ``key.path=low:high`` (default
            :data:`DEFAULT_PARAMS`: ``control.K1=0:20``, ``control.K2=0:40``); each bound must be
            a valid value of the field.
        overrides: ``--set``-style ``key.path=value`` overrides of the scenario, in every run.
        sampler: ``tpe`` (Optuna's Bayesian search over the ``params`` ranges) or ``grid``
            (``grid_points`` values per parameter).
        grid_points: values per parameter, evenly spaced over its range, for the ``grid``
            sampler; at least 1 (the grid has ``grid_points ** len(params)`` points).
        seeds: runs per trial, on the scenario's seed, seed + 1, ...; the trial is told the
            metric's mean over them. At least 1.
        workers: the backend's processes (at least 1); trials asked at a time: ``workers`` with
            the rendered sensor or on Ray, :data:`TRIALS_PER_WORKER` times as many otherwise.
        sensor: perception input of every run, ``analytic`` or ``rendered``; None for none
            (``--sensor none``).
        backend_name: ``local`` (a process pool) or ``ray`` (Ray, extra ``distributed``).
        address: an existing Ray cluster for the ``ray`` backend (None: start a local one).
        storage: the URL of an RDB server shared by several machines (``postgresql://`` needs
            the extra ``postgres``); None keeps the study in ``out``'s journal.
        metric: the ``summary.json`` metric to minimise, one of :data:`METRICS` (a metric that
            perception reports is refused without a sensor); None: ``tracking_cost_m``
            (:func:`agvsim.metrics.tracking_cost`), which needs runs longer than 5 s.
        progress: show a progress bar on stderr (trials done, best value so far); by default
            only when stderr is a terminal.

    Raises:
        InputError: on a bad argument, scenario or storage, or an output directory (or storage)
            that holds a study of something else.
    """
    _check_arguments(trials, seeds, workers, sampler, grid_points)
    metric = metric or DEFAULT_METRIC
    check_metric(metric, sensor)
    optuna = _optuna()
    from tqdm import tqdm

    from agvsim.scenario import Override, load_scenario

    space = [parse_param(p) for p in (params or DEFAULT_PARAMS)]
    base = load_scenario(scenario_path, overrides or [])
    _check_duration(metric, base.duration_s, scenario_path, overrides)
    for key, low, high in space:  # the bounds must be valid scenario values
        given = f"--param {key}={low:g}:{high:g}"
        load_scenario(scenario_path, [*(overrides or []), Override(f"{key}={low}", given)])
        load_scenario(scenario_path, [*(overrides or []), Override(f"{key}={high}", given)])
    if storage is None:
        out.mkdir(parents=True, exist_ok=True)
    storage_obj = open_storage(optuna, storage, out)  # a server that is down leaves no --out
    out.mkdir(parents=True, exist_ok=True)
    smp, target = _sampler(optuna, sampler, space, grid_points, base.seed, trials)
    study = optuna.create_study(
        study_name=f"agvsim-{Path(scenario_path).stem}",
        storage=storage_obj,
        sampler=smp,
        direction="minimize",
        load_if_exists=True,
    )
    spec = {
        "scenario": base.model_dump(mode="json"),
        "params": [[k, lo, hi] for k, lo, hi in space],
        "metric": metric,
        "sampler": sampler,
        "grid_points": grid_points if sampler == "grid" else None,
        "seeds": seeds,
        "sensor": sensor,
    }
    if storage is None:
        _check_spec(study, spec, str(out), "--out")
    else:
        _check_spec(study, spec, "--storage", shown_url(storage))
    run = backend(backend_name, workers, address)
    # One run per task for the rendered sensor and on Ray (as a sweep's runs there).
    alone = sensor == "rendered" or backend_name == "ray"
    asked = workers if alone else workers * TRIALS_PER_WORKER
    threads = physics_threads(workers)
    state = optuna.trial.TrialState
    worker = f"{socket.gethostname()}:{os.getpid()}"

    _say_recovered(recover_stale_trials(optuna, study))
    distributions = {k: optuna.distributions.FloatDistribution(lo, hi) for k, lo, hi in space}

    def taken() -> int:  # trials finished or running, by any process sharing the study
        return counted(optuna, study, (*_finished(state), state.RUNNING))

    def finished() -> int:
        return counted(optuna, study, _finished(state))

    show = sys.stderr.isatty() if progress is None else progress
    with tqdm(
        total=target, initial=min(finished(), target), disable=not show, unit="trial", desc="tune"
    ) as bar:
        _show_best(bar, study, metric)
        while True:
            # One trial at a time, each after counting the study again: processes sharing it
            # stop together at --trials.
            batch = []
            while len(batch) < asked and taken() < target:
                with quiet_experimental():  # "heartbeat ... with Study.optimize": we beat (below)
                    trial = study.ask(distributions)  # its parameters are drawn and stored here
                trial.set_user_attr("worker", worker)
                batch.append(trial)
            if not batch:
                break
            tasks = []
            for trial in batch:
                values = tuple((k, trial.suggest_float(k, lo, hi)) for k, lo, hi in space)
                tasks += [Task(trial.number, values, base.seed + i) for i in range(seeds)]
            path, sets = str(scenario_path), list(overrides or [])
            if alone:
                argsets = [(path, sets, t, sensor, None) for t in tasks]
                rows = run(run_task, argsets)
            else:
                shares = [(path, sets, b, sensor, threads) for b in batches(tasks, workers, 1)]
                rows = flat(run(run_tasks, shares))

            def progressed() -> None:
                bar.n = min(finished(), target)
                _show_best(bar, study, metric)

            _run_batch(optuna, study, batch, rows, seeds, metric, progressed)
    complete = study.get_trials(deepcopy=False, states=(state.COMPLETE,))
    # A process that joined a shared study whose --trials other processes had already asked ran
    # none itself: it reports the study once their trials are in (a bounded wait: a stopped
    # process's trials stay RUNNING until a later tune recovers them).
    deadline = time.monotonic() + OTHERS_WAIT_S
    while not complete and counted(optuna, study, (state.RUNNING,)) and time.monotonic() < deadline:
        time.sleep(0.2)
        complete = study.get_trials(deepcopy=False, states=(state.COMPLETE,))
    if not complete:
        raise InputError(str(scenario_path), "tune", "no trial completed; see the runs' errors")
    result = _best(study, len(complete), metric, sampler, storage, out, scenario_path, overrides)
    if sampler == "grid":
        result["grid_size"] = grid_points ** len(space)
    (out / "best.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    _history_plot(optuna, study, out / "history.png")
    return result


def _say_recovered(numbers: list[int]) -> None:
    """One line on stderr naming the trials recovered from a stopped process (if any)."""
    if numbers:
        print(
            f"agvsim tune: recovered trial{'s' if len(numbers) > 1 else ''} "
            f"{', '.join(f'#{n}' for n in numbers)}, left running by a process that stopped: "
            "failed, and their parameters run again",
            file=sys.stderr,
        )


def _run_batch(
    optuna: Any,
    study: Any,
    batch: list[Any],
    rows_in: Any,
    seeds: int,
    metric: str,
    progressed: Any,
) -> None:
    """Runs a batch of asked trials and tells each as soon as its seeds are in.

    ``rows_in``: the backend's results rows of the batch's runs, as they come.

    An interrupt (SIGINT, SIGTERM) queues the untold trials again, so that a resume runs their
    parameters; any other error fails them.
    """
    state = optuna.trial.TrialState
    by_number = {trial.number: trial for trial in batch}
    results: dict[int, list[dict[str, Any]]] = {}
    told: set[int] = set()
    try:
        with heartbeats(study, batch):
            for row in rows_in:
                number = int(row["point"])
                rows = results.setdefault(number, [])
                rows.append(row)
                if len(rows) == seeds:  # every seed of this trial is in: tell it now
                    _tell(optuna, study, by_number[number], rows, metric)
                    told.add(number)
                    progressed()
    except KeyboardInterrupt:
        requeue(optuna, study, [t for t in batch if t.number not in told])
        raise
    except BaseException:  # a trial left running would count for ever: fail it
        for trial in batch:
            if trial.number not in told:
                study.tell(trial, state=state.FAIL)
        raise


def _sampler(
    optuna: Any,
    sampler: str,
    space: list[tuple[str, float, float]],
    grid_points: int,
    seed: int,
    trials: int,
) -> tuple[Any, int]:
    """The Optuna sampler and the number of trials to run (a grid's size at most)."""
    if sampler != "grid":
        # The constant liar (Optuna's advice for trials asked in parallel or in batches): the
        # trials still running count as bad ones, so a batch's asks spread out.
        with quiet_experimental():
            return optuna.samplers.TPESampler(seed=seed, constant_liar=True), trials
    search = {k: [float(v) for v in np.linspace(lo, hi, grid_points)] for k, lo, hi in space}
    # Optuna gives trial n < grid size the grid's point n: the first trials cover the grid.
    return _grid_sampler(optuna, search, seed), min(trials, grid_points ** len(space))


def _check_duration(
    metric: str, duration_s: float, scenario_path: str, overrides: list[str] | None
) -> None:
    """Refuses a metric of the settled run (after 5 s) on runs that end before it settles."""
    from agvsim.metrics import SETTLE_S

    if "after_5s" in metric or metric == DEFAULT_METRIC:
        if duration_s <= SETTLE_S:
            given = ", ".join(f"--set {o}" for o in overrides or [])
            source = f"{scenario_path} (with {given})" if overrides else str(scenario_path)
            raise InputError(
                source,
                "duration_s",
                f"{duration_s:g} s: --metric {metric} scores the run after its first "
                f"{SETTLE_S:g} s; give a longer duration or another --metric",
            )


def _check_arguments(trials: int, seeds: int, workers: int, sampler: str, grid_points: int) -> None:
    """The study's counts and sampler (:func:`run_tune`'s arguments), or InputError."""
    if trials < 1:
        raise InputError("--trials", str(trials), "must be at least 1")
    if seeds < 1 or workers < 1:
        raise InputError("--seeds/--workers", str(min(seeds, workers)), "must be at least 1")
    if sampler not in ("tpe", "grid"):
        raise InputError("--sampler", sampler, "expected tpe or grid")
    if sampler == "grid" and grid_points < 1:
        raise InputError("--grid-points", str(grid_points), "must be at least 1")


def _best(
    study: Any,
    complete: int,
    metric: str,
    sampler: str,
    storage: str | None,
    out: Path,
    scenario_path: str,
    overrides: list[str] | None,
) -> dict[str, Any]:
    """``best.json`` of a study: its best trial and the command that runs it."""
    best = study.best_trial
    return {
        "metric": metric,
        "best_value": best.value,
        "best_params": best.params,
        "best_trial": best.number,
        "trials": len(study.trials),
        "complete": complete,
        "sampler": sampler,
        "storage": shown_url(storage) if storage else str(out / "study.journal"),
        "run_best": shlex.join(
            ["agvsim", "run", str(scenario_path)]
            + [a for o in overrides or [] for a in ("--set", o)]
            + [a for k, v in best.params.items() for a in ("--set", f"{k}={v:.6g}")]
        ),
    }


def _finished(state: Any) -> tuple[Any, ...]:
    return (state.COMPLETE, state.FAIL, state.PRUNED)


def _tell(optuna: Any, study: Any, trial: Any, rows: list[dict[str, Any]], metric: str) -> None:
    good = [r for r in rows if r.get("status") == "ok" and r.get("completed")]
    if len(good) < len(rows) or any(r.get(metric) is None for r in good):
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
    else:
        study.tell(trial, float(np.mean([r[metric] for r in good])))


def _show_best(bar: Any, study: Any, metric: str) -> None:
    if bar.disable:
        return
    try:
        bar.set_postfix_str(f"best {metric} = {study.best_value:.4g}")
    except ValueError:  # no trial has completed yet
        bar.set_postfix_str(f"best {metric} = -")


def _history_plot(optuna: Any, study: Any, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import warnings

    import matplotlib.pyplot as plt

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # optuna marks its matplotlib plots experimental
        ax = optuna.visualization.matplotlib.plot_optimization_history(study)
    ax.figure.set_size_inches(8, 4.5)
    ax.figure.tight_layout()
    ax.figure.savefig(path, dpi=110)
    plt.close(ax.figure)


def best_gains_text(result: dict[str, Any]) -> str:
    """What the command prints."""
    params = ", ".join(f"{k} = {v:.4g}" for k, v in result["best_params"].items())
    value = result["best_value"]
    shown = f"{value:.4g}" if math.isfinite(value) else str(value)
    text = (
        f"best of {result['complete']} completed trials (#{result['best_trial']}): {params}; "
        f"{result['metric']} = {shown}\nrun it: {result['run_best']}"
    )
    grid = result.get("grid_size")
    if grid is not None and result["trials"] >= grid:
        text += f"\nthe grid is exhausted: all its {grid} points are evaluated"
    return text
