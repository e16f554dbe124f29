"""Plots of a run (matplotlib, Agg backend; imported only when a plot is written)."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from agvsim.scenario import Scenario

if TYPE_CHECKING:
    from agvsim.runner import RunResult


def plot_trajectory(scenario: Scenario, result: RunResult, path: Path) -> None:
    """Top view: corridor, beacons, obstacles, the planned, true and estimated paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from agvsim.runner import TRAJECTORY_COLUMNS

    c = scenario.corridor
    col = TRAJECTORY_COLUMNS.index
    rows = result.rows
    xy = np.array([[r[col("x")], r[col("y")]] for r in rows])
    est = np.array(
        [[r[col("x_est")], r[col("y_est")]] for r in rows if r[col("x_est")] is not None]
    )
    aspect = c.width_m / c.length_m
    fig, ax = plt.subplots(figsize=(12, max(2.5, min(8.0, 12 * aspect + 1.5))))
    ax.add_patch(
        Rectangle((0, -c.width_m / 2), c.length_m, c.width_m, fill=False, lw=1.5, ec="0.3")
    )
    for ob in scenario.obstacles:
        sx, sy, _ = ob.size_m
        ax.add_patch(
            Rectangle(
                (ob.position_m[0] - sx / 2, ob.position_m[1] - sy / 2),
                sx,
                sy,
                color="saddlebrown",
                alpha=0.6,
                label="obstacle",
            )
        )
    style = {"window": "lightskyblue", "radiator": "0.6", "fire_hydrant": "red"}
    for obj in c.interference:
        y = c.width_m / 2 if obj.side == "left" else -c.width_m / 2
        ax.plot(
            [obj.x_m - obj.width_m / 2, obj.x_m + obj.width_m / 2],
            [y, y],
            color=style[obj.kind],
            lw=5,
            solid_capstyle="butt",
            label=obj.kind.replace("_", " "),
        )
    if result.beacons:
        b = np.array([bb["world_xyz"][:2] for bb in result.beacons])
        ax.scatter(
            b[:, 0],
            b[:, 1],
            c=[bb["rgb"] for bb in result.beacons],
            s=18,
            zorder=3,
            label="beacons (ceiling)",
        )
    wp = scenario.path().waypoints
    ax.plot(wp[:, 0], wp[:, 1], "--", color="tab:blue", lw=1.2, label="planned path")
    ax.plot(xy[:, 0], xy[:, 1], color="tab:red", lw=1.5, label="AGV (ground truth)")
    if est.size:
        ax.plot(est[:, 0], est[:, 1], color="tab:green", lw=1.0, label="AGV (estimate)")
    ax.set_aspect("equal")
    ax.set_xlim(-0.3, c.length_m + 0.3)
    ax.set_ylim(-c.width_m / 2 - 0.3, c.width_m / 2 + 0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    s = result.summary
    reason = s["terminated_reason"] or "completed"
    ax.set_title(
        f"{scenario.name}: {s['sim_time_s']:.1f} s, {s['distance_m']:.2f} m, "
        f"cross-track RMS {s['cross_track_rms_m'] * 100:.1f} cm ({reason})"
    )
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    ax.legend(
        unique.values(),
        unique.keys(),
        loc="upper center",
        bbox_to_anchor=(0.5, -0.2),
        ncol=min(len(unique), 7),
        fontsize=8,
        frameon=False,
    )
    with warnings.catch_warnings():
        # A scenario name in a script the font lacks draws as boxes; that is no reason to warn.
        warnings.filterwarnings("ignore", "Glyph .* missing from font", UserWarning)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
    plt.close(fig)
