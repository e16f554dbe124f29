"""ROS 2 bags: a run written as a rosbag2, and a bag's camera and odometry read back.

The one module that imports ``rosbags`` (extra ``ros``), lazily (:func:`rosbags_modules`):
:class:`BagWriter` is an observer of ticks (like the Rerun recorder and the video) that writes
a rosbag2 directory with MCAP storage and CDR-serialised standard messages (those of every tick
through :mod:`agvsim.viz.cdr`); :mod:`agvsim.viz.bag_reader` reads the images, camera info,
track encoders and ground truth that ``agvsim replay`` feeds the on-board computer.

Stamps are simulated time (the bag starts at 0 s); units and axes follow REP-103 (m, rad, s;
x forward, y left, z up; the camera's optical frame z along the axis, x right, y down) and the
frames REP-105: ``map → odom → base_link`` from the on-board estimate, ``map →
base_link_truth`` the ground truth, ``base_link → camera_link → camera_optical_frame`` the
camera's true mount. ``docs/ros2.md`` has the topics' table.
"""

from __future__ import annotations

import functools
import math
import queue
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from agvsim import constants as names
from agvsim.errors import InputError
from agvsim.perception.onboard_core import propagate
from agvsim.scenario import planned_path
from agvsim.viz.cdr import (
    I32U32,
    INFRARED,
    ZEROS36,
    cdr_clock,
    cdr_joint_state,
    cdr_odometry,
    cdr_range,
    cdr_sphere_lists,
    cdr_tf,
    cdr_twist_stamped,
    pose_covariance,
    yaw_quat,
)

if TYPE_CHECKING:
    from agvsim.loop import RunInfo, Tick
    from agvsim.perception.lens import Lens

IMAGE_MODES = ("raw", "png", "jpeg", "none")
"""``--bag-images``: ``sensor_msgs/Image`` rgb8, ``CompressedImage`` PNG or JPEG, or none."""
DEFAULT_IMAGES = "jpeg"
JPEG_QUALITY = 90
# zlib's fastest level and no row filter: 3x faster than OpenCV's default filters, 40 % larger.
_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]

# agvsim's topic names (agvsim replay takes these as its defaults).
TOPIC_IMAGE = "/camera/image_raw"
TOPIC_COMPRESSED = "/camera/image_raw/compressed"
TOPIC_CAMERA_INFO = "/camera/camera_info"
TOPIC_JOINTS = "/joint_states"
TOPIC_TRUTH = "/ground_truth/odom"
TOPIC_ODOM = "/odom"
TOPIC_RANGE = "/range/front"

MAP, ODOM, BASE, TRUTH = "map", "odom", "base_link", "base_link_truth"
CAMERA_LINK, OPTICAL = "camera_link", "camera_optical_frame"
TRACK_JOINTS = ("left_track", "right_track")
# camera_link (x along the optical axis, REP-103) from the optical frame (z along it): the
# optical frame's x is camera_link's −y, its y camera_link's −z, its z camera_link's x.
_LINK_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
_DIAGNOSTICS_EVERY_S = 1.0
_RANGE_FOV_RAD = 0.05  # the rangefinders are single rays; a narrow cone for viewers
_RANGE_MAX_M = 4.0  # their cutoff (models/agv/agv.xml)


def _modules() -> tuple[Any, Any]:
    """(rosbag2 module, interfaces module), or the extra's one-line message."""
    try:
        from rosbags import interfaces, rosbag2
    except ImportError:
        raise InputError(
            "--bag", "rosbags", "ROS 2 bags need the extra 'ros': pip install 'agvsim[ros]'"
        ) from None
    return rosbag2, interfaces


@functools.cache
def _typestore() -> Any:
    """ROS 2 Jazzy's message types (loading them takes ~0.5 s: once per process)."""
    _modules()
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def rosbags_modules() -> tuple[Any, Any, Any]:
    """(rosbag2 module, typestore, interfaces module), or the extra's one-line message."""
    rosbag2, interfaces = _modules()
    return rosbag2, _typestore(), interfaces


