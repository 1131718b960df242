"""`stereotrack` command line: synth, run, demo, record, eval seg|depth|aruco, bench.

argparse rather than a dataclass-to-CLI generator: the prompt flags (`--box [ID:]x0,y0,x1,y1`,
repeated `--point`) and nested `eval` subcommands are plain to express here and need no extra
dependency; the dataclass configs stay the single source of defaults.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

EPILOG_SYNTH = """examples:
  stereotrack synth --list
  stereotrack synth fruit-1 --out data/fruit-1
  stereotrack synth bottle --out data/bottle-1080 --frames 40 --resolution 1920x1080 --seed 3
  stereotrack synth apple --out data/apple-clean --clean
"""

EPILOG_RUN = """examples:
  stereotrack run --source synth:apple --box 1:250,170,330,240 --box 2:330,160,400,230 --out runs/apple
  stereotrack run --source data/fruit-1 --point 1:300,200 --point 1:310,190 --video runs/fruit.mp4
  stereotrack run --source data/fruit-3 --text "apple." --detector oracle --redetect-every 10 --out runs/f3
  stereotrack run --source data/bottle --box 300,120,380,300 --refine auto --out runs/bottle --save-depth
  stereotrack run --source data/rec --tracker sam2 --model facebook/sam2.1-hiera-tiny --device cuda --box ...
"""

EPILOG_EVAL = """examples:
  stereotrack eval seg --pred runs/fruit-1 --gt data/fruit-1
  stereotrack eval seg --pred runs/fruit-1 --gt data/fruit-1 --frames every:5 --json
  stereotrack eval depth --pred sgbm --gt data/fruit-1
  stereotrack eval depth --pred runs/bottle --gt data/bottle --json
  stereotrack eval aruco data/aruco --dict DICT_6X6_250 --marker-size 0.06 --plot aruco.png
"""

EPILOG_EVAL_SEG = """examples:
  stereotrack eval seg --pred runs/fruit-1 --gt data/fruit-1
  stereotrack eval seg --pred runs/fruit-1 --gt data/fruit-1 --frames every:5 --json
  stereotrack eval seg --pred runs/a runs/b --names 720p,1080p --gt data/apple --frames keyframes
  stereotrack eval seg --case apple data/apple runs/apple-720 runs/apple-1080@data/apple-1080 \\
                       --case bottle data/bottle runs/bottle-720 runs/bottle-1080@data/bottle-1080 \\
                       --names 720p,1080p --md table.md --csv table.csv --plot seg.png
PRED@GT scores PRED against its own GT recording (runs at another resolution need GT at that size).
"""

EPILOG_EVAL_ARUCO = """examples:
  stereotrack synth aruco --out data/aruco --frames 40 --resolution 1280x720
  stereotrack eval aruco data/aruco --dict DICT_6X6_250 --marker-size 0.06 --plot aruco-6x6.png
  stereotrack eval aruco data/aruco --dict DICT_7X7_250 --marker-size 0.15 --depth gt --json
  stereotrack synth charuco --out data/charuco --frames 40 --resolution 1280x720
  stereotrack eval aruco data/charuco --dict DICT_5X5_250 --charuco 7x5 --square 0.03 --marker-size 0.022
"""

EPILOG_BENCH = """examples:
  stereotrack bench                                          # the full matrix, classical tracker, synth:fruit-1
  stereotrack bench --refine none,auto --resolutions 640x360 --objects 1,2 --frames 10
  stereotrack bench --source data/rec --md fps.md --csv fps.csv --plot fps.png --json
  stereotrack bench --tracker sam2 --random-weights --device cuda   # full-size SAM2, no download
