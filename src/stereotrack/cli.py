"""`stereotrack` command line: synth, run, demo, record, ros2, eval seg|depth|aruco, bench.

Config flags are generated from the dataclass fields (``stereotrack.cli_flags``): type, choices, help
and default come from the config, which stays the one source of defaults. Hand-written here: the
prompt syntax (``--box [ID:]x0,y0,x1,y1``, ``--point [ID:]x,y[,label]``), ``--set a.b=c`` for any
nested field, ``--source-option K=V`` and ``--config run.json``. ``run`` lives in cli_run.py, eval and bench
in cli_eval.py; this module has the small commands, the parser and main's error policy.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from stereotrack.cli_flags import add_flags, finite_float, positive_int, resolution
from stereotrack.cli_run import RUN_FLAGS, ZED_SECTION_HELP, _add_run_parser, build_sinks, parse_prompts
from stereotrack.pipeline_config import PipelineConfig

__all__ = ["build_parser", "build_sinks", "main", "parse_prompts"]

EPILOG_SYNTH = """examples:
  stereotrack synth --list
  stereotrack synth fruit-1 --out data/fruit-1
  stereotrack synth bottle --out data/bottle-1080 --frames 40 --resolution 1920x1080 --seed 3
  stereotrack synth apple --out data/apple-clean --clean