def ros_available() -> None:
    """Checks the ``ros`` extra is installed (before a run starts).

    Raises:
        InputError: naming the extra when it is not.
    """
    _modules()


def stamp_ns(t_s: float) -> int:
    """Simulated seconds as integer nanoseconds (the bag's clock)."""
    return round(t_s * 1e9)


def _matrix_quat(r: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method)."""
    m = r
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = (
            0.25 * s,
            (m[2, 1] - m[1, 2]) / s,
            (m[0, 2] - m[2, 0]) / s,
            (m[1, 0] - m[0, 1]) / s,
        )
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (
            (m[2, 1] - m[1, 2]) / s,
            0.25 * s,
            (m[0, 1] + m[1, 0]) / s,
            (m[0, 2] + m[2, 0]) / s,
        )
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (
            (m[0, 2] - m[2, 0]) / s,
            (m[0, 1] + m[1, 0]) / s,
            0.25 * s,
            (m[1, 2] + m[2, 1]) / s,
        )
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (
            (m[1, 0] - m[0, 1]) / s,
            (m[0, 2] + m[2, 0]) / s,
            (m[1, 2] + m[2, 1]) / s,
            0.25 * s,
        )
    return float(x), float(y), float(z), float(w)


def lens_camera_info(lens: Lens) -> tuple[str, list[float]]:
    """(``distortion_model``, D) of a lens for ``sensor_msgs/CameraInfo``.

    Equidistant and Kannala-Brandt lenses are ROS's ``equidistant`` model (OpenCV's fish-eye:
    θd = θ(1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸), D = k1..k4); the other radial models keep
    agvsim's name with no coefficients.
    """
    if lens.model == "equidistant":
        return "equidistant", [0.0, 0.0, 0.0, 0.0]
    if lens.model == "kannala_brandt":
        return "equidistant", [float(k) for k in lens.k]
    return lens.model, []


@dataclass
class _Conn:
    """A topic's connection and its message type."""

    conn: Any
    msgtype: str
    count: int = 0


@dataclass
class _Odom:
    """Dead reckoning of the encoders in the odom frame (REP-105: continuous, drifting)."""

    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    distance: list[float] = field(default_factory=lambda: [0.0, 0.0])


