"""The ``agvsim`` command line.

Exit codes (docs/architecture.md#exit-codes): 0 success, 2 bad input, 1 anything else, 130
interrupted.
"""

from __future__ import annotations

import argparse
import functools
import signal
import sys
import threading
from collections.abc import Sequence

from agvsim import commands
from agvsim.errors import InputError


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default, unless it has none worth showing or the help names it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        d = action.default
        empty = d is None or d is False or d is argparse.SUPPRESS or (isinstance(d, list) and not d)
        if empty or "default" in text.lower():
            return text
        return super()._get_help_string(action)


def _add_scenario_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY.PATH=VALUE",
        help="override a scenario field (YAML value; repeatable), e.g. --set control.K1=1.5",
    )


def _add_bag_options(p: argparse.ArgumentParser, text: str) -> None:
    p.add_argument("--bag", action="store_true", help=text)
    p.add_argument(
        "--bag-images",
        choices=("raw", "png", "jpeg", "none"),
        default="jpeg",
        help="the bag's camera images: sensor_msgs/Image rgb8, CompressedImage png (lossless) "
        "or jpeg (quality 90; the default: cheap enough to keep a rendered run near its speed), "
        "or none",
    )


def _add_backend_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="output directory (re-running resumes)")
    p.add_argument("--seeds", type=int, default=1, help="runs per point: seed, seed+1, ...")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="runs in parallel (default: one per core this process may use)",
    )
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="a local process pool, or Ray (extra 'distributed')",
    )
    p.add_argument("--address", help="an existing Ray cluster (default: start a local one)")
    p.add_argument(
        "--sensor",
        choices=("analytic", "rendered", "none"),
        default="analytic",
        help="perception input of every run (default: analytic, for speed)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``agvsim`` command."""
    from agvsim import __version__

    parser = argparse.ArgumentParser(
        prog="agvsim", description="Closed-loop simulator of a fish-eye vision-guided tracked AGV."
    )
    parser.add_argument("--version", action="version", version=f"agvsim {__version__}")
    # Every subcommand's help shows the defaults.
    sub = parser.add_subparsers(
        dest="command",
        required=True,
        metavar="COMMAND",
        parser_class=functools.partial(argparse.ArgumentParser, formatter_class=_HelpFormatter),
    )

    run = sub.add_parser("run", help="run a scenario headless and write its output directory")
    run.add_argument("scenario", help="scenario YAML file")
    run.add_argument(
        "--out",
        help="output directory (default: runs/<scenario name>, replacing an earlier run there)",
    )
    run.add_argument("--seed", type=int, help="override the scenario's seed")
    run.add_argument(
        "--sensor",
        choices=("rendered", "analytic", "none"),
        default="rendered",
        help="perception input: the rendered fish-eye camera (default), the analytic "
        "ground-truth projection, or none (physics only)",
    )
    run.add_argument(
        "--rerun",
        choices=("off", "save", "spawn"),
        default="off",
        help="record the run for the Rerun viewer: save run.rrd in the output directory, or "
        "spawn a viewer (needs a display; if the viewer cannot start, the run still writes its "
        "files and exits 1)",
    )
    run.add_argument(
        "--rerun-connect",
        metavar="URL",
        help="stream to a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy "
        "(if none listens there, the run still writes its files and exits 1)",
    )
    run.add_argument("--video", action="store_true", help="write fisheye.mp4 (rendered sensor)")
    _add_bag_options(run, "write bag/: the run as a ROS 2 bag (MCAP; extra 'ros'; docs/ros2.md)")
    _add_scenario_options(run)
    run.set_defaults(func=commands.cmd_run)

    render = sub.add_parser("render", help="render one fish-eye frame with its ground truth")
    render.add_argument("scenario", help="scenario YAML file")
    render.add_argument("--out", required=True, help="output directory")
    render.add_argument(
        "--time",
        type=float,
        default=0.0,
        help="simulated time of the frame (s): the scenario runs closed loop, in any mode, to "
        "the first control tick at or after it",
    )
    render.add_argument(
        "--sensor",
        choices=("rendered", "analytic"),
        default="rendered",
        help="what the AGV navigates by on its way to --time (as agvsim run --sensor; manual "
        "mode needs none)",
    )
    render.add_argument("--seed", type=int, help="override the scenario's seed")
    _add_scenario_options(render)
    render.set_defaults(func=commands.cmd_render)

    cal = sub.add_parser(
        "calibrate", help="render a 30-dot target from several poses and fit u0, v0 and f"
    )
    cal.add_argument("scenario", nargs="?", help="scenario whose camera is the true lens")
    cal.add_argument("--out", help="write calibration.json and the target views here")
    _add_scenario_options(cal)
    cal.set_defaults(func=commands.cmd_calibrate)

    ana = sub.add_parser(
        "analyze", help="margins, closed-loop poles and a K1 x K2 stability map (python-control)"
    )
    ana.add_argument("scenario", help="scenario YAML file")
    ana.add_argument("--out", help="directory for k1_k2_map.png (default: runs/<name>_analysis)")
    ana.add_argument(
        "--uncompensated",
        action="store_true",
        help="model the perception latency as a pure delay (the loop compensates it by odometry)",
    )
    _add_scenario_options(ana)
    ana.set_defaults(func=commands.cmd_analyze)

    ident = sub.add_parser(
        "identify",
        help="drive spot turns and arcs in manual mode and fit the tracks' ICR kinematics "
        "(effective gauge for the odometry)",
    )
    ident.add_argument("scenario", help="scenario YAML file (its AGV, floor and timing)")
    ident.add_argument(
        "--out", help="directory for identify.json/.csv/.png (default: runs/<name>_identify)"
    )
    ident.add_argument(
        "--friction",
        metavar="MU1,MU2,...",
        help="identify on each of these floor frictions (agv.track_friction) instead of the "
        "scenario's: one table and plot series per floor",
    )
    ident.add_argument(
        "--profile",
        choices=("reference", "fast"),
        help="physics profile (default: the scenario's; auto is fast)",
    )
    ident.add_argument(
        "--seconds", type=float, default=8.0, help="measured per manoeuvre, after 2 s to settle"
    )
    _add_scenario_options(ident)
    ident.set_defaults(func=commands.cmd_identify)

    sweep = sub.add_parser("sweep", help="run a grid over scenario fields (results.csv)")
    sweep.add_argument("scenario", help="scenario YAML file")
    sweep.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY.PATH=V1,V2,...",
        help="a field and its values, or start:stop:count (repeatable: the grid is the product)",
    )
    _add_backend_options(sweep)
    sweep.add_argument(
        "--rerun",
        choices=("off", "save"),
        default="off",
        help="save one Rerun recording per run (own recording id)",
    )
    _add_bag_options(sweep, "write one ROS 2 bag per run under bags/ (extra 'ros'; docs/ros2.md)")
    _add_scenario_options(sweep)
    sweep.set_defaults(func=commands.cmd_sweep)

    tune = sub.add_parser("tune", help="Optuna search over gains (extra 'tune')")
    tune.add_argument("scenario", help="scenario YAML file")
    tune.add_argument(
        "--trials",
        type=int,
        required=True,
        help="trials in the study in all, whichever process ran them (a grid study also ends "
        "when its grid is exhausted)",
    )
    tune.add_argument(
        "--param",
        action="append",
        metavar="KEY.PATH=LOW:HIGH",
        help="a field to tune and its range (repeatable; default control.K1=0:20, control.K2=0:40)",
    )
    tune.add_argument(
        "--sampler",
        choices=("tpe", "grid"),
        default="tpe",
        help="Optuna's sampler: tpe (Bayesian search over the --param ranges) or grid "
        "(--grid-points values per parameter; the study ends when the grid is exhausted)",
    )
    tune.add_argument("--grid-points", type=int, default=5, help="per parameter, grid sampler")
    tune.add_argument(
        "--storage",
        metavar="URL",
        help="an RDB server shared by several machines (postgresql:// needs the extra 'postgres')",
    )
    tune.add_argument(
        "--metric",
        default=None,
        help="summary.json metric to minimise (default tracking_cost_m: the cross-track RMS "
        "after 5 s plus 0.1 mm per second of settling to within 1 cm; an unknown name is "
        "refused with the list)",
    )
    _add_backend_options(tune)
    _add_scenario_options(tune)
    tune.set_defaults(func=commands.cmd_tune)

    val = sub.add_parser("validate", help="check scenario files (exit 2 if any is bad)")
    val.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario YAML files")
    _add_scenario_options(val)
    val.set_defaults(func=commands.cmd_validate)

    bud = sub.add_parser("budget", help="error budget of the reality gap's sources")
    bud.add_argument("scenario", help="scenario YAML file")
    bud.add_argument("--out", help="output directory (default: runs/<scenario name>_budget)")
    bud.add_argument("--seeds", type=int, default=3, help="runs per configuration: seed, seed+1...")
    bud.add_argument("--workers", type=int, default=2, help="runs in parallel")
    bud.add_argument(
        "--sensor",
        choices=("analytic", "rendered"),
        default="analytic",
        help="perception input of every run",
    )
    _add_scenario_options(bud)
    bud.set_defaults(func=commands.cmd_budget)

    bench = sub.add_parser(
        "benchmark-laws",
        help="tune every built-in steering law alike, compare them on every world "
        "(docs/controllers.md)",
    )
    bench.add_argument("--out", default="runs/benchmark_laws", help="studies and rows.json")
    bench.add_argument("--page", help="the Markdown page to write (its '## Reading' is kept)")
    bench.add_argument("--trials", type=int, default=24, help="Optuna trials per law")
    bench.add_argument("--seeds", type=int, default=5, help="seeds per law and world")
    bench.add_argument("--workers", type=int, default=2, help="runs in parallel")
    bench.set_defaults(func=commands.cmd_benchmark_laws)

    rep = sub.add_parser(
        "replay",
        help="run the on-board computer open loop on a ROS 2 bag's images and odometry "
        "(extra 'ros'; docs/ros2.md)",
    )
    rep.add_argument("bag", help="a rosbag2 directory or an .mcap file")
    rep.add_argument(
        "--scenario", required=True, help="scenario YAML file: the landmark map and the camera"
    )
    rep.add_argument("--out", required=True, help="output directory")
    rep.add_argument(
        "--image-topic",
        default="/camera/image_raw",
        help="sensor_msgs/Image (rgb8, bgr8) or CompressedImage (png, jpeg); <topic>/compressed "
        "when only that is there",
    )
    rep.add_argument(
        "--camera-info-topic",
        default="/camera/camera_info",
        help="sensor_msgs/CameraInfo; when the bag has it, it replaces the scenario's camera",
    )
    rep.add_argument(
        "--odom-topic",
        default="/joint_states",
        help="the track odometry: sensor_msgs/JointState (track speeds, m/s) or nav_msgs/Odometry",
    )
    rep.add_argument(
        "--joints",
        default="left_track,right_track",
        metavar="LEFT,RIGHT",
        help="the track joints' names in the JointState",
    )
    rep.add_argument(
        "--truth-topic",
        default="/ground_truth/odom",
        help="nav_msgs/Odometry of the ground truth, if the bag has one (errors against it)",
    )
    rep.add_argument(
        "--seed",
        type=int,
        help="perception's seed (default: the bag's agvsim seed, else the scenario's)",
    )
    rep.add_argument(
        "--rerun",
        choices=("off", "save"),
        default="off",
        help="save replay.rrd: the frames, what perception saw and the estimate, for Rerun",
    )
    _add_scenario_options(rep)
    rep.set_defaults(func=commands.cmd_replay)

    schema = sub.add_parser("schema", help="print the JSON Schema of scenario files")
    schema.add_argument("--out", help="write to this file instead of standard output")
    schema.set_defaults(func=commands.cmd_schema)
    return parser


def _terminate(signum: int, frame: object) -> None:
    """SIGTERM as SIGINT: the command stops the same way, cleaning up what it had started."""
    raise KeyboardInterrupt


def _interrupted(error: BaseException | None) -> bool:
    """Whether ``error`` is an interrupt, or an error a library raised because one reached it.

    A SIGINT or SIGTERM runs its handler in whatever Python code is running: inside numba's
    boxing of a kernel's result (``_numba_unpickle``), the KeyboardInterrupt comes back as a
    SystemError chained to it. Either way the command was interrupted.
    """
    seen: set[int] = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, KeyboardInterrupt):
            return True
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return False


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``agvsim`` and ``python -m agvsim``."""
    args = build_parser().parse_args(argv)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
        # A shell without job control starts a background command (``agvsim sweep … &`` in a
        # script) with SIGINT ignored, and Python then leaves it ignored: ``kill -INT`` did
        # nothing. Ctrl-C and SIGINT stop every command the same way, however it was started.
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return int(args.func(args))
    except InputError as e:
        print(f"agvsim: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print(f"agvsim: {e}" if e.args else "agvsim: interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        if not _interrupted(e):
            raise
        print("agvsim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
