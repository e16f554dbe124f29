"""``agvsim replay``: the on-board computer run open loop on a ROS 2 bag's images and odometry.

The scenario gives the landmark map, the camera (unless the bag has a ``CameraInfo``, which
replaces it) and the on-board settings; the bag gives the frames and the track odometry, which
are matched by stamp: before a frame, every reading stamped at or before its exposure reaches
the EKF, as in the live loop (:class:`agvsim.loop.Loop`: a frame at t_k, then the reading of the
period ending at t_k+1). The on-board computer is driven through its public interface only
(:class:`agvsim.onboard.OnboardComputer`: ``perceive``, ``odometry``, ``decide``), its
perception built as the live run builds it (:func:`agvsim.perception_setup.build_perception`,
the same random stream for the same seed), so a lossless bag of an agvsim run replays to the
run's estimate bit for bit.

Writes ``frames.csv`` (the per-frame estimate, :data:`agvsim.records.FRAME_COLUMNS`),
``estimates.csv`` (the delivered estimate and the supervisor per odometry reading),
``summary.json`` (with the rates seen and where the camera came from), ``trajectory.png`` and,
with ``rerun``, ``replay.rrd``; errors against the ground truth when the bag has it.
"""

from __future__ import annotations

import json
import math
import time
from bisect import bisect_left
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agvsim import constants as names
from agvsim.errors import InputError
from agvsim.metrics import FrameScore, PerceptionStats, wrap_angle
from agvsim.onboard import OnboardComputer
from agvsim.perception.lens import LENS_MODELS
from agvsim.perception_setup import build_perception
from agvsim.records import FRAME_COLUMNS, ColumnLog, Measurement
from agvsim.run_plan import plan_run
from agvsim.scenario import Scenario, dump_scenario, planned_path
from agvsim.viz.bag_reader import BagContents, BagTopics, bag_images, read_bag

REPLAY_MARKER_FILES = ("summary.json", "estimates.csv")
ESTIMATE_COLUMNS = (
    "t",
    "x_est",
    "y_est",
    "yaw_est",
    "fix_age_s",
    "supervisor",
    "x",
    "y",
    "yaw",
    "position_err_m",
    "heading_err_rad",
)
_NS = 1_000_000_000


@dataclass
class ReplayResult:
    """What a replay produced.

    Attributes:
        summary: the ``summary.json`` mapping.
        frames: one record per frame (:data:`agvsim.records.FRAME_COLUMNS`).
        estimates: one record per odometry reading (:data:`ESTIMATE_COLUMNS`).
        scenario: the scenario as replayed (the bag's camera and rates in it).
    """

    summary: dict[str, Any]
    frames: ColumnLog
    estimates: ColumnLog
    scenario: Scenario


def _median_period_ns(stamps: list[int]) -> int | None:
    d = np.diff(np.asarray(sorted(stamps), dtype=np.int64))
    d = d[d > 0]
    return int(np.median(d)) if d.size else None


def camera_from_info(scenario: Scenario, contents: BagContents, topic: str) -> Scenario:
    """The scenario with its camera replaced by the bag's ``CameraInfo`` (when it has one).

    Raises:
        InputError: a distortion model that is not a fish-eye one agvsim has, or a camera matrix
            with non-square pixels.
    """
    info = contents.camera_info
    if info is None:
        return scenario
    src = str(contents.path)
    model = info.distortion_model
    d = list(info.d)
    if model == "equidistant":
        kb = (d + [0.0] * 4)[:4]
        lens_model = "equidistant" if not any(kb) else "kannala_brandt"
    elif model in LENS_MODELS:
        lens_model, kb = model, list(scenario.camera.kb_coeffs)
    else:
        raise InputError(
            src,
            f"{topic}: distortion_model",
            f"{model!r} is not a fish-eye model (expected equidistant, or one of "
            f"{', '.join(LENS_MODELS)})",
        )
    fx, fy, cx, cy = info.k[0], info.k[4], info.k[2], info.k[5]
    if not fx > 0 or abs(fx - fy) > 1e-3 * fx:
        raise InputError(src, f"{topic}: k", f"fx = {fx:g} and fy = {fy:g}: expected square pixels")
    camera = scenario.camera.model_copy(
        update={
            "lens_model": lens_model,
            "kb_coeffs": [float(k) for k in kb],
            "focal_px": float(fx),
            "center_px": [float(cx), float(cy)],
            "width_px": info.width,
            "height_px": info.height,
        }
    )
    # The bag's calibration is what the AGV believes: no calibrated_intrinsics file over it.
    reality = scenario.reality.model_copy(update={"calibrated_intrinsics": None})
    return scenario.model_copy(update={"camera": camera, "reality": reality})


