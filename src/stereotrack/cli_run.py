"""`stereotrack run`: its flags (generated from PipelineConfig), prompts, --set/--source-option/--config, sinks."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from stereotrack.cli_flags import Flag, add_flags, given, positive_int, resolution
from stereotrack.pipeline_config import PipelineConfig

EPILOG_RUN = """examples:
  stereotrack run --source synth:apple --box 1:250,170,330,240 --box 2:330,160,400,230 --out runs/apple
  stereotrack run --source data/fruit-1 --point 1:300,200 --point 1:310,190 --video runs/fruit.mp4
  stereotrack run --source data/fruit-3 --text "apple." --detector oracle --redetect-every 10 --out runs/f3
  stereotrack run --source data/bottle --box 300,120,380,300 --refine auto --out runs/bottle --save-depth
  stereotrack run --source data/rec --tracker sam2 --device cuda --box ... --set sam2.num_recent=3
  stereotrack run --source realsense: --source-option stream=ir --box 1:200,100,300,220
  stereotrack run --config runs/apple/run.json --out runs/apple-again      # reproduce a run
"""

RUN_FLAGS = (
    Flag("source", "--source"),
    Flag("text", "--text"),
    Flag("detector", "--detector", kind="detector"),
    Flag("detector_model", "--detector-model"),
    Flag("prompter.redetect_every", "--redetect-every"),
    Flag("prompter.lost_after", "--lost-after"),
    Flag("prompter.max_objects", "--max-objects"),
    Flag("tracker", "--tracker", kind="tracker"),
    Flag("sam2.model", "--model"),
    Flag("device", "--device"),
    Flag("depth", "--depth", kind="depth"),
    Flag("refine", "--refine", kind="refiner", extra_choices=("none",)),
)
SAM2_FLAGS = (
    Flag("sam2.image_size", "--image-size"),
    Flag("sam2.precision", "--precision"),
    Flag("sam2.compile", "--compile"),
    Flag("sam2.num_recent", "--num-recent"),
)


def _split_id(text: str, flag: str) -> tuple[int | None, list[float]]:
    obj_id: int | None = None
    body = text
    if ":" in text:
        head, body = text.split(":", 1)
        try:
            obj_id = int(head)
        except ValueError as err:
            raise argparse.ArgumentTypeError(
                f"{flag} {text!r}: the id before ':' must be an integer"
            ) from err
    try:
        values = [float(v) for v in body.split(",")]
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{flag} {text!r}: expected comma-separated numbers") from err
    return obj_id, values


def parse_prompts(boxes: Sequence[str], points: Sequence[str]) -> list[Any]:
    """`--box [ID:]x0,y0,x1,y1` and `--point [ID:]x,y[,label]` -> Prompts.

    Prompts without an id get 1, 2, ... in the order given (skipping ids used explicitly);
    several points with one id make one object.
    """
    from stereotrack.prompt import Prompt

    parsed: list[tuple[str, int | None, list[float]]] = []
    for b in boxes:
        obj_id, v = _split_id(b, "--box")
        if len(v) != 4:
            raise argparse.ArgumentTypeError(f"--box {b!r}: expected 4 numbers x0,y0,x1,y1")
        parsed.append(("box", obj_id, v))
    for p in points:
        obj_id, v = _split_id(p, "--point")
        if len(v) not in (2, 3):
            raise argparse.ArgumentTypeError(f"--point {p!r}: expected x,y or x,y,label (1 fg, 0 bg)")
        parsed.append(("point", obj_id, v))
    used = {i for _, i, _ in parsed if i is not None}
    next_id = 1
    objects: dict[int, dict[str, Any]] = {}
    for kind, obj_id, v in parsed:
        if obj_id is None:
            while next_id in used:
                next_id += 1
            obj_id = next_id
            used.add(obj_id)
        spec = objects.setdefault(obj_id, {"box": None, "points": [], "labels": []})
        if kind == "box":
            if spec["box"] is not None:  # which one? never silently the second
                raise argparse.ArgumentTypeError(
                    f"--box: two boxes for object {obj_id}; give each object one box (points may add to it)"
                )
            spec["box"] = tuple(v)
        else:
            spec["points"].append((v[0], v[1]))
            if len(v) == 3 and v[2] not in (0.0, 1.0):  # int(0.5) would silently make it background
                raise argparse.ArgumentTypeError(
                    f"--point {obj_id}: the label must be 1 (object) or 0 (background), got {v[2]:g}"
                )
            spec["labels"].append(int(v[2]) if len(v) == 3 else 1)
    try:
        return [
            Prompt(i, box=s["box"], points=tuple(s["points"]), labels=tuple(s["labels"]))
            for i, s in objects.items()
        ]
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from err


# ---- run -----------------------------------------------------------------------------------------
def load_config(path_text: str | None) -> PipelineConfig:
    """``--config``: a run folder's run.json or a PipelineConfig JSON/YAML; the defaults without one."""
    if not path_text:
        return PipelineConfig()
    path = Path(path_text)
    if not path.is_file():
        raise FileNotFoundError(f"--config {path}: no such file (a run.json, or a PipelineConfig JSON/YAML)")
    import yaml

    data = yaml.safe_load(path.read_text()) or {}
    if isinstance(data, dict) and isinstance(data.get("config"), dict):
        data = data["config"]  # a run folder's run.json
    return PipelineConfig.from_dict(data, where=str(path))


