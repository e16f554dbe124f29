"""``agvsim benchmark-laws``: each built-in steering law tuned alike, then compared on many worlds.

1. Each law is tuned by :func:`agvsim.tools.tune.run_tune` (Optuna TPE) with the same trial
   budget on the paper corridor (analytic sensor, one seed, the default tuning metric), over its
   two tunable parameters (:data:`TUNED`).
2. Each law, with its tuned parameters, runs ``seeds`` seeds of every case of :data:`CASES`.
3. ``docs/controllers.md`` gets the tables; the page's ``## Reading`` section (written by hand
   from the numbers) is kept when the page is written again.
"""

from __future__ import annotations

import concurrent.futures
import json
import math
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agvsim.metrics import SETTLED_BAND_M, settling_time
from agvsim.scenario import BUILTIN_LAWS, TUNABLE, load_scenario

LAWS = list(BUILTIN_LAWS)

# Each law's two tunable parameters and their ranges (the same budget of trials for each).
TUNED: dict[str, list[str]] = {
    law: [
        f"control.{'' if law == 'incremental_pid' else 'law_params.'}{name}={low:g}:{high:g}"
        for name, low, high in TUNABLE[law]
    ]
    for law in LAWS
}

# What the analytic sensor of a worn or badly lit camera sees (no shipped scenario holds one).
DEGRADED = [
    "perception.analytic.pixel_noise_std_px=1.5",
    "perception.analytic.miss_probability=0.2",
    "perception.analytic.false_positives_per_frame=0.5",
]
LATENCIES = [1, 2, 3, 4, 6, 8, 10]


@dataclass(frozen=True)
class Case:
    """One evaluation world: a scenario file, overrides, a sensor."""

    name: str
    scenario: str
    overrides: tuple[str, ...]
    sensor: str


CASES: list[Case] = [
    Case("straight corridor, analytic", "paper_corridor.yaml", (), "analytic"),
    Case("straight corridor, rendered", "paper_corridor.yaml", (), "rendered"),
    Case("L-turn, analytic", "l_turn.yaml", (), "analytic"),
    Case("L-turn, rendered", "l_turn.yaml", (), "rendered"),
    Case("right turn, analytic", "right_turn.yaml", (), "analytic"),
    Case("S-bends, analytic", "s_bends.yaml", (), "analytic"),
    Case("long corridor, analytic", "long_corridor.yaml", (), "analytic"),
    Case("realistic world, analytic", "paper_realistic.yaml", (), "analytic"),
    Case("degraded camera, analytic", "paper_corridor.yaml", tuple(DEGRADED), "analytic"),
    *(
        Case(
            f"latency {n} frames, analytic",
            "paper_corridor.yaml",
            (f"timing.perception_latency_frames={n}",),
            "analytic",
        )
        for n in LATENCIES
    ),
]


def tune_law(law: str, trials: int, out: Path, workers: int) -> dict[str, float]:
    """The law's tuned parameters (``key.path`` → value) from ``trials`` Optuna trials."""
    from agvsim.tools.tune import run_tune

    best = run_tune(
        str(_scenario_path("paper_corridor.yaml")),
        out / law,
        trials=trials,
        params=TUNED[law],
        overrides=[f"control.law={law}"],
        workers=workers,
        progress=False,
    )
    return {k: float(v) for k, v in best["best_params"].items()}


def _scenario_path(name: str) -> Path:
    return Path(__file__).resolve().parents[2] / "scenarios" / name


def evaluate_one(law: str, tuned: dict[str, float], case: Case, seed: int) -> dict[str, Any]:
    """One run of ``case`` with ``law`` and its tuned parameters: the table's figures."""
    from agvsim.tools.runner import run_scenario

    overrides = [f"control.law={law}", *(f"{k}={v!r}" for k, v in tuned.items())]
    overrides += [*case.overrides, f"seed={seed}"]
    scenario = load_scenario(_scenario_path(case.scenario), overrides)
    result = run_scenario(scenario, sensor=case.sensor)
    s, log = result.summary, result.trajectory
    t = log.array("t")
    cross = log.array("cross_track_m")
    settle_s = settling_time(t, cross)
    xy = np.column_stack([log.array("x"), log.array("y")])
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    settle_m = float(np.interp(settle_s, t, travelled)) if t.size else 0.0
    following = np.array([v == "following" for v in log.values("status")])
    u = 0.5 * (log.array("v_right_cmd") - log.array("v_left_cmd"))
    du = np.abs(np.diff(u))[following[1:] & following[:-1]]
    return {
        "law": law,
        "case": case.name,
        "seed": seed,
        "completed": bool(s["completed"]),
        "rms_after_5s_m": s["cross_track_rms_after_5s_m"],
        "max_after_5s_m": s["cross_track_max_after_5s_m"],
        "heading_rms_deg": s["heading_rms_deg"],
        "settling_m": settle_m,
        "effort_mps": float(np.mean(du)) if du.size else 0.0,
        "wall_s": s["wall_time_s"],
    }


def _mean(rows: list[dict[str, Any]], key: str) -> float:
    values = [r[key] for r in rows if r[key] is not None]
    return float(np.mean(values)) if values else math.nan


def _spread(rows: list[dict[str, Any]], key: str, scale: float = 1.0) -> str:
    """``mean ± sd`` over the seeds (the sd alone needs two)."""
    values = scale * np.array([r[key] for r in rows if r[key] is not None], dtype=float)
    if values.size == 0:
        return "-"
    if values.size == 1:
        return f"{values[0]:.2f}"
    return f"{values.mean():.2f} ± {values.std(ddof=1):.2f}"