def _with_rates(scenario: Scenario, frame_ns: int | None, odo_ns: int | None) -> Scenario:
    """The scenario at the bag's frame and odometry rates (where they differ from its own)."""
    update: dict[str, Any] = {}
    if frame_ns is not None:
        rate = _NS / frame_ns
        if abs(rate - scenario.camera.frame_rate_hz) > 1e-6 * rate:
            update["camera"] = scenario.camera.model_copy(update={"frame_rate_hz": rate})
    if odo_ns is not None:
        period = odo_ns / _NS
        if abs(period - scenario.timing.control_period_s) > 1e-9:
            update["timing"] = scenario.timing.model_copy(update={"control_period_s": period})
    return scenario.model_copy(update=update) if update else scenario


def perception_rng(seed: int) -> np.random.Generator:
    """Perception's generator in a run of ``seed``: as :class:`agvsim.loop.Loop` spawns it."""
    rng = np.random.default_rng(seed)
    _sim_rng, sensor_rng = rng.spawn(2)
    stream, _detector_rng = sensor_rng.spawn(2)
    return stream


class _Truth:
    """The bag's ground truth, looked up by stamp (the nearest within half a period)."""

    def __init__(self, truth: list[tuple[int, float, float, float]], tolerance_ns: int) -> None:
        self.stamps = [t for t, *_ in truth]
        self.poses = [p for _, *p in truth]
        self.tolerance = tolerance_ns

    def __bool__(self) -> bool:
        return bool(self.stamps)

    def at(self, t_ns: int) -> tuple[float, float, float] | None:
        i = bisect_left(self.stamps, t_ns)
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(self.stamps) and abs(self.stamps[j] - t_ns) <= self.tolerance:
                if best is None or abs(self.stamps[j] - t_ns) < abs(self.stamps[best] - t_ns):
                    best = j
        return None if best is None else tuple(self.poses[best])  # type: ignore[return-value]


