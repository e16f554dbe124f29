"""``agvsim sweep``: a grid over scenario fields, run on a local process pool or a Ray cluster.

Each point of the grid is run once per seed (``--seeds N``: the scenario's seed, +1, ... +N−1).
Every finished run appends one row to ``results.csv`` (the parameters, the seed, the status and
every ``summary.json`` metric), so re-running the same command resumes: runs already recorded
are skipped. A run that fails is recorded with its error and does not stop the sweep. At the end
the file is rewritten in grid order, and a two-parameter grid gets ``heatmap.png`` of the mean
``tracking_cost_m``, the metric ``agvsim tune`` minimises (``cross_track_rms_m`` for runs of 5 s
or less). A crash leaves at most a torn last row, which a resume drops and runs again
(:mod:`agvsim.tools.integrity`). Ctrl-C (SIGINT) or SIGTERM stops the workers (or cancels the
Ray tasks) at once, keeps every run that had finished and says how to resume; a terminal shows a
progress bar.

Workers are separate processes (``spawn``: an EGL renderer does not survive a ``fork``), each
building its own worlds. With the analytic sensor (or none) a local worker runs its share of the
grid points × seeds as batches of single runs ticked in lockstep (:func:`run_tasks`,
:class:`agvsim.run_batch.RunBatch`: two batches a worker, at most :data:`SWEEP_BATCH` runs each);
a row is the single run's (``agvsim run --set ... --seed ...``), its wall time the run's share of
its batch's. A rendered run, one with a recording or a bag, and every run on Ray (a task Ray
schedules and retries on its own) runs alone (:func:`run_task`), and
its worker keeps its renderer from run to run (making one costs ~0.3-0.5 s:
:func:`agvsim.plant.camera.keep_renderers`). ``--workers`` defaults to the cores this process may
use.

This module runs a sweep (:func:`run_sweep`) and one of its runs (:func:`run_task`); the grid is
:mod:`agvsim.tools.sweep_grid`, the pool and Ray :mod:`agvsim.tools.sweep_backends`, ``results.csv``
and ``heatmap.png`` :mod:`agvsim.tools.sweep_results` (their names are importable from here too).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from agvsim.errors import InputError
from agvsim.tools.sweep_backends import backend, default_workers
from agvsim.tools.sweep_grid import Task, make_tasks, overrides_for, parse_grid, parse_grids
from agvsim.tools.sweep_results import (
    RESULTS,
    TIMING_METRICS,
    append_result,
    colour_limits,
    heatmap,
    heatmap_figure,
    label_colour,
    read_results,
    write_results,
)

__all__ = [
    "RESULTS",
    "SPEC",
    "TIMING_METRICS",
    "Task",
    "backend",
    "colour_limits",
    "default_workers",
    "heatmap",
    "heatmap_figure",
    "label_colour",
    "make_tasks",
    "overrides_for",
    "parse_grid",
    "parse_grids",
    "read_results",
    "run_sweep",
    "run_task",
    "run_tasks",
    "write_results",
]

SPEC = "sweep.json"


# A worker runs its share of the grid's analytic runs as batches of at most this many (and at
# least two batches a worker: a stopped sweep keeps the batches that had finished, and the
# progress bar moves).
SWEEP_BATCH = 32


def run_task(
    scenario_path: str,
    base_overrides: list[str],
    task: Task,
    sensor: str | None,
    rerun_dir: str | None = None,
    bag: tuple[str, str] | None = None,
) -> dict[str, Any]:
    """Runs one task and returns its results row (a worker's job, one run at a time).

    For the rendered sensor and for runs with a recording or a bag.

    ``bag``: (directory, image mode) to write the run's ROS 2 bag under
    (:class:`agvsim.viz.rosbag.BagWriter`), or None. A failing run returns a row with ``status``
    ``error`` and the error's message.
    """
    from agvsim.scenario import load_scenario
    from agvsim.tools.runner import run_scenario

    try:
        overrides = [*base_overrides, *overrides_for(task)]
        if rerun_dir is not None:
            overrides.append("camera.render=full")  # a recording shows the whole image
        scenario = load_scenario(scenario_path, overrides)
        observers = []
        if rerun_dir is not None:
            from agvsim.viz.rerun import RerunRecorder

            path = Path(rerun_dir) / f"point{task.point:04d}_seed{task.seed}.rrd"
            rid = f"sweep-{Path(scenario_path).stem}-{task.point}-{task.seed}"
            observers.append(
                lambda info: RerunRecorder(scenario, info, mode="save", path=path, recording_id=rid)
            )
        if bag is not None:
            import shutil

            from agvsim.viz.rosbag import BagWriter

            bag_path = Path(bag[0]) / f"point{task.point:04d}_seed{task.seed}"
            shutil.rmtree(bag_path, ignore_errors=True)  # an interrupted run's partial bag
            observers.append(lambda info: BagWriter(bag_path, info, bag[1]))
        summary = run_scenario(
            scenario, sensor=sensor, source=scenario_path, observers=observers
        ).summary
    except Exception as e:  # a sweep records every failure (with its message) and goes on
        return _row(task, e)
    return _row(task, summary)


def run_tasks(
    scenario_path: str,
    base_overrides: list[str],
    tasks: list[Task],
    sensor: str | None,
    threads: int | None = None,
) -> list[dict[str, Any]]:
    """Runs tasks as one batch of single runs (:func:`agvsim.tools.runner.run_batch`); their rows.

    What a worker executes for the analytic sensor (or none): row i is :func:`run_task`'s for
    ``tasks[i]``, bit for bit but for the wall-clock columns (a run's share of the batch's
    time). A run that fails gives its error row; the others go on.

    Args:
        scenario_path: the sweep's scenario file.
        base_overrides: its ``--set`` overrides.
        tasks: the runs.
        sensor: ``analytic`` or None.
        threads: physics threads of the batch (None: one per core this process may use).
    """
    from agvsim.scenario import load_scenario
    from agvsim.tools import runner

    rows: list[dict[str, Any] | None] = [None] * len(tasks)
    scenarios, where = [], []
    for i, task in enumerate(tasks):
        try:
            scenarios.append(load_scenario(scenario_path, [*base_overrides, *overrides_for(task)]))
            where.append(i)
        except Exception as e:
            rows[i] = _row(task, e)
    results = runner.run_batch(
        scenarios, sensor=sensor, sources=[scenario_path] * len(scenarios), threads=threads
    )
    for i, result in zip(where, results, strict=True):
        rows[i] = _row(tasks[i], result if isinstance(result, Exception) else result.summary)
    return [r for r in rows if r is not None]


def _row(task: Task, outcome: dict[str, Any] | BaseException) -> dict[str, Any]:
    """A task's results row: its parameters and seed, then its summary's numbers or its error."""
    row: dict[str, Any] = {"point": task.point, "seed": task.seed, **dict(task.params)}
    if isinstance(outcome, BaseException):
        error = f"{type(outcome).__name__}: {outcome}".replace("\n", " ")
        row.update(status="error", error=error)
        return row
    row.update(status="ok", error="")
    for k, v in outcome.items():
        if k in ("versions", "mujoco_warnings"):
            continue
        row.update(_flatten(k, v))
    return row


def batches(tasks: list[Task], workers: int, per_worker: int = 2) -> list[list[Task]]:
    """The tasks in batches, in order: ``per_worker`` a worker, of at most :data:`SWEEP_BATCH`."""
    if not tasks:
        return []
    size = min(-(-len(tasks) // (per_worker * max(1, workers))), SWEEP_BATCH)
    return [tasks[i : i + size] for i in range(0, len(tasks), size)]


def physics_threads(workers: int) -> int:
    """Physics threads of each worker's batch: the cores this process may use, shared."""
    return max(1, default_workers() // max(1, workers))


def flat(results: Iterator[list[dict[str, Any]]]) -> Iterator[dict[str, Any]]:
    """The rows of a backend's batches, one at a time (closing it closes the backend's run)."""
    try:
        for rows in results:
            yield from rows
    finally:
        close = getattr(results, "close", None)
        if close is not None:
            close()


def _flatten(key: str, value: Any) -> dict[str, Any]:
    """One column per number: ``randomisation.light_scale``, ``faults[0].recovery_time_s``."""
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(f"{key}.{k}", v))
        return out
    if isinstance(value, list):
        out = {}
        for i, v in enumerate(value):
            out.update(_flatten(f"{key}[{i}]", v))
        return out
    return {key: value}


def run_sweep(
    scenario_path: str,
    grid_specs: list[str],
    out: Path,
    *,
    overrides: list[str] | None = None,
    seeds: int = 1,
    workers: int = 1,
    sensor: str | None = "analytic",
    backend_name: str = "local",
    address: str | None = None,
    rerun: bool = False,
    progress: bool | None = None,
    bag: str | None = None,
    batch: bool = True,
) -> list[dict[str, Any]]:
    """Runs (or resumes) a sweep; returns all its rows in grid order.

    ``batch``: analytic runs as batches of single runs (:func:`run_tasks`); False runs each
    alone (:func:`run_task`, as the rendered sensor does: the same rows but for wall times).

    ``bag``: write each run's ROS 2 bag under ``bags/`` with these images (``--bag-images``), or
    None.

    Raises:
        InputError: on a bad grid, a grid point whose scenario does not validate, or an output
            directory that holds a different sweep.
    """
    from tqdm import tqdm

    from agvsim.scenario import Override, load_scenario

    if not grid_specs:
        raise InputError("--grid", "", "give at least one --grid key.path=values")
    if seeds < 1 or workers < 1:
        raise InputError("--seeds/--workers", str(min(seeds, workers)), "must be at least 1")
    grids = parse_grids(grid_specs)
    keys = [k for k, _ in grids]
    base = load_scenario(scenario_path, overrides or [])
    tasks = make_tasks(grids, base.seed, seeds)
    # Every point must validate before anything runs (bad input is exit 2, not a failed row).
    for task in tasks[::seeds]:
        point = [Override(o, f"--grid {o}") for o in overrides_for(task)[:-1]]
        load_scenario(scenario_path, [*(overrides or []), *point])
    out.mkdir(parents=True, exist_ok=True)
    spec = {
        "scenario": str(scenario_path),
        "grid": grid_specs,
        "overrides": overrides or [],
        "seeds": seeds,
        "sensor": sensor,
    }
    spec_path = out / SPEC
    if spec_path.exists() and json.loads(spec_path.read_text()) != spec:
        raise InputError(str(out), "--out", "holds a different sweep; use another directory")
    spec_path.write_text(json.dumps(spec, indent=2) + "\n")
    results = out / RESULTS
    rows: list[dict[str, Any]] = read_results(results)
    done = {(int(r["point"]), int(r["seed"])) for r in rows}
    todo = [t for t in tasks if t.key not in done]
    rerun_dir = None
    if rerun:
        (out / "recordings").mkdir(exist_ok=True)
        rerun_dir = str(out / "recordings")
    bag_arg = None
    if bag is not None:
        (out / "bags").mkdir(exist_ok=True)
        bag_arg = (str(out / "bags"), bag)
    run = backend(backend_name, workers, address)
    show = sys.stderr.isatty() if progress is None else progress
    alone = sensor == "rendered" or rerun_dir is not None or bag_arg is not None
    if not batch or alone or backend_name == "ray":
        # One run per task: a rendered run keeps its worker's renderer, a recording or a bag is
        # written by one run at a time, and Ray schedules (and retries, a node lost) each run.
        argsets = [
            (str(scenario_path), list(overrides or []), t, sensor, rerun_dir, bag_arg) for t in todo
        ]
        finished = run(run_task, argsets)
    else:
        # Each worker's share as one batch of single runs (agvsim.run_batch).
        shares = [
            (str(scenario_path), list(overrides or []), share, sensor, physics_threads(workers))
            for share in batches(todo, workers)
        ]
        finished = flat(run(run_tasks, shares))
    try:
        with tqdm(
            total=len(tasks), initial=len(tasks) - len(todo), disable=not show, unit="run"
        ) as bar:
            for row in finished:
                rows.append(row)
                append_result(results, keys, row, rows)
                bar.update(1)
    except KeyboardInterrupt:
        finished.close()  # stops the workers if the backend has not already
        write_results(results, keys, rows)
        # One line for the user: the CLI prints the interrupt's message instead of its own.
        raise KeyboardInterrupt(
            f"sweep interrupted: {len(rows)} of {len(tasks)} runs kept in {results}; "
            f"run the same command again to run the other {len(tasks) - len(rows)}"
        ) from None
    write_results(results, keys, rows)
    heatmap(out / "heatmap.png", grids, rows, scenario=f"{base.name} ({Path(scenario_path).name})")
    return sorted(rows, key=lambda r: (int(r["point"]), int(r["seed"])))
