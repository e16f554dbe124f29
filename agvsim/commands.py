"""What each ``agvsim`` command does (:mod:`agvsim.cli` parses the command line and calls these).

Each takes the parsed arguments and returns the exit code; bad input raises
:class:`~agvsim.errors.InputError` (exit code 2). The heavy imports happen inside each command,
so that ``agvsim --help`` and ``agvsim validate`` start at once.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agvsim.errors import InputError, one_line


def _default_out(scenario: str, suffix: str = "") -> Path:
    """``runs/<scenario name><suffix>``: the output directory when ``--out`` is not given."""
    return Path("runs") / f"{Path(scenario).stem}{suffix}"


def cmd_run(args: argparse.Namespace) -> int:
    """``agvsim run``: one scenario to its end, its files in ``--out``."""
    from agvsim.outputs import atomic_output_dir, check_output_dir, replaced_note
    from agvsim.scenario import Override, load_scenario
    from agvsim.tools.runner import RUN_MARKER_FILES, law_failed, run_scenario, write_run_files

    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(Override(f"seed={args.seed}", f"--seed {args.seed}"))
    if args.video or args.rerun != "off" or args.rerun_connect:
        overrides.append("camera.render=full")  # they show the whole 185° image
    scenario = load_scenario(args.scenario, overrides)
    out = Path(args.out) if args.out else _default_out(args.scenario)
    sensor = None if args.sensor == "none" else args.sensor
    if args.video and sensor != "rendered":
        raise InputError("--video", "--sensor", "a video needs the rendered camera")
    if args.rerun_connect:
        from agvsim.viz.rerun import viewer_address

        viewer_address(args.rerun_connect)
    if args.bag:
        from agvsim.viz.rosbag import ros_available

        ros_available()  # a missing extra is said before the run, not after it
    replaced = check_output_dir(out, RUN_MARKER_FILES, "run")
    no_viewer = _viewer_unavailable(args, out)
    recorders = []
    with atomic_output_dir(out, RUN_MARKER_FILES, "run") as tmp:
        observers = []
        if (args.rerun != "off" or args.rerun_connect) and not no_viewer:
            from agvsim.viz.rerun import RerunRecorder

            mode = "connect" if args.rerun_connect else args.rerun

            def recorder(info):
                rec = RerunRecorder(
                    scenario, info, mode=mode, path=tmp / "run.rrd", url=args.rerun_connect
                )
                recorders.append(rec)
                return rec

            observers.append(recorder)
        if args.video:
            from agvsim.viz.video import FisheyeVideo

            observers.append(lambda info: FisheyeVideo(tmp / "fisheye.mp4", info))
        if args.bag:
            from agvsim.viz.rosbag import BagWriter

            observers.append(lambda info: BagWriter(tmp / "bag", info, args.bag_images))
        result = run_scenario(
            scenario,
            sensor=sensor,
            source=args.scenario,
            progress=sys.stderr.isatty(),
            observers=observers,
        )
        write_run_files(result, scenario, tmp)
    s = result.summary
    status = "completed" if s["completed"] else f"terminated: {s['terminated_reason']}"
    after = s["cross_track_rms_after_5s_m"]
    print(
        f"{out}{replaced_note(replaced)}: {status}; {s['sim_time_s']:.2f} s simulated, "
        f"{s['distance_m']:.2f} m, cross-track RMS {s['cross_track_rms_m']:.4f} m "
        f"(whole run; after 5 s {'-' if after is None else f'{after:.4f} m'}), "
        f"real-time factor {s['real_time_factor']:.1f}"
    )
    if law_failed(s):
        return 1  # the files hold the run up to the tick the law failed: it is incomplete
    if no_viewer:
        return 1  # said before the run: the viewer asked for was not there
    lost = [r.unreachable for r in recorders if r.unreachable]
    if lost:
        # The run and its files are complete; what was asked of the viewer was not done.
        print(
            f"agvsim: {one_line(lost[0])}; the run's files are in {out}, without a Rerun "
            "recording (--rerun save writes one to view later)",
            file=sys.stderr,
        )
        return 1
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """``agvsim replay``: the on-board computer on a ROS 2 bag, its files in ``--out``."""
    from agvsim.outputs import atomic_output_dir, check_output_dir, replaced_note
    from agvsim.scenario import load_scenario
    from agvsim.viz.bag_reader import BagTopics
    from agvsim.viz.rosbag import ros_available

    ros_available()
    scenario = load_scenario(args.scenario, args.overrides)
    if not Path(args.bag).exists():
        raise InputError(args.bag, "", "no such bag (a rosbag2 directory or an .mcap file)")
    joints = [j.strip() for j in args.joints.split(",")]
    if len(joints) != 2 or not all(joints):
        raise InputError(args.joints, "--joints", "expected two names: LEFT,RIGHT")
    from agvsim.tools.replay import REPLAY_MARKER_FILES, replay_bag, write_replay_files

    out = Path(args.out)
    replaced = check_output_dir(out, REPLAY_MARKER_FILES, "replay")
    topics = BagTopics(
        image=args.image_topic,
        camera_info=args.camera_info_topic,
        odometry=args.odom_topic,
        truth=args.truth_topic,
        joints=(joints[0], joints[1]),
    )
    with atomic_output_dir(out, REPLAY_MARKER_FILES, "replay") as tmp:
        result = replay_bag(
            Path(args.bag),
            scenario,
            topics=topics,
            seed=args.seed,
            progress=sys.stderr.isatty(),
            rerun=tmp / "replay.rrd" if args.rerun == "save" else None,
        )
        write_replay_files(result, tmp)
    s = result.summary
    errors = ""
    if s["localisation_rms_m"] is not None:
        errors = (
            f", localisation RMS {s['localisation_rms_m'] * 1000:.1f} mm against the ground truth"
        )
    print(
        f"{out}{replaced_note(replaced)}: {s['frames']} frames at {s['frame_rate_hz']:.2f} Hz, "
        f"{s['frames'] - s['frames_without_fix']} with a fix{errors}; {s['camera']}"
    )
    return 0


def _viewer_unavailable(args: argparse.Namespace, out: Path) -> bool:
    """``--rerun spawn`` where no viewer can open: said at once, before the run goes ahead."""
    if args.rerun != "spawn":
        return False
    from agvsim.viz.rerun import spawn_unavailable

    reason = spawn_unavailable()
    if reason is None:
        return False
    print(
        f"agvsim: {reason}; the run goes ahead without a viewer, writes its files in {out} "
        "and exits 1 (--rerun save writes a recording to view later)",
        file=sys.stderr,
        flush=True,
    )
    return True


def cmd_render(args: argparse.Namespace) -> int:
    """``agvsim render``: a snapshot of the scenario's world and camera."""
    from agvsim.outputs import check_output_dir, replaced_note
    from agvsim.scenario import Override, load_scenario
    from agvsim.tools.snapshot import SNAPSHOT_MARKER_FILES, render_snapshot

    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(Override(f"seed={args.seed}", f"--seed {args.seed}"))
    scenario = load_scenario(args.scenario, overrides)
    replaced = check_output_dir(args.out, SNAPSHOT_MARKER_FILES, "render")
    info = render_snapshot(
        scenario, args.out, time_s=args.time, sensor=_sensor(args.sensor), source=args.scenario
    )
    seen = sum(lm["uv"] is not None for lm in info["landmarks"])
    total = len(info["landmarks"])
    print(
        f"{args.out}{replaced_note(replaced)}: frame at t = {info['t_s']:.2f} s, "
        f"{seen} of {total} beacons in view"
    )
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """``agvsim calibrate``: u0, v0 and f fitted from rendered views of a 30-dot target."""
    from agvsim.outputs import check_output_dir, replaced_note
    from agvsim.scenario import apply_overrides, load_scenario, scenario_from_mapping
    from agvsim.tools.calibration_rig import CALIBRATION_MARKER_FILES, calibrate

    if args.scenario:
        scenario = load_scenario(args.scenario, args.overrides)
    else:
        scenario = scenario_from_mapping(apply_overrides({}, args.overrides, "--set"), "--set")
    source = args.scenario or "defaults"
    if scenario.camera.lens_model != "equidistant":
        raise InputError(source, "camera.lens_model", "calibration fits the equidistant model")
    replaced = args.out and check_output_dir(args.out, CALIBRATION_MARKER_FILES, "calibrate")
    report = calibrate(scenario)
    r, t, e = report.result, report.true_lens, report.errors()
    print(f"views used: {report.views_used} of {report.views_total}, {r.n_points} points")
    print(f"{'':12}{'fitted':>12}{'true':>12}{'error':>12}")
    print(f"{'u0 (px)':12}{r.u0:12.3f}{t.cx:12.3f}{e['u0_px']:+12.3f}")
    print(f"{'v0 (px)':12}{r.v0:12.3f}{t.cy:12.3f}{e['v0_px']:+12.3f}")
    print(f"{'f (px/rad)':12}{r.focal_px:12.3f}{t.focal_px:12.3f}{e['focal_rel'] * 100:+11.3f}%")
    print(f"reprojection RMS: {r.rms_px:.3f} px")
    if args.out:
        import json

        import cv2

        from agvsim.outputs import atomic_output_dir

        with atomic_output_dir(args.out, CALIBRATION_MARKER_FILES, "calibrate") as tmp:
            for i, image in enumerate(report.images):
                cv2.imwrite(str(tmp / f"view_{i:02d}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
            result = {
                "fitted": {"u0_px": r.u0, "v0_px": r.v0, "focal_px": r.focal_px},
                "true": t.to_dict(),
                "errors": e,
                "reprojection_rms_px": r.rms_px,
                "per_view_rms_px": r.per_view_rms_px,
                "views_used": report.views_used,
                "views_total": report.views_total,
                "points": r.n_points,
            }
            (tmp / "calibration.json").write_text(json.dumps(result, indent=2) + "\n")
        views = len(report.images)
        print(f"calibration.json and {views} views: {args.out}{replaced_note(replaced)}")
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    """``agvsim analyze``: margins, closed-loop poles and a K1 × K2 stability map."""
    from agvsim.outputs import atomic_output_dir, check_output_dir, replaced_note
    from agvsim.scenario import load_scenario
    from agvsim.tools.analyze import (
        ANALYSIS_MARKER_FILES,
        check_linearised,
        lateral_model,
        report_text,
        write_lqr_map,
        write_map,
    )

    scenario = load_scenario(args.scenario, args.overrides)
    check_linearised(scenario, args.scenario)
    out = Path(args.out) if args.out else _default_out(args.scenario, "_analysis")
    replaced = check_output_dir(out, ANALYSIS_MARKER_FILES, "analyze")
    model = lateral_model(scenario, compensated=not args.uncompensated)
    text = report_text(scenario, model)
    print(text)
    lqr = scenario.control.law == "lqr"
    name = "q_map.png" if lqr else "k1_k2_map.png"
    with atomic_output_dir(out, ANALYSIS_MARKER_FILES, "analyze") as tmp:
        (tmp / "report.txt").write_text(text + "\n", encoding="utf-8")
        if lqr:
            write_lqr_map(scenario, model, tmp / name)
        else:
            write_map(scenario, model, tmp / name, progress=sys.stderr.isatty())
    what = "LQR q_cross x q_heading map" if lqr else "K1 x K2 map"
    print(f"{what}: {out / name}{replaced_note(replaced)}")
    return 0


def cmd_identify(args: argparse.Namespace) -> int:
    """``agvsim identify``: the tracks' ICR kinematics fitted from spot turns and arcs."""
    from agvsim.outputs import atomic_output_dir, check_output_dir, replaced_note
    from agvsim.plant.identify import (
        IDENTIFY_MARKER_FILES,
        IdentificationError,
        identify,
        table_text,
        write_outputs,
    )
    from agvsim.scenario import load_scenario

    overrides = list(args.overrides)
    if args.profile:
        overrides.append(f"timing.profile={args.profile}")
    scenario = load_scenario(args.scenario, overrides)
    frictions: list[float | None] = [None]
    if args.friction:
        try:
            frictions = [float(v) for v in args.friction.split(",")]
        except ValueError:
            raise InputError(args.friction, "--friction", "expected numbers: 1.0,0.6,...") from None
        if any(not 0.05 < f <= 3.0 for f in frictions):
            raise InputError(args.friction, "--friction", "each must lie in (0.05, 3]")
    if not 1.0 <= args.seconds <= 120.0:
        raise InputError(str(args.seconds), "--seconds", "must lie in [1, 120]")
    out = Path(args.out) if args.out else _default_out(args.scenario, "_identify")
    replaced = check_output_dir(out, IDENTIFY_MARKER_FILES, "identify")
    try:
        ids = [identify(scenario, seconds=args.seconds, friction=f) for f in frictions]
    except IdentificationError as e:
        raise InputError(args.scenario, "agv", f"cannot identify the tracks: {e}") from None
    print(table_text(ids), end="")
    with atomic_output_dir(out, IDENTIFY_MARKER_FILES, "identify") as tmp:
        write_outputs(ids, tmp)
    print(f"identify.json, identify.csv, identify.png: {out}{replaced_note(replaced)}")
    return 0


def _sensor(name: str) -> str | None:
    return None if name == "none" else name


def cmd_sweep(args: argparse.Namespace) -> int:
    """``agvsim sweep``: the scenario over a grid of parameters."""
    from agvsim.outputs import check_output_dir
    from agvsim.tools.sweep import RESULTS, SPEC, parse_grids, run_sweep

    parse_grids(args.grid)  # bad or repeated grids are refused before anything else
    if args.bag:
        from agvsim.viz.rosbag import ros_available

        ros_available()
    out = Path(args.out)
    check_output_dir(out, (SPEC, RESULTS), "sweep")  # its own earlier output is resumed
    rows = run_sweep(
        args.scenario,
        args.grid,
        out,
        overrides=args.overrides,
        seeds=args.seeds,
        workers=_workers(args),
        sensor=_sensor(args.sensor),
        backend_name=args.backend,
        address=args.address,
        rerun=args.rerun == "save",
        bag=args.bag_images if args.bag else None,
    )
    failed = sum(r.get("status") != "ok" for r in rows)
    print(f"{out / RESULTS}: {len(rows)} runs, {failed} failed")
    return 0


def _workers(args: argparse.Namespace) -> int:
    """``--workers``, or one per core."""
    from agvsim.tools.sweep import default_workers

    return default_workers() if args.workers is None else args.workers


def cmd_tune(args: argparse.Namespace) -> int:
    """``agvsim tune``: K1 and K2 searched with Optuna."""
    from agvsim.outputs import check_output_dir
    from agvsim.tools.tune import best_gains_text, run_tune

    # Its own earlier output (the study journal, best.json) is resumed.
    check_output_dir(args.out, ("study.journal", "best.json"), "tune")
    result = run_tune(
        args.scenario,
        Path(args.out),
        trials=args.trials,
        params=args.param,
        overrides=args.overrides,
        sampler=args.sampler,
        grid_points=args.grid_points,
        seeds=args.seeds,
        workers=_workers(args),
        sensor=_sensor(args.sensor),
        backend_name=args.backend,
        address=args.address,
        storage=args.storage,
        metric=args.metric,
    )
    print(best_gains_text(result))
    return 0


def cmd_benchmark_laws(args: argparse.Namespace) -> int:
    """``agvsim benchmark-laws``: the built-in steering laws tuned alike and compared."""
    from agvsim.tools.law_benchmark import run_benchmark

    for name in ("trials", "seeds", "workers"):
        if getattr(args, name) < 1:
            raise InputError(f"--{name}", f"--{name}", "must be at least 1")
    command = " ".join(
        ["agvsim benchmark-laws", f"--trials {args.trials}", f"--seeds {args.seeds}"]
        + [f"--workers {args.workers}", f"--out {args.out}"]
        + ([f"--page {args.page}"] if args.page else [])
    )
    rows = run_benchmark(
        Path(args.out),
        trials=args.trials,
        seeds=args.seeds,
        workers=args.workers,
        page=Path(args.page) if args.page else None,
        command=command,
    )
    done = sum(r["completed"] for r in rows)
    print(f"{args.out}/rows.json: {len(rows)} runs, {done} completed")
    return 0


def cmd_budget(args: argparse.Namespace) -> int:
    """``agvsim budget``: the error budget of the reality gap's sources."""
    from agvsim.outputs import atomic_output_dir
    from agvsim.scenario import load_scenario
    from agvsim.tools import budget

    scenario = load_scenario(args.scenario, args.overrides)
    out = Path(args.out) if args.out else _default_out(args.scenario, "_budget")
    on = budget.sources_on(scenario)
    usable = [s for s in on if args.sensor == "rendered" or s not in budget.RENDERED_ONLY]
    if not usable:
        given = ", ".join(f"--set {o}" for o in args.overrides)
        source = f"{args.scenario} (with {given})" if args.overrides else args.scenario
        why = (
            f"turns on only {', '.join(on)}, which needs --sensor rendered"
            if on
            else "turns on no source of the reality gap (camera mount or reality.*)"
        )
        raise InputError(
            source, "reality", f"{why}: the budget would compare the ideal world with itself"
        )
    left_out = [s for s in on if s not in usable]
    if left_out:
        fields = ", ".join(
            f"{s} ({budget.SOURCES[s][0]}.{budget.SOURCES[s][1][0]})" for s in left_out
        )
        print(f"agvsim budget: left out, as it needs --sensor rendered: {fields}")
    rows, labels = budget.run_budget(scenario, args.seeds, args.sensor, args.workers)
    with atomic_output_dir(out, budget.BUDGET_MARKER_FILES, "budget") as tmp:
        budget.write_csv(tmp / "budget.csv", rows)
        md = budget.markdown(rows, labels, Path(args.scenario).name, args.sensor, args.seeds)
        (tmp / "budget.md").write_text(md, encoding="utf-8")
        budget.tornado(tmp / "tornado.png", rows, labels, scenario.name)
    for label in labels:
        print(budget.summary_line(rows, label))
    print(f"{out}: {len(rows)} runs")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    """``agvsim validate``: checks scenario files without running them."""
    from agvsim.scenario import load_scenario

    failed = 0
    for name in args.scenarios:
        try:
            load_scenario(name, args.overrides)
        except InputError as e:
            print(f"agvsim: {e}", file=sys.stderr)
            failed += 1
        else:
            print(f"{name}: ok")
    return 2 if failed else 0


def cmd_schema(args: argparse.Namespace) -> int:
    """``agvsim schema``: the JSON Schema of scenario files."""
    from agvsim.scenario import Scenario

    text = json.dumps(Scenario.model_json_schema(), indent=2) + "\n"
    if args.out:
        from agvsim.outputs import write_text_file

        write_text_file(args.out, text)
    else:
        sys.stdout.write(text)
    return 0
