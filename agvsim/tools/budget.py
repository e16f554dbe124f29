"""``agvsim budget``: the error budget of the reality gap's sources (docs/fidelity.md).

The scenario runs with no source, with each source it turns on alone, and with all of them,
over N seeds (the scenario's seed, seed + 1, ...). ``budget.csv`` holds one row per run;
``budget.md`` the mean (and spread) of each configuration with its cost over the ideal world;
``tornado.png`` a tornado plot of cross-track RMS / max after 5 s and localisation RMS.

Sources (:data:`SOURCES`): ``mount`` (``camera.mount_roll_deg``, ``mount_pitch_deg``,
``lens_offset_error_m``), ``mast``, ``floor``, ``friction`` (patches), ``survey``, ``drive``,
``intrinsics``, ``lens`` (the true lens) and ``image`` (``reality.*``). All but ``image`` are
physics, geometry, where the true lens puts a beacon, or the on-board belief, so the analytic
sensor (which projects from the true camera pose through the true lens) reproduces them as the
rendered one does; ``image`` (PAL image formation) needs the rendered image: on the analytic
sensor it is left out of the budget, and said so (:data:`RENDERED_ONLY`).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from agvsim.errors import InputError
from agvsim.scenario import CameraConfig, RealityConfig, Scenario

BUDGET_MARKER_FILES = ("budget.csv", "budget.md")
METRICS = (
    ("cross_track_rms_after_5s_m", "cross-track RMS after 5 s"),
    ("cross_track_max_after_5s_m", "cross-track max after 5 s"),
    ("localisation_rms_m", "localisation RMS"),
)
# Each source: its scenario section and the fields that make it.
SOURCES: dict[str, tuple[str, tuple[str, ...]]] = {
    "mount": ("camera", ("mount_roll_deg", "mount_pitch_deg", "lens_offset_error_m")),
    "mast": ("reality", ("mast",)),
    "floor": ("reality", ("floor",)),
    "friction": ("reality", ("friction",)),
    "survey": ("reality", ("survey",)),
    "drive": ("reality", ("drive",)),
    "intrinsics": ("reality", ("calibrated_intrinsics",)),
    "lens": ("reality", ("lens_kb_coeffs",)),
    "image": ("reality", ("image",)),
}
# Sources that only the rendered image can show: the analytic sensor has no image.
RENDERED_ONLY: tuple[str, ...] = ("image",)
_SECTIONS = {"camera": CameraConfig, "reality": RealityConfig}


def _default(section: str, name: str) -> Any:
    return _SECTIONS[section].model_fields[name].get_default(call_default_factory=True)


def without_sources(scenario: Scenario) -> Scenario:
    """The scenario with every source at its default (off): the ideal world."""
    updates: dict[str, dict[str, Any]] = {"camera": {}, "reality": {}}
    for section, fields in SOURCES.values():
        for name in fields:
            updates[section][name] = _default(section, name)
    return scenario.model_copy(
        update={s: getattr(scenario, s).model_copy(update=u) for s, u in updates.items()}
    )


def with_only(scenario: Scenario, source: str) -> Scenario:
    """The ideal world with ``source`` as the scenario has it."""
    ideal = without_sources(scenario)
    section, fields = SOURCES[source]
    values = {name: getattr(getattr(scenario, section), name) for name in fields}
    return ideal.model_copy(update={section: getattr(ideal, section).model_copy(update=values)})


def sources_on(scenario: Scenario) -> list[str]:
    """The sources the scenario turns on, in :data:`SOURCES` order."""
    ideal = without_sources(scenario)
    return [
        name
        for name, (section, fields) in SOURCES.items()
        if any(
            getattr(getattr(scenario, section), f) != getattr(getattr(ideal, section), f)
            for f in fields
        )
    ]


def configurations(scenario: Scenario, sensor: str = "analytic") -> list[tuple[str, Scenario]]:
    """(label, scenario) of the budget: ``none``, each source alone, ``all``.

    On the analytic sensor the image's sources are left out: it has no image to form.
    """
    out = [("none", without_sources(scenario))]
    out += [
        (name, with_only(scenario, name))
        for name in sources_on(scenario)
        if sensor == "rendered" or name not in RENDERED_ONLY
    ]
    out.append(("all", scenario))
    return out


def run_one(label: str, scenario_data: dict[str, Any], seed: int, sensor: str) -> dict[str, Any]:
    """One run of the budget (what a worker executes with the rendered sensor): its row."""
    from agvsim.tools.runner import run_scenario

    scenario = Scenario.model_validate({**scenario_data, "seed": seed})
    return _row(label, seed, run_scenario(scenario, sensor=sensor).summary)


def run_many(
    tasks: list[tuple[str, dict[str, Any], int, str]], threads: int | None = None
) -> list[dict[str, Any]]:
    """Runs of the budget as one batch of single runs (a worker's share, analytic): their rows.

    Row i is :func:`run_one`'s for ``tasks[i]``, bit for bit (:func:`agvsim.tools.runner.
    run_scenarios`).
    """
    from agvsim.tools.runner import run_scenarios

    scenarios = [Scenario.model_validate({**data, "seed": seed}) for _, data, seed, _ in tasks]
    sensors = {sensor for *_, sensor in tasks}
    if len(sensors) != 1:
        raise ValueError("a batch of the budget runs one sensor")
    results = run_scenarios(scenarios, sensor=sensors.pop(), threads=threads)
    return [
        _row(label, seed, r.summary) for (label, _, seed, _), r in zip(tasks, results, strict=True)
    ]


def _row(label: str, seed: int, summary: dict[str, Any]) -> dict[str, Any]:
    """A budget row of a run's summary."""
    row: dict[str, Any] = {
        "source": label,
        "seed": seed,
        "completed": summary["completed"],
        "terminated_reason": summary["terminated_reason"],
    }
    row.update({k: summary.get(k) for k, _ in METRICS})
    return row


def run_budget(
    scenario: Scenario, seeds: int, sensor: str, workers: int = 1
) -> tuple[list[dict[str, Any]], list[str]]:
    """Runs the budget. Returns the rows (configuration order, then seed) and the labels."""
    from agvsim.tools.sweep import backend, physics_threads

    if seeds < 1 or workers < 1:
        raise InputError("--seeds/--workers", str(min(seeds, workers)), "must be at least 1")
    configs = configurations(scenario, sensor)
    tasks = [
        (label, sc.model_dump(), scenario.seed + k, sensor)
        for label, sc in configs
        for k in range(seeds)
    ]
    run = backend("local", workers)
    if sensor == "rendered":
        rows = list(run(run_one, tasks))
    else:  # each worker's share as one batch of single runs
        size = -(-len(tasks) // workers)
        shares = [
            (tasks[i : i + size], physics_threads(workers)) for i in range(0, len(tasks), size)
        ]
        rows = [row for share in run(run_many, shares) for row in share]
    order = {label: i for i, (label, _) in enumerate(configs)}
    rows.sort(key=lambda r: (order[r["source"]], r["seed"]))
    return rows, [label for label, _ in configs]


def _stats(rows: list[dict[str, Any]], label: str, key: str) -> tuple[float, float]:
    v = np.array([np.nan if r[key] is None else r[key] for r in rows if r["source"] == label])
    return float(np.nanmean(v)), float(np.nanstd(v))


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """``budget.csv``: one row per run."""
    keys = ["source", "seed", "completed", *(k for k, _ in METRICS), "terminated_reason"]
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(keys)
        for r in rows:
            w.writerow(
                [
                    "" if r[k] is None else (repr(r[k]) if isinstance(r[k], float) else r[k])
                    for k in keys
                ]
            )


def markdown(
    rows: list[dict[str, Any]], labels: list[str], scenario: str, sensor: str, seeds: int
) -> str:
    """``budget.md``: mean ± std per configuration, in cm, and the cost over ``none``."""
    head = ["source", *(f"{name} (cm)" for _, name in METRICS), "runs completed"]
    lines = [
        f"# Error budget: {scenario} ({sensor} sensor, {seeds} seed(s))",
        "",
        "Mean ± std over the seeds; in brackets the mean's excess over the ideal world (none).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    base = {k: _stats(rows, "none", k)[0] for k, _ in METRICS}
    for label in labels:
        cells = [label]
        for k, _ in METRICS:
            mean, std = _stats(rows, label, k)
            extra = "" if label == "none" else f" [{100 * (mean - base[k]):+.2f}]"
            cells.append(f"{100 * mean:.2f} ± {100 * std:.2f}{extra}")
        n = [r["completed"] for r in rows if r["source"] == label]
        cells.append(f"{sum(n)}/{len(n)}")
        lines.append("| " + " | ".join(cells) + " |")
    if sensor == "analytic" and RENDERED_ONLY:
        lines += [
            "",
            f"Not in this budget (they need --sensor rendered): {', '.join(RENDERED_ONLY)}.",
        ]
    return "\n".join(lines) + "\n"


def tornado(path: Path, rows: list[dict[str, Any]], labels: list[str], scenario: str) -> None:
    """``tornado.png``: per metric, each source's mean, as a bar from the ideal world's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sources = [label for label in labels if label != "none"]
    fig, axes = plt.subplots(
        1, len(METRICS), figsize=(4.2 * len(METRICS), 0.5 * len(sources) + 1.6)
    )
    for ax, (key, name) in zip(axes, METRICS, strict=True):
        base = 100 * _stats(rows, "none", key)[0]
        means = [100 * _stats(rows, s, key)[0] for s in sources]
        spread = [100 * _stats(rows, s, key)[1] for s in sources]
        order = np.argsort([abs(m - base) for m in means])
        y = np.arange(len(sources))
        ax.barh(
            y,
            [means[i] - base for i in order],
            left=base,
            xerr=[spread[i] for i in order],
            color=["#555" if sources[i] == "all" else "#d62" for i in order],
        )
        ax.set_yticks(y, [sources[i] for i in order])
        ax.axvline(base, color="k", lw=0.8)
        ax.set_xlabel(f"{name} (cm)")
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(f"{scenario}: error budget (bars start at the ideal world's value)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary_line(rows: list[dict[str, Any]], label: str) -> str:
    """``label: cross-track RMS a cm, max b cm, localisation c cm`` (means)."""
    vals = [100 * _stats(rows, label, k)[0] for k, _ in METRICS]
    return f"{label}: cross-track RMS {vals[0]:.2f} cm, max {vals[1]:.2f} cm, localisation " + (
        f"{vals[2]:.2f} cm" if not math.isnan(vals[2]) else "n/a"
    )
