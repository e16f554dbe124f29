"""Rerun visualisation of a run: the one module that imports ``rerun`` (lazily, from the runner).

Entities, on the ``sim_time`` timeline (simulated seconds):

- ``/world`` — the corridor (``/world/corridor``: floor, walls and ceiling as boxes), the wall
  objects (``/world/interference``), the beacons in their colours (``/world/landmarks``) and the
  planned path (``/world/path``), all static;
- ``/world/agv`` — the ground-truth pose (with the AGV's body as a box under it);
  ``/world/agv_est`` — the on-board estimate, with its 3σ covariance ellipsoid
  (``/world/agv_est/covariance``); ``/world/trajectory_gt`` and ``/world/trajectory_est`` — the
  paths driven so far as line strips (updated once a simulated second and at the end);
- ``/camera/fisheye`` — the fish-eye image (JPEG), with ``/camera/fisheye/detections`` (the
  recogniser's candidates and the beacons tracked), ``/camera/fisheye/particles`` (every filter's
  particles) and ``/camera/fisheye/landmarks_gt`` (ground-truth projections); ``/camera/rectified``
  — the metric ceiling-plane view;
- ``/metrics/...`` — cross-track and heading error, localisation error, commanded and actual track
  speeds, the PID's u and e, tracker re-initialisations and the range sensors.
"""

from __future__ import annotations

import math
import os
import socket
import sys
import time
import uuid
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

import cv2
import numpy as np

from agvsim import constants as names
from agvsim.errors import InputError
from agvsim.perception.rectify import ceiling_view
from agvsim.scenario import Scenario, planned_path

if TYPE_CHECKING:
    from agvsim.loop import RunInfo, Tick

RECTIFIED_SIZE = (240, 192)
RECTIFIED_METRES_PER_PX = 0.015
_JPEG = [int(cv2.IMWRITE_JPEG_QUALITY), 70]
# Every fourth particle of each filter is logged: enough to see the cloud, a quarter of the data.
_PARTICLE_STRIDE = 4
# Scalars and poses are sent in columns, and the trajectories redrawn, once a simulated second.
_FLUSH_EVERY_S = 1.0
# Bounded waits for a viewer (Rerun's own flush waits forever by default): how long a spawned
# viewer gets to start listening, a connection attempt, and the final flush to a viewer or file.
SPAWN_WAIT_S = 8.0
CONNECT_TIMEOUT_S = 3.0
VIEWER_FLUSH_TIMEOUT_S = 10.0
FILE_FLUSH_TIMEOUT_S = 120.0
SPAWN_PORT = 9876


def viewer_address(url: str) -> tuple[str, int]:
    """Host and port of a viewer's gRPC URL (``rerun+http://HOST:PORT/proxy``).

    Raises:
        InputError: naming ``--rerun-connect`` when the URL is not of that form.
    """
    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme not in ("rerun+http", "rerun+https", "rerun") or not parts.hostname:
        raise InputError("--rerun-connect", url, "expected rerun+http://HOST:PORT/proxy")
    if port is None:
        port = 443 if parts.scheme == "rerun+https" else SPAWN_PORT
    return parts.hostname, port