def flag_overrides(args: argparse.Namespace, config: PipelineConfig) -> dict[str, Any]:
    """The generated flags, ``--set`` and ``--allow-pickle-weights`` as dotted ``override`` keys."""
    from stereotrack.config import parse_assignment

    overrides: dict[str, Any] = dict(given(args))
    for text in args.set or []:
        key, value = parse_assignment(text, "--set")
        overrides[key] = value
    if getattr(args, "allow_pickle_weights", False):
        detector = overrides.get("detector", config.detector)
        overrides[f"{detector}.allow_pickle_weights"] = True  # the detector's own config field
    return overrides


def configured(args: argparse.Namespace) -> PipelineConfig:
    """``--config`` (or the defaults) with the flags applied: the config of ``run`` and ``ros2`` alike."""
    config = load_config(args.config)
    return config.override(flag_overrides(args, config))


def _run_config(args: argparse.Namespace) -> PipelineConfig:
    """The run's config: --config file (or defaults), then generated flags, --set, prompts, source options."""
    from stereotrack.config import parse_assignment

    if not args.config and "source" not in given(args):
        raise argparse.ArgumentTypeError("run: give --source (or --config RUN/run.json)")
    config = load_config(args.config)
    overrides = flag_overrides(args, config)
    config = config.override(overrides)
    changes: dict[str, Any] = {}
    if args.box or args.point:
        changes["prompts"] = tuple(parse_prompts(args.box or [], args.point or []))
    source_options = dict(config.source_options) if "source" not in overrides else {}
    if config.source.startswith("synth:"):
        for key, value in (("frames", args.frames), ("resolution", args.resolution), ("seed", args.seed)):
            if value is not None:
                source_options[key] = value
    elif args.frames:
        changes["max_frames"] = args.frames
    if args.calib:
        source_options["calib"] = args.calib
    if args.zed_section:
        source_options["zed_section"] = args.zed_section
    if getattr(args, "topics", None):
        source_options["topics"] = args.topics
    if args.on_bad_frame != "stop":
        source_options["on_bad_frame"] = args.on_bad_frame
    for text in args.source_option or []:
        key, value = parse_assignment(text, "--source-option")
        source_options[key] = value
    changes["source_options"] = source_options
    import dataclasses

    return dataclasses.replace(config, **changes)