"""


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"resolution {text!r}: expected WIDTHxHEIGHT, e.g. 640x360") from err
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"resolution {text!r}: width and height must be positive")
    return w, h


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
    """`--box [ID:]x0,y0,x1,y1` and `--point [ID:]x,y[,label]` -> PromptSpecs.

    Prompts without an id get 1, 2, ... in the order given (skipping ids used explicitly);
    several points with one id make one object.
    """
    from stereotrack.pipeline import PromptSpec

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
            spec["box"] = tuple(v)
        else:
            spec["points"].append((v[0], v[1]))
            spec["labels"].append(int(v[2]) if len(v) == 3 else 1)
    return [
        PromptSpec(obj_id=i, box=s["box"], points=tuple(s["points"]), point_labels=tuple(s["labels"]))
        for i, s in objects.items()
    ]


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


# ---- eval ----------------------------------------------------------------------------------------
def _frames_arg(text: str | None) -> Any:
    if text is None or text.startswith(("every:", "keyframes")):
        return text
    return [int(v) for v in text.replace("list:", "").split(",") if v]


def _seg_cases(args: argparse.Namespace) -> tuple[list[Any], list[str]]:
    """--case NAME GT PRED... (repeatable) or --gt with one or more --pred -> SegCases and run names."""
    from stereotrack.eval.seg import SegCase

    raw = [(c[0], c[1], c[2:]) for c in args.case or []]
    for c in args.case or []:
        if len(c) < 3:
            raise argparse.ArgumentTypeError(f"--case {' '.join(c)}: expected NAME GT PRED [PRED ...]")
    if args.pred:
        if not args.gt:
            raise argparse.ArgumentTypeError("eval seg: --pred needs --gt (the recording with gt/masks/)")
        raw.insert(0, (Path(args.gt).name or str(args.gt), args.gt, args.pred))
    if not raw:
        raise argparse.ArgumentTypeError(
            "eval seg: give --pred RUN [RUN ...] --gt REC, or --case NAME GT PRED ..."
        )
    width = max(len(p) for _, _, p in raw)
    names = [n.strip() for n in args.names.split(",")] if args.names else []
    if names and len(names) != width:
        raise argparse.ArgumentTypeError(f"--names has {len(names)} names for {width} runs per case")
    if not names:
        names = [Path(p.split("@")[0]).name for p in raw[0][2]] if width > 1 else ["run"]
        if len(set(names)) < len(names):
            names = [f"run{k + 1}" for k in range(width)]
    cases = []
    for case_name, gt, preds in raw:
        pred_map: dict[str, str] = {}
        gt_map: dict[str, str] = {}
        for run, item in zip(names, preds, strict=False):
            pred, _, own_gt = item.partition("@")
            pred_map[run] = pred
            if own_gt:
                gt_map[run] = own_gt
        cases.append(SegCase(case_name, gt, pred_map, gt_map))
    return cases, names


def cmd_eval_seg(args: argparse.Namespace) -> int:
    from stereotrack.eval.report import json_dumps
    from stereotrack.eval.seg import (
        cases_csv,
        evaluate_cases,
        evaluate_segmentation,
        format_cases_markdown,
        format_seg_table,
        plot_cases,
    )

    frames = _frames_arg(args.frames)
    only = [int(v) if v.strip().isdigit() else v.strip() for v in args.only.split(",")] if args.only else None
    single = not args.case and args.pred is not None and len(args.pred) == 1 and "@" not in args.pred[0]
    if single and not (args.csv or args.md or args.plot):
        # One run against one GT: the original per-object table / JSON (keys per_object, mean, ...).
        result = evaluate_segmentation(args.pred[0], args.gt, frames=frames, only=only)
        print(json_dumps(result) if args.json else format_seg_table(result))
        return 0
    cases, names = _seg_cases(args)
    table = evaluate_cases(cases, frames=frames, runs=names, only=only)
    if single:  # keep the single-run JSON keys alongside the table
        table.update(evaluate_segmentation(args.pred[0], args.gt, frames=frames, only=only))
    _emit_tables(args, table, format_cases_markdown(table), cases_csv, plot_cases)
    return 0


def _emit_tables(
    args: argparse.Namespace,
    result: dict[str, Any],
    markdown: str,
    to_csv: Any,
    plot: Any,
) -> None:
    """Write --md/--csv/--plot files when asked, print markdown (or --json)."""
    from stereotrack.eval.report import json_dumps, write_text

    if args.md:
        write_text(args.md, markdown)
    if args.csv:
        write_text(args.csv, to_csv(result))
    if args.plot:
        plot(result, args.plot)
    print(json_dumps(result) if args.json else markdown)


def _charuco_arg(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--charuco {text!r}: expected COLSxROWS squares, e.g. 7x5") from err
    return cols, rows


def cmd_eval_aruco(args: argparse.Namespace) -> int:
    from stereotrack.eval.aruco import ArucoConfig, evaluate_aruco, format_aruco_table, plot_aruco
    from stereotrack.eval.report import json_dumps

    config = ArucoConfig(
        dictionary=args.dict,
        marker_size_m=args.marker_size,
        bin_m=args.bin,
        max_depth_m=args.max_depth if args.max_depth > 0 else None,
        min_depth_m=args.min_depth,
        marker_ids=tuple(int(v) for v in args.ids.split(",")) if args.ids else None,
        charuco=_charuco_arg(args.charuco),
        square_m=args.square,
        min_samples=args.min_samples,
    )
    result = evaluate_aruco(
        args.recording, config, depth=args.depth, frames=_frames_arg(args.frames), samples=args.samples
    )
    if args.plot:
        plot_aruco(result, args.plot)
        result["plot"] = str(args.plot)
    print(json_dumps(result) if args.json else format_aruco_table(result))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from stereotrack.eval.bench import (
        BenchConfig,
        bench_csv,
        format_bench_markdown,
        parse_resolutions,
        plot_bench,
        run_bench,
    )

    config = BenchConfig(
        source=args.source,
        refine=tuple(v.strip() for v in args.refine.split(",") if v.strip()),
        resolutions=parse_resolutions(args.resolutions),
        objects=tuple(int(v) for v in args.objects.split(",") if v.strip()),
        frames=args.frames,
        warmup=args.warmup,
        tracker=args.tracker,
        model=args.model,
        random_weights=args.random_weights,
        sam2=_sam2_settings(args),
        device=args.device,
        depth=args.depth,
    )
    result = run_bench(config, progress=not args.quiet)
    _emit_tables(args, result, format_bench_markdown(result), bench_csv, plot_bench)
    return 0


def cmd_eval_depth(args: argparse.Namespace) -> int:
    from stereotrack.eval.depth import evaluate_depth, format_depth_table

    z_range = tuple(float(v) for v in args.z_range.split(","))
    result = evaluate_depth(args.pred, args.gt, z_range=z_range, frames=_frames_arg(args.frames))
    print(json.dumps(result, indent=1) if args.json else format_depth_table(result))
    return 0


# ---- run -----------------------------------------------------------------------------------------
def _source_options(args: argparse.Namespace) -> dict[str, Any]:
    opts: dict[str, Any] = {}
    if args.source.startswith("synth:"):
        if args.frames:
            opts["frames"] = args.frames
        if args.resolution:
            opts["resolution"] = args.resolution
        if args.seed is not None:
            opts["seed"] = args.seed
    if getattr(args, "calib", None):
        opts["calib"] = args.calib
    return opts


def build_sinks(args: argparse.Namespace, config_dict: dict[str, Any], pipeline: Any = None) -> list[Any]:
    sinks: list[Any] = []
    if args.video:
        from stereotrack.sinks.video import VideoSink

        sinks.append(VideoSink(args.video))
    if args.viewer == "rerun" or args.rrd:
        from stereotrack.sinks.rerun_sink import RerunSink

        sinks.append(RerunSink(save=args.rrd))
    if args.viewer == "window":
        from stereotrack.sinks.window import WindowSink

        sinks.append(WindowSink(pipeline))
    if args.out:
        from stereotrack.sinks.recorder import RunRecorder

        sinks.append(
            RunRecorder(
                args.out, config_dict, save_depth=args.save_depth, save_ply=args.ply, overwrite=args.overwrite
            )
        )
    return sinks


def _add_sam2_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("SAM2 speed options (--tracker sam2)")
    g.add_argument(
        "--image-size", type=int, help="model input size, multiple of 32 (default: the model's, 1024)"
    )
    g.add_argument("--precision", default="fp32", choices=["fp32", "bf16", "fp16"], help="mixed precision")
    g.add_argument("--compile", action="store_true", help="torch.compile the image encoder (CUDA)")
    g.add_argument("--num-recent", type=int, default=6, help="recent frames in each object's memory (0-6)")


def _sam2_settings(args: argparse.Namespace) -> Any:
    from stereotrack.track.sam2_settings import Sam2Settings

    return Sam2Settings(
        image_size=args.image_size, precision=args.precision, compile=args.compile, num_recent=args.num_recent
    )


def cmd_run(args: argparse.Namespace) -> int:
    from stereotrack.config import to_dict
    from stereotrack.pipeline import Pipeline, PipelineConfig
    from stereotrack.sinks.progress import ProgressReporter

    prompts = tuple(parse_prompts(args.box or [], args.point or []))
    if not prompts and args.text is None:
        print(
            "stereotrack run: give --box, --point or --text so there is something to track", file=sys.stderr
        )
        return 2
    config = PipelineConfig(
        source=args.source,
        source_options=_source_options(args),
        tracker=args.tracker,
        model=args.model,
        sam2=_sam2_settings(args),
        device=args.device,
        depth=args.depth,
        refine=args.refine,
        prompts=prompts,
        text=args.text,
        detector=args.detector,
        detector_model=args.detector_model,
        redetect_every=args.redetect_every,
        lost_after=args.lost_after,
        max_objects=args.max_objects,
        max_frames=args.frames if not args.source.startswith("synth:") else None,
    )
    pipeline = Pipeline(config)
    try:
        sinks = build_sinks(args, to_dict(config), pipeline)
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
    print(
        f"{summary['frames']} frames, {reporter.fps:.1f} FPS, stopped: {summary['stop_reason']}"
        + (f", {summary['dropped']} frames dropped" if summary["dropped"] else "")
    )
    if args.out:
        print(f"run folder: {args.out}")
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
    source = open_source(args.source, **opts)
    n = record(source, args.out, frames=args.frames, seconds=args.seconds)
    print(f"recorded {n} frames to {args.out}")
    return 0


# ---- parser --------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog="stereotrack",
        description="Object-level stereo vision: prompted masks, tracking, metric depth and 3-D objects.",
        formatter_class=fmt,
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
    p.add_argument("--frames", type=int, default=20, help="number of frames (default 20)")
    p.add_argument("--resolution", type=_resolution, help="WxH, default 640x360 (fx scales with width)")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same scene)")
    p.add_argument("--noise", type=float, help="sensor noise sigma in grey levels")
    p.add_argument("--clean", action="store_true", help="no blur, noise, JPEG or exposure difference")
    p.add_argument("--overwrite", action="store_true", help="replace an existing recording in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(fn=cmd_synth)

    p = sub.add_parser(
        "run", help="track prompted objects on a source", epilog=EPILOG_RUN, formatter_class=fmt
    )
    p.add_argument("--source", required=True, help="recording folder, synth:SCENARIO, or a camera spec")
    p.add_argument("--box", action="append", metavar="[ID:]x0,y0,x1,y1", help="box prompt (repeatable)")
    p.add_argument(
        "--point", action="append", metavar="[ID:]x,y[,l]", help="point prompt; l=0 background (repeatable)"
    )
    p.add_argument("--text", help='text prompt, GroundingDINO style: "apple. single banana."')
    p.add_argument("--detector", default="grounding-dino", choices=["grounding-dino", "owlv2", "oracle"])
    p.add_argument("--detector-model", help="detector checkpoint id or folder")
    p.add_argument(
        "--redetect-every", type=int, default=30, help="re-detect every N frames (0: start-up only)"
    )
    p.add_argument("--lost-after", type=int, default=5, help="re-detect when an object is absent N frames")
    p.add_argument("--max-objects", type=int, default=10, help="cap on objects per text phrase")
    p.add_argument("--tracker", default="classical", choices=["classical", "sam2"])
    p.add_argument("--model", default="facebook/sam2.1-hiera-tiny", help="SAM2 checkpoint id or local folder")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    _add_sam2_flags(p)
    p.add_argument("--depth", default="sgbm", choices=["sgbm", "camera", "gt"], help="depth source")
    p.add_argument("--refine", default="none", choices=["none", "thesis", "plane", "quadric", "auto"])
    p.add_argument("--calib", help="calibration file for stereo video / UVC sources")
    p.add_argument("--frames", type=int, help="stop after N frames (synth: scene length)")
    p.add_argument("--resolution", type=_resolution, help="synth sources: WxH")
    p.add_argument("--seed", type=int, help="synth sources: scene seed")
    p.add_argument("--out", help="run folder to write (results.jsonl, masks/, run.json)")
    p.add_argument(
        "--save-depth", action="store_true", help="also write the depth used for 3-D to OUT/depth/"
    )
    p.add_argument("--ply", action="store_true", help="also write a PLY point cloud per object and frame")
    p.add_argument("--video", help="annotated MP4 to write")
    p.add_argument("--viewer", default="none", choices=["none", "rerun", "window"])
    p.add_argument("--rrd", help="save the rerun log to this .rrd file")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar / status line")
    p.set_defaults(fn=cmd_run)

    p = sub.add_parser(
        "demo",
        help="the main job: synthetic scenes through the full pipeline, annotated videos and a results table",
        formatter_class=fmt,
        epilog="examples:\n  stereotrack demo\n  stereotrack demo --scenarios apple occlusion --frames 30 --out runs/demo\n",
    )
    p.add_argument("--scenarios", nargs="*", help="scenarios to run (default: all)")
    p.add_argument("--frames", type=int, default=20, help="frames per scenario")
    p.add_argument("--resolution", type=_resolution, default=(640, 360), help="WxH (default 640x360)")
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
    p.add_argument("--source", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--frames", type=int)
    p.add_argument("--seconds", type=float)
    p.add_argument("--calib")
    p.set_defaults(fn=cmd_record)

    p = sub.add_parser(
        "eval", help="evaluate runs against ground truth", epilog=EPILOG_EVAL, formatter_class=fmt
    )
    esub = p.add_subparsers(dest="eval_command", required=True, metavar="WHAT")
    e = esub.add_parser(
        "seg",
        help="IoU, boundary IoU and J&F per object; several runs x test cases as a table",
        epilog=EPILOG_EVAL_SEG,
        formatter_class=fmt,
    )
    e.add_argument(
        "--pred", nargs="+", metavar="RUN", help="run folder(s) (masks/); several = runs side by side"
    )
    e.add_argument("--gt", help="recording with gt/masks/ (the test case of --pred)")
    e.add_argument(
        "--case",
        action="append",
        nargs="+",
        metavar="NAME GT PRED",
        help="a test case: NAME, its GT recording, one run folder per run (PRED@GT: own GT); repeatable",
    )
    e.add_argument("--names", help="comma-separated run names (table columns), e.g. 720p,1080p")
    e.add_argument(
        "--frames",
        help='every:N, a list 0,5,10, or keyframes[:FLAG] (frames.jsonl lines with "keyframe": true)',
    )
    e.add_argument(
        "--only", help="score only these GT objects: ids or labels, e.g. 1,2 or apple (the tracked targets)"
    )
    e.add_argument("--md", help="write the per-case table as markdown to this file")
    e.add_argument("--csv", help="write the per-case table as CSV to this file")
    e.add_argument("--plot", help="write IoU/BIoU bars per case to this PNG")
    e.add_argument("--json", action="store_true", help="machine-readable output (see README)")
    e.set_defaults(fn=cmd_eval_seg)
    e = esub.add_parser("depth", help="depth errors vs ground truth", epilog=EPILOG_EVAL, formatter_class=fmt)
    e.add_argument("--pred", required=True, help="folder with depth/ (run or recording), or 'sgbm'")
    e.add_argument("--gt", required=True, help="recording with gt/depth/")
    e.add_argument(
        "--z-range", default="0.2,1.0", help="metres, GT pixels outside are ignored (default 0.2,1.0)"
    )
    e.add_argument("--frames", help="every:N, or a list 0,5,10")
    e.add_argument("--json", action="store_true")
    e.set_defaults(fn=cmd_eval_depth)

    e = esub.add_parser(
        "aruco",
        help="depth error against ArUco markers / ChArUco boards, binned by distance, with fitted curves",
        epilog=EPILOG_EVAL_ARUCO,
        formatter_class=fmt,
    )
    e.add_argument("recording", help="recording folder (left/, right/, camera.yaml; depth/ optional)")
    e.add_argument("--dict", default="DICT_6X6_250", help="ArUco dictionary (default DICT_6X6_250)")
    e.add_argument("--marker-size", type=float, default=0.06, help="marker side, m (default 0.06)")
    e.add_argument("--bin", type=float, default=0.02, help="depth bin width, m (default 0.02)")
    e.add_argument(
        "--max-depth", type=float, default=0.855, help="drop points beyond, m (default 0.855; 0 = none)"
    )
    e.add_argument("--min-depth", type=float, default=0.0, help="drop points nearer, m")
    e.add_argument(
        "--depth",
        default="auto",
        choices=["auto", "sgbm", "camera", "gt"],
        help="depth under test: auto = the recording's depth/ when present, else SGBM",
    )
    e.add_argument("--ids", help="only these marker ids, e.g. 0,1,2")
    e.add_argument("--charuco", metavar="COLSxROWS", help="a ChArUco board of COLSxROWS squares")
    e.add_argument("--square", type=float, help="ChArUco square side, m")
    e.add_argument(
        "--min-samples", type=int, default=5, help="bins with fewer points are not fitted (default 5)"
    )
    e.add_argument("--frames", help="every:N, a list, or keyframes")
    e.add_argument("--plot", help="PNG of RMSE per bin with both fits")
    e.add_argument("--samples", action="store_true", help="include every point in the JSON")
    e.add_argument("--json", action="store_true", help="machine-readable output (see README)")
    e.set_defaults(fn=cmd_eval_aruco)

    p = sub.add_parser(
        "bench",
        help="FPS matrix of the full pipeline: refinement x resolution x tracked objects",
        epilog=EPILOG_BENCH,
        formatter_class=fmt,
    )
    p.add_argument("--source", default="synth:fruit-1", help="recording with gt/masks/ or synth:SCENARIO")
    p.add_argument("--refine", default="none,thesis,plane,auto", help="comma-separated refinement methods")
    p.add_argument("--resolutions", default="1280x720,1920x1080", help="comma-separated WxH")
    p.add_argument("--objects", default="1,2,3", help="comma-separated numbers of tracked objects")
    p.add_argument("--frames", type=int, default=5, help="timed frames per cell (default 5)")
    p.add_argument("--warmup", type=int, default=1, help="untimed frames per cell first (default 1)")
    p.add_argument("--tracker", default="classical", choices=["classical", "sam2"])
    p.add_argument("--model", default="facebook/sam2.1-hiera-tiny", help="SAM2 checkpoint id or folder")
    p.add_argument(
        "--random-weights", action="store_true", help="SAM2: full-size model, random weights (no download)"
    )
    p.add_argument("--device", default="cpu", help="cpu or cuda (SAM2)")
    _add_sam2_flags(p)
    p.add_argument("--depth", default="sgbm", choices=["sgbm", "camera", "gt"])
    p.add_argument("--md", help="write the markdown tables to this file")
    p.add_argument("--csv", help="write one CSV row per cell to this file")
    p.add_argument("--plot", help="write FPS bars to this PNG")
    p.add_argument("--json", action="store_true", help="machine-readable output (see README)")
    p.add_argument("--quiet", action="store_true", help="no per-cell progress on stderr")
    p.set_defaults(fn=cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.fn(args) or 0)
    except (FileNotFoundError, FileExistsError, ValueError, ImportError, OSError) as err:
        print(f"stereotrack {args.command}: error: {err}", file=sys.stderr)
        return 1
    except argparse.ArgumentTypeError as err:
        parser.error(str(err))
        return 2


if __name__ == "__main__":
    sys.exit(main())