def _listening(host: str, port: int, wait_s: float) -> bool:
    """Whether something accepts TCP connections at host:port within ``wait_s`` seconds."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
            return True
        except OSError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.2)


def _no_display() -> bool:
    """True on Linux without an X or Wayland display, where the native viewer cannot open."""
    if not sys.platform.startswith("linux"):
        return False
    return not any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))


def spawn_unavailable() -> str | None:
    """Why ``--rerun spawn`` cannot open a viewer here (checked before a run), or None."""
    if _no_display():
        return "cannot start the Rerun viewer: no display (DISPLAY and WAYLAND_DISPLAY unset)"
    return None


def _rerun():
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError as e:  # pragma: no cover - rerun-sdk is a core dependency
        raise InputError("--rerun", "rerun-sdk", f"cannot import rerun ({e})") from None
    return rr, rrb


def blueprint():
    """The default layout: the 3-D world, the camera's views and the time series.

    The camera's views are the fish-eye with its overlays and the rectified view.
    """
    _, rrb = _rerun()
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="world"),
            rrb.Vertical(
                rrb.Spatial2DView(origin="/camera/fisheye", name="fish-eye"),
                rrb.Spatial2DView(origin="/camera/rectified", name="ceiling (rectified)"),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/metrics/errors", name="errors"),
                rrb.TimeSeriesView(origin="/metrics/tracks", name="track speeds"),
                rrb.TimeSeriesView(origin="/metrics/ranges", name="range sensors"),
                rrb.TextLogView(origin="/events", name="faults and stops"),
            ),
            column_shares=[2, 2, 1.5],
        ),
        collapse_panels=True,
    )


def _jpeg(image_rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR), _JPEG)
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def _yaw_quat(yaw: float) -> list[float]:
    return [0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)]  # x, y, z, w


class RerunRecorder:
    """Logs a run to Rerun, tick by tick (an observer of :class:`agvsim.loop.Loop`).

    Reads only the run's :class:`~agvsim.loop.RunInfo` and each :class:`~agvsim.loop.Tick`.

    Args:
        scenario: the scenario (for the static world).
        info: the run being logged.
        mode: ``save`` (to ``path``), ``spawn`` (open a viewer), or ``connect`` (to ``url``).
        path: the ``.rrd`` file for ``save``.
        url: a running viewer's gRPC URL for ``connect``.
        recording_id: the recording's id (a new UUID by default; sweeps give each run its own).

    A viewer that cannot be started or reached does not stop the run: nothing is sent, and
    :attr:`unreachable` says why (also when the final flush to the viewer times out).
    """

    unreachable: str | None

    def __init__(
        self,
        scenario: Scenario,
        info: RunInfo,
        *,
        mode: str,
        path: Path | None = None,
        url: str | None = None,
        recording_id: str | None = None,
    ) -> None:
        rr, _ = _rerun()
        self.rr = rr
        self.info = info
        self.rec = rr.RecordingStream("agvsim", recording_id=recording_id or str(uuid.uuid4()))
        # Simulated time is the only clock that matters: no wall-clock or log-tick timelines.
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self.mode = mode
        self.unreachable = None
        if mode == "save":
            self.rec.save(str(path), default_blueprint=blueprint())
        elif mode == "spawn":
            self.url = f"rerun+http://127.0.0.1:{SPAWN_PORT}/proxy"
            self.unreachable = self._spawn()
        elif mode == "connect":
            self.url = url or ""
            host, port = viewer_address(self.url)
            if _listening(host, port, 0.0):
                self.rec.connect_grpc(url, default_blueprint=blueprint())
            else:
                self.unreachable = f"no Rerun viewer is listening at {url}"
        else:
            raise ValueError(f"unknown rerun mode {mode!r}")
        if self.unreachable is not None:
            return
        self._truth: list[list[float]] = []
        self._estimate: list[list[float]] = []
        self._next_flush_s = 0.0
        self._scalars: dict[str, tuple[list[float], list[float]]] = {}
        self._poses: dict[str, tuple[list[float], list[list[float]], list[list[float]]]] = {}
        self._rectifier = None
        self._faults = ""
        self._status = ""
        self._reinits = 0
        self._relocalisations = 0
        if info.sensor == "rendered" and info.ceiling_plane is not None:
            lens, plane_height_m = info.ceiling_plane
            self._rectifier = ceiling_view(
                lens,
                plane_height_m=plane_height_m,
                metres_per_px=RECTIFIED_METRES_PER_PX,
                width=RECTIFIED_SIZE[0],
                height=RECTIFIED_SIZE[1],
            )
        self._log_world(scenario)

    def _spawn(self) -> str | None:
        """Starts a viewer and connects to it; returns why it could not, or None."""
        reason = spawn_unavailable()
        if reason is not None:
            return reason
        try:
            self.rec.spawn(port=SPAWN_PORT, connect=False)
        except RuntimeError as e:  # no viewer executable on PATH
            return f"cannot start the Rerun viewer: {str(e).strip().splitlines()[0]}"
        if not _listening("127.0.0.1", SPAWN_PORT, SPAWN_WAIT_S):
            return f"the Rerun viewer did not start listening on port {SPAWN_PORT}"
        self.rec.connect_grpc(self.url, default_blueprint=blueprint())
        return None

    # --- static -------------------------------------------------------------------------------

    def _log_world(self, sc: Scenario) -> None:
        rr, rec = self.rr, self.rec
        c = sc.corridor
        L, W, H, t = c.length_m, c.width_m, c.ceiling_height_m, 0.1
        rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(
            "/world/corridor",
            rr.Boxes3D(
                centers=[
                    [L / 2, 0, -0.01],
                    [L / 2, W / 2 + t / 2, H / 2],
                    [L / 2, -W / 2 - t / 2, H / 2],
                    [L / 2, 0, H + t / 2],
                ],
                half_sizes=[
                    [L / 2, W / 2, 0.01],
                    [L / 2, t / 2, H / 2],
                    [L / 2, t / 2, H / 2],
                    [L / 2, W / 2, t / 2],
                ],
                colors=[[110, 105, 95], [200, 200, 190], [200, 200, 190], [215, 215, 210]],
                labels=["floor", "left wall", "right wall", "ceiling"],
                fill_mode="majorwireframe",
            ),
            static=True,
        )
        colours = {
            "window": [180, 210, 240],
            "radiator": [235, 235, 225],
            "fire_hydrant": [205, 15, 10],
        }
        if c.interference:
            rec.log(
                "/world/interference",
                rr.Boxes3D(
                    centers=[
                        [
                            o.x_m,
                            (W / 2 - 0.04) * (1 if o.side == "left" else -1),
                            o.bottom_m + o.height_m / 2,
                        ]
                        for o in c.interference
                    ],
                    half_sizes=[[o.width_m / 2, 0.04, o.height_m / 2] for o in c.interference],
                    colors=[colours[o.kind] for o in c.interference],
                    labels=[o.kind for o in c.interference],
                    fill_mode="solid",
                ),
                static=True,
            )
        beacons = self.info.beacons
        rec.log(
            "/world/landmarks",
            rr.Ellipsoids3D(
                centers=[b.world_xyz for b in beacons],
                half_sizes=[[sc.landmarks.disc_diameter_m / 2] * 2 + [0.005] for _ in beacons],
                colors=[[int(255 * x) for x in b.rgb] for b in beacons],
                labels=[f"{b.id} (group {b.group})" for b in beacons],
                fill_mode="solid",
            ),
            static=True,
        )
        wp = planned_path(sc).waypoints
        rec.log(
            "/world/path",
            rr.LineStrips3D([np.c_[wp, np.full(len(wp), 0.005)]], colors=[[40, 110, 230]]),
            static=True,
        )
        rec.log(
            "/world/agv/body",
            rr.Boxes3D(
                centers=[[0, 0, 0.2]], half_sizes=[[0.35, 0.3, 0.2]], colors=[[240, 140, 25]]
            ),
            static=True,
        )

    # --- per tick -----------------------------------------------------------------------------

    def _scalar(self, entity: str, t: float, value: float) -> None:
        self._scalars.setdefault(entity, ([], []))
        self._scalars[entity][0].append(t)
        self._scalars[entity][1].append(value)

    def _pose(self, entity: str, t: float, x: float, y: float, yaw: float) -> None:
        self._poses.setdefault(entity, ([], [], []))
        times, xyz, quats = self._poses[entity]
        times.append(t)
        xyz.append([x, y, 0.0])
        quats.append(_yaw_quat(yaw))

    def _flush_columns(self) -> None:
        """Sends the buffered scalars and poses as columns (far cheaper than a log call each)."""
        rr, rec = self.rr, self.rec
        for entity, (times, values) in self._scalars.items():
            if times:
                rec.send_columns(
                    entity,
                    indexes=[rr.TimeColumn("sim_time", duration=times)],
                    columns=rr.Scalars.columns(scalars=values),
                )
        for entity, (times, xyz, quats) in self._poses.items():
            if times:
                rec.send_columns(
                    entity,
                    indexes=[rr.TimeColumn("sim_time", duration=times)],
                    columns=rr.Transform3D.columns(translation=xyz, quaternion=quats),
                )
        self._scalars.clear()
        self._poses.clear()

    def __call__(self, tick: Tick) -> None:
        """Logs one control tick (and its frame, if one was taken)."""
        if self.unreachable is not None:
            return
        s = tick.state
        t = round(s.t_s, 6)
        self.rec.set_time("sim_time", duration=t)
        self._pose("/world/agv", t, s.x_m, s.y_m, s.yaw_rad)
        self._truth.append([s.x_m, s.y_m, 0.01])
        e = tick.estimate
        if e is not None:
            self._pose("/world/agv_est", t, float(e[0]), float(e[1]), float(e[2]))
            self._estimate.append([float(e[0]), float(e[1]), 0.02])
            self._scalar(
                "/metrics/errors/localisation_m", t, math.hypot(e[0] - s.x_m, e[1] - s.y_m)
            )
        self._scalar("/metrics/errors/cross_track_m", t, tick.errors.cross_track_m)
        self._scalar(
            "/metrics/errors/heading_err_deg", t, math.degrees(tick.errors.heading_err_rad)
        )
        for name, value in (
            ("left_cmd", tick.command[0]),
            ("right_cmd", tick.command[1]),
            ("left_actual", s.track_left_mps),
            ("right_actual", s.track_right_mps),
        ):
            self._scalar(f"/metrics/tracks/{name}_mps", t, value)
        if tick.pid is not None:
            self._scalar("/metrics/pid/u_mps", t, tick.pid.u)
            self._scalar("/metrics/pid/e", t, tick.pid.e)
        for name, value in zip(names.RANGE_SENSORS, tick.ranges, strict=True):
            if math.isfinite(value):
                self._scalar(f"/metrics/ranges/{name}_m", t, float(value))
        if tick.fix_age_s is not None:
            self._scalar("/metrics/fix_age_s", t, tick.fix_age_s)
        self._scalar("/metrics/faults_active", t, float(len(tick.faults.split())))
        if tick.faults != self._faults or tick.status != self._status:
            # Fault onsets and ends, and the mode logic's changes (stops, resumes), as a log.
            text = f"status {tick.status}; faults: {tick.faults or 'none'}"
            level = "WARN" if tick.faults or tick.status == "localisation_lost" else "INFO"
            self.rec.log("/events", self.rr.TextLog(text, level=level))
            self._faults, self._status = tick.faults, tick.status
        if tick.relocalised:
            fix = tick.frame.output.fix if tick.frame is not None else None
            where = "" if fix is None else f" at ({fix.pose[0]:.2f}, {fix.pose[1]:.2f}) m"
            text = f"relocalised from vision alone{where}"
            self.rec.log("/events", self.rr.TextLog(text, level="WARN"))
            self._relocalisations += 1
            self._scalar("/metrics/relocalisations", t, float(self._relocalisations))
        if tick.frame is not None:
            self._reinits += tick.frame.output.reinits
            self._scalar("/metrics/tracker_reinits", t, float(self._reinits))
            if e is not None and tick.covariance is not None:
                self._log_covariance(tick.covariance)
            self._log_frame(tick)
        if s.t_s + 1e-9 >= self._next_flush_s:
            self._log_strips()
            self._flush_columns()
            self._next_flush_s += _FLUSH_EVERY_S

    def _log_covariance(self, covariance: np.ndarray) -> None:
        rr = self.rr
        cov = covariance[:2, :2]
        vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
        half = 3.0 * np.sqrt(np.maximum(vals, 1e-12))
        angle = math.atan2(vecs[1, 0], vecs[0, 0])
        self.rec.log(
            "/world/agv_est/covariance",
            rr.Ellipsoids3D(
                half_sizes=[[half[0], half[1], 0.005]],
                quaternions=[_yaw_quat(angle)],
                colors=[[40, 170, 60, 120]],
            ),
        )

    def _log_strips(self) -> None:
        rr = self.rr
        if len(self._truth) >= 2:
            self.rec.log(
                "/world/trajectory_gt", rr.LineStrips3D([self._truth], colors=[[220, 40, 40]])
            )
        if len(self._estimate) >= 2:
            self.rec.log(
                "/world/trajectory_est", rr.LineStrips3D([self._estimate], colors=[[40, 170, 60]])
            )

    def _log_frame(self, tick: Tick) -> None:
        rr, rec = self.rr, self.rec
        frame = tick.frame
        out = frame.output
        if frame.image is not None:
            rec.log(
                "/camera/fisheye",
                rr.EncodedImage(contents=_jpeg(frame.image), media_type="image/jpeg"),
            )
            if self._rectifier is not None:
                rect = self._rectifier.apply(frame.image)
                rec.log(
                    "/camera/rectified",
                    rr.EncodedImage(contents=_jpeg(rect), media_type="image/jpeg"),
                )
        cands = out.candidates
        tracked = out.beacons
        points = [c.uv for c in cands] + [b.uv for b in tracked]
        rec.log(
            "/camera/fisheye/detections",
            rr.Points2D(
                points if points else np.zeros((0, 2)),
                radii=[2.0] * len(cands) + [4.0] * len(tracked),
                colors=[[255, 255, 0]] * len(cands) + [[0, 255, 0]] * len(tracked),
                labels=[""] * len(cands) + [str(b.id) for b in tracked],
            ),
        )
        parts = tick.particles or {}
        allp = (
            np.concatenate([p[::_PARTICLE_STRIDE] for p in parts.values()])
            if parts
            else np.zeros((0, 2))
        )
        rec.log("/camera/fisheye/particles", rr.Points2D(allp, radii=0.6, colors=[[255, 128, 255]]))
        gt = [uv for uv in frame.truth_uv if uv is not None]
        gt_points = rr.Points2D(gt if gt else np.zeros((0, 2)), radii=1.5, colors=[[0, 200, 255]])
        rec.log("/camera/fisheye/landmarks_gt", gt_points)

    def close(self) -> None:
        """Logs what is buffered and the final trajectories, and closes the recording.

        The flush waits a bounded time; a viewer that does not take the data within it sets
        :attr:`unreachable` (a file that cannot be written raises).
        """
        if self.unreachable is not None:
            return
        self._log_strips()
        self._flush_columns()
        if self.mode == "save":
            self.rec.flush(timeout_sec=FILE_FLUSH_TIMEOUT_S)
        else:
            try:
                self.rec.flush(timeout_sec=VIEWER_FLUSH_TIMEOUT_S)
            except RuntimeError as e:
                self.unreachable = f"the Rerun viewer at {self.url} did not take the data ({e})"
        self.rec.disconnect()