"""


# ---- synth ---------------------------------------------------------------------------------------
def cmd_synth(args: argparse.Namespace) -> int:
    from stereotrack.sources.synthetic import SynthConfig, list_scenarios, render_recording

    if args.list:
        for name, desc in list_scenarios():
            print(f"{name:16s} {desc}")
        return 0
    if not args.scenario or not args.out:
        print("stereotrack synth: give a SCENARIO and --out DIR (or --list)", file=sys.stderr)
        return 2
    options: dict[str, Any] = {"scenario": args.scenario, "frames": args.frames, "seed": args.seed}
    if args.resolution:
        options["resolution"] = args.resolution
    if args.noise is not None:
        options["noise_sigma"] = args.noise
    if args.clean:
        options["clean"] = True
    path = render_recording(
        SynthConfig(**options), args.out, progress=not args.quiet, overwrite=args.overwrite
    )
    print(f"wrote {args.frames} frames of '{args.scenario}' to {path}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from stereotrack.demo import run_demo

    return run_demo(
        scenarios=args.scenarios,
        out=Path(args.out),
        frames=args.frames,
        resolution=args.resolution,
        as_json=args.json,
        overwrite=True,
    )


def cmd_record(args: argparse.Namespace) -> int:
    from stereotrack.sources.base import open_source
    from stereotrack.sources.record import record

    opts: dict[str, Any] = {"calib": args.calib} if args.calib else {}
    if args.zed_section:
        opts["zed_section"] = args.zed_section
    if args.on_bad_frame != "stop":
        opts["on_bad_frame"] = args.on_bad_frame
    source = open_source(args.source, **opts)
    try:
        n = record(source, args.out, frames=args.frames, seconds=args.seconds, strict=True)
    finally:
        source.close()
    skipped = int(getattr(source, "skipped", 0) or 0)
    print(f"recorded {n} frames to {args.out}" + (f" ({skipped} bad frames skipped)" if skipped else ""))
    return 0


def _one_line_warnings(prefix: str) -> None:
    """Warnings as one line each ("stereotrack run: warning: ..."), not file:line plus source code."""
    import warnings

    def show(message: Warning | str, category: type[Warning], *_: object, **__: object) -> None:
        print(f"{prefix}: warning: {message}", file=sys.stderr)

    warnings.showwarning = show


MAX_FRAMES_ENV = "STEREOTRACK_MAX_FRAMES"
"""Caps every --frames (synth, run, demo, record, bench; a sweep's runs) for smoke tests, e.g. the README
example test."""


def _cap_frames(args: argparse.Namespace) -> None:
    import os

    text = os.environ.get(MAX_FRAMES_ENV, "").strip()
    if not text or args.command not in ("synth", "run", "demo", "record", "bench", "sweep"):
        return
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"${MAX_FRAMES_ENV}={text!r}: expected a positive integer")
    cap = int(text)
    if args.command == "sweep":  # a run key fixed in every run (as --set frames=N)
        args.set = [*[(k, v) for k, v in args.set if k != "frames"], ("frames", cap)]
        return
    if args.command == "bench":  # generated flags (cfg:FIELD); no warm-up: a capped recording is short
        setattr(args, "cfg:frames", min(getattr(args, "cfg:frames", cap), cap))
        setattr(args, "cfg:warmup", 0)
        return
    if hasattr(args, "frames"):
        args.frames = cap if args.frames is None else min(args.frames, cap)


def cmd_ros2(args: argparse.Namespace) -> int:
    """Run as a ROS 2 node; the pipeline config comes from --config / flags / --set as for `run`."""
    import dataclasses

    from stereotrack.cli_run import configured

    config = dataclasses.replace(configured(args), prompts=())
    from stereotrack.ros2_node import main as node_main  # ImportError without rclpy: one line, exit 1

    ros_args = list(args.ros_args)
    return node_main(["stereotrack", *ros_args], config)


def _add_ros2_parser(sub: Any, fmt: Any) -> None:
    p = sub.add_parser(
        "ros2",
        help="run as a ROS 2 node (needs rclpy: a sourced ROS 2 Humble/Jazzy; see README)",
        formatter_class=fmt,
        epilog="examples:\n  stereotrack ros2 --ros-args -p depth_topic:=/zed/zed_node/depth/depth_registered\n"
        "  stereotrack ros2 --tracker sam2 --device cuda --ros-args -p left_topic:=/camera/camera/infra1/"
        "image_rect_raw -p right_topic:=/camera/camera/infra2/image_rect_raw\n",
    )
    p.add_argument("--config", help="a run.json or PipelineConfig JSON/YAML (the source part is ignored)")
    add_flags(p, PipelineConfig, [f for f in RUN_FLAGS if f.path != "source"])
    p.add_argument(
        "--set", action="append", metavar="SECTION.FIELD=VALUE", help="set any config field (repeatable)"
    )
    p.add_argument(
        "ros_args", nargs=argparse.REMAINDER, help="--ros-args ... (node parameters: README 'ROS 2 node')"
    )
    p.set_defaults(fn=cmd_ros2)


def build_parser() -> argparse.ArgumentParser:
    from stereotrack import cli_eval

    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog="stereotrack",
        description="Object-level stereo vision: prompted masks, tracking, metric depth and 3-D objects.",
        formatter_class=fmt,
    )
    parser.add_argument(
        "--debug", action="store_true", help="show the Python traceback of an error (or STEREOTRACK_DEBUG=1)"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "synth",
        help="render a synthetic stereo scene with ground truth",
        epilog=EPILOG_SYNTH,
        formatter_class=fmt,
    )
    p.add_argument("scenario", nargs="?", help="scenario name (see --list)")
    p.add_argument("--out", help="recording folder to write")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--frames", type=positive_int, default=20, help="number of frames (default 20)")
    p.add_argument("--resolution", type=resolution, help="WxH, default 640x360 (fx scales with width)")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same scene)")
    p.add_argument("--noise", type=finite_float, help="sensor noise sigma in grey levels")
    p.add_argument("--clean", action="store_true", help="no blur, noise, JPEG or exposure difference")
    p.add_argument("--overwrite", action="store_true", help="replace an existing recording in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(fn=cmd_synth)

    _add_run_parser(sub, fmt)

    p = sub.add_parser(
        "demo",
        help="the main job: synthetic scenes through the full pipeline, annotated videos and a results table",
        formatter_class=fmt,
        epilog="examples:\n  stereotrack demo\n  stereotrack demo --scenarios apple occlusion --frames 30 --out runs/demo\n",
    )
    p.add_argument("--scenarios", nargs="*", help="scenarios to run (default: all)")
    p.add_argument("--frames", type=positive_int, default=20, help="frames per scenario")
    p.add_argument("--resolution", type=resolution, default=(640, 360), help="WxH (default 640x360)")
    p.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.set_defaults(fn=cmd_demo)

    p = sub.add_parser(
        "record",
        help="record any source into a recording folder",
        formatter_class=fmt,
        epilog="examples:\n  stereotrack record --source zed: --out data/rec1 --seconds 20\n"
        "  stereotrack record --source video.avi --calib SN12345.conf --out data/rec2 --frames 300\n",
    )
    p.add_argument("--source", required=True, help="any source spec (see README 'Sources'), e.g. zed:, uvc:0")
    p.add_argument("--out", required=True, help="recording folder to write (replayable with run --source)")
    p.add_argument("--frames", type=positive_int, help="stop after N frames (default: until the source ends)")
    p.add_argument("--seconds", type=finite_float, help="stop after this many seconds of recording")
    p.add_argument("--calib", help="calibration file for stereo video / UVC sources")
    p.add_argument("--zed-section", metavar="SECTION", help=ZED_SECTION_HELP)
    p.add_argument(
        "--on-bad-frame",
        default="stop",
        choices=["stop", "skip"],
        help="recorded sources: an unreadable frame stops (exit 1) or is skipped and counted",
    )
    p.set_defaults(fn=cmd_record)

    _add_ros2_parser(sub, fmt)
    cli_eval.add_parsers(sub, fmt)
    from stereotrack.sweep.cli import add_command as add_sweep_command

    add_sweep_command(sub, fmt)
    return parser


BAD_INPUT = (ValueError, TypeError, FileNotFoundError, FileExistsError, NotADirectoryError, ImportError)
"""Errors that mean the input is wrong (exit code 2; a TypeError is an option a backend does not take);
anything else failed during the run (exit code 1)."""
_PLAIN = (ValueError, FileNotFoundError, FileExistsError, NotADirectoryError, ImportError, OSError)
"""Errors whose message is shown as is; others get their type name and the --debug hint."""


def _error_line(err: BaseException) -> str:
    """One line: the message (which names the input and the fix), newlines folded."""
    from stereotrack.pipeline import PipelineError  # its message names the stage and the frame

    text = " ".join(str(err).split()) or type(err).__name__
    if not isinstance(err, (*_PLAIN, PipelineError, argparse.ArgumentTypeError)):
        text = f"{type(err).__name__}: {text} (--debug shows the traceback)"
    return text


def _exit_code(err: BaseException) -> int:
    from stereotrack.pipeline import PipelineError

    if isinstance(err, PipelineError) and err.__cause__ is not None:
        err = err.__cause__  # a stage refusing the input (e.g. --depth camera without depth/)
    return 2 if isinstance(err, (*BAD_INPUT, argparse.ArgumentTypeError)) else 1


def main(argv: Sequence[str] | None = None) -> int:
    """Run a command. Bad input: one line naming it and the fix, exit code 2; a failure during the run:
    one line, exit code 1. ``--debug`` (or STEREOTRACK_DEBUG=1) shows the traceback instead."""
    import os

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("STEREOTRACK_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]  # accepted anywhere on the line
    parser = build_parser()
    ros_args: list[str] = []
    if "--ros-args" in argv:  # ROS 2's own arguments (-p name:=value ...) are rclpy's to parse
        cut = argv.index("--ros-args")
        argv, ros_args = argv[:cut], argv[cut:]
    args = parser.parse_args(argv)
    _one_line_warnings(f"stereotrack {args.command}")
    if ros_args:
        if args.command != "ros2":
            parser.error("--ros-args belongs to `stereotrack ros2`")
        args.ros_args = ros_args
    try:
        _cap_frames(args)
        return int(args.fn(args) or 0)
    except argparse.ArgumentTypeError as err:
        if debug:
            raise
        parser.error(str(err))
        return 2
    except KeyboardInterrupt:
        print(f"stereotrack {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as err:
        if debug:
            raise
        print(f"stereotrack {args.command}: error: {_error_line(err)}", file=sys.stderr)
        return _exit_code(err)


if __name__ == "__main__":
    sys.exit(main())