class BagWriter:
    """Writes a run as a rosbag2 (MCAP, CDR), tick by tick (an observer of the loop).

    Reads only the run's :class:`~agvsim.loop.RunInfo` and each :class:`~agvsim.loop.Tick`.

    Args:
        path: the bag's directory (created; must not exist).
        info: the run.
        images: one of :data:`IMAGE_MODES`.

    Raises:
        InputError: without the ``ros`` extra.
    """

    def __init__(self, path: Path, info: RunInfo, images: str = DEFAULT_IMAGES) -> None:
        if images not in IMAGE_MODES:
            raise ValueError(f"unknown image mode {images!r}; expected one of {IMAGE_MODES}")
        rosbag2, self.ts, interfaces = rosbags_modules()
        self.info = info
        self.images = images
        sc = info.scenario
        self.period = sc.timing.control_period_s
        self.gauge = float(sc.perception.effective_gauge_m)
        self._k = 0
        self._odom = _Odom()
        self._headers: dict[tuple[int, str], Any] = {}
        self._front = names.RANGE_SENSORS.index("range_front")
        self._camera_info: bytearray | None = None
        self._cov: tuple[float, ...] = ZEROS36
        self._next_diag_s = 0.0
        self._status = ""
        self._faults = ""
        self._relocalisations = 0
        self._protective_stops = 0
        self.writer = rosbag2.Writer(path, version=9, storage_plugin=rosbag2.StoragePlugin.MCAP)
        # MCAP's own chunk compression (zstd): standard, read by ros2 bag, Foxglove and the mcap
        # libraries; it packs the raw images' black around the zone ~100x for about a
        # millisecond a frame.
        self.writer.set_compression(rosbag2.CompressionMode.STORAGE, rosbag2.CompressionFormat.ZSTD)
        self.writer.set_custom_data("agvsim.scenario", sc.name)
        self.writer.set_custom_data("agvsim.seed", str(sc.seed))
        self.writer.set_custom_data("agvsim.sensor", str(info.sensor))
        self.writer.open()
        self._types = self.ts.types
        latched = interfaces.Qos(
            interfaces.QosHistory.KEEP_LAST,
            1,
            interfaces.QosReliability.RELIABLE,
            interfaces.QosDurability.TRANSIENT_LOCAL,
            interfaces.QosTime(0, 0),
            interfaces.QosTime(0, 0),
            interfaces.QosLiveliness.AUTOMATIC,
            interfaces.QosTime(0, 0),
            False,  # avoid_ros_namespace_conventions
        )
        self.conns: dict[str, _Conn] = {}
        topics = [
            ("/clock", "rosgraph_msgs/msg/Clock", False),
            ("/tf", "tf2_msgs/msg/TFMessage", False),
            ("/tf_static", "tf2_msgs/msg/TFMessage", True),
            (TOPIC_ODOM, "nav_msgs/msg/Odometry", False),
            (TOPIC_TRUTH, "nav_msgs/msg/Odometry", False),
            ("/cmd_vel", "geometry_msgs/msg/TwistStamped", False),
            (TOPIC_JOINTS, "sensor_msgs/msg/JointState", False),
            (TOPIC_RANGE, "sensor_msgs/msg/Range", False),
            ("/landmarks/map", "visualization_msgs/msg/MarkerArray", True),
            ("/plan", "nav_msgs/msg/Path", True),
            ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", False),
        ]
        if info.sensor is not None:
            topics += [
                (TOPIC_CAMERA_INFO, "sensor_msgs/msg/CameraInfo", False),
                ("/landmarks/detections", "visualization_msgs/msg/MarkerArray", False),
            ]
            if info.sensor == "rendered" and images == "raw":
                topics.append((TOPIC_IMAGE, "sensor_msgs/msg/Image", False))
            elif info.sensor == "rendered" and images in ("png", "jpeg"):
                topics.append((TOPIC_COMPRESSED, "sensor_msgs/msg/CompressedImage", False))
        for topic, msgtype, latch in topics:
            conn = self.writer.add_connection(
                topic, msgtype, typestore=self.ts, offered_qos_profiles=[latched] if latch else []
            )
            self.conns[topic] = _Conn(conn, msgtype)
        self._write_static()
        # Ticks are written on a thread of their own, so that encoding an image (OpenCV lets go
        # of Python's lock) and writing overlap the next tick's rendering; a bounded queue keeps
        # the run from getting ahead by more than a second or so.
        self._error: BaseException | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=32)
        self._thread = threading.Thread(target=self._drain, name="agvsim-bag", daemon=True)
        self._thread.start()

    # --- message helpers -------------------------------------------------------------------------

    def _t(self, name: str) -> Any:
        return self._types[name]

    def _raw(self, topic: str, t_ns: int, data: bytes) -> None:
        c = self.conns[topic]
        self.writer.write(c.conn, t_ns, data)
        c.count += 1

    def _write(self, topic: str, t_ns: int, msg: Any) -> None:
        c = self.conns[topic]
        self.writer.write(c.conn, t_ns, self.ts.serialize_cdr(msg, c.msgtype))
        c.count += 1

    def _header(self, t_ns: int, frame: str) -> Any:
        # Headers are read-only once built: the messages of one stamp share them.
        key = (t_ns, frame)
        header = self._headers.get(key)
        if header is None:
            if len(self._headers) > 64:
                self._headers.clear()
            time = self._t("builtin_interfaces/msg/Time")(
                sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000
            )
            header = self._headers[key] = self._t("std_msgs/msg/Header")(stamp=time, frame_id=frame)
        return header

    def _transform(
        self, t_ns: int, parent: str, child: str, xyz: tuple[float, float, float], q: tuple
    ) -> Any:
        g = self._t
        return g("geometry_msgs/msg/TransformStamped")(
            header=self._header(t_ns, parent),
            child_frame_id=child,
            transform=g("geometry_msgs/msg/Transform")(
                translation=g("geometry_msgs/msg/Vector3")(x=xyz[0], y=xyz[1], z=xyz[2]),
                rotation=g("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )

    def _pose(self, x: float, y: float, z: float, q: tuple) -> Any:
        g = self._t
        return g("geometry_msgs/msg/Pose")(
            position=g("geometry_msgs/msg/Point")(x=x, y=y, z=z),
            orientation=g("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    def _colour(self, rgb: tuple[float, float, float], a: float = 1.0) -> Any:
        return self._t("std_msgs/msg/ColorRGBA")(r=rgb[0], g=rgb[1], b=rgb[2], a=a)

    @functools.cached_property
    def _marker_parts(self) -> dict[str, Any]:
        """The parts every marker has alike (read-only: shared by all of them)."""
        g = self._t
        return {
            "pose": self._pose(0.0, 0.0, 0.0, (0.0, 0.0, 0.0, 1.0)),
            "lifetime": g("builtin_interfaces/msg/Duration")(sec=0, nanosec=0),
            "texture": g("sensor_msgs/msg/CompressedImage")(
                header=self._header(0, ""), format="", data=np.zeros(0, dtype=np.uint8)
            ),
            "mesh_file": g("visualization_msgs/msg/MeshFile")(
                filename="", data=np.zeros(0, dtype=np.uint8)
            ),
        }

    def _marker(self, t_ns: int, frame: str, ns: str, mid: int, kind: int, **kw: Any) -> Any:
        g = self._t
        m = g("visualization_msgs/msg/Marker")
        vec3 = g("geometry_msgs/msg/Vector3")
        parts = self._marker_parts
        return m(
            header=self._header(t_ns, frame),
            ns=ns,
            id=mid,
            type=kind,
            action=m.ADD,
            pose=kw.get("pose", parts["pose"]),
            scale=vec3(*kw.get("scale", (0.05, 0.05, 0.05))),
            color=kw.get("color", self._colour((1.0, 1.0, 1.0))),
            lifetime=parts["lifetime"],
            frame_locked=False,
            points=kw.get("points", []),
            colors=kw.get("colors", []),
            texture_resource="",
            texture=parts["texture"],
            uv_coordinates=[],
            text=kw.get("text", ""),
            mesh_resource="",
            mesh_file=parts["mesh_file"],
            mesh_use_embedded_materials=False,
        )

    # --- static topics ---------------------------------------------------------------------------

    def _write_static(self) -> None:
        g = self._t
        info = self.info
        transforms = []
        mount = info.body_from_camera
        if mount is not None:
            # camera_link at the lens, x along the optical axis; the optical frame under it.
            r_link = mount[:3, :3] @ _LINK_FROM_OPTICAL.T
            xyz = tuple(float(v) for v in mount[:3, 3])
            transforms.append(self._transform(0, BASE, CAMERA_LINK, xyz, _matrix_quat(r_link)))
            transforms.append(
                self._transform(
                    0, CAMERA_LINK, OPTICAL, (0.0, 0.0, 0.0), _matrix_quat(_LINK_FROM_OPTICAL)
                )
            )
        self._write("/tf_static", 0, g("tf2_msgs/msg/TFMessage")(transforms=transforms))
        m = g("visualization_msgs/msg/Marker")
        diameter = info.world.landmarks.disc_diameter_m
        markers = [
            self._marker(
                0,
                MAP,
                "beacons",
                b.id,
                m.CYLINDER,
                pose=self._pose(
                    b.world_xyz[0], b.world_xyz[1], b.world_xyz[2] - 0.005, (0, 0, 0, 1.0)
                ),
                scale=(diameter, diameter, 0.01),
                color=self._colour(b.rgb),
                text=f"{b.id} ({b.colour}, group {b.group})",
            )
            for b in info.beacons
        ]
        self._write("/landmarks/map", 0, g("visualization_msgs/msg/MarkerArray")(markers=markers))
        poses = [
            g("geometry_msgs/msg/PoseStamped")(
                header=self._header(0, MAP),
                pose=self._pose(float(x), float(y), 0.0, (0, 0, 0, 1.0)),
            )
            for x, y in planned_path(info.scenario).waypoints
        ]
        self._write("/plan", 0, g("nav_msgs/msg/Path")(header=self._header(0, MAP), poses=poses))

    def camera_info(self, t_ns: int) -> Any:
        """``sensor_msgs/CameraInfo`` of the on-board lens (the valid zone as its ROI)."""
        g = self._t
        assert self.info.ceiling_plane is not None
        lens = self.info.ceiling_plane[0]
        model, d = lens_camera_info(lens)
        f, cx, cy = lens.focal_px, lens.cx, lens.cy
        zone = math.radians(self.info.scenario.perception.valid_zone_deg)
        r = float(lens.theta_to_radius(zone))
        u0, v0 = max(0, math.floor(cx - r)), max(0, math.floor(cy - r))
        u1, v1 = min(lens.width, math.ceil(cx + r) + 1), min(lens.height, math.ceil(cy + r) + 1)
        return g("sensor_msgs/msg/CameraInfo")(
            header=self._header(t_ns, OPTICAL),
            height=lens.height,
            width=lens.width,
            distortion_model=model,
            d=np.array(d, dtype=np.float64),
            k=np.array([f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0]),
            r=np.eye(3).reshape(-1),
            p=np.array([f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0]),
            binning_x=0,
            binning_y=0,
            roi=g("sensor_msgs/msg/RegionOfInterest")(
                x_offset=u0, y_offset=v0, height=v1 - v0, width=u1 - u0, do_rectify=False
            ),
        )

    # --- per tick --------------------------------------------------------------------------------

    def __call__(self, tick: Tick) -> None:
        """Hands one control tick (and its frame, if one was sensed) to the writing thread.

        Raises:
            Exception: what writing an earlier tick raised (a full disk, say).
        """
        if self._error is not None:
            raise self._error
        frame = tick.frame
        image = None
        if frame is not None and frame.image is not None and self.images != "none":
            image = frame.image.copy()  # the bag's own copy: the thread encodes it later
        self._queue.put((tick, image))

    def _drain(self) -> None:
        """The writing thread: builds, encodes, serialises and writes each tick, in order."""
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is None:
                try:
                    self._handle(*item)
                except BaseException as e:  # raised again in the run's thread
                    self._error = e

    def _handle(self, tick: Tick, image: np.ndarray | None) -> None:
        """Writes one control tick (and its frame)."""
        k = self._k
        self._k += 1
        t = round(k * self.period, 9)
        t_ns = stamp_ns(t)
        s = tick.state
        self._raw("/clock", t_ns, cdr_clock(t_ns))
        # Odometry: tick k carries the encoders' reading of the period ending at t_k (none at 0).
        left, right = tick.odometry
        v_odo, w_odo = 0.5 * (left + right), (right - left) / self.gauge
        o = self._odom
        if k > 0:
            o.pose = propagate(*o.pose, left, right, self.period, self.gauge)
            o.distance[0] += left * self.period
            o.distance[1] += right * self.period
            joints = cdr_joint_state(t_ns, BASE, TRACK_JOINTS, o.distance, [left, right])
            self._raw(TOPIC_JOINTS, t_ns, joints)
        ox, oy, oyaw = o.pose
        transforms = []
        e = tick.estimate
        if e is not None:
            x, y, yaw = (float(v) for v in e[:3])
            # map → odom = estimate ∘ odom pose⁻¹ (so that map → odom → base_link is the estimate).
            myaw = yaw - oyaw
            c, sn = math.cos(myaw), math.sin(myaw)
            mx, my = x - (c * ox - sn * oy), y - (sn * ox + c * oy)
            transforms.append((t_ns, MAP, ODOM, (mx, my, 0.0), yaw_quat(myaw)))
        transforms.append((t_ns, ODOM, BASE, (ox, oy, 0.0), yaw_quat(oyaw)))
        transforms.append((t_ns, MAP, TRUTH, (s.x_m, s.y_m, 0.0), yaw_quat(s.yaw_rad)))
        self._raw("/tf", t_ns, cdr_tf(transforms))
        if tick.covariance is not None:
            self._cov = pose_covariance(tick.covariance)
        if e is not None:
            pose = (float(e[0]), float(e[1]), float(e[2]))
            self._raw(
                TOPIC_ODOM, t_ns, cdr_odometry(t_ns, MAP, BASE, pose, self._cov, v_odo, w_odo)
            )
        truth = (s.x_m, s.y_m, s.yaw_rad)
        self._raw(
            TOPIC_TRUTH,
            t_ns,
            cdr_odometry(t_ns, MAP, TRUTH, truth, ZEROS36, s.speed_mps, s.yaw_rate_rps),
        )
        lc, rc = tick.command
        v_cmd, w_cmd = 0.5 * (lc + rc), (rc - lc) / self.gauge
        self._raw("/cmd_vel", t_ns, cdr_twist_stamped(t_ns, BASE, v_cmd, w_cmd))
        # The front rangefinder (the protective stop's); all five are in trajectory.csv. +inf:
        # no return (REP-117).
        value = float(tick.ranges[self._front])
        rng = cdr_range(t_ns, BASE, INFRARED, _RANGE_FOV_RAD, 0.0, _RANGE_MAX_M, value)
        self._raw(TOPIC_RANGE, t_ns, rng)
        if tick.frame is not None and self.info.sensor is not None:
            self._write_frame(tick, image)
        if tick.relocalised:
            self._relocalisations += 1
        if tick.status != self._status and tick.status == "protective_stop":
            self._protective_stops += 1
        changed = tick.status != self._status or tick.faults != self._faults or tick.relocalised
        if changed or t + 1e-9 >= self._next_diag_s:
            self._write("/diagnostics", t_ns, self._diagnostics(t_ns, tick))
            self._status, self._faults = tick.status, tick.faults
            while self._next_diag_s <= t + 1e-9:
                self._next_diag_s += _DIAGNOSTICS_EVERY_S

    def _write_frame(self, tick: Tick, image: np.ndarray | None) -> None:
        g = self._t
        frame = tick.frame
        assert frame is not None
        t_ns = stamp_ns(frame.output.t_s)  # the exposure
        if self._camera_info is None:
            self._camera_info = bytearray(
                self.ts.serialize_cdr(self.camera_info(0), "sensor_msgs/msg/CameraInfo")
            )
        # The same message every frame but for its stamp, the header's first field.
        self._camera_info[4:12] = I32U32.pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
        self._raw(TOPIC_CAMERA_INFO, t_ns, bytes(self._camera_info))
        if image is not None and self.images == "raw":
            h, w = image.shape[:2]
            self._write(
                TOPIC_IMAGE,
                t_ns,
                g("sensor_msgs/msg/Image")(
                    header=self._header(t_ns, OPTICAL),
                    height=h,
                    width=w,
                    encoding="rgb8",
                    is_bigendian=0,
                    step=3 * w,
                    data=np.ascontiguousarray(image).reshape(-1),
                ),
            )
        elif image is not None and self.images in ("png", "jpeg"):
            self._write(TOPIC_COMPRESSED, t_ns, self._compressed(t_ns, image))
        self._raw("/landmarks/detections", t_ns, self._detections(t_ns, tick))

    def _compressed(self, t_ns: int, image: np.ndarray) -> Any:
        bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        if self.images == "png":
            ok, buf = cv2.imencode(".png", bgr, _PNG_PARAMS)
        else:
            ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            raise RuntimeError(f"{self.images} encoding failed")
        return self._t("sensor_msgs/msg/CompressedImage")(
            header=self._header(t_ns, OPTICAL),
            # The plain codec name, which Foxglove reads; image_transport takes a format of no
            # pattern of its own as a bgr8 image, which this is.
            format=self.images,
            data=buf.reshape(-1),
        )

    def _detections(self, t_ns: int, tick: Tick) -> bytes:
        """The frame's candidates and tracked beacons on the ceiling plane, camera frame."""
        assert tick.frame is not None and self.info.ceiling_plane is not None
        lens, plane = self.info.ceiling_plane
        out = tick.frame.output
        uvs = [c.uv for c in out.candidates] + [b.uv for b in out.beacons]
        pts: list[tuple[float, float, float] | None] = []
        if uvs:
            # One ray per detection, met with the ceiling plane (camera frame, m).
            for x, y, z in lens.unproject(np.asarray(uvs, dtype=np.float64)).tolist():
                pts.append((x * plane / z, y * plane / z, plane) if z > 1e-6 else None)
        n = len(out.candidates)
        ids = " ".join(str(b.id) for b in out.beacons)
        return cdr_sphere_lists(
            t_ns,
            OPTICAL,
            [
                ("candidates", [p for p in pts[:n] if p], 0.06, (1.0, 1.0, 0.0, 1.0), ""),
                ("tracked", [p for p in pts[n:] if p], 0.12, (0.0, 1.0, 0.0, 1.0), ids),
            ],
        )

    def _diagnostics(self, t_ns: int, tick: Tick) -> Any:
        g = self._t
        st = g("diagnostic_msgs/msg/DiagnosticStatus")
        kv = g("diagnostic_msgs/msg/KeyValue")
        lost = tick.status == "localisation_lost"
        fix_age = "" if tick.fix_age_s is None else f"{tick.fix_age_s:.3f}"
        statuses = [
            st(
                level=st.ERROR if lost else st.OK,
                name="agvsim: localisation",
                message="lost: stopped" if lost else "ok",
                hardware_id="agvsim",
                values=[
                    kv(key="status", value=tick.status),
                    kv(key="fix_age_s", value=fix_age),
                    kv(key="beacons", value=str(tick.n_beacons)),
                    kv(key="relocalisations", value=str(self._relocalisations)),
                ],
            ),
            st(
                level=st.WARN if tick.faults else st.OK,
                name="agvsim: faults",
                message=tick.faults or "none",
                hardware_id="agvsim",
                values=[kv(key="faults", value=tick.faults)],
            ),
            st(
                level=st.WARN if tick.status == "protective_stop" else st.OK,
                name="agvsim: protective stop",
                message="stopped" if tick.status == "protective_stop" else "clear",
                hardware_id="agvsim",
                values=[kv(key="stops", value=str(self._protective_stops))],
            ),
        ]
        return g("diagnostic_msgs/msg/DiagnosticArray")(
            header=self._header(t_ns, ""), status=statuses
        )

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return {topic: c.count for topic, c in self.conns.items()}

    def close(self) -> None:
        """Writes what is queued and finishes the bag (its MCAP summary, ``metadata.yaml``).

        Raises:
            Exception: what writing a tick raised.
        """
        if self.writer is None:
            return
        self._queue.put(None)
        self._thread.join()
        self.writer.close()
        self.writer = None
        if self._error is not None:
            raise self._error
