"""Reading a ROS 2 bag for ``agvsim replay``: its camera, camera info, odometry and ground truth.

Through :mod:`agvsim.viz.rosbag`, the module that owns ``rosbags`` (extra ``ros``): a rosbag2
directory or an ``.mcap`` file, from any writer. Whatever cannot be read is bad input: one line
naming the bag and the topic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from agvsim.errors import InputError
from agvsim.viz.rosbag import (
    TOPIC_CAMERA_INFO,
    TOPIC_IMAGE,
    TOPIC_JOINTS,
    TOPIC_TRUTH,
    TRACK_JOINTS,
    rosbags_modules,
)

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
ODOMETRY_TYPES = ("sensor_msgs/msg/JointState", "nav_msgs/msg/Odometry")


@dataclass(frozen=True)
class BagTopics:
    """The topics ``agvsim replay`` reads (agvsim's names by default).

    Attributes:
        image: ``sensor_msgs/Image`` (rgb8, bgr8) or ``CompressedImage`` (PNG, JPEG); when it is
            absent and ``<image>/compressed`` is there, that (image_transport's name).
        camera_info: ``sensor_msgs/CameraInfo`` (optional: without it the scenario's camera).
        odometry: ``sensor_msgs/JointState`` with the two tracks' speeds (m/s) or
            ``nav_msgs/Odometry`` (its twist's v and ω, split over the tracks by the gauge).
        truth: ``nav_msgs/Odometry`` of the ground truth (optional).
        joints: the (left, right) track joints' names in the JointState.
    """

    image: str = TOPIC_IMAGE
    camera_info: str = TOPIC_CAMERA_INFO
    odometry: str = TOPIC_JOINTS
    truth: str = TOPIC_TRUTH
    joints: tuple[str, str] = TRACK_JOINTS


@dataclass
class CameraInfoSeen:
    """The first ``CameraInfo`` of a bag: what replaces the scenario's camera.

    Attributes:
        width, height: the image size.
        distortion_model: ``equidistant`` (or one of agvsim's lens models).
        k: (9,) the camera matrix, row-major.
        d: the distortion coefficients.
    """

    width: int
    height: int
    distortion_model: str
    k: list[float]
    d: list[float]


@dataclass
class BagContents:
    """What :func:`read_bag` found: everything but the images, which :func:`bag_images` streams.

    Attributes:
        path: the bag (a rosbag2 directory or an ``.mcap`` file).
        topics: every topic's message type.
        image_topic: the image topic used and its type.
        image_stamps: the images' header stamps (ns), in the bag's order.
        camera_info: the first CameraInfo, or None.
        odometry: (stamp ns, left m/s, right m/s) per reading, by stamp.
        truth: (stamp ns, x, y, yaw) of the ground truth, by stamp (empty: none).
        custom: the bag's ``custom_data`` (an agvsim bag's scenario, seed and sensor).
    """

    path: Path
    topics: dict[str, str]
    image_topic: tuple[str, str]
    image_stamps: list[int]
    camera_info: CameraInfoSeen | None
    odometry: list[tuple[int, float, float]]
    truth: list[tuple[int, float, float, float]]
    custom: dict[str, str]


def _stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _open(path: Path) -> Any:
    """An open rosbags reader, or one line naming the file."""
    rosbag2, _, _ = rosbags_modules()
    try:
        reader = rosbag2.Reader(path)
        reader.open()
    except Exception as e:  # whatever the library raises on a bad file
        why = f"not a readable rosbag2 or MCAP file ({_first_line(e)})"
        raise InputError(str(path), "", why) from None
    return reader


def _custom(reader: Any) -> dict[str, str]:
    """A rosbag2 directory's ``custom_data`` (a bare MCAP file has none)."""
    metadata = getattr(reader.storage, "metadata", None)
    custom = getattr(metadata, "custom", None)
    return {str(k): str(v) for k, v in (custom or {}).items()}


def _image_topic(found: dict[str, str], topics: BagTopics, src: str) -> str:
    """The image topic to read (``<image>/compressed`` when only that is there), checked."""
    image = topics.image
    if image not in found and f"{image}/compressed" in found:
        image = f"{image}/compressed"
    if image not in found:
        there = ", ".join(sorted(found))
        raise InputError(src, image, f"no such topic in the bag (topics: {there})")
    if found[image] not in IMAGE_TYPES:
        raise InputError(src, image, f"is {found[image]}, not an image topic")
    odo = topics.odometry
    if odo not in found:
        raise InputError(src, odo, "no such topic in the bag: the EKF needs the odometry")
    if found[odo] not in ODOMETRY_TYPES:
        raise InputError(src, odo, f"is {found[odo]}, expected {' or '.join(ODOMETRY_TYPES)}")
    return image


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0]}" if text else type(e).__name__


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def read_bag(path: Path, topics: BagTopics, gauge_m: float) -> BagContents:
    """Reads a bag's camera info, odometry and ground truth, and finds its images.

    Args:
        path: a rosbag2 directory or an ``.mcap`` file.
        topics: the topic names.
        gauge_m: the odometry's effective gauge (to split an Odometry twist over the tracks).

    Raises:
        InputError: one line naming the bag and the topic or what is wrong: an unreadable file,
            a missing image or odometry topic, no images, a topic of the wrong type.
    """
    _, ts, _ = rosbags_modules()
    src = str(path)
    reader = _open(path)
    try:
        found = {c.topic: c.msgtype for c in reader.connections}
        image = _image_topic(found, topics, src)
        wanted = {topics.camera_info, topics.odometry, topics.truth, image}
        conns = [c for c in reader.connections if c.topic in wanted]
        info: CameraInfoSeen | None = None
        odometry: list[tuple[int, float, float]] = []
        truth: list[tuple[int, float, float, float]] = []
        stamps: list[int] = []
        left_name, right_name = topics.joints
        try:
            for conn, _, raw in reader.messages(connections=conns):
                if conn.topic == image:
                    stamps.append(_image_stamp(raw, conn.msgtype, ts))
                    continue
                msg = ts.deserialize_cdr(raw, conn.msgtype)
                if conn.topic == topics.camera_info and conn.msgtype.endswith("CameraInfo"):
                    if info is None:
                        info = CameraInfoSeen(
                            int(msg.width),
                            int(msg.height),
                            str(msg.distortion_model),
                            [float(v) for v in msg.k],
                            [float(v) for v in msg.d],
                        )
                elif conn.topic == topics.odometry:
                    odometry.append(
                        _reading(
                            msg, conn.msgtype, left_name, right_name, gauge_m, src, topics.odometry
                        )
                    )
                elif conn.topic == topics.truth and conn.msgtype.endswith("Odometry"):
                    p = msg.pose.pose
                    truth.append(
                        (_stamp(msg), float(p.position.x), float(p.position.y), _yaw(p.orientation))
                    )
        except InputError:
            raise
        except Exception as e:  # a message that cannot be read
            raise InputError(
                src, "", f"cannot read the bag's messages ({_first_line(e)})"
            ) from None
        custom = _custom(reader)
    finally:
        reader.close()
    if not stamps:
        raise InputError(src, image, "the bag has no images on this topic")
    if not odometry:
        raise InputError(src, topics.odometry, "the bag has no odometry on this topic")
    odometry.sort(key=lambda r: r[0])
    truth.sort(key=lambda r: r[0])
    return BagContents(path, found, (image, found[image]), stamps, info, odometry, truth, custom)


def _image_stamp(raw: bytes, msgtype: str, ts: Any) -> int:
    # Only the header is needed here: the images themselves are decoded once, in bag_images.
    return _stamp(ts.deserialize_cdr(raw, msgtype))


def _reading(
    msg: Any, msgtype: str, left: str, right: str, gauge_m: float, src: str, topic: str
) -> tuple[int, float, float]:
    if msgtype.endswith("JointState"):
        joint_names = list(msg.name)
        if left not in joint_names or right not in joint_names:
            raise InputError(
                src,
                topic,
                f"no joints {left!r} and {right!r} (it has {', '.join(joint_names) or 'none'})",
            )
        v = msg.velocity
        if len(v) != len(joint_names):
            raise InputError(src, topic, "its velocities do not match its joints")
        return _stamp(msg), float(v[joint_names.index(left)]), float(v[joint_names.index(right)])
    v, w = float(msg.twist.twist.linear.x), float(msg.twist.twist.angular.z)
    return _stamp(msg), v - 0.5 * w * gauge_m, v + 0.5 * w * gauge_m


def bag_images(contents: BagContents) -> Any:
    """Yields (stamp ns, (H, W, 3) uint8 RGB image) of the bag's image topic, in bag order.

    Raises:
        InputError: an image that is not in colour (mono: the colour recogniser cannot work),
            an encoding or format it cannot decode, a message that cannot be read.
    """
    _, ts, _ = rosbags_modules()
    src = str(contents.path)
    topic, msgtype = contents.image_topic
    reader = _open(contents.path)
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        messages = reader.messages(connections=conns)
        while True:
            try:
                item = next(messages, None)
                msg = None if item is None else ts.deserialize_cdr(item[2], msgtype)
            except Exception as e:  # the file or a message that cannot be read
                raise InputError(src, topic, f"cannot read an image ({_first_line(e)})") from None
            if msg is None:
                return
            yield _stamp(msg), _decode(msg, msgtype, src, topic)
    finally:
        reader.close()


def _decode(msg: Any, msgtype: str, src: str, topic: str) -> np.ndarray:
    if msgtype.endswith("CompressedImage"):
        fmt = str(msg.format).lower()
        if "mono" in fmt or "8uc1" in fmt or "16uc1" in fmt:
            raise InputError(
                src,
                topic,
                f"format {msg.format!r}: a mono image (the colour recogniser needs colour)",
            )
        bgr = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
        if bgr is None:
            raise InputError(
                src, topic, f"cannot decode a compressed image (format {msg.format!r})"
            )
        if bgr.ndim == 2 or bgr.shape[2] == 1:
            raise InputError(src, topic, "a mono image (the colour recogniser needs colour)")
        if bgr.dtype != np.uint8:
            raise InputError(src, topic, f"{bgr.dtype} pixels: expected 8 bits per channel")
        if bgr.shape[2] == 4:
            bgr = cv2.cvtColor(bgr, cv2.COLOR_BGRA2BGR)
        # image_transport's "rgb8; png compressed rgb8": the codec's channels are RGB already.
        if fmt.startswith("rgb8") and "compressed rgb8" in fmt:
            return bgr
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    enc = str(msg.encoding).lower()
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if enc in ("mono8", "mono16", "8uc1", "16uc1"):
        raise InputError(
            src,
            topic,
            f"encoding {msg.encoding!r}: a mono image (the colour recogniser needs colour)",
        )
    if enc not in ("rgb8", "bgr8"):
        raise InputError(
            src, topic, f"encoding {msg.encoding!r}: expected rgb8 or bgr8 (or a compressed image)"
        )
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < 3 * w or data.size < step * h:
        raise InputError(src, topic, f"an image of {data.size} bytes for {w}x{h} at step {step}")
    img = data[: step * h].reshape(h, step)[:, : 3 * w].reshape(h, w, 3)
    return np.ascontiguousarray(img) if enc == "rgb8" else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
