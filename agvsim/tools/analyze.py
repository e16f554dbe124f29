"""``agvsim analyze``: the scenario's lateral loop, linearised, through python-control."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from agvsim.control.analysis import (
    LateralModel,
    LoopReport,
    analyse,
    analyse_lqr,
    stability_map,
    time_constant_s,
)
from agvsim.control.laws import Lqr, lqr_gain
from agvsim.errors import InputError
from agvsim.scenario import Scenario, incremental_gains, steering_law

K1_GRID = np.linspace(0.0, 30.0, 41)
K2_GRID = np.linspace(0.0, 60.0, 41)
# The LQR's map: Q's weights (R's weight fixed; only the ratios matter).
Q_CROSS_GRID = np.geomspace(0.5, 500.0, 25)
Q_HEADING_GRID = np.linspace(0.0, 50.0, 25)
ANALYSIS_MARKER_FILES = ("k1_k2_map.png", "q_map.png", "report.txt")
# The laws whose loop the command linearises; pure pursuit and Stanley are not (yet).
LINEARISED = ("incremental_pid", "lqr")


def check_linearised(scenario: Scenario, source: str) -> None:
    """Refuses a law the analysis does not linearise (naming ``control.law``)."""
    law = scenario.control.law
    if law not in LINEARISED:
        raise InputError(
            source,
            "control.law",
            f"agvsim analyze linearises {' and '.join(LINEARISED)}; {law} is not linearised "
            "(compare it in closed loop: agvsim benchmark-laws, docs/controllers.md)",
        )


def lqr_of(scenario: Scenario, model: LateralModel) -> tuple[Lqr, np.ndarray]:
    """The scenario's LQR and its gain, designed as a run designs it (its delay states)."""
    law = steering_law(scenario.control)
    assert isinstance(law, Lqr), "the scenario's law is lqr"
    from agvsim.scenario.objects import delivery_delay_s

    d = law.delay_ticks
    if d is None:
        d = round(delivery_delay_s(scenario) / model.period_s)
    gain = lqr_gain(
        model.speed_mps, model.gauge_m, model.period_s, d, law.q_cross, law.q_heading, law.r_steer
    )
    return law, gain


def lateral_model(scenario: Scenario, *, compensated: bool = True) -> LateralModel:
    """The linearised lateral loop of the scenario.

    Args:
        scenario: the scenario.
        compensated: the loop carries each vision fix forward to the current tick with odometry
            (what :class:`agvsim.loop.Loop` does), so no measurement delay is left; False
            models the perception latency and the serial delay as a pure delay instead.
    """
    from agvsim.run_plan import plan_run

    # The gauge an analytic run would use (``auto``: identified on its profile's physics).
    gauge = plan_run(scenario, "analytic").effective_gauge_m
    t = scenario.timing
    period = t.control_period_s
    delay = 0
    if not compensated:
        latency = t.perception_latency_frames * scenario.camera_period_s + t.serial_delay_s
        delay = round(latency / period)
    return LateralModel(
        speed_mps=scenario.control.base_speed_mps,
        gauge_m=gauge,
        motor_tau_s=scenario.agv.motor.time_constant_s,
        period_s=period,
        delay_ticks=delay,
    )


def report_text(scenario: Scenario, model: LateralModel) -> str:
    """Margins and closed-loop poles for the scenario's law and gains, as the command prints."""
    c = scenario.control
    if c.law == "lqr":
        law, gain = lqr_of(scenario, model)
        r = analyse_lqr(model, gain)
        gains = (
            f"law: lqr, q_cross = {law.q_cross:g}, q_heading = {law.q_heading:g}, "
            f"r_steer = {law.r_steer:g}, {gain.shape[1] - 2} delay state(s); "
            f"K = [{', '.join(f'{k:.4g}' for k in gain[0])}]"
        )
    else:
        g = incremental_gains(c.pid)
        abc = (g.a, g.b, g.c)
        r = analyse(model, c.K1, c.K2, abc)
        gains = (
            f"gains: K1 = {c.K1:g}, K2 = {c.K2:g}, "
            f"A = {abc[0]:.4g}, B = {abc[1]:.4g}, C = {abc[2]:.4g}"
        )
    return _report_lines(model, gains, r)


