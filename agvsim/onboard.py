"""The on-board computer: what the vehicle itself runs, fed only what the vehicle would have.

:class:`OnboardComputer` takes the camera's measurements (an image or detections), the range
readings and the track encoders' readings, and holds:

- perception (:class:`~agvsim.perception.pipeline.Perception`), run on each measurement;
- the serial link to the IPC: a result reaches the controller ``perception_latency_frames``
  camera periods plus the serial delay (plus any link fault's extra delay) after its exposure,
  in the order sent;
- dead reckoning: the delivered estimate carried forward to the current tick with the odometry;
- the supervisor: no vision fix for ``control.localisation_timeout_s`` stops the AGV (status
  ``localisation_lost``) until one arrives, whoever commands it;
- the navigator (automatic and semi-automatic modes), the manual schedule, or an external
  command given to :meth:`OnboardComputer.decide`.

The serial link, dead reckoning, the EKF's state and the timeout's clock are a row of an
on-board core (:class:`agvsim.perception.onboard_core.OnboardCore`, compiled kernels over an env
axis): a single run's computer holds a core of one row, and a batch moves its envs' computers onto
rows of one core (:meth:`OnboardComputer.move_to`), so that a batched env is the single run.
Perception's state between frames is a row of the same core, and the analytic frames of a tick
go through perception over rows (:func:`perceive_detections`: one compiled call for the trusted
rows, :func:`agvsim.perception.pipeline.process_rows`); a single run's frame is its one row.

It never sees the ground truth or MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np

from agvsim import constants as names
from agvsim.control.navigator import PidTerms
from agvsim.perception.frame_rows import DetectionRows
from agvsim.perception.lens import Lens
from agvsim.perception.onboard_core import OnboardCore
from agvsim.perception.pipeline import Perception, RowFix, process_rows
from agvsim.perception.records import PerceptionOutput
from agvsim.records import Measurement, Status
from agvsim.scenario import make_navigator, manual_schedule

if TYPE_CHECKING:
    from agvsim.run_plan import RunPlan


@dataclass(frozen=True)
class Decision:
    """What the on-board computer decided at a tick.

    Attributes:
        command: (left, right) track speeds for the next period.
        status: what the mode logic did.
        estimate: the pose estimate (delivered and carried forward), or None.
        n_beacons: beacons measured in the last delivered frame (None without perception).
        fix_age_s: time since the exposure of the last vision fix delivered (None without
            perception).
    """

    command: tuple[float, float]
    status: Status
    estimate: np.ndarray | None
    n_beacons: int | None
    fix_age_s: float | None


class OnboardComputer:
    """Perception, the serial link, dead reckoning, the supervisor and the navigator.

    Args:
        plan: the run (:func:`agvsim.run_plan.plan_run`): its scenario is the nominal one (what
            the AGV believes), its periods, delays and odometry gauge concrete.
        perception: the perception stack, or None (no camera: manual runs).
    """

    def __init__(self, plan: RunPlan, perception: Perception | None) -> None:
        scenario = plan.scenario
        self._perception = perception
        self._schedule = manual_schedule(scenario)
        self._navigator = make_navigator(scenario) if scenario.mode != "manual" else None
        self.period = plan.control_period_s
        self.delivery_delay = plan.delivery_delay_s
        self.localisation_timeout = scenario.control.localisation_timeout_s
        self._gauge = plan.effective_gauge_m  # dead reckoning's
        # The link, dead reckoning and the EKF: a row of an on-board core, perception's own (or
        # one of this computer's without perception) until moved onto a batch's (move_to).
        if perception is not None:
            self._core, self._row = perception.pose_filter.core, perception.pose_filter.row
        else:
            self._core, self._row = OnboardCore(1), 0
        self._core.set_link(
            self._row,
            self.period,
            plan.camera_period_s,
            self.delivery_delay,
            self.localisation_timeout,
            self._gauge,
        )
        self._had_fix = False

    def move_to(self, core: OnboardCore, row: int) -> None:
        """Goes on in ``core``'s row ``row`` (this computer's state copied there): a batch's."""
        core.copy_row(row, self._core, self._row)
        if self._perception is not None:
            self._perception.pose_filter.move_to(core, row)
        self._core, self._row = core, row

    @property
    def last_odometry(self) -> tuple[float, float]:
        """The last (left, right) encoder reading."""
        return self._core.last_odometry(self._row)

    @property
    def perception(self) -> Perception | None:
        """The perception stack, for tests and benchmarks of perception itself.

        Observers read the :class:`~agvsim.loop.Tick` instead.
        """
        return self._perception

    # --- inputs ----------------------------------------------------------------------------

    def kidnap(self, left_m: float, yaw_rad: float) -> None:
        """The ``estimate_jump`` fault: the estimate jumps to the AGV's (believed) left, turns."""
        if self._perception is None:
            return
        yaw = float(self._perception.estimate.pose[2])
        delta = np.array([-math.sin(yaw) * left_m, math.cos(yaw) * left_m, yaw_rad])
        self._perception.displace(delta)

    def perceive(
        self, measurement: Measurement, link_delay_s: float = 0.0
    ) -> tuple[PerceptionOutput, bool]:
        """Runs perception on a frame and sends its estimate over the serial link.

        Args:
            measurement: the camera's image (the analytic sensor's frames go through
                :func:`perceive_detections`).
            link_delay_s: extra delay of the link for this result (a fault).

        Returns:
            (output, relocalised): what perception reported, and whether the frame relocalised
            the AGV from vision alone after an earlier fix (the run's first fix does not count).
        """
        perception = self._perception
        assert perception is not None, "no perception on board"
        assert measurement.image is not None, "an image (analytic frames: perceive_detections)"
        out = perception.process_image(measurement.image, measurement.t_s, measurement.box)
        # The serial link keeps the order of what it carries (onboard_core.send).
        perception.send(out, link_delay_s)
        return out, self._perceived(out)

    def _perceived(self, out: PerceptionOutput) -> bool:
        """Notes a frame's output; whether it relocalised the AGV after an earlier fix."""
        relocalised = out.relocalised and self._had_fix
        self._had_fix |= out.fix is not None
        return relocalised

    def odometry(self, t_read: float, left_mps: float, right_mps: float) -> None:
        """Takes the track encoders' readings of the period ending at ``t_read``.

        The EKF predicts with them; dead reckoning keeps them while it may need them.
        """
        predict = self._perception is not None
        self._core.odometry(self._row, t_read, left_mps, right_mps, predict)

    # --- the decision ----------------------------------------------------------------------

    def decide(
        self, t: float, ranges: np.ndarray, command: tuple[float, float] | None = None
    ) -> Decision:
        """The track-speed command for the period starting at ``t``.

        Args:
            t: simulated time of the tick.
            ranges: the range sensors' readings (front sensors first).
            command: an external (left, right) command; None lets the scenario's mode decide
                (manual mode: the schedule). Either way the localisation timeout stops the AGV.
        """
        x, y, yaw, has, n, age = self._core.decide(self._row, t).tolist()
        estimate = np.array([x, y, yaw]) if has else None
        n_beacons = fix_age = None
        if self._perception is not None:
            n_beacons, fix_age = int(n), age
        lost = fix_age is not None and fix_age > self.localisation_timeout + 1e-9
        if command is not None:
            status = "external"
            if lost:
                command, status = (0.0, 0.0), "localisation_lost"
        elif self._navigator is None:
            command, status = self._schedule.command(t), "manual"
        else:
            front = ranges[: len(names.FRONT_RANGE_SENSORS)]
            command = self._navigator.command(
                t, estimate, front, localised=not lost, covariance=self.covariance
            )
            status = self._navigator.status
        return Decision(command, cast(Status, status), estimate, n_beacons, fix_age)

    # --- settings and diagnostics ----------------------------------------------------------

    def set_gains(self, k1: float, k2: float) -> None:
        """Sets the navigator's K1 and K2 (the PID keeps its state).

        Raises:
            ValueError: without a navigator (manual mode).
        """
        if self._navigator is None:
            raise ValueError("no navigator on board (manual mode): no gains to set")
        self._navigator.pid.k1, self._navigator.pid.k2 = float(k1), float(k2)

    def set_law_params(self, values: dict[str, float]) -> None:
        """Sets the steering law's parameters by name (the law keeps its state).

        Raises:
            ValueError: without a navigator (manual mode), or a name the law does not have.
        """
        if self._navigator is None:
            raise ValueError("no navigator on board (manual mode): no law to set")
        self._navigator.set_law_params(values)

    @property
    def pid_terms(self) -> PidTerms | None:
        """The PID's terms now (None without a navigator)."""
        return None if self._navigator is None else self._navigator.terms

    def covariance(self) -> np.ndarray | None:
        """(3, 3) covariance of perception's current estimate (x, y, yaw), a copy, or None."""
        if self._perception is None:
            return None
        cov = self._perception.estimate.cov
        if type(cov) is np.ndarray and cov.dtype == np.float64:
            return cov.copy()
        return np.array(cov, dtype=np.float64)

    def particles(self) -> dict[int, np.ndarray]:
        """Each active particle filter's particles: beacon id → (N, 2) pixels (copies)."""
        return {} if self._perception is None else self._perception.particles()

    def ceiling_plane(self) -> tuple[Lens, float] | None:
        """(lens, ceiling plane height above the lens in m) as calibrated on board, or None."""
        if self._perception is None:
            return None
        return self._perception.mount.lens, self._perception.recogniser.plane_height_m


