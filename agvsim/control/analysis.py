"""Loop analysis of the lateral controller with python-control.

The lateral dynamics about a straight path at speed V, linearised (small heading error):

    ṙ = V θ,   θ̇ = 2 w / B,   ẇ = (u − w) / τ

with r the cross-track error, θ the heading error, w the actual half-difference of the track
speeds (right = V + w, left = V − w), u its command, B the *effective* track gauge (skid
steering slips) and τ the motor lag. The plant is discretised with a zero-order hold at the
control period T; the measurement may be delayed by d ticks (0 when the loop carries the vision
fix forward to the current tick with odometry, as :class:`agvsim.loop.Loop` does). The controller
is the incremental PID of eq. 7–9 on e = −(K1 θ + K2 r):

    C(z) = (A z² + B z + C) / (z² − z)

Saturation and the acceleration limit are left out: the analysis holds for small deviations.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import control as ct
import numpy as np


@dataclass(frozen=True)
class LateralModel:
    """Parameters of the linearised lateral loop.

    Attributes:
        speed_mps: V.
        gauge_m: effective track gauge B.
        motor_tau_s: motor lag τ (0: none).
        period_s: control period T.
        delay_ticks: measurement delay d in control ticks.
    """

    speed_mps: float
    gauge_m: float
    motor_tau_s: float
    period_s: float
    delay_ticks: int = 0


@dataclass(frozen=True)
class LoopReport:
    """Margins and closed-loop poles for one set of gains.

    Attributes:
        gain_margin: gain margin (factor; inf if none).
        phase_margin_deg: phase margin in degrees (inf if none).
        gain_crossover_rps: frequency of the phase margin (rad/s).
        poles: closed-loop poles (z-plane).
        stable: all poles inside the unit circle.
        damping: smallest damping ratio of the poles (as s = ln z / T).
    """

    gain_margin: float
    phase_margin_deg: float
    gain_crossover_rps: float
    poles: np.ndarray
    stable: bool
    damping: float


def _sampled(model: LateralModel, c: np.ndarray) -> ct.StateSpace:
    """The plant from u to ``c`` · (r, θ) (``c``: (m, 2)), sampled with a zero-order hold."""
    v, b, tau = model.speed_mps, model.gauge_m, model.motor_tau_s
    if tau > 0:
        a = np.array([[0.0, v, 0.0], [0.0, 0.0, 2.0 / b], [0.0, 0.0, -1.0 / tau]])
        bu = np.array([[0.0], [0.0], [1.0 / tau]])
        c = np.hstack([c, np.zeros((len(c), 1))])  # w is not measured
    else:
        a = np.array([[0.0, v], [0.0, 0.0]])
        bu = np.array([[0.0], [2.0 / b]])
    return ct.sample_system(ct.ss(a, bu, c, np.zeros((len(c), 1))), model.period_s, method="zoh")


def _delay(model: LateralModel) -> ct.TransferFunction:
    """The measurement delay of d ticks, z^−d."""
    return ct.tf([1.0], [1.0] + [0.0] * model.delay_ticks, model.period_s)


def plant(model: LateralModel, k1: float, k2: float) -> ct.TransferFunction:
    """Discrete transfer function from u to K1·θ + K2·r, with the measurement delay."""
    g = ct.ss2tf(_sampled(model, np.array([[k2, k1]])))
    return g * _delay(model) if model.delay_ticks > 0 else g


def controller(a: float, b: float, c: float, period_s: float) -> ct.TransferFunction:
    """The incremental PID, eq. 7–8: C(z) = (A z² + B z + C) / (z² − z)."""
    return ct.tf([a, b, c], [1.0, -1.0, 0.0], period_s)


def analyse(
    model: LateralModel, k1: float, k2: float, abc: tuple[float, float, float]
) -> LoopReport:
    """Margins and closed-loop poles of the lateral loop for gains K1, K2 and A, B, C."""
    loop = controller(*abc, model.period_s) * plant(model, k1, k2)
    return _report(loop, ct.feedback(loop, 1), model.period_s)


def _report(open_loop: ct.LTI, closed_loop: ct.LTI, period_s: float) -> LoopReport:
    """The margins of ``open_loop`` (negative feedback) and the poles of ``closed_loop``."""
    poles = np.asarray(ct.poles(closed_loop), dtype=complex)
    stable = bool(np.all(np.abs(poles) < 1.0 - 1e-9))
    with warnings.catch_warnings():
        # python-control says when it falls back from the polynomial method to the frequency
        # response one: that is a detail of how, not a problem with the result.
        warnings.filterwarnings("ignore", message="stability_margins", category=UserWarning)
        gm, pm, _, wcp = ct.margin(open_loop)
    return LoopReport(
        gain_margin=float(gm),
        phase_margin_deg=float(pm),
        gain_crossover_rps=float(wcp),
        poles=poles,
        stable=stable,
        damping=_min_damping(poles, period_s),
    )


def _min_damping(poles: np.ndarray, period_s: float) -> float:
    zetas = []
    for p in poles:
        if abs(p) < 1e-12:
            continue  # a pure delay pole: infinitely fast
        s = np.log(complex(p)) / period_s
        zetas.append(-s.real / abs(s) if abs(s) > 0 else 1.0)
    return float(min(zetas)) if zetas else 1.0


def stability_map(
    model: LateralModel,
    abc: tuple[float, float, float],
    k1_values: np.ndarray,
    k2_values: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-loop verdicts on a K1 × K2 grid.

    Returns:
        (stable (len(k2), len(k1)) bool, damping (len(k2), len(k1)) float; NaN where unstable).
    """
    stable = np.zeros((len(k2_values), len(k1_values)), dtype=bool)
    damping = np.full(stable.shape, np.nan)
    c = controller(*abc, model.period_s)
    for i, k2 in enumerate(k2_values):
        for j, k1 in enumerate(k1_values):
            if k1 == 0 and k2 == 0:
                continue  # no feedback at all: the heading integrates freely (marginal)
            poles = np.asarray(ct.poles(ct.feedback(c * plant(model, k1, k2), 1)), dtype=complex)
            if np.all(np.abs(poles) < 1.0 - 1e-9):
                stable[i, j] = True
                damping[i, j] = _min_damping(poles, model.period_s)
    return stable, damping


