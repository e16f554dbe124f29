"""``agvsim tune``: Optuna search over controller gains (extra ``tune``), on the sweep backends.

The study is stored as an Optuna journal file in the output directory (``study.journal``; safe for
several processes), or in an RDB server with ``--storage URL`` (several machines). Trials are
asked in batches of ``--workers``, each run over ``--seeds`` seeds on the local pool or Ray, and
told the mean of the metric; a run that fails (or does not complete) fails its trial. The best
gains go to ``best.json`` and the optimisation history to ``history.png``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from agvsim.errors import InputError
from agvsim.sweep import Task, backend, run_task

DEFAULT_PARAMS = ("control.K1=0:20", "control.K2=0:40")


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
    metric: str = "cross_track_rms_m",
) -> dict[str, Any]:
    """Runs (or continues) a study; returns the best trial as ``best.json`` has it."""
    optuna = _optuna()
    from agvsim.scenario import load_scenario

    space = [parse_param(p) for p in (params or DEFAULT_PARAMS)]
    base = load_scenario(scenario_path, overrides or [])
    for key, low, high in space:  # the bounds must be valid scenario values
        load_scenario(scenario_path, [*(overrides or []), f"{key}={low}"])
        load_scenario(scenario_path, [*(overrides or []), f"{key}={high}"])
    if trials < 1:
        raise InputError("--trials", str(trials), "must be at least 1")
    out.mkdir(parents=True, exist_ok=True)
    if storage is None:
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalFileBackend

        storage_obj: Any = JournalStorage(JournalFileBackend(str(out / "study.journal")))
    else:
        storage_obj = storage
    if sampler == "grid":
        search = {k: [float(v) for v in np.linspace(lo, hi, grid_points)] for k, lo, hi in space}
        smp = optuna.samplers.GridSampler(search, seed=base.seed)
    elif sampler == "tpe":
        smp = optuna.samplers.TPESampler(seed=base.seed)
    else:
        raise InputError("--sampler", sampler, "expected tpe or grid")
    study = optuna.create_study(
        study_name=f"agvsim-{Path(scenario_path).stem}", storage=storage_obj, sampler=smp,
        direction="minimize", load_if_exists=True,
    )  # fmt: skip
    run = backend(backend_name, workers, address)
    finished = sum(t.state.is_finished() for t in study.trials)
    while finished < trials:
        batch = [study.ask() for _ in range(min(workers, trials - finished))]
        tasks = []
        for trial in batch:
            values = tuple((k, trial.suggest_float(k, lo, hi)) for k, lo, hi in space)
            tasks += [Task(trial.number, values, base.seed + i) for i in range(seeds)]
        argsets = [(str(scenario_path), list(overrides or []), t, sensor, None) for t in tasks]
        results: dict[int, list[dict[str, Any]]] = {}
        for row in run(run_task, argsets):
            results.setdefault(int(row["point"]), []).append(row)
        for trial in batch:
            rows = results.get(trial.number, [])
            good = [r for r in rows if r.get("status") == "ok" and r.get("completed")]
            if len(good) < seeds or any(r.get(metric) is None for r in good):
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
            else:
                study.tell(trial, float(np.mean([r[metric] for r in good])))
            finished += 1
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not complete:
        raise InputError(str(scenario_path), "tune", "no trial completed; see the runs' errors")
    best = study.best_trial
    result = {
        "metric": metric,
        "best_value": best.value,
        "best_params": best.params,
        "best_trial": best.number,
        "trials": len(study.trials),
        "complete": len(complete),
        "sampler": sampler,
        "storage": storage or str(out / "study.journal"),
        "run_best": "agvsim run "
        + str(scenario_path)
        + "".join(f" --set {k}={v:.6g}" for k, v in best.params.items()),
    }
    (out / "best.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    _history_plot(optuna, study, out / "history.png")
    return result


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
    return (
        f"best of {result['complete']} completed trials (#{result['best_trial']}): {params}; "
        f"{result['metric']} = {shown}\nrun it: {result['run_best']}"
    )