def perceive_detections(
    computers: Sequence[OnboardComputer],
    t_s: Sequence[float],
    detections: DetectionRows,
    link_delays_s: Sequence[float],
    outputs: bool = True,
    fixes: dict[int, RowFix] | None = None,
) -> tuple[list[tuple[PerceptionOutput | None, bool]], dict[int, Exception]]:
    """The analytic sensor's frames of M computers in CSR form (a batch's tick, or one run's).

    One compiled call for the trusted rows (:func:`agvsim.perception.pipeline.process_rows`);
    the frames' candidate lists are made only for the frames that Python handles or whose
    output is built (:class:`~agvsim.perception.frame_rows.DetectionRows`).

    Args:
        computers: the computers with a frame (each with perception).
        t_s: each frame's exposure time.
        detections: row m the frame of ``computers[m]``.
        link_delays_s: extra delay of each one's link for this result (a fault).
        outputs: build each frame's output (else None where the kernel fixed it).
        fixes: the kernel's fixes without an output, by index (``process_rows``').

    Returns:
        (results, errors): each frame's (output or None, relocalised), see
        :meth:`OnboardComputer.perceive`, and what each failed frame raised, by its index
        (that computer is in a state of its own; the others go on).
    """
    stacks = [cast(Perception, c._perception) for c in computers]
    outs, errors = process_rows(stacks, detections, t_s, link_delays_s, outputs, fixes)
    results: list[tuple[PerceptionOutput | None, bool]] = [(None, False)] * len(computers)
    for m, out in enumerate(outs):
        if out is not None:  # (None: a trusted frame fixed, so not the run's first fix)
            results[m] = out, computers[m]._perceived(out)
    return results, errors