def time_constant_s(report: LoopReport, period_s: float) -> float:
    """Time constant of the slowest closed-loop pole (s); inf if not stable."""
    if not report.stable:
        return math.inf
    mags = np.abs(report.poles)
    slowest = float(np.max(mags[mags > 1e-12])) if np.any(mags > 1e-12) else 0.0
    return -period_s / math.log(slowest) if 0 < slowest < 1 else 0.0


# --- the LQR -------------------------------------------------------------------------------------


def lqr_controller(gain: np.ndarray, period_s: float) -> ct.StateSpace:
    """The LQR law (:class:`agvsim.control.laws.Lqr`) as a system from (r, θ) to u.

    Its states are the delay line of the commands it sent: u(k) = −K_y·(r, θ) − K_z·z(k), and
    z shifts by one each tick, taking u(k).
    """
    k = np.asarray(gain, dtype=np.float64).reshape(1, -1)
    ky, kz = k[:, :2], k[:, 2:]
    d = kz.shape[1]
    if d == 0:  # a static gain (a state that stays 0 keeps python-control's shapes)
        return ct.ss(np.zeros((1, 1)), np.zeros((1, 2)), np.zeros((1, 1)), -ky, period_s)
    shift = np.eye(d, k=1)
    last = np.zeros((d, 1))
    last[-1, 0] = 1.0
    return ct.ss(shift - last @ kz, -last @ ky, -kz, -ky, period_s)


def analyse_lqr(model: LateralModel, gain: np.ndarray) -> LoopReport:
    """Margins (at the plant's input) and closed-loop poles of the LQR on the lateral plant."""
    # The plant from u to (r, θ), the measurement delay at its input: in a loop with one input
    # it may sit there (the loop's poles are the same).
    p = _sampled(model, np.eye(2))
    p = p * ct.ss(_delay(model)) if model.delay_ticks > 0 else p
    c = lqr_controller(gain, model.period_s)
    # The loop broken at u, negative feedback.
    return _report(-(c * p), ct.feedback(p, c, sign=1), model.period_s)
