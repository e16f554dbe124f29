"""ROS 2 bags: `run --bag` read back by another reader (mcap + mcap-ros2-support), and `replay`.

The bags are written by ``rosbags`` and agvsim's own CDR (agvsim/viz/rosbag.py, cdr.py) and
read here with ``mcap_ros2``; the bags of other topic names, bgr8 images and another frame rate
are written here with ``mcap_ros2``'s writer and replayed by agvsim (which reads with
``rosbags``).
"""

from __future__ import annotations

import builtins
import csv
import json
import math
from collections import Counter, defaultdict
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("mcap_ros2")

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as McapRos2Writer

from agvsim.cli import main
from agvsim.records import FRAME_COLUMNS
from agvsim.scenario import load_scenario
from agvsim.tools.replay import replay_bag
from agvsim.tools.runner import run_scenario
from agvsim.viz.bag_reader import BagTopics
from agvsim.viz.rosbag import BagWriter

from .conftest import SCENARIOS, assert_bad_input

CORRIDOR = str(SCENARIOS / "paper_corridor.yaml")
# What replay must give exactly as the live run did (pixel_err_max_px needs the beacons'
# ground-truth pixels, which a bag does not carry; the heading error's truth comes back from
# a quaternion, equal to ~1e-16 rad).
EXACT = [c for c in FRAME_COLUMNS if c not in ("pixel_err_max_px", "heading_err_rad")]


class _Msg:
    def __init__(self, channel, message, ros_msg) -> None:
        self.channel, self.log_time_ns, self.ros_msg = channel, message.log_time, ros_msg


def _messages(bag_dir: Path) -> list[_Msg]:
    """Every message of an agvsim bag, decoded by mcap-ros2-support (not by rosbags)."""
    (path,) = bag_dir.glob("*.mcap")
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [_Msg(c, m, d) for _, c, m, d in reader.iter_decoded_messages(log_time_order=True)]


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _tf_reaches(edges: set[tuple[str, str]], root: str) -> set[str]:
    children = defaultdict(set)
    for parent, child in edges:
        children[parent].add(child)
    seen, todo = {root}, [root]
    while todo:
        for c in children[todo.pop()]:
            if c not in seen:
                seen.add(c)
                todo.append(c)
    return seen


# --- the analytic sensor through the command line (fast) -----------------------------------------


