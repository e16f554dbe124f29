"""A sweep's output: ``results.csv`` and ``heatmap.png``.

``results.csv`` holds one row per run and is read back to resume; ``heatmap.png`` shows a
two-parameter grid.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from agvsim.tools.integrity import append_line, csv_line, read_results_checked

RESULTS = "results.csv"
BASE_COLUMNS = ("point", "seed", "status", "error")
STATUSES = ("ok", "error")  # a row's status: its run finished, or raised (error says what)
# Metrics that depend on the machine, not on the simulation: left out when comparing runs.
TIMING_METRICS = ("wall_time_s", "real_time_factor")


def read_results(path: Path) -> list[dict[str, str]]:
    """Rows of an existing results.csv (empty when there is none).

    A torn last row (a crash while it was written) is dropped, so that its run is done again;
    any other damage is bad input naming the file and the row (:mod:`agvsim.tools.integrity`).
    """
    return read_results_checked(path, BASE_COLUMNS[:2], STATUSES)


def _columns(keys: list[str], rows: list[dict[str, Any]]) -> list[str]:
    metrics = sorted({k for r in rows for k in r} - set(BASE_COLUMNS) - set(keys))
    return [*BASE_COLUMNS[:2], *keys, *BASE_COLUMNS[2:], *metrics]


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def write_results(path: Path, keys: list[str], rows: list[dict[str, Any]]) -> None:
    """Writes all rows, sorted by (point, seed), atomically."""
    rows = sorted(rows, key=lambda r: (int(r["point"]), int(r["seed"])))
    columns = _columns(keys, rows)
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(columns)
        for r in rows:
            writer.writerow([_cell(r.get(c)) for c in columns])
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)


def colour_limits(values: np.ndarray) -> tuple[float, float]:
    """Colour-scale limits that one outlier cannot flatten.

    The range of the values within Tukey's fences (1.5 interquartile ranges beyond the
    quartiles): values outside them are drawn in the end colour and marked, so the other cells
    keep their contrast. Data without outliers keeps its full range.

    Args:
        values: the cells, any shape; NaN (failed) cells are ignored.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return 0.0, 1.0
    if v.size >= 4:  # quartiles of fewer values say little
        q1, q3 = np.percentile(v, [25, 75])
        v = v[(v >= q1 - 1.5 * (q3 - q1)) & (v <= q3 + 1.5 * (q3 - q1))]
    lo, hi = float(v.min()), float(v.max())
    if hi <= lo:  # all (inner) cells alike
        pad = 0.05 * abs(lo) or 0.5
        lo, hi = lo - pad, hi + pad
    return lo, hi


def label_colour(rgba: tuple[float, ...]) -> str:
    """``"black"`` on a light cell, ``"white"`` on a dark one.

    The threshold 0.179 on the WCAG relative luminance is where black and white text have the
    same contrast ratio with the cell.

    Args:
        rgba: the cell's colour, sRGB components in [0, 1] (alpha ignored).
    """
    lin = [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in rgba[:3]]
    luminance = 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]
    return "black" if luminance > 0.179 else "white"


# How the heatmap shows a metric: its name, the unit of the cells and their scale from SI.
METRIC_LABELS = {
    "tracking_cost_m": ("Tracking cost (RMS after 5 s + 0.1 mm per s of settling)", "mm", 1000.0),
    "cross_track_rms_m": ("Cross-track RMS", "cm", 100.0),
    "cross_track_rms_after_5s_m": ("Cross-track RMS after 5 s", "mm", 1000.0),
}


def _has(rows: list[dict[str, Any]], metric: str) -> bool:
    return any(r.get("status") == "ok" and r.get(metric) not in ("", None) for r in rows)


def heatmap_metric(rows: list[dict[str, Any]]) -> str:
    """The metric a heatmap shows: ``tune``'s default, where the runs have it (longer than 5 s)."""
    from agvsim.metrics import DEFAULT_METRIC

    return DEFAULT_METRIC if _has(rows, DEFAULT_METRIC) else "cross_track_rms_m"


