"""The paper's incremental PID (§5.2, eq. 7–9) on the combined angle and position error.

    e(k)  = K1·θ(k) + K2·r(k)                                   (eq. 9, last line)
    Δu(k) = A·e(k) + B·e(k−1) + C·e(k−2),
            A = Kp + Ki + Kd, B = −(Kp + 2 Kd), C = Kd          (eq. 7, 8)
    u(k)  = u(k−1) + Δu(k)
    left  = V − u(k),  right = V + u(k)                         (eq. 9)

How we read eq. 9. As printed it says SpeedL = Speed − Δu(k), SpeedR = Speed + Δu(k) while the
text says the increments are used "in the calculation of u(k)". Read literally, the speed
difference would be the increment alone — a PID on the rate of change of the steering, which
does not hold a correction once the error stops changing. We read Speed as the speed *command*
being updated (SpeedL(k) = SpeedL(k−1) − Δu(k)), which is the velocity-form PID: the track speeds
are V ∓ u(k) with u(k) the sum of the increments. That is also what the incremental form is for.

Signs. θ(k) and r(k) in eq. 9 are the deviations *of the path from the AGV*: positive when the
path lies to the AGV's left (so that a positive e steers left, right track faster). Our path
errors (docs/architecture.md#frames) are those of the AGV from the path, positive when the AGV is
left of the path: the paper's θ, r are their negatives, and :meth:`IncrementalPid.step` takes
ours.

Saturation and anti-windup: the commanded u is clamped to the room the navigator leaves (both
track speeds within their limit, and an optional bounded turn rate). Clamping
the velocity-form state itself would be wrong: it throws away the proportional
part of a large error (the P increments then pull u back while the error is still large and only
the I term is left to close it, slowly). So the state u(k) = u(k−1) + Δu(k) keeps its P and D
increments, and the integral increment Ki·e(k) (= (A + B + C)·e(k)) is skipped while the
output is saturated in its direction (conditional integration): u cannot run away, and the
controller comes out of saturation as soon as the error allows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from agvsim.control.laws import LawInput


@dataclass(frozen=True)
class IncrementalGains:
    """A, B, C of eq. 8.

    Attributes:
        a, b, c: the increment's weights on e(k), e(k−1), e(k−2).
    """

    a: float
    b: float
    c: float

    @classmethod
    def from_pid(cls, kp: float, ki: float, kd: float) -> IncrementalGains:
        """Eq. 8: A = Kp + Ki + Kd, B = −(Kp + 2 Kd), C = Kd."""
        return cls(a=kp + ki + kd, b=-(kp + 2.0 * kd), c=kd)


class IncrementalPid:
    """The incremental PID of eq. 7–9 with saturation and conditional integration.

    Args:
        gains: A, B, C.
        k1: weight of the angle deviation θ (per rad).
        k2: weight of the position deviation r (per m).
    """

    def __init__(self, gains: IncrementalGains, k1: float, k2: float) -> None:
        self.gains = gains
        self.k1 = k1
        self.k2 = k2
        self.reset()

    def reset(self) -> None:
        """Forgets the error history and the steering state."""
        self.u = 0.0
        self.e1 = 0.0
        self.e2 = 0.0
        self.saturated = False

    def steer(self, x: LawInput) -> float:
        """The steering law's tick (:class:`agvsim.control.laws.SteeringLaw`): u of eq. 9."""
        return self.step(x.heading_err_rad, x.cross_track_m, x.steer_room_mps)

    def step(self, heading_err_rad: float, cross_track_m: float, room: float) -> float:
        """One control tick: eq. 7–8 with conditional integration.

        Args:
            heading_err_rad: θ > 0 when the AGV points left of the path
                (docs/architecture.md#frames).
            cross_track_m: r > 0 when the AGV is left of the path.
            room: the largest |u| the limits leave (the tracks get V − u and V + u, eq. 9).

        Returns:
            u(k), clamped to ±``room``.
        """
        g = self.gains
        e = -(self.k1 * heading_err_rad + self.k2 * cross_track_m)  # eq. 9, from our errors
        du = g.a * e + g.b * self.e1 + g.c * self.e2  # eq. 8
        self.e2, self.e1 = self.e1, e
        du_integral = (g.a + g.b + g.c) * e  # the Ki·e(k) part of Δu(k)
        u = self.u + du  # eq. 7: u(k) = u(k−1) + Δu(k)
        if abs(u) > room and du_integral * u > 0:
            u -= du_integral  # conditional integration: no windup while saturated
        self.u = u
        self.saturated = abs(u) > room
        return min(max(u, -room), room)
