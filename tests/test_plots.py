"""The run's and the paper reproduction's plots: what a reader needs is in them and unobstructed."""

from __future__ import annotations

import importlib.util
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest

from agvsim.scenario import load_scenario
from agvsim.tools.runner import run_scenario
from agvsim.viz.plotting import trajectory_figure

from .conftest import REPO, SCENARIOS


@pytest.fixture(scope="module")
def paper_run():
    scenario = load_scenario(SCENARIOS / "paper_corridor.yaml", ["duration_s=6"])
    return scenario, run_scenario(scenario, sensor="analytic")


def _overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def test_trajectory_legend_names_both_beacon_colours_and_covers_nothing(paper_run):
    scenario, result = paper_run
    fig = trajectory_figure(scenario, result)
    try:
        top, errors = fig.axes
        labels = [t.get_text() for t in top.get_legend().get_texts()]
        assert "beacon red (ceiling)" in labels and "beacon blue (ceiling)" in labels
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        for ax in (top, errors):
            legend = ax.get_legend().get_window_extent(renderer)
            assert not _overlap(legend, ax.xaxis.label.get_window_extent(renderer))
            assert not _overlap(legend, ax.get_window_extent(renderer))
    finally:
        plt.close(fig)


def test_trajectory_separates_truth_and_estimate_in_an_error_panel(paper_run):
    scenario, result = paper_run
    fig = trajectory_figure(scenario, result)
    try:
        _, errors = fig.axes
        lines = {ln.get_label(): ln for ln in errors.get_lines()}
        loc = lines["localisation error |estimate - truth|"].get_ydata()
        cross = lines["cross-track error (truth)"].get_ydata()
        # The estimate's millimetres are drawn on their own curve, not hidden under the truth's.
        assert 0.0 < float(np.median(loc)) < 2.0 and abs(float(cross[0])) > 25.0
        assert errors.get_yscale() == "symlog"
    finally:
        plt.close(fig)


def _paper_reproduction():
    spec = importlib.util.spec_from_file_location(
        "paper_reproduction", REPO / "scripts" / "paper_reproduction.py"
    )
    module = importlib.util.module_from_spec(spec)
    os.environ.setdefault("MUJOCO_GL", "egl")
    spec.loader.exec_module(module)
    return module


def test_fig13_legend_leaves_the_curves_clear():
    module = _paper_reproduction()
    x = np.linspace(1.0, 23.0, 100)
    curves = [("angle only (K2 = 0)", x, np.full_like(x, 0.28)), ("angle + position", x, 0 * x)]
    fig = module.fig13_figure(curves, "analytic")
    try:
        (ax,) = fig.axes
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        assert not _overlap(ax.get_legend().get_window_extent(renderer), ax.get_window_extent())
    finally:
        plt.close(fig)


def test_the_paper_reproduction_runs_the_world_as_built_and_the_controller_as_printed():
    """What its page says the Fig. 13 runs leave out, they leave out: no faults, no
    randomisation, no reality-gap source, and no turn-rate bound (the paper's PID as printed)."""
    module = _paper_reproduction()
    assert [name for name, _ in module.RUNS] == [
        "paper_fig13_angle_only",
        "paper_fig13_angle_position",
    ]
    gains = []
    for name, _ in module.RUNS:
        scenario = load_scenario(SCENARIOS / f"{name}.yaml")
        assert scenario.control.max_turn_rate_dps is None
        assert scenario.faults == [] and not scenario.randomisation.active
        assert not scenario.reality.active
        assert (scenario.agv.start.y_m, scenario.agv.start.yaw_deg) == (0.3, 5.0)
        gains.append((scenario.control.K1, scenario.control.K2))
    (k1_angle, k2_angle), (k1_both, k2_both) = gains
    assert k2_angle == 0 and k2_both > 0 and k1_angle == k1_both > 0