def heatmap_figure(
    grids: list[tuple[str, list[Any]]],
    rows: list[dict[str, Any]],
    scenario: str,
    metric: str | None = None,
    log: bool = False,
):
    """The figure of ``heatmap.png`` (a matplotlib Figure), or None if the grid is not 2-D numbers.

    Each cell is the metric's mean over its seeds, labelled with its value in a colour that
    contrasts with the cell; cells beyond the colour scale (see `colour_limits`) are labelled
    with ▲ or ▼, failed points are grey.

    Args:
        grids: the two grids, (key, values): x then y.
        rows: results rows (``point`` in ``itertools.product`` order, ``status``, the metric).
        scenario: how the title names the scenario.
        metric: the column to show; None: :func:`heatmap_metric` (what ``agvsim tune``
            minimises by default, ``tracking_cost_m``, where the runs have it).
        log: a logarithmic colour scale over the whole range (values spanning decades).
    """
    metric = metric or heatmap_metric(rows)
    name, unit, scale = METRIC_LABELS.get(metric, (metric, "", 1.0))
    if len(grids) != 2:
        return None
    (kx, vx), (ky, vy) = grids
    try:
        xs, ys = [float(v) for v in vx], [float(v) for v in vy]
    except (TypeError, ValueError):
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.full((len(ys), len(xs)), np.nan)
    by_point: dict[int, list[float]] = {}
    for r in rows:
        if r.get("status") == "ok" and r.get(metric) not in ("", None):
            by_point.setdefault(int(r["point"]), []).append(float(r[metric]))
    for i in range(len(xs)):
        for j in range(len(ys)):
            vals = by_point.get(i * len(ys) + j)  # points run in itertools.product order
            if vals:
                grid[j, i] = np.mean(vals) * scale
    finite = grid[np.isfinite(grid)]
    if log and finite.size and finite.min() > 0:
        lo, hi = float(finite.min()), float(finite.max())
    else:
        log = False
        lo, hi = colour_limits(grid)
    below, above = bool((finite < lo).any()), bool((finite > hi).any())
    cmap = matplotlib.colormaps["viridis_r"].with_extremes(bad="0.85")
    fig, ax = plt.subplots(figsize=(1.2 * len(xs) + 3, 0.9 * len(ys) + 2.5))
    scale: dict[str, Any] = {"vmin": lo, "vmax": hi}
    if log:
        scale = {"norm": matplotlib.colors.LogNorm(lo, hi)}
    im = ax.imshow(grid, origin="lower", cmap=cmap, aspect="auto", **scale)
    ax.grid(False)  # a style left by another plot (Optuna's) would draw lines over the cells
    ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
    ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
    ax.set_xlabel(kx)
    ax.set_ylabel(ky)
    for j in range(len(ys)):
        for i in range(len(xs)):
            value = grid[j, i]
            if np.isnan(value):
                text = "failed"
            else:
                text = f"{value:.1f}" + ("▲" if value > hi else "▼" if value < lo else "")
            colour = label_colour(cmap(im.norm(value)))
            ax.text(i, j, text, ha="center", va="center", color=colour, fontsize=8)
    seeds = max((len(v) for v in by_point.values()), default=1)
    shown = f"{name} ({unit})" if unit else name
    ax.set_title(
        f"{shown}, mean over {seeds} seed{'s' if seeds > 1 else ''}\n{scenario}",
        fontsize=10,
    )
    extend = {(False, False): "neither", (True, False): "min", (False, True): "max"}
    label = (
        metric
        + (f" ({unit})" if unit else "")
        + (": ▲▼ beyond the scale" if below or above else "")
    )
    fig.colorbar(im, ax=ax, label=label, extend=extend.get((below, above), "both"))
    fig.tight_layout()
    return fig


def heatmap(
    path: Path,
    grids: list[tuple[str, list[Any]]],
    rows: list[dict[str, Any]],
    scenario: str = "",
    metric: str | None = None,
    log: bool = False,
) -> bool:
    """Writes ``heatmap.png`` (see `heatmap_figure`); False if the grid is not 2-D numbers."""
    fig = heatmap_figure(grids, rows, scenario, metric, log)
    if fig is None:
        return False
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def append_result(
    path: Path, keys: list[str], row: dict[str, Any], rows: list[dict[str, Any]]
) -> None:
    """Appends ``row`` (the last of ``rows``) to results.csv.

    Rewrites the file when a new metric column appears (the first success, say).
    """
    columns = _columns(keys, rows)
    if path.exists():
        with open(path, newline="", encoding="utf-8") as f:
            header = next(csv.reader(f), [])
        if header == columns:
            # One write of the whole line: a crash leaves it whole or torn, never half of it.
            append_line(path, csv_line([_cell(row.get(c)) for c in columns]))
            return
    write_results(path, keys, rows)
