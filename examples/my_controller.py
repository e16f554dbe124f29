"""A steering law of your own: a proportional law on the path errors, with its own parameters.

Run it from the repository's root (the module must be on the Python path)::

    PYTHONPATH=examples agvsim run scenarios/paper_corridor.yaml --sensor analytic \\
        --set control.law=my_controller:ProportionalLaw \\
        --set control.law_params.k_cross=1.5 --set control.law_params.k_heading=1.2

The navigator calls :meth:`ProportionalLaw.steer` every control tick while it follows a path
segment, with an :class:`agvsim.control.laws.LawInput`; it returns u of eq. 9 (half the
track-speed difference, m/s, > 0 turns left). The navigator clamps u to the room the track-speed
limit and the turn bound leave, and does the corners, the goal and the stops itself.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from agvsim.control.laws import LawInput


class ProportionalParams(BaseModel):
    """The law's parameters, validated: a bad one is bad input (exit 2, naming it)."""

    model_config = ConfigDict(extra="forbid")

    k_cross: float = Field(
        1.0, gt=0.0, le=50.0, description="Yaw rate per m of cross-track (1/ms)."
    )
    k_heading: float = Field(1.0, gt=0.0, le=50.0, description="Yaw rate per rad of heading (1/s).")


class ProportionalLaw:
    """ω = −(k_cross·V·r + k_heading·θ): turn back towards the path, harder the farther off.

    Args:
        params: ``control.law_params`` as the scenario gives it.
    """

    def __init__(self, params: dict[str, Any]) -> None:
        self.params = ProportionalParams.model_validate(params)

    def reset(self) -> None:
        """No state to forget."""

    def steer(self, x: LawInput) -> float:
        """u of eq. 9 from the cross-track and heading errors (m/s)."""
        p = self.params
        yaw_rate = -(p.k_cross * x.speed_mps * x.cross_track_m + p.k_heading * x.heading_err_rad)
        return x.yaw_rate_to_u(yaw_rate)