def replay_bag(
    bag: Path,
    scenario: Scenario,
    *,
    topics: BagTopics | None = None,
    seed: int | None = None,
    progress: bool = False,
    rerun: Path | None = None,
) -> ReplayResult:
    """Runs the on-board computer on a bag's frames and odometry, open loop.

    Args:
        bag: a rosbag2 directory or an ``.mcap`` file.
        scenario: the scenario (map, camera, on-board settings).
        topics: the topic names (agvsim's by default).
        seed: perception's seed; None: the bag's (an agvsim bag records it), else the
            scenario's.
        progress: show a progress bar (on a terminal).
        rerun: write the replay as a Rerun recording to this ``.rrd`` file, or None.

    Raises:
        InputError: one line for a bag that cannot be replayed (see :func:`read_bag`).
    """
    from tqdm import tqdm

    wall_start = time.perf_counter()
    topics = topics or BagTopics()
    src = str(bag)
    scenario = plan_run(scenario, "rendered").scenario  # the odometry's gauge concrete
    gauge = float(scenario.perception.effective_gauge_m)
    contents = read_bag(bag, topics, gauge)
    frame_ns = _median_period_ns(contents.image_stamps)
    odo_ns = _median_period_ns([t for t, _, _ in contents.odometry])
    replayed = _with_rates(
        camera_from_info(scenario, contents, topics.camera_info), frame_ns, odo_ns
    )
    if seed is None:
        recorded = contents.custom.get("agvsim.seed", "")
        seed = int(recorded) if recorded.lstrip("-").isdigit() else scenario.seed
    from agvsim.plant.world import build_model

    model, world = build_model(replayed)
    plan = plan_run(replayed, "rendered")  # the bag's rates and camera, resolved once
    perception = build_perception(plan, model, world.beacons, perception_rng(seed))
    onboard = OnboardComputer(plan, perception)
    n_beacons = len(world.beacons)
    period = replayed.timing.control_period_s
    truth = _Truth(contents.truth, round(period * _NS / 2))
    stats = PerceptionStats()
    observer = None if rerun is None else ReplayRecording(rerun, replayed, world.beacons, truth)
    estimates = ColumnLog(ESTIMATE_COLUMNS)
    ranges = np.full(len(names.RANGE_SENSORS), np.inf)
    odometry = contents.odometry
    width, height = replayed.camera.width_px, replayed.camera.height_px
    next_reading = 0
    lost_ticks = 0

    def tick(t_ns: int) -> None:
        """The supervisor at the tick before a reading: the delivered estimate, the fix's age."""
        nonlocal lost_ticks
        t = t_ns / _NS
        d = onboard.decide(t, ranges, (0.0, 0.0))
        lost = d.status == "localisation_lost"
        lost_ticks += lost
        e = None if d.estimate is None else d.estimate.tolist()
        gt = truth.at(t_ns)
        err = head = None
        if e is not None and gt is not None:
            err = math.hypot(e[0] - gt[0], e[1] - gt[1])
            head = wrap_angle(e[2] - gt[2])
        estimates.append(
            (
                round(t, 9),
                *((None,) * 3 if e is None else e),
                d.fix_age_s,
                "localisation_lost" if lost else "ok",
                *((None,) * 3 if gt is None else gt),
                err,
                head,
            )
        )

    def readings_until(t_ns: int | None) -> None:
        nonlocal next_reading
        while next_reading < len(odometry) and (t_ns is None or odometry[next_reading][0] <= t_ns):
            stamp, left, right = odometry[next_reading]
            tick(stamp - round(period * _NS))
            onboard.odometry(stamp / _NS, left, right)
            next_reading += 1

    relocalisations = 0
    try:
        with tqdm(total=len(contents.image_stamps), disable=not progress, unit="frame") as bar:
            for t_ns, image in bag_images(contents):
                if image.shape[:2] != (height, width):
                    raise InputError(
                        src,
                        contents.image_topic[0],
                        f"a {image.shape[1]}x{image.shape[0]} image for a {width}x{height} camera",
                    )
                readings_until(t_ns)
                t = t_ns / _NS
                out, relocalised = onboard.perceive(Measurement(t, image=image))
                relocalisations += relocalised
                gt = truth.at(t_ns)
                stats.add(
                    FrameScore.of(out, [None] * n_beacons), t, gt or (math.nan,) * 3, relocalised
                )
                if observer is not None:
                    observer(t, out, image, onboard)
                bar.update(1)
    finally:
        if observer is not None:
            observer.close()
    readings_until(None)
    if odometry:
        tick(odometry[-1][0])
    frames = ColumnLog(FRAME_COLUMNS)
    for row in stats.log.rows():  # no ground truth: empty cells, not NaN
        frames.append([None if isinstance(v, float) and math.isnan(v) else v for v in row])
    # Errors over the frames the ground truth covers (a bag's truth may have gaps).
    err = [v for v in frames.values("position_err_m") if v is not None]
    head = [v for v in frames.values("heading_err_rad") if v is not None]
    info = contents.camera_info
    camera_note = (
        f"the bag's CameraInfo on {topics.camera_info} ({info.distortion_model}, "
        f"f = {info.k[0]:g} px, centre ({info.k[2]:g}, {info.k[5]:g}) px, "
        f"{info.width}x{info.height}) replaced the scenario's camera"
        if info is not None
        else f"no CameraInfo on {topics.camera_info}: the scenario's camera"
    )
    wall = time.perf_counter() - wall_start
    summary: dict[str, Any] = {
        "bag": src,
        "scenario": scenario.name,
        "seed": seed,
        "camera": camera_note,
        "camera_from_bag": info is not None,
        "image_topic": contents.image_topic[0],
        "image_type": contents.image_topic[1],
        "odometry_topic": topics.odometry,
        "frames": stats.frames,
        "frame_rate_hz": None if frame_ns is None else _NS / frame_ns,
        "odometry_readings": len(odometry),
        "odometry_rate_hz": None if odo_ns is None else _NS / odo_ns,
        "frames_without_fix": stats.frames_without_fix,
        "first_fix_s": stats.first_fix_s,
        "tracker_reinits": stats.reinits,
        "relocalisations": relocalisations,
        "localisation_lost_ticks": lost_ticks,
        "ground_truth": bool(truth),
        "frames_with_ground_truth": len(err),
        "localisation_rms_m": math.sqrt(sum(e * e for e in err) / len(err)) if err else None,
        "localisation_max_m": max(err) if err else None,
        "localisation_heading_rms_deg": (
            math.degrees(math.sqrt(sum(h * h for h in head) / len(head))) if head else None
        ),
        "wall_time_s": wall,
    }
    return ReplayResult(summary, frames, estimates, replayed)