def markdown(
    rows: list[dict[str, Any]],
    tuned: dict[str, dict[str, float]],
    *,
    header: str,
    reading: str,
) -> str:
    """``docs/controllers.md``: the header, the tuned parameters, the tables, the reading."""
    seeds = len({r["seed"] for r in rows})
    lines = [header, "", "## Tuned parameters", ""]
    lines += ["| law | parameters (tuned on the straight corridor, analytic) |", "|---|---|"]
    for law in LAWS:
        text = ", ".join(f"`{k.split('.')[-1]}` = {v:.4g}" for k, v in tuned[law].items())
        lines.append(f"| `{law}` | {text} |")
    lines += ["", "## Results", ""]
    lines.append(
        f"Means over {seeds} seeds (± their standard deviation). Cross-track RMS and max after "
        "the first 5 s (mm), heading RMS over the run (deg), settling distance: metres "
        "travelled until the cross-track "
        f"error stays within {SETTLED_BAND_M * 100:g} cm (the corridor and the realistic world "
        "start 0.3 m off the path), steering effort: mean |Δu| per control tick while following "
        "(mm/s). The shipped scenarios' perception latency is 1 frame: the latency sweep's "
        "1-frame case is the straight corridor again."
    )
    for case in CASES:
        these = [r for r in rows if r["case"] == case.name]
        if not these:
            continue
        lines += ["", f"### {case.name}", ""]
        lines += [
            "| law | completed | RMS after 5 s (mm) | max after 5 s (mm) | heading RMS (deg) "
            "| settling (m) | effort (mm/s) |",
            "|---|---|---|---|---|---|---|",
        ]
        for law in LAWS:
            rl = [r for r in these if r["law"] == law]
            done = sum(r["completed"] for r in rl)
            lines.append(
                f"| `{law}` | {done}/{len(rl)} | {_spread(rl, 'rms_after_5s_m', 1000)} | "
                f"{1000 * _mean(rl, 'max_after_5s_m'):.2f} | {_mean(rl, 'heading_rms_deg'):.2f} | "
                f"{_spread(rl, 'settling_m')} | {1000 * _mean(rl, 'effort_mps'):.2f} |"
            )
    lines += ["", "### Largest latency survived", ""]
    lines += [
        "The largest perception latency (frames) of the sweep at which every seed completed.",
        "",
        "| law | " + " | ".join(f"{n} frames" for n in LATENCIES) + " | largest survived |",
        "|---|" + "---|" * (len(LATENCIES) + 1),
    ]
    for law in LAWS:
        cells, survived = [], "none"
        for n in LATENCIES:
            rl = [
                r for r in rows if r["law"] == law and r["case"] == f"latency {n} frames, analytic"
            ]
            done = sum(r["completed"] for r in rl)
            cells.append(f"{done}/{len(rl)}")
            if rl and done == len(rl):
                survived = f"{n} frames" + (" (all of the sweep)" if n == LATENCIES[-1] else "")
        lines.append(f"| `{law}` | " + " | ".join(cells) + f" | {survived} |")
    lines += ["", "## Reading", "", reading.strip() or "(to be written from the numbers above)", ""]
    return "\n".join(lines)


def _kept_reading(path: Path) -> str:
    if not path.exists():
        return ""
    text = path.read_text(encoding="utf-8")
    _, sep, reading = text.partition("\n## Reading\n")
    return reading if sep else ""


def run_benchmark(
    out: Path, *, trials: int, seeds: int, workers: int, page: Path | None, command: str
) -> list[dict[str, Any]]:
    """Tunes every law, evaluates them on every case; writes ``out/rows.json`` and the page.

    Args:
        out: the directory for the studies and ``rows.json``.
        trials: Optuna trials per law.
        seeds: seeds per (law, case).
        workers: processes running the evaluation (and each study's trials).
        page: the Markdown page to write (its ``## Reading`` is kept), or None.
        command: the command line, for the page's header.
    """
    out.mkdir(parents=True, exist_ok=True)
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    start = time.perf_counter()
    tuned = {law: tune_law(law, trials, out / "studies", workers) for law in LAWS}
    tune_s = time.perf_counter() - start
    jobs = [
        (law, tuned[law], case, seed) for case in CASES for law in LAWS for seed in range(seeds)
    ]
    with concurrent.futures.ProcessPoolExecutor(workers) as pool:
        rows = list(pool.map(evaluate_one, *zip(*jobs, strict=True)))
    total_s = time.perf_counter() - start
    (out / "rows.json").write_text(json.dumps({"tuned": tuned, "rows": rows}, indent=1) + "\n")
    if page is not None:
        header = "\n".join(
            [
                "# Steering laws compared",
                "",
                "Generated by:",
                "",
                f"    {command}",
                "",
                f"on a machine whose `uptime` read, as it started: `{uptime}`. It took "
                f"{total_s / 60:.1f} min ({tune_s / 60:.1f} min tuning: {trials} Optuna TPE trials "
                f"per law on the straight corridor, analytic sensor, one seed, minimising "
                f"`tracking_cost_m`; then {seeds} seeds of each case below, {workers} worker "
                "processes).",
                "",
                "How to choose a law, and how to write one of your own: "
                "[the steering-law interface](architecture.md#steering-laws). The degraded camera "
                "is the analytic sensor with " + ", ".join(f"`{o}`" for o in DEGRADED) + "; the "
                "rendered camera runs on the straight corridor and the L-turn only (it is about "
                "ten times slower).",
            ]
        )
        page.write_text(
            markdown(rows, tuned, header=header, reading=_kept_reading(page)), encoding="utf-8"
        )
    return rows