def build_sinks(args: argparse.Namespace, config_dict: dict[str, Any], pipeline: Any = None) -> list[Any]:
    """The sinks the run flags ask for, built through the registry."""
    from stereotrack import registry

    sinks: list[Any] = []
    # The recorder first: it creates OUT, where a viewer without a display falls back to viewer.rrd.
    if args.out:
        sinks.append(
            registry.create(
                "sink",
                "recorder",
                args.out,
                config_dict,
                save_depth=args.save_depth,
                save_ply=args.ply,
                overwrite=args.overwrite,
            )
        )
    if args.video:
        sinks.append(registry.create("sink", "video", args.video, out_root=args.out))
    if args.viewer.startswith("rerun"):
        from stereotrack.sinks.rerun_sink import parse_viewer

        mode, path = parse_viewer(args.viewer)
        if mode == "save" or args.rrd:
            sinks.append(registry.create("sink", "rerun", mode="save", save=path or args.rrd))
        else:
            fallback = (
                Path(args.out) / "viewer.rrd"
                if args.out
                else Path(f"stereotrack-{time.strftime('%Y%m%d-%H%M%S')}.rrd")
            )
            sinks.append(
                registry.create(
                    "sink",
                    "rerun",
                    mode=mode,
                    host=args.viewer_host,
                    port=args.viewer_port or 9876,
                    fallback=fallback,
                )
            )
    elif args.rrd:
        sinks.append(registry.create("sink", "rerun", mode="save", save=args.rrd))
    if args.viewer == "window":
        sinks.append(registry.create("sink", "window", pipeline))
    if args.mcap:
        sinks.append(registry.create("sink", "mcap", args.mcap, overwrite=args.overwrite))
    if args.viewer == "foxglove":
        from stereotrack.sinks.foxglove_sink import FoxgloveConfig

        port = args.viewer_port if args.viewer_port is not None else FoxgloveConfig().port
        fox = registry.create("sink", "foxglove", host=args.viewer_host, port=port)
        if pipeline is not None:
            fox.attach(pipeline)  # points published on /clicked_point become prompts
        sinks.append(fox)
        print(f"Foxglove: connect to ws://{fox.host}:{fox.port} (layout: {fox.layout_path})", file=sys.stderr)
    return sinks


def cmd_run(args: argparse.Namespace) -> int:
    from stereotrack.pipeline import Pipeline
    from stereotrack.sinks.progress import ProgressReporter

    config = _run_config(args)
    if not config.prompts and config.text is None:
        print(
            "stereotrack run: give --box, --point or --text so there is something to track", file=sys.stderr
        )
        return 2
    pipeline = Pipeline(config)
    try:
        sinks = build_sinks(args, config.to_dict(), pipeline)
    except Exception:
        pipeline.close()
        raise
    pipeline.sinks.extend(sinks)
    reporter = ProgressReporter(pipeline, quiet=args.quiet)
    pipeline.on_status = reporter.message
    try:
        for result in pipeline:
            reporter.update(result)
    except KeyboardInterrupt:
        pipeline.stop_reason = "interrupted (Ctrl-C)"
    finally:
        pipeline.close()
        reporter.close()
    summary = pipeline.summary()
    skipped = int(getattr(pipeline.source, "skipped", 0) or 0)
    print(
        f"{summary['frames']} frames, {reporter.fps:.1f} FPS, stopped: {summary['stop_reason']}"
        + (f", {summary['dropped']} frames dropped" if summary["dropped"] else "")
        + (f", {skipped} bad frames skipped" if skipped else "")
    )
    if args.out:
        print(f"run folder: {args.out}")
    if str(summary["stop_reason"]).startswith("source failed"):
        print(
            f"stereotrack run: error: stopped early, {summary['stop_reason']}; the {summary['frames']} frames "
            "before it are saved (--on-bad-frame skip skips unreadable recorded frames)",
            file=sys.stderr,
        )
        return 1
    return 0


# ---- parser --------------------------------------------------------------------------------------
VIEWERS = ("none", "window", "rerun", "rerun+serve", "foxglove", "rerun:FILE.rrd")


def _viewer(text: str) -> str:
    if text in VIEWERS[:-1] or (text.startswith("rerun:") and len(text) > len("rerun:")):
        return text
    raise argparse.ArgumentTypeError(f"--viewer {text!r}: choose one of {', '.join(VIEWERS)}")


ZED_SECTION_HELP = (
    "ZED SN<serial>.conf: the section the stream was scaled from (HD, FHD, 2K, VGA...); default: the one "
    "the frame size derives from by a whole-number factor (640x360 = HD/2)"
)