class ReplayRecording:
    """``--rerun save``: the replay as a Rerun recording (``replay.rrd``), frame by frame.

    Each frame becomes a :class:`agvsim.loop.Tick` for :class:`agvsim.viz.rerun.RerunRecorder`
    (the one module that imports Rerun): the image, what perception saw, its particles and
    covariance, the estimate; the AGV's pose is the bag's ground truth, or, without one, the
    estimate itself (then the errors shown are the estimate's against the path).

    Args:
        path: the ``.rrd`` file.
        scenario: the scenario as replayed.
        beacons: the map's beacons.
        truth: the bag's ground truth by stamp.
    """

    def __init__(self, path: Path, scenario: Scenario, beacons: list, truth: _Truth) -> None:
        self.path, self.scenario, self.beacons, self.truth = path, scenario, beacons, truth
        self.recorder: Any = None
        self._path = planned_path(scenario)

    def __call__(self, t: float, out: Any, image: np.ndarray, onboard: OnboardComputer) -> None:
        """Logs one frame (its exposure ``t``, perception's output, the image)."""
        from agvsim.loop import RunInfo, Tick
        from agvsim.plant.sim import AgvState
        from agvsim.records import SensedFrame
        from agvsim.viz.rerun import RerunRecorder

        if self.recorder is None:
            info = RunInfo(
                self.scenario, self.scenario, self.beacons, "rendered", onboard.ceiling_plane()
            )
            self.recorder = RerunRecorder(self.scenario, info, mode="save", path=self.path)
        est = None if out.estimate is None else out.estimate.pose
        pose = self.truth.at(round(t * _NS)) or (None if est is None else tuple(est.tolist()))
        if pose is None:
            return
        left, right = onboard.last_odometry
        state = AgvState(t, *pose, 0.5 * (left + right), 0.0, left, right)
        self.recorder(
            Tick(
                state=state,
                errors=self._path.errors(*pose),
                command=(left, right),
                estimate=est,
                n_beacons=len(out.beacons),
                odometry=(left, right),
                ranges=np.full(len(names.RANGE_SENSORS), np.inf),
                status="external",
                frame=SensedFrame(out, [None] * len(self.beacons), image),
                covariance=onboard.covariance(),
                particles=onboard.particles(),
            )
        )

    def close(self) -> None:
        """Finishes the recording."""
        if self.recorder is not None:
            self.recorder.close()


def write_replay_files(result: ReplayResult, tmp: Path) -> None:
    """Writes a replay's files into the (temporary) directory ``tmp``; ``summary.json`` last."""
    result.frames.to_csv(tmp / "frames.csv")
    result.estimates.to_csv(tmp / "estimates.csv")
    (tmp / "scenario.resolved.yaml").write_text(dump_scenario(result.scenario), encoding="utf-8")
    plot_replay(result, tmp / "trajectory.png")
    (tmp / "summary.json").write_text(json.dumps(result.summary, indent=2) + "\n", encoding="utf-8")


def plot_replay(result: ReplayResult, path: Path) -> None:
    """``trajectory.png``: the map, the estimate (and the truth) over the errors along the way."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sc = result.scenario
    est, fr = result.estimates, result.frames
    fig, (ax, err_ax) = plt.subplots(2, 1, figsize=(12, 6.5), gridspec_kw={"height_ratios": [3, 2]})
    c = sc.corridor
    ax.add_patch(
        matplotlib.patches.Rectangle(
            (0, -c.width_m / 2), c.length_m, c.width_m, fill=False, lw=1.2, ec="0.4"
        )
    )
    wp = planned_path(sc).waypoints
    ax.plot(wp[:, 0], wp[:, 1], color="tab:blue", lw=1, label="planned path")
    if result.summary["ground_truth"]:
        ax.plot(est.array("x"), est.array("y"), color="tab:red", lw=1.2, label="ground truth")
    ax.plot(est.array("x_est"), est.array("y_est"), color="tab:green", lw=1.2, label="estimate")
    ax.plot(
        fr.array("x_fix"), fr.array("y_fix"), ".", ms=2, color="k", label="vision fixes (frames)"
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_title(f"replay of {Path(result.summary['bag']).name} on {sc.name}")
    if result.summary["ground_truth"]:
        err_ax.plot(est.array("t"), est.array("position_err_m") * 100, color="tab:green")
        err_ax.set_ylabel("estimate's position error (cm)")
    else:
        err_ax.plot(fr.array("t"), fr.array("n_beacons"), color="tab:green")
        err_ax.set_ylabel("beacons measured")
    err_ax.set_xlabel("t (s)")
    err_ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
