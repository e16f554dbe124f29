"""Steering laws: what turns the path errors into the steering u of eq. 9, one tick at a time.

The navigator (:class:`agvsim.control.navigator.Navigator`) keeps everything around the law:
corners and spot turns, the approach and the goal stop, the operator's buttons, the protective
stop, the turn bound and the track-speed saturation. While it follows a segment it hands the law
a :class:`LawInput` each control tick and sends ``left = V − u``, ``right = V + u`` with the law's
u clamped to the room the limits leave (:attr:`LawInput.steer_room_mps`).

A law is any object with the two methods of :class:`SteeringLaw` (a protocol: subclassing is not
needed). It is stateful, one object per run: a batch of N runs holds N laws, each called with
its own run's input (there is no batch axis in the interface).

The built-in laws (``control.law`` in a scenario):

* ``incremental_pid``: the paper's law (:class:`agvsim.control.pid.IncrementalPid`);
* ``pure_pursuit``: :class:`PurePursuit` (Coulter 1992);
* ``stanley``: :class:`Stanley` (Hoffmann, Tabin, Thrun et al. 2007);
* ``lqr``: :class:`Lqr`, an infinite-horizon discrete LQR on the lateral model.

Signs are those of docs/architecture.md#frames: the cross-track error r > 0 and the heading error
θ > 0 when the AGV is (points) left of the path; u > 0 turns left (right track faster). The yaw
rate of a steering u is ω = 2·u / gauge (the odometry's effective gauge).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from agvsim.control.path import Polyline


@dataclass(frozen=True)
class LawInput:
    """What the vehicle knows at a control tick, as a steering law gets it.

    Attributes:
        t_s: simulated time of the tick (s).
        pose: the on-board pose estimate (x, y, yaw): (3,) float64, the last vision fix carried
            forward to this tick with odometry.
        covariance: (3, 3) float64 covariance of perception's latest estimate (x, y, yaw), or
            None where the run has no perception to give one.
        path: the planned path.
        segment: the index of the path segment being followed (``path.segment(segment)``).
        along_m: the distance along the segment's line from its start (m).
        cross_track_m: r, the cross-track error against the segment's line (m, > 0: left).
        heading_err_rad: θ, the heading error against the segment (rad, > 0: points left).
        speed_mps: V this tick: the base speed, lowered on the approach to a corner or the goal.
        base_speed_mps: the base speed the scenario (or the operator's last ``set_speed``) set.
        control_period_s: the control period T (s).
        delay_s: how long after its exposure a frame's result reaches the controller (s): the
            perception latency plus the serial delay.
        gauge_m: the odometry's effective gauge (m): yaw rate = 2·u / gauge.
        steer_room_mps: the largest |u| the track-speed limit and the turn bound leave this tick
            (the navigator clamps to it; a law may use it against windup).
    """

    t_s: float
    pose: np.ndarray
    covariance: np.ndarray | None
    path: Polyline
    segment: int
    along_m: float
    cross_track_m: float
    heading_err_rad: float
    speed_mps: float
    base_speed_mps: float
    control_period_s: float
    delay_s: float
    gauge_m: float
    steer_room_mps: float

    def yaw_rate_to_u(self, yaw_rate_rps: float) -> float:
        """The steering u (m/s) of a commanded yaw rate: ω·gauge/2."""
        return 0.5 * yaw_rate_rps * self.gauge_m


@runtime_checkable
class SteeringLaw(Protocol):
    """The interface of a steering law: a stateful object, one per run.

    A user law is a class named in the scenario as ``control.law: "package.module:Class"``; it is
    constructed with the ``control.law_params`` mapping as its one argument (a ``dict``), which it
    may validate with its own pydantic model: a ``ValueError``, ``TypeError`` or pydantic
    ``ValidationError`` there is bad input (exit 2, naming the parameter).
    See ``examples/my_controller.py``.
    """

    def reset(self) -> None:
        """Forgets the law's state (called when the navigator stops, and after a spot turn)."""

    def steer(self, x: LawInput) -> float:
        """The steering u of eq. 9 for this tick (m/s; half the track-speed difference)."""


def clamp(value: float, room: float) -> float:
    """``value`` within ±``room``."""
    return min(max(value, -room), room)


class PurePursuit:
    """Pure pursuit (Coulter 1992): steer along the arc through a point a look-ahead ahead.

    The goal point lies on the segment's line at distance ``L = lookahead_m + lookahead_gain_s·V``
    from the AGV (or, when the AGV is farther than L from the line, at the foot of the
    perpendicular). With α the goal's bearing from the AGV's heading, the arc's curvature is
    κ = 2·sin α / L, and the yaw rate ω = V·κ.

    Args:
        lookahead_m: the look-ahead distance at standstill (m).
        lookahead_gain_s: its growth with speed (s): L = lookahead_m + this·V.
    """

    def __init__(self, lookahead_m: float = 1.0, lookahead_gain_s: float = 0.0) -> None:
        self.lookahead_m = lookahead_m
        self.lookahead_gain_s = lookahead_gain_s

    def reset(self) -> None:
        """Pure pursuit has no state."""

    def steer(self, x: LawInput) -> float:
        """U = ω·gauge/2 with ω = V·2·sin α / L."""
        v = x.speed_mps
        look = self.lookahead_m + self.lookahead_gain_s * v
        r = x.cross_track_m
        ahead = math.sqrt(max(look * look - r * r, 0.0))
        # The goal in the path's frame is (ahead, −r) from the AGV; α is its bearing from the
        # AGV's heading, θ from the path's.
        alpha = math.atan2(-r, ahead) - x.heading_err_rad
        distance = max(math.hypot(ahead, r), 1e-6)
        return x.yaw_rate_to_u(v * 2.0 * math.sin(alpha) / distance)


class Stanley:
    """The Stanley law (Hoffmann, Tabin, Thrun et al. 2007), for a tracked vehicle.

    The steering angle δ = −(heading_gain·θ + atan(k·r / (V + ε))) of the paper is turned into the
    yaw rate of a kinematic bicycle of wheelbase ``wheelbase_m`` at the same speed,
    ω = V·tan δ / wheelbase, with |δ| ≤ ``max_steer_deg``. The reference point is the AGV's
    centre (a tracked vehicle has no front axle).

    Args:
        k_per_s: k, the cross-track gain (1/s).
        softening_mps: ε, keeps the cross-track term finite at low speed (m/s).
        heading_gain: the weight of the heading term (1 in the paper).
        wheelbase_m: the virtual wheelbase that turns δ into a yaw rate (m).
        max_steer_deg: the steering angle's bound (deg).
    """

    def __init__(
        self,
        k_per_s: float = 1.0,
        softening_mps: float = 0.1,
        heading_gain: float = 1.0,
        wheelbase_m: float = 1.0,
        max_steer_deg: float = 60.0,
    ) -> None:
        self.k_per_s = k_per_s
        self.softening_mps = softening_mps
        self.heading_gain = heading_gain
        self.wheelbase_m = wheelbase_m
        self.max_steer_rad = math.radians(max_steer_deg)

    def reset(self) -> None:
        """The Stanley law has no state."""

    def steer(self, x: LawInput) -> float:
        """U = ω·gauge/2 with ω = V·tan δ / wheelbase."""
        v = x.speed_mps
        delta = -(
            self.heading_gain * x.heading_err_rad
            + math.atan(self.k_per_s * x.cross_track_m / (v + self.softening_mps))
        )
        delta = clamp(delta, self.max_steer_rad)
        return x.yaw_rate_to_u(v * math.tan(delta) / self.wheelbase_m)


def lqr_model(
    speed_mps: float, gauge_m: float, period_s: float, delay_ticks: int
) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the discrete lateral model about a straight path, the delay as states.

    State (r, θ, u(k−d), …, u(k−1)), input u(k):

        r(k+1) = r(k) + T·V·θ(k)
        θ(k+1) = θ(k) + T·(2/gauge)·u(k−d)

    the last d commands held in a delay line (d = 0: θ takes u(k) directly).
    """
    n = 2 + delay_ticks
    a = np.zeros((n, n))
    b = np.zeros((n, 1))
    a[0, 0] = a[1, 1] = 1.0
    a[0, 1] = period_s * speed_mps
    gain = period_s * 2.0 / gauge_m
    if delay_ticks == 0:
        b[1, 0] = gain
    else:
        a[1, 2] = gain  # the oldest command in the line acts now
        for i in range(2, n - 1):
            a[i, i + 1] = 1.0  # the line shifts by one
        b[n - 1, 0] = 1.0  # and takes this tick's command
    return a, b


def lqr_gain(
    speed_mps: float,
    gauge_m: float,
    period_s: float,
    delay_ticks: int,
    q_cross: float,
    q_heading: float,
    r_steer: float,
) -> np.ndarray:
    """The LQR's state feedback K ((1, 2 + d)): u = −K·x minimises Σ q_r·r² + q_θ·θ² + R·u².

    A design takes python-control tens of milliseconds; the N runs of a batch or a sweep that
    share one design compute it once (a cache of the pure function).
    """
    model = (speed_mps, gauge_m, period_s, int(delay_ticks))
    return np.array(_lqr_gain(model, (q_cross, q_heading, r_steer)))


@functools.lru_cache(maxsize=256)
def _lqr_gain(
    model: tuple[float, float, float, int], weights: tuple[float, float, float]
) -> tuple[tuple[float, ...], ...]:
    """:func:`lqr_gain` of :func:`lqr_model`'s arguments and (q_cross, q_heading, r_steer)."""
    import control as ct

    a, b = lqr_model(*model)
    q_cross, q_heading, r_steer = weights
    q = np.zeros((a.shape[0], a.shape[0]))
    q[0, 0], q[1, 1] = q_cross, q_heading
    k, _, _ = ct.dlqr(a, b, q, np.array([[r_steer]]))
    return tuple(tuple(float(x) for x in row) for row in np.asarray(k, dtype=np.float64))


class Lqr:
    """Infinite-horizon discrete LQR on the linearised lateral model, the frame delay as states.

    The model (:func:`lqr_model`) is the lateral one of docs/architecture.md about a straight
    path at the base speed, ṙ = V·θ, θ̇ = ω = 2u/gauge, discretised at the control period, with
    the last d commands as states (a delay line). The gain comes from ``control.dlqr``
    (python-control) and is designed again when the base speed, the period, the gauge or the
    delay change. The law keeps the commands it sent (clamped as the navigator clamps them) for
    the delay line's states.

    Args:
        q_cross: Q's weight on r² (1/m²).
        q_heading: Q's weight on θ² (1/rad²).
        r_steer: R, the weight on u² (s²/m²).
        delay_ticks: d, in control ticks; None: the run's frame delay (perception latency plus
            serial delay) rounded to ticks. The on-board computer carries each fix forward with
            odometry, so most of that delay is compensated: d = None is the cautious design.
    """

    def __init__(
        self,
        q_cross: float = 10.0,
        q_heading: float = 1.0,
        r_steer: float = 1.0,
        delay_ticks: int | None = None,
    ) -> None:
        self.q_cross = q_cross
        self.q_heading = q_heading
        self.r_steer = r_steer
        self.delay_ticks = delay_ticks
        self._designed: tuple[float, ...] | None = None
        self.gain = np.zeros((1, 2))
        self.reset()

    def reset(self) -> None:
        """Empties the delay line."""
        self._sent: list[float] = []

    def design(self, x: LawInput) -> np.ndarray:
        """The gain K for this input's speed, period, gauge and delay (cached)."""
        d = self.delay_ticks
        if d is None:
            d = round(x.delay_s / x.control_period_s)
        speed = max(x.base_speed_mps, 0.05)
        key = (speed, x.gauge_m, x.control_period_s, d, self.q_cross, self.q_heading, self.r_steer)
        if key != self._designed:
            self.gain = lqr_gain(*key)
            self._designed = key
            self._sent = self._sent[-d:] if d else []
        return self.gain

    def steer(self, x: LawInput) -> float:
        """U = −K·(r, θ, u(k−d), …, u(k−1))."""
        k = self.design(x)
        d = k.shape[1] - 2
        line = ([0.0] * d + self._sent)[-d:] if d else []
        u = -float(k[0, 0] * x.cross_track_m + k[0, 1] * x.heading_err_rad)
        for gain, sent in zip(k[0, 2:].tolist(), line, strict=True):
            u -= gain * sent
        out = clamp(u, x.steer_room_mps)
        if d:
            self._sent = [*line[1:], out]
        return u