@pytest.fixture(scope="module")
def analytic_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bag") / "run"
    code = main(
        [
            "run",
            CORRIDOR,
            "--sensor",
            "analytic",
            "--set",
            "duration_s=3",
            "--bag",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    return out


def test_analytic_bag_has_every_topic_once_per_tick_or_frame(analytic_run):
    summary = json.loads((analytic_run / "summary.json").read_text())
    trajectory = _rows(analytic_run / "trajectory.csv")
    frames = _rows(analytic_run / "frames.csv")
    ticks = summary["control_ticks"]
    with_estimate = sum(r["x_est"] != "" for r in trajectory)
    counts = Counter(m.channel.topic for m in _messages(analytic_run / "bag"))
    per_tick = ["/clock", "/tf", "/ground_truth/odom", "/cmd_vel", "/range/front"]
    for topic in per_tick:
        assert counts[topic] == ticks, topic
    assert counts["/joint_states"] == ticks - 1  # tick 0 has no encoder reading yet
    assert counts["/odom"] == with_estimate > 0
    assert counts["/camera/camera_info"] == counts["/landmarks/detections"] == len(frames) > 0
    for topic in ("/tf_static", "/landmarks/map", "/plan"):
        assert counts[topic] == 1, topic
    assert counts["/diagnostics"] >= summary["sim_time_s"]  # at least once a simulated second
    # The analytic sensor writes no images, but its detections.
    assert not any(t.startswith("/camera/image_raw") for t in counts)


def test_stamps_are_simulated_time_and_monotonic(analytic_run):
    last: dict[str, int] = {}
    for m in _messages(analytic_run / "bag"):
        topic = m.channel.topic
        assert m.log_time_ns >= last.get(topic, 0), topic
        last[topic] = m.log_time_ns
        if hasattr(m.ros_msg, "header"):
            assert _stamp(m.ros_msg) == m.log_time_ns, topic
    assert last["/clock"] == round(3.0e9)


def test_tf_tree_is_connected_and_composes_to_the_estimate(analytic_run):
    msgs = _messages(analytic_run / "bag")
    edges = set()
    for m in msgs:
        if m.channel.topic in ("/tf", "/tf_static"):
            edges |= {(t.header.frame_id, t.child_frame_id) for t in m.ros_msg.transforms}
    wanted = {"odom", "base_link", "base_link_truth", "camera_link", "camera_optical_frame"}
    assert wanted <= _tf_reaches(edges, "map")
    # map → odom → base_link at the last tick is the on-board estimate there.
    last_tf = [m.ros_msg for m in msgs if m.channel.topic == "/tf"][-1]
    tf = {t.child_frame_id: t.transform for t in last_tf.transforms}

    def pose(t):
        q = t.rotation
        return t.translation.x, t.translation.y, 2 * math.atan2(q.z, q.w)

    mx, my, myaw = pose(tf["odom"])
    ox, oy, oyaw = pose(tf["base_link"])
    x = mx + math.cos(myaw) * ox - math.sin(myaw) * oy
    y = my + math.sin(myaw) * ox + math.cos(myaw) * oy
    last = _rows(analytic_run / "trajectory.csv")[-1]
    assert x == pytest.approx(float(last["x_est"]), abs=1e-9)
    assert y == pytest.approx(float(last["y_est"]), abs=1e-9)
    assert math.remainder(myaw + oyaw - float(last["yaw_est"]), math.tau) == pytest.approx(
        0.0, abs=1e-9
    )
    # The ground truth's own frame is the run's true pose.
    truth = tf["base_link_truth"].translation
    assert (truth.x, truth.y) == pytest.approx((float(last["x"]), float(last["y"])), abs=1e-12)


def test_odometry_carries_the_ekf_covariance_and_the_dead_reckoned_twist(analytic_run):
    odom = [m.ros_msg for m in _messages(analytic_run / "bag") if m.channel.topic == "/odom"]
    assert odom[-1].header.frame_id == "map" and odom[-1].child_frame_id == "base_link"
    cov = np.array(odom[-1].pose.covariance).reshape(6, 6)
    assert cov[0, 0] > 0 and cov[1, 1] > 0 and cov[5, 5] > 0
    assert cov[2, 2] == cov[3, 3] == cov[4, 4] == 0.0
    speeds = [o.twist.twist.linear.x for o in odom]
    assert max(speeds) > 0.2  # the AGV drives off at its base speed


def test_replay_refuses_a_bag_without_images(analytic_run, tmp_path, capsys):
    assert_bad_input(
        ["replay", str(analytic_run / "bag"), "--scenario", CORRIDOR, "--out", str(tmp_path / "r")],
        capsys,
        "/camera/image_raw",
        "no such topic",
    )


def test_replay_refuses_a_corrupt_file(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"not a bag" * 50)
    assert_bad_input(
        ["replay", str(bad), "--scenario", CORRIDOR, "--out", str(tmp_path / "r")],
        capsys,
        "bad.mcap",
        "not a readable",
    )


def test_replay_refuses_a_bag_cut_short(analytic_run, tmp_path, capsys):
    (mcap,) = (analytic_run / "bag").glob("*.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    assert_bad_input(
        ["replay", str(cut), "--scenario", CORRIDOR, "--out", str(tmp_path / "r")],
        capsys,
        "cut.mcap",
    )


def test_sweep_writes_one_bag_per_run(tmp_path):
    out = tmp_path / "sweep"
    args = ["sweep", CORRIDOR, "--grid", "control.K1=2,4", "--set", "duration_s=0.5"]
    assert main([*args, "--workers", "1", "--bag", "--bag-images", "none", "--out", str(out)]) == 0
    bags = sorted(p.name for p in (out / "bags").iterdir())
    assert bags == ["point0000_seed7", "point0001_seed7"]
    for name in bags:
        counts = Counter(m.channel.topic for m in _messages(out / "bags" / name))
        assert counts["/clock"] == 13  # 0.5 s at 25 Hz, both ends


def test_a_physics_only_run_writes_a_bag_without_camera_topics(tmp_path):
    out = tmp_path / "manual"
    args = ["run", str(SCENARIOS / "manual_demo.yaml"), "--sensor", "none"]
    assert main([*args, "--set", "duration_s=0.4", "--bag", "--out", str(out)]) == 0
    counts = Counter(m.channel.topic for m in _messages(out / "bag"))
    assert counts["/clock"] == 11 and counts["/ground_truth/odom"] == 11
    assert not any(t.startswith("/camera") for t in counts) and "/odom" not in counts


def test_missing_ros_extra_names_it(tmp_path, capsys, monkeypatch):
    real_import = builtins.__import__

    def no_rosbags(name, *args, **kwargs):
        if name.startswith("rosbags"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rosbags)
    assert_bad_input(
        ["run", CORRIDOR, "--sensor", "analytic", "--bag", "--out", str(tmp_path / "r")],
        capsys,
        "agvsim[ros]",
    )
    assert not (tmp_path / "r").exists()


# --- the rendered camera (slow tier) -------------------------------------------------------------


class _Keep:
    """An observer that keeps every tick (the frames the camera rendered)."""

    def __init__(self, ticks: list) -> None:
        self.ticks = ticks

    def __call__(self, tick) -> None:
        self.ticks.append(tick)

    def close(self) -> None:
        pass


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A 1 s rendered run with a PNG bag, its ticks kept (to write the other bags from)."""
    root = tmp_path_factory.mktemp("rendered")
    scenario = load_scenario(CORRIDOR, ["duration_s=1"])
    ticks: list = []
    infos: list = []

    def keep(info):
        infos.append(info)
        return _Keep(ticks)

    result = run_scenario(
        scenario,
        sensor="rendered",
        observers=[lambda info: BagWriter(root / "png", info, "png"), keep],
    )
    return SimpleNamespace(root=root, scenario=scenario, result=result, ticks=ticks, info=infos[0])


def _write_bag(path: Path, info, ticks, images: str) -> Path:
    writer = BagWriter(path, info, images)
    for tick in ticks:
        writer(tick)
    writer.close()
    return path


@pytest.mark.slow
@pytest.mark.parametrize("images", ["png", "raw"])
def test_lossless_bag_replays_to_the_live_estimate_bit_for_bit(rendered, images):
    r = rendered
    bag = r.root / "png" if images == "png" else _write_bag(r.root / "raw", r.info, r.ticks, "raw")
    replay = replay_bag(bag, r.scenario)
    assert replay.summary["camera_from_bag"] and replay.summary["frame_rate_hz"] == 25.0
    live = list(r.result.frames.rows())
    again = list(replay.frames.rows())
    assert len(again) == len(live) == len(r.ticks)
    idx = [FRAME_COLUMNS.index(c) for c in EXACT]
    for a, b in zip(live, again, strict=True):
        assert [a[i] for i in idx] == [b[i] for i in idx]
    assert sum(r[FRAME_COLUMNS.index("fix")] for r in again) > 0


@pytest.mark.slow
def test_jpeg_bag_replays_close_to_the_live_estimate(rendered):
    r = rendered
    replay = replay_bag(_write_bag(r.root / "jpeg", r.info, r.ticks, "jpeg"), r.scenario)
    live = np.array([[r[9], r[10]] for r in r.result.frames.rows()], dtype=float)
    again = np.array([[r[9], r[10]] for r in replay.frames.rows()], dtype=float)
    gap = np.hypot(*(live - again).T)
    assert replay.summary["frames_without_fix"] == r.result.summary["frames_without_fix"]
    assert gap.max() < 0.01  # within a centimetre of the lossless estimate (docs/ros2.md)


@pytest.mark.slow
def test_rendered_bag_images_and_camera_info_read_by_mcap(rendered, tmp_path):
    r = rendered
    msgs = _messages(r.root / "png")
    images = [m.ros_msg for m in msgs if m.channel.topic == "/camera/image_raw/compressed"]
    infos = [m.ros_msg for m in msgs if m.channel.topic == "/camera/camera_info"]
    assert len(images) == len(infos) == r.result.summary["frames"] == len(r.ticks)
    # An image decodes to the frame the camera rendered (PNG: exactly).
    k = len(r.ticks) // 2
    bgr = cv2.imdecode(np.frombuffer(bytes(images[k].data), np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), r.ticks[k].frame.image)
    assert images[k].format == "png"
    # The camera info is the lens `agvsim render` reports in frame.json.
    assert main(["render", CORRIDOR, "--out", str(tmp_path / "frame")]) == 0
    lens = json.loads((tmp_path / "frame" / "frame.json").read_text())["lens"]
    ci = infos[0]
    assert (ci.width, ci.height) == (lens["width"], lens["height"])
    assert ci.distortion_model == "equidistant" and list(ci.d) == [0.0] * 4
    assert list(ci.k) == pytest.approx(
        [
            lens["focal_px"],
            0,
            lens["center_px"][0],
            0,
            lens["focal_px"],
            lens["center_px"][1],
            0,
            0,
            1,
        ],
        abs=1e-9,
    )
    assert 0 < ci.roi.width < ci.width and 0 < ci.roi.height < ci.height


def _ros2_msgdef(msgtype: str) -> str:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY).generate_msgdef(msgtype, ros_version=2)[0]


def _header(t_ns: int, frame: str) -> dict:
    return {"stamp": {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9}, "frame_id": frame}


def _foreign_bag(
    path: Path, ticks, info, *, every: int = 1, encoding: str = "bgr8", gauge: float | None = None
) -> Path:
    """A bag from another writer: its own topic names, bgr8 images, JointState of its own.

    With ``gauge``, the odometry is a ``nav_msgs/Odometry`` twist (v, ω) instead.
    """
    lens = info.ceiling_plane[0]
    period_ns = round(info.scenario.timing.control_period_s * 1e9)
    with open(path, "wb") as f:
        w = McapRos2Writer(f)
        image_s = w.register_msgdef("sensor_msgs/msg/Image", _ros2_msgdef("sensor_msgs/msg/Image"))
        info_s = w.register_msgdef(
            "sensor_msgs/msg/CameraInfo", _ros2_msgdef("sensor_msgs/msg/CameraInfo")
        )
        joint_s = w.register_msgdef(
            "sensor_msgs/msg/JointState", _ros2_msgdef("sensor_msgs/msg/JointState")
        )
        odom_s = w.register_msgdef("nav_msgs/msg/Odometry", _ros2_msgdef("nav_msgs/msg/Odometry"))
        for k, tick in enumerate(ticks):
            t_ns = k * period_ns
            if k > 0 and gauge is not None:
                left, right = tick.odometry
                twist = {"linear": {"x": 0.5 * (left + right), "y": 0.0, "z": 0.0}}
                twist["angular"] = {"x": 0.0, "y": 0.0, "z": (right - left) / gauge}
                pose = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}}
                pose["orientation"] = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
                odom = {"header": _header(t_ns, "odom"), "child_frame_id": "base"}
                odom["pose"] = {"pose": pose, "covariance": [0.0] * 36}
                odom["twist"] = {"twist": twist, "covariance": [0.0] * 36}
                w.write_message("/robot/wheels", odom_s, odom, log_time=t_ns)
            elif k > 0:
                left, right = tick.odometry
                joints = {"header": _header(t_ns, "base"), "name": ["wl", "wr"]}
                joints |= {"position": [0.0, 0.0], "velocity": [left, right], "effort": []}
                w.write_message("/robot/wheels", joint_s, joints, log_time=t_ns)
            if tick.frame is None or k % every:
                continue
            f_ns = round(tick.frame.output.t_s * 1e9)
            img = tick.frame.image
            if encoding == "bgr8":
                data, step = cv2.cvtColor(img, cv2.COLOR_RGB2BGR).tobytes(), 3 * img.shape[1]
            else:
                data, step = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).tobytes(), img.shape[1]
            w.write_message(
                "/robot/cam/image",
                image_s,
                {
                    "header": _header(f_ns, "cam"),
                    "height": img.shape[0],
                    "width": img.shape[1],
                    "encoding": encoding,
                    "is_bigendian": 0,
                    "step": step,
                    "data": data,
                },
                log_time=f_ns,
            )
            f_px, cx, cy = lens.focal_px, lens.cx, lens.cy
            w.write_message(
                "/robot/cam/info",
                info_s,
                {
                    "header": _header(f_ns, "cam"),
                    "height": img.shape[0],
                    "width": img.shape[1],
                    "distortion_model": "equidistant",
                    "d": [0.0, 0.0, 0.0, 0.0],
                    "k": [f_px, 0.0, cx, 0.0, f_px, cy, 0.0, 0.0, 1.0],
                    "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
                    "p": [f_px, 0.0, cx, 0.0, 0.0, f_px, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
                    "binning_x": 0,
                    "binning_y": 0,
                    "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0},
                },
                log_time=f_ns,
            )
        w.finish()
    return path


@pytest.mark.slow
def test_a_foreign_bag_with_bgr8_images_at_12_5_hz_replays(rendered, tmp_path, capsys):
    r = rendered
    bag = _foreign_bag(tmp_path / "robot.mcap", r.ticks, r.info, every=2)
    out = tmp_path / "replay"
    code = main(
        [
            "replay",
            str(bag),
            "--scenario",
            CORRIDOR,
            "--out",
            str(out),
            "--image-topic",
            "/robot/cam/image",
            "--camera-info-topic",
            "/robot/cam/info",
            "--odom-topic",
            "/robot/wheels",
            "--joints",
            "wl,wr",
            "--rerun",
            "save",
        ]
    )
    line = capsys.readouterr().out
    assert code == 0
    assert "12.50 Hz" in line and "replaced the scenario's camera" in line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frame_rate_hz"] == 12.5 and summary["frames"] == (len(r.ticks) + 1) // 2
    assert summary["ground_truth"] is False and summary["localisation_rms_m"] is None
    assert summary["frames"] - summary["frames_without_fix"] > 0
    for name in (
        "frames.csv",
        "estimates.csv",
        "trajectory.png",
        "scenario.resolved.yaml",
        "replay.rrd",
    ):
        assert (out / name).exists(), name
    rows = _rows(out / "frames.csv")
    assert rows[-1]["position_err_m"] == ""  # no ground truth: no errors


@pytest.mark.slow
def test_odometry_as_a_twist_and_no_camera_info_replay_as_the_run(rendered, tmp_path):
    """nav_msgs/Odometry split over the tracks by the gauge; the scenario's camera."""
    r = rendered
    gauge = float(r.info.scenario.perception.effective_gauge_m)
    bag = _foreign_bag(tmp_path / "odom.mcap", r.ticks, r.info, gauge=gauge)
    topics = BagTopics(image="/robot/cam/image", camera_info="/none", odometry="/robot/wheels")
    replay = replay_bag(bag, r.scenario, topics=topics)
    assert not replay.summary["camera_from_bag"] and "scenario's camera" in replay.summary["camera"]
    live = np.array([row[9:12] for row in r.result.frames.rows()], dtype=float)
    again = np.array([row[9:12] for row in replay.frames.rows()], dtype=float)
    assert np.abs(again - live).max() < 1e-9  # v, ω and back: the same speeds to rounding


@pytest.mark.slow
def test_a_mono_bag_is_refused_in_one_line(rendered, tmp_path, capsys):
    r = rendered
    bag = _foreign_bag(tmp_path / "mono.mcap", r.ticks[:3], r.info, encoding="mono8")
    args = ["replay", str(bag), "--scenario", CORRIDOR, "--out", str(tmp_path / "r")]
    args += ["--image-topic", "/robot/cam/image", "--odom-topic", "/robot/wheels"]
    args += ["--joints", "wl,wr"]
    assert_bad_input(args, capsys, "mono.mcap", "/robot/cam/image", "mono")


def test_fast_cdr_is_rosbags_cdr_byte_for_byte():
    """The messages written every tick: agvsim's own CDR against rosbags' serialiser."""
    from rosbags.typesys import Stores, get_typestore

    from agvsim.viz import cdr as rb

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    t_ns = 12_345_678_901

    def header(frame):
        stamp = T["builtin_interfaces/msg/Time"](sec=12, nanosec=345_678_901)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vec(x, y, z):
        return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def quat(q):
        return T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])

    def same(ours, msg, msgtype):
        assert bytes(ours) == bytes(ts.serialize_cdr(msg, msgtype)), msgtype

    same(
        rb.cdr_clock(t_ns),
        T["rosgraph_msgs/msg/Clock"](clock=header("").stamp),
        "rosgraph_msgs/msg/Clock",
    )
    q = rb.yaw_quat(0.3)
    tf = [
        (t_ns, "map", "odom", (1.0, -2.0, 0.0), q),
        (t_ns, "odom", "base_link_x", (3.0, 4.0, 0.0), q),
    ]
    msg = T["tf2_msgs/msg/TFMessage"](
        transforms=[
            T["geometry_msgs/msg/TransformStamped"](
                header=header(p),
                child_frame_id=c,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=vec(*xyz), rotation=quat(qq)
                ),
            )
            for _, p, c, xyz, qq in tf
        ]
    )
    same(rb.cdr_tf(tf), msg, "tf2_msgs/msg/TFMessage")
    cov = rb.pose_covariance(np.array([[1.0, 0.1, 0.2], [0.1, 2.0, 0.3], [0.2, 0.3, 3.0]]))
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=1.5, y=-0.25, z=0.0),
        orientation=quat(rb.yaw_quat(0.7)),
    )
    twist = T["geometry_msgs/msg/Twist"](linear=vec(0.6, 0.0, 0.0), angular=vec(0.0, 0.0, -0.1))
    msg = T["nav_msgs/msg/Odometry"](
        header=header("map"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.array(cov)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
    )
    same(
        rb.cdr_odometry(t_ns, "map", "base_link", (1.5, -0.25, 0.7), cov, 0.6, -0.1),
        msg,
        "nav_msgs/msg/Odometry",
    )
    msg = T["geometry_msgs/msg/TwistStamped"](header=header("base_link"), twist=twist)
    same(rb.cdr_twist_stamped(t_ns, "base_link", 0.6, -0.1), msg, "geometry_msgs/msg/TwistStamped")
    for names_, pos, vel in (
        (("left_track", "right_track"), [1.0, 2.0], [0.5, 0.6]),
        (("a",), [], []),
    ):
        msg = T["sensor_msgs/msg/JointState"](
            header=header("base"),
            name=list(names_),
            position=np.array(pos, dtype=float),
            velocity=np.array(vel, dtype=float),
            effort=np.zeros(0),
        )
        same(rb.cdr_joint_state(t_ns, "base", names_, pos, vel), msg, "sensor_msgs/msg/JointState")
    rng = T["sensor_msgs/msg/Range"]
    for value in (1.25, math.inf):
        msg = rng(
            header=header("b"),
            radiation_type=rng.INFRARED,
            field_of_view=0.05,
            min_range=0.0,
            max_range=4.0,
            range=value,
            variance=0.0,
        )
        same(
            rb.cdr_range(t_ns, "b", rng.INFRARED, 0.05, 0.0, 4.0, value),
            msg,
            "sensor_msgs/msg/Range",
        )


def test_fast_marker_cdr_is_rosbags_cdr_byte_for_byte():
    from rosbags.typesys import Stores, get_typestore

    from agvsim.viz import cdr as rb

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    t_ns = 3_040_000_000
    lists = [
        ("candidates", [(0.1, -0.2, 2.0), (1.0, 2.0, 2.0)], 0.06, (1.0, 1.0, 0.0, 1.0), ""),
        ("tracked", [], 0.12, (0.0, 1.0, 0.0, 1.0), "3 4"),
    ]

    def header(t, frame):
        stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    m = T["visualization_msgs/msg/Marker"]
    markers = [
        m(
            header=header(t_ns, "cam"),
            ns=ns,
            id=0,
            type=m.SPHERE_LIST,
            action=m.ADD,
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            scale=T["geometry_msgs/msg/Vector3"](x=size, y=size, z=size),
            color=T["std_msgs/msg/ColorRGBA"](r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
            lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
            frame_locked=False,
            points=[T["geometry_msgs/msg/Point"](x=x, y=y, z=z) for x, y, z in pts],
            colors=[],
            texture_resource="",
            texture=T["sensor_msgs/msg/CompressedImage"](
                header=header(0, ""), format="", data=np.zeros(0, dtype=np.uint8)
            ),
            uv_coordinates=[],
            text=text,
            mesh_resource="",
            mesh_file=T["visualization_msgs/msg/MeshFile"](
                filename="", data=np.zeros(0, dtype=np.uint8)
            ),
            mesh_use_embedded_materials=False,
        )
        for ns, pts, size, rgba, text in lists
    ]
    expected = ts.serialize_cdr(
        T["visualization_msgs/msg/MarkerArray"](markers=markers),
        "visualization_msgs/msg/MarkerArray",
    )
    assert rb.cdr_sphere_lists(t_ns, "cam", lists) == bytes(expected)


def test_topic_defaults_are_agvsims():
    t = BagTopics()
    assert (t.image, t.camera_info, t.odometry) == (
        "/camera/image_raw",
        "/camera/camera_info",
        "/joint_states",
    )