def _report_lines(model: LateralModel, gains: str, r: LoopReport) -> str:
    lines = [
        f"lateral loop at V = {model.speed_mps:g} m/s, effective gauge {model.gauge_m:g} m, "
        f"motor lag {model.motor_tau_s:g} s, T = {model.period_s:g} s, "
        f"measurement delay {model.delay_ticks} tick(s)",
        gains,
        f"closed loop: {'stable' if r.stable else 'UNSTABLE'}, smallest damping {r.damping:.3f}, "
        f"slowest time constant {time_constant_s(r, model.period_s):.2f} s",
        f"gain margin {_fmt(r.gain_margin)}, phase margin {_fmt(r.phase_margin_deg)}° "
        f"at {_fmt(r.gain_crossover_rps)} rad/s",
        "closed-loop poles (z):",
    ]
    for p in sorted(r.poles, key=lambda z: -abs(z)):
        lines.append(f"  {p.real:+.5f} {p.imag:+.5f}j   |z| = {abs(p):.5f}")
    return "\n".join(lines)


def _fmt(x: float) -> str:
    return "inf" if not math.isfinite(x) else f"{x:.3g}"


def write_map(
    scenario: Scenario, model: LateralModel, path: Path, *, progress: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Writes the K1 × K2 stability and damping map as PNG; returns (stable, damping).

    Args:
        scenario: the scenario (its PID and gains).
        model: the linearised loop.
        path: the PNG to write.
        progress: show a progress bar over the map's rows (on a terminal).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from tqdm import tqdm

    g = incremental_gains(scenario.control.pid)
    abc = (g.a, g.b, g.c)
    rows = [
        stability_map(model, abc, K1_GRID, K2_GRID[i : i + 1])
        for i in tqdm(range(len(K2_GRID)), disable=not progress, unit="row", desc="K1 x K2 map")
    ]  # one K2 row at a time, so that the bar moves
    stable = np.vstack([r[0] for r in rows])
    damping = np.vstack([r[1] for r in rows])
    fig, ax = plt.subplots(figsize=(7, 5.5))
    mesh = ax.pcolormesh(
        K1_GRID, K2_GRID, damping, cmap="viridis", vmin=0, vmax=1, shading="nearest"
    )
    fig.colorbar(mesh, ax=ax, label="smallest damping ratio ζ (blank: unstable)")
    ax.contour(K1_GRID, K2_GRID, stable.astype(float), levels=[0.5], colors="red", linewidths=1.5)
    ax.plot(scenario.control.K1, scenario.control.K2, "w*", ms=14, mec="k", label="scenario gains")
    ax.set_xlabel("K1 (angle weight, 1/rad)")
    ax.set_ylabel("K2 (position weight, 1/m)")
    ax.set_title(
        f"{scenario.name}: lateral loop at {model.speed_mps:g} m/s, A,B,C = "
        + ", ".join(f"{x:.3g}" for x in abc)
    )
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return stable, damping


def lqr_map(scenario: Scenario, model: LateralModel) -> tuple[np.ndarray, np.ndarray]:
    """The LQR's closed loop on a q_cross × q_heading grid: (stable, damping), (25, 25) each."""
    stable = np.zeros((len(Q_HEADING_GRID), len(Q_CROSS_GRID)), dtype=bool)
    damping = np.full(stable.shape, np.nan)
    for i, qh in enumerate(Q_HEADING_GRID):
        for j, qc in enumerate(Q_CROSS_GRID):
            design = scenario.control.model_copy(
                update={
                    "law_params": {**scenario.control.law_params, "q_cross": qc, "q_heading": qh}
                }
            )
            _, gain = lqr_of(scenario.model_copy(update={"control": design}), model)
            r = analyse_lqr(model, gain)
            if r.stable:
                stable[i, j], damping[i, j] = True, r.damping
    return stable, damping


def write_lqr_map(
    scenario: Scenario, model: LateralModel, path: Path
) -> tuple[np.ndarray, np.ndarray]:
    """Writes the LQR's q_cross × q_heading stability and damping map as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    law, _ = lqr_of(scenario, model)
    stable, damping = lqr_map(scenario, model)
    fig, ax = plt.subplots(figsize=(7, 5.5))
    mesh = ax.pcolormesh(
        Q_CROSS_GRID, Q_HEADING_GRID, damping, cmap="viridis", vmin=0, vmax=1, shading="nearest"
    )
    fig.colorbar(mesh, ax=ax, label="smallest damping ratio ζ (blank: unstable)")
    ax.plot(law.q_cross, law.q_heading, "w*", ms=14, mec="k", label="scenario weights")
    ax.set_xscale("log")
    ax.set_xlabel("q_cross (Q's weight on r², 1/m²)")
    ax.set_ylabel("q_heading (Q's weight on θ², 1/rad²)")
    ax.set_title(
        f"{scenario.name}: LQR on the lateral loop at {model.speed_mps:g} m/s, R = {law.r_steer:g}"
    )
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return stable, damping
