"""Navigation along the planned path: the on-board computer's side of the loop.

From the pose estimate the navigator follows the current path segment with a steering law
(:mod:`agvsim.control.laws`; the paper's incremental PID unless the scenario names another); it
slows down before a corner, turns on the spot to the next segment (tracks can), and stops at the
end of the path. On top: the operator's buttons (semi-automatic mode: stop, resume, speed) and
the protective stop on the range sensors, which resumes once the way is clear. The law decides
the steering u while following; the navigator clamps it to the room the track-speed limit and
the turn bound leave, and sends left = V − u, right = V + u (eq. 9).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agvsim.control.laws import LawInput, SteeringLaw
from agvsim.control.path import Polyline
from agvsim.control.pid import IncrementalGains, IncrementalPid


@dataclass(frozen=True)
class NavigatorSettings:
    """Navigation settings (from the scenario's control section).

    Attributes:
        base_speed_mps: V.
        k1, k2: weights of the angle and position deviations.
        gains: A, B, C of the incremental PID.
        track_speed_limit_mps: track-speed saturation.
        stop_distance_m: protective stop when a front range sensor reads less.
        resume_clearance_m: resume once all read more than stop distance + this, for resume_s.
        resume_s: how long the way must stay clear.
        turn_speed_mps: track speed of a spot turn at a corner.
        approach_decel_mps2: deceleration used to plan stopping at corners and at the goal.
        control_period_s: the controller's period.
        max_turn_rate_rps: while following, the commanded yaw rate (track-speed difference over
            ``gauge_m``) stays within this: a large error (a start off the path, a jump of the
            estimate after a relocalisation) turns the AGV at a bounded rate instead of
            saturating the PID into a spot turn. None: the paper's controller, limited by the
            track speeds alone.
        gauge_m: the odometry's effective gauge, to turn the rate into a track-speed difference.
        delay_s: a frame's result reaches the controller this long after its exposure (for the
            law's input).
    """

    base_speed_mps: float
    k1: float
    k2: float
    gains: IncrementalGains
    track_speed_limit_mps: float
    stop_distance_m: float = 0.5
    resume_clearance_m: float = 0.15
    resume_s: float = 0.5
    turn_speed_mps: float = 0.25
    approach_decel_mps2: float = 0.6
    control_period_s: float = 0.04
    max_turn_rate_rps: float | None = None
    gauge_m: float = 1.9
    delay_s: float = 0.0

    @property
    def steer_limit_mps(self) -> float:
        """The largest u of eq. 9 (half the track-speed difference) while following."""
        if self.max_turn_rate_rps is None:
            return math.inf
        return 0.5 * self.max_turn_rate_rps * self.gauge_m


@dataclass(frozen=True)
class PidTerms:
    """A read-only view of the steering after a tick (for observers and envs).

    Another law than the incremental PID has no error history and no gains: its ``e`` and
    ``e_prev`` are 0, its ``k1`` and ``k2`` NaN.

    Attributes:
        u: the steering u(k) (m/s; before saturation).
        e: the combined error e(k) of eq. 9.
        e_prev: e(k−1).
        k1, k2: the gains in force.
        saturated: whether u exceeded the room left by the track-speed limits.
    """

    u: float
    e: float
    e_prev: float
    k1: float
    k2: float
    saturated: bool


class LawError(RuntimeError):
    """The steering law raised, or gave a steering that is not a finite number.

    Args:
        t_s: simulated time of the tick.
        cause: what went wrong.
    """

    def __init__(self, t_s: float, cause: str) -> None:
        self.t_s = t_s
        self.cause = cause
        super().__init__(f"at t = {t_s:.2f} s: {cause}")


@dataclass(frozen=True)
class OperatorAction:
    """A scheduled operator command: ``stop``, ``resume`` or ``set_speed``."""

    t_s: float
    action: str
    speed_mps: float | None = None


# Corners sharper than this are taken by stopping and turning on the spot.
_SPOT_TURN_RAD = math.radians(20.0)
_ALIGNED_RAD = math.radians(2.0)
_CREEP_MPS = 0.05


class Navigator:
    """Path following with a steering law, corners, goal, operator and protective stop.

    Args:
        path: the planned path.
        settings: navigation settings.
        operator: scheduled operator actions (semi-automatic mode), in time order.
        law: the steering law (:class:`agvsim.control.laws.SteeringLaw`); None: the incremental
            PID of ``settings``.
    """

    def __init__(
        self,
        path: Polyline,
        settings: NavigatorSettings,
        operator: list[OperatorAction] | None = None,
        law: SteeringLaw | None = None,
    ) -> None:
        self.path = path
        self.settings = settings
        self.operator = list(operator or [])
        if law is None:
            law = IncrementalPid(settings.gains, settings.k1, settings.k2)
        self.law = law
        self._u = 0.0
        self._saturated = False
        self.segment = 0
        self.turning = False
        self.goal_reached = False
        self.operator_stopped = False
        self.speed = settings.base_speed_mps
        self.protective_stop = False
        self._clear_since: float | None = None
        self._next_op = 0
        self.status = "start"

    @property
    def pid(self) -> IncrementalPid | PidTerms:
        """The incremental PID when it is the law (its gains settable), else :attr:`terms`."""
        if isinstance(self.law, IncrementalPid):
            return self.law
        return self.terms

    @property
    def terms(self) -> PidTerms:
        """The steering's terms after the last tick (:class:`PidTerms`)."""
        law = self.law
        if isinstance(law, IncrementalPid):
            return PidTerms(law.u, law.e1, law.e2, law.k1, law.k2, law.saturated)
        return PidTerms(self._u, 0.0, 0.0, math.nan, math.nan, self._saturated)

    def set_law_params(self, values: dict[str, float]) -> None:
        """Sets the law's parameters by name from the next tick on (the law keeps its state).

        Raises:
            ValueError: a name the law has no attribute of.
        """
        for name, value in values.items():
            if not hasattr(self.law, name):
                raise ValueError(f"the steering law {type(self.law).__name__} has no {name!r}")
            setattr(self.law, name, float(value))

    # --- the tick -------------------------------------------------------------------------------

    def _apply_operator(self, t: float) -> None:
        while self._next_op < len(self.operator) and self.operator[self._next_op].t_s <= t + 1e-9:
            op = self.operator[self._next_op]
            self._next_op += 1
            if op.action == "stop":
                self.operator_stopped = True
            elif op.action == "resume":
                self.operator_stopped = False
            elif op.action == "set_speed" and op.speed_mps is not None:
                self.speed = op.speed_mps

    def _update_protective_stop(self, t: float, front_ranges: np.ndarray) -> None:
        s = self.settings
        # A handful of readings: plain floats (NaN wins, as in np.min).
        values = np.asarray(front_ranges, dtype=np.float64).ravel().tolist()
        nearest = math.nan if any(v != v for v in values) else min(values, default=math.inf)
        if nearest < s.stop_distance_m:
            self.protective_stop = True
            self._clear_since = None
        elif self.protective_stop:
            if nearest > s.stop_distance_m + s.resume_clearance_m:
                if self._clear_since is None:
                    self._clear_since = t
                if t - self._clear_since >= s.resume_s - 1e-9:
                    self.protective_stop = False
            else:
                self._clear_since = None

    def command(
        self,
        t: float,
        pose: np.ndarray | None,
        front_ranges: np.ndarray,
        *,
        localised: bool = True,
        covariance: Callable[[], np.ndarray | None] | None = None,
    ) -> tuple[float, float]:
        """Track-speed commands for this tick.

        Args:
            t: simulated time.
            pose: the on-board pose estimate (x, y, yaw), or None while there is none.
            front_ranges: readings of the forward-looking range sensors (m, inf = clear).
            localised: False while vision fixes have stopped arriving for too long: the AGV
                stops (status ``localisation_lost``) until they return.
            covariance: gives the (3, 3) covariance of perception's latest estimate (or None),
                for the law's input; called only when a law other than the built-in PID steers.

        Returns:
            (left, right) in m/s.

        Raises:
            LawError: the law raised, or its steering is not a finite number.
        """
        s = self.settings
        self._apply_operator(t)
        self._update_protective_stop(t, front_ranges)
        if self.goal_reached:
            self.status = "goal"
            return 0.0, 0.0
        for reason, active in (
            ("waiting_for_fix", pose is None),
            ("localisation_lost", not localised),
            ("protective_stop", self.protective_stop),
            ("operator_stop", self.operator_stopped),
        ):
            if active:
                self.status = reason
                self.law.reset()
                return 0.0, 0.0
        assert pose is not None
        path = self.path
        x, y, yaw = pose.tolist()
        if self.turning:
            # Spot turn onto the next segment, then follow it.
            _, _, h_next = path.segment_errors(x, y, yaw, self.segment + 1)
            if abs(h_next) <= _ALIGNED_RAD:
                self.turning = False
                self.segment += 1
                self.law.reset()
            else:
                self.status = "turning"
                u = -math.copysign(min(s.turn_speed_mps, 2.0 * abs(h_next) + 0.03), h_next)
                return -u, u

        while True:
            along, cross, heading = path.segment_errors(x, y, yaw, self.segment)
            length = path.segment_length(self.segment)
            corner = path.turn_after(self.segment)
            last = self.segment + 1 >= path.n_segments
            # A gentle bend is driven through: past its vertex, follow the next segment.
            if along >= length and not last and abs(corner) < _SPOT_TURN_RAD:
                self.segment += 1
            else:
                break
        remaining = length - along
        stop_here = last or abs(corner) >= _SPOT_TURN_RAD
        speed = self.speed
        if stop_here:
            if remaining <= 0.01:
                if last:
                    self.goal_reached = True
                    self.status = "goal"
                    return 0.0, 0.0
                self.turning = True
                self.status = "turning"
                return 0.0, 0.0
            # Plan to arrive at the corner (or the goal) at creeping speed.
            speed = min(speed, max(_CREEP_MPS, math.sqrt(2.0 * s.approach_decel_mps2 * remaining)))
        self.status = "following"
        # Both V − u and V + u within ±limit, and |u| within the steering limit.
        room = min(max(s.track_speed_limit_mps - abs(speed), 0.0), s.steer_limit_mps)
        law = self.law
        if type(law) is IncrementalPid:  # the paper's law needs no LawInput (its steer())
            u = law.step(heading, cross, room)
        else:
            x = LawInput(
                t_s=t,
                pose=np.array(pose, dtype=np.float64),  # a copy: the law cannot move it
                covariance=None if covariance is None else covariance(),
                path=path,
                segment=self.segment,
                along_m=along,
                cross_track_m=cross,
                heading_err_rad=heading,
                speed_mps=speed,
                base_speed_mps=self.speed,
                control_period_s=s.control_period_s,
                delay_s=s.delay_s,
                gauge_m=s.gauge_m,
                steer_room_mps=room,
            )
            try:
                u = float(law.steer(x))
            except Exception as e:  # a user's law can raise anything: the run ends cleanly
                raise LawError(t, f"{type(e).__name__}: {e}") from e
        if not math.isfinite(u):
            raise LawError(t, f"the steering is {u}")
        out = min(max(u, -room), room)
        self._u, self._saturated = u, abs(u) > room
        return speed - out, speed + out  # eq. 9
