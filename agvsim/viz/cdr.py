"""CDR of the ROS 2 messages a bag gets every tick, written straight into bytes.

``rosbags`` (:mod:`agvsim.viz.rosbag`) builds a message object per field and serialises it,
~50 µs a message; these write the same bytes at once (``tests/test_bag.py`` compares them with
``rosbags``' byte for byte). Plain Python: no dependency.
"""

from __future__ import annotations

import math
import struct

import numpy as np


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


# CDR (little-endian): a 4-byte encapsulation header, then each primitive aligned to its size from
# the header's end; a string is its length with the NUL, its bytes and the NUL; a sequence its
# count, then its items (an empty one of numbers is not aligned).

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little-endian
I32U32 = struct.Struct("<iI")
_U32 = struct.Struct("<I")


class _Cdr:
    """A CDR payload being written."""

    __slots__ = ("b",)

    def __init__(self) -> None:
        self.b = bytearray(_ENCAPSULATION)

    def _align(self, n: int) -> None:
        pad = -(len(self.b) - 4) % n
        if pad:
            self.b += bytes(pad)

    def u32(self, v: int) -> None:
        self._align(4)
        self.b += _U32.pack(v)

    def u8(self, v: int) -> None:
        self.b.append(v)

    def f64(self, *values: float) -> None:
        self._align(8)
        self.b += struct.pack(f"<{len(values)}d", *values)

    def f32(self, *values: float) -> None:
        self._align(4)
        self.b += struct.pack(f"<{len(values)}f", *values)

    def string(self, text: str) -> None:
        data = text.encode()
        self.u32(len(data) + 1)
        self.b += data
        self.b.append(0)

    def f64_seq(self, values: list[float]) -> None:
        self.u32(len(values))
        if values:
            self.f64(*values)

    def header(self, t_ns: int, frame: str) -> None:
        self._align(4)
        self.b += I32U32.pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
        self.string(frame)


ZEROS36 = (0.0,) * 36
INFRARED = 1  # sensor_msgs/Range.INFRARED


def pose_covariance(cov: np.ndarray) -> tuple[float, ...]:
    """(3, 3) covariance of (x, y, yaw) as ROS's row-major 6 × 6 of (x, y, z, roll, pitch, yaw)."""
    out = np.zeros((6, 6))
    idx = np.array([0, 1, 5])
    out[np.ix_(idx, idx)] = cov
    return tuple(out.reshape(-1).tolist())


def cdr_clock(t_ns: int) -> bytes:
    """``rosgraph_msgs/Clock``."""
    return _ENCAPSULATION + I32U32.pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def cdr_tf(transforms: list[tuple[int, str, str, tuple, tuple]]) -> bytes:
    """``tf2_msgs/TFMessage`` of (stamp, parent, child, (x, y, z), (qx, qy, qz, qw))."""
    c = _Cdr()
    c.u32(len(transforms))
    for t_ns, parent, child, xyz, q in transforms:
        c.header(t_ns, parent)
        c.string(child)
        c.f64(*xyz, *q)
    return bytes(c.b)


def cdr_odometry(
    t_ns: int,
    frame: str,
    child: str,
    pose: tuple[float, float, float],
    cov: tuple[float, ...],
    v: float,
    w: float,
) -> bytes:
    """``nav_msgs/Odometry`` of a planar pose (x, y, yaw), its 6 × 6 covariance, v and ω."""
    c = _Cdr()
    c.header(t_ns, frame)
    c.string(child)
    c.f64(pose[0], pose[1], 0.0, *yaw_quat(pose[2]))
    c.f64(*cov)
    c.f64(v, 0.0, 0.0, 0.0, 0.0, w)
    c.f64(*ZEROS36)
    return bytes(c.b)


def cdr_twist_stamped(t_ns: int, frame: str, v: float, w: float) -> bytes:
    """``geometry_msgs/TwistStamped`` of v (along x) and ω (about z)."""
    c = _Cdr()
    c.header(t_ns, frame)
    c.f64(v, 0.0, 0.0, 0.0, 0.0, w)
    return bytes(c.b)


def cdr_joint_state(
    t_ns: int, frame: str, joints: tuple[str, ...], position: list[float], velocity: list[float]
) -> bytes:
    """``sensor_msgs/JointState`` with positions and velocities (no efforts)."""
    c = _Cdr()
    c.header(t_ns, frame)
    c.u32(len(joints))
    for name in joints:
        c.string(name)
    c.f64_seq(position)
    c.f64_seq(velocity)
    c.f64_seq([])
    return bytes(c.b)


_SPHERE_LIST = 7  # visualization_msgs/Marker.SPHERE_LIST


def cdr_sphere_lists(
    t_ns: int,
    frame: str,
    lists: list[tuple[str, list[tuple[float, float, float]], float, tuple, str]],
) -> bytes:
    """``visualization_msgs/MarkerArray`` of SPHERE_LIST markers (id 0, action ADD).

    Args:
        t_ns: the stamp.
        frame: the markers' frame.
        lists: per marker (namespace, points, sphere diameter, (r, g, b, a), text).
    """
    c = _Cdr()
    c.u32(len(lists))
    for ns, points, size, rgba, text in lists:
        c.header(t_ns, frame)
        c.string(ns)
        c.u32(0)  # id
        c.b += struct.pack("<ii", _SPHERE_LIST, 0)  # type, action ADD (aligned: after an int)
        c.f64(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # pose
        c.f64(size, size, size)  # scale
        c.f32(*rgba)
        c.u32(0)  # lifetime.sec
        c.u32(0)  # lifetime.nanosec
        c.u8(0)  # frame_locked
        c.u32(len(points))
        for p in points:
            c.f64(*p)
        c.u32(0)  # colors
        c.string("")  # texture_resource
        c.header(0, "")  # texture: an empty CompressedImage
        c.string("")
        c.u32(0)
        c.u32(0)  # uv_coordinates
        c.string(text)
        c.string("")  # mesh_resource
        c.string("")  # mesh_file.filename
        c.u32(0)  # mesh_file.data
        c.u8(0)  # mesh_use_embedded_materials
    return bytes(c.b)


def cdr_range(
    t_ns: int, frame: str, radiation: int, fov: float, lo: float, hi: float, value: float
) -> bytes:
    """``sensor_msgs/Range`` (variance 0)."""
    c = _Cdr()
    c.header(t_ns, frame)
    c.u8(radiation)
    c.f32(fov, lo, hi, value, 0.0)
    return bytes(c.b)