def _add_run_parser(sub: Any, fmt: Any) -> None:
    p = sub.add_parser(
        "run", help="track prompted objects on a source", epilog=EPILOG_RUN, formatter_class=fmt
    )
    p.add_argument(
        "--config", help="a run folder's run.json (or PipelineConfig JSON/YAML); flags override it"
    )
    p.add_argument("--box", action="append", metavar="[ID:]x0,y0,x1,y1", help="box prompt (repeatable)")
    p.add_argument(
        "--point", action="append", metavar="[ID:]x,y[,l]", help="point prompt; l=0 background (repeatable)"
    )
    add_flags(p, PipelineConfig, RUN_FLAGS)
    add_flags(p.add_argument_group("SAM2 speed options (--tracker sam2)"), PipelineConfig, SAM2_FLAGS)
    p.add_argument(
        "--set",
        action="append",
        metavar="SECTION.FIELD=VALUE",
        help="set any config field, e.g. sgbm.block_size=5, classical.work_long_side=480, bm.num_disparities=64 "
        "(repeatable; sections: sgbm, classical, sam2, refinement, prompter, or a backend's name)",
    )
    p.add_argument(
        "--source-option", action="append", metavar="K=V", help="source option, e.g. stream=ir (repeatable)"
    )
    p.add_argument(
        "--allow-pickle-weights",
        action="store_true",
        help="let the text detector load .bin (pickle) weights when its checkpoint has no safetensors: only "
        "for checkpoints you trust (pickle files can run code)",
    )
    p.add_argument("--calib", help="calibration file for stereo video / UVC sources")
    p.add_argument("--zed-section", metavar="SECTION", help=ZED_SECTION_HELP)
    p.add_argument("--frames", type=positive_int, help="stop after N frames (synth: scene length)")
    p.add_argument("--resolution", type=resolution, help="synth sources: WxH")
    p.add_argument(
        "--on-bad-frame",
        default="stop",
        choices=["stop", "skip"],
        help="a recorded frame that cannot be read: stop (exit 1, run.json complete=false) or skip and count it",
    )
    p.add_argument("--seed", type=int, help="synth sources: scene seed")
    p.add_argument("--out", help="run folder to write (results.jsonl, masks/, run.json)")
    p.add_argument(
        "--save-depth", action="store_true", help="also write the depth used for 3-D to OUT/depth/"
    )
    p.add_argument("--ply", action="store_true", help="also write a PLY point cloud per object and frame")
    p.add_argument("--video", help="annotated MP4 to write")
    p.add_argument(
        "--viewer",
        default="none",
        type=_viewer,
        metavar="VIEWER",
        help="none (default), window (OpenCV), rerun (a local viewer; without a display: OUT/viewer.rrd), "
        "rerun+serve (a rerun server for remote viewers), foxglove (a Foxglove WebSocket server, port 8765), "
        "rerun:FILE.rrd",
    )
    p.add_argument(
        "--viewer-host",
        default="127.0.0.1",
        help="address viewer servers bind (default 127.0.0.1: this machine only; 0.0.0.0 = every interface)",
    )
    p.add_argument("--viewer-port", type=int, help="viewer server port (default: the viewer's own)")
    p.add_argument("--rrd", help="save the rerun log to this .rrd file")
    _add_ros_flags(p)
    p.add_argument("--overwrite", action="store_true", help="replace an existing run folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar / status line")
    p.set_defaults(fn=cmd_run)


def _add_ros_flags(p: argparse.ArgumentParser) -> None:
    """--mcap and --topics (bag sources); --viewer foxglove shares --viewer-host / --viewer-port."""
    from stereotrack.config import field_docs
    from stereotrack.sources.bag import BagConfig

    p.add_argument(
        "--mcap", metavar="OUT.mcap", help="also write the results as ROS 2 messages to this MCAP file"
    )
    p.add_argument(
        "--topics",
        metavar="left=/a,right=/b,...",
        help=f"bag sources: {field_docs(BagConfig)['topics'].replace('``', '')} (roles: left, right, left_info, "
        "right_info, depth; infos default to the image's camera_info, depth= turns depth off)",
    )
