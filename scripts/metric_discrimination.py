"""Does the tuning metric rank gains? Best against median trial on fresh seeds, and landscapes.

Runs the README's tune command (``agvsim tune paper_corridor.yaml --trials 40 --workers 2
--param control.K1=0:20 --param control.K2=0:40``) once with the old default metric
(``cross_track_rms_m``) and once with the new one (``tracking_cost_m``), re-runs each study's
best and median trial on 5 fresh seeds, and sweeps K1 x K2 for the landscape of both metrics
(``docs/tuning/landscape_*.png``). Prints the figures (docs/tuning.md quotes them) and writes
them to ``docs/tuning/metric_discrimination.json``. Running it again resumes the studies and the
sweep in ``--out`` (delete it to start over).

    python scripts/metric_discrimination.py [--trials 40] [--workers 2] [--out runs/metric]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from agvsim.scenario import load_scenario
from agvsim.tools.sweep import Task, backend, run_sweep, run_task
from agvsim.tools.sweep_results import heatmap

REPO = Path(__file__).resolve().parent.parent
DOCS = REPO / "docs" / "tuning"
SCENARIO = "paper_corridor.yaml"
METRICS = ("cross_track_rms_m", "tracking_cost_m")
FRESH_SEEDS = range(1000, 1005)  # the tune's runs use the scenario's seed (7)


def _tune(out: Path, metric: str, trials: int, workers: int) -> list:
    import optuna

    from agvsim.tools.tune import run_tune

    run_tune(SCENARIO, out, trials=trials, workers=workers, metric=metric, progress=False)
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    from agvsim.tools.tune_recovery import FlockLock

    path = str(out / "study.journal")
    storage = JournalStorage(JournalFileBackend(path, lock_obj=FlockLock(path)))
    study = optuna.load_study(study_name="agvsim-paper_corridor", storage=storage)
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    return sorted(done, key=lambda t: t.value)


def _evaluate(params: dict[str, float], workers: int) -> dict[str, list[float]]:
    """Both metrics of ``params`` on each fresh seed."""
    values = tuple(params.items())
    argsets = [(SCENARIO, [], Task(0, values, seed), "analytic", None) for seed in FRESH_SEEDS]
    rows = list(backend("local", workers)(run_task, argsets))
    return {m: [float(r[m]) for r in rows] for m in METRICS}


def _vals(rows: list[dict], metric: str) -> list[float]:
    return [float(r[metric]) for r in rows if r.get(metric) not in ("", None)]


def _text(v: list[float]) -> str:
    return f"{np.mean(v) * 1000:.3f} ± {np.std(v) * 1000:.3f} mm"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--grid", type=int, default=9, help="values per gain in the landscape")
    parser.add_argument("--out", type=Path, default=Path("runs/metric_discrimination"))
    args = parser.parse_args()
    report: dict = {
        "command": "agvsim tune paper_corridor.yaml --trials "
        f"{args.trials} --workers {args.workers} --param control.K1=0:20 "
        "--param control.K2=0:40 [--metric M]",
        "fresh_seeds": list(FRESH_SEEDS),
    }
    for metric in METRICS:
        trials = _tune(args.out / f"tune_{metric}", metric, args.trials, args.workers)
        best, median = trials[0], trials[len(trials) // 2]
        entry = {
            "trials_complete": len(trials),
            "study_values_m": [trials[0].value, trials[-1].value],
        }
        print(
            f"\n--metric {metric}: {len(trials)} trials, study values "
            f"{trials[0].value * 1000:.3f} .. {trials[-1].value * 1000:.3f} mm"
        )
        for label, trial in (("best", best), ("median", median)):
            scores = _evaluate(trial.params, args.workers)
            gains = {k.split(".")[-1]: round(v, 3) for k, v in trial.params.items()}
            entry[label] = {
                "trial": trial.number,
                "gains": gains,
                "study_value_m": trial.value,
                "fresh": scores,
            }
            print(
                f"  {label:6} #{trial.number:<3} K1 {gains['K1']:6.2f} K2 {gains['K2']:6.2f}: "
                + "; ".join(f"{m} {_text(scores[m])}" for m in METRICS)
            )
        for m in METRICS:
            b, md = np.mean(entry["best"]["fresh"][m]), np.mean(entry["median"]["fresh"][m])
            entry[f"median_over_best_{m}"] = md / b
            print(f"  on 5 fresh seeds, {m}: median / best = {md / b:.3f}")
        report[metric] = entry
    # The landscape of both metrics over the tune's ranges.
    n = args.grid
    grids = [f"control.K1=0:20:{n}", f"control.K2=0:40:{n}"]
    rows = run_sweep(SCENARIO, grids, args.out / "sweep", workers=args.workers, progress=False)
    from agvsim.tools.sweep_grid import parse_grids

    parsed = parse_grids(grids)
    DOCS.mkdir(parents=True, exist_ok=True)
    name = load_scenario(SCENARIO).name
    for metric in METRICS:
        short = metric.removesuffix("_m")
        heatmap(
            DOCS / f"landscape_{short}.png", parsed, rows, f"{name} ({SCENARIO})", metric, log=True
        )
    report["landscape"] = {
        m: {"min_m": min(_vals(rows, m)), "max_m": max(_vals(rows, m))} for m in METRICS
    }
    (DOCS / "metric_discrimination.json").write_text(json.dumps(report, indent=1) + "\n")
    print(f"\nlandscapes: {DOCS}/landscape_*.png; figures: {DOCS}/metric_discrimination.json")


if __name__ == "__main__":
    main()
