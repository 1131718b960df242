"""`stereotrack eval seg|depth|aruco` and `stereotrack bench`: flags, and the calls into stereotrack.eval."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from stereotrack.cli_flags import Flag, add_flags, comma_list, given, resolution
from stereotrack.eval.aruco import ArucoConfig
from stereotrack.eval.bench import BenchConfig

EPILOG_EVAL_DEPTH = """examples:
  stereotrack eval depth --pred sgbm --gt data/fruit-1
  stereotrack eval depth --pred bm --gt data/fruit-1 --z-range 0.2,0.8 --json
  stereotrack eval depth --pred runs/bottle --gt data/bottle     # a run saved with --save-depth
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


def _charuco(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--charuco {text!r}: expected COLSxROWS squares, e.g. 7x5") from err
    return cols, rows


def _depth_limit(text: str) -> float | None:
    value = float(text)
    return None if value <= 0 else value


ARUCO_FLAGS = (
    Flag("dictionary", "--dict"),
    Flag("marker_size_m", "--marker-size"),
    Flag("bin_m", "--bin"),
    Flag(
        "max_depth_m",
        "--max-depth",
        parse=_depth_limit,
        help="drop points beyond this ArUco depth, m; 0 = none",
    ),
    Flag("min_depth_m", "--min-depth"),
    Flag("marker_ids", "--ids", parse=comma_list(int), metavar="ID,ID"),
    Flag("charuco", "--charuco", parse=_charuco, metavar="COLSxROWS"),
    Flag("square_m", "--square"),
    Flag("min_samples", "--min-samples"),
)

BENCH_FLAGS = (
    Flag("source", "--source"),
    Flag("refine", "--refine", parse=comma_list(str), metavar="M,M"),
    Flag("resolutions", "--resolutions", parse=comma_list(resolution), metavar="WxH,WxH"),
    Flag("objects", "--objects", parse=comma_list(int), metavar="N,N"),
    Flag("frames", "--frames"),
    Flag("warmup", "--warmup"),
    Flag("tracker", "--tracker", kind="tracker"),
    Flag("sam2.model", "--model"),
    Flag("random_weights", "--random-weights"),
    Flag("device", "--device"),
    Flag("depth", "--depth", kind="depth"),
    Flag("sam2.image_size", "--image-size"),
    Flag("sam2.precision", "--precision"),
    Flag("sam2.compile", "--compile"),
    Flag("sam2.num_recent", "--num-recent"),
)


def _nested(flat: dict[str, Any]) -> dict[str, Any]:
    from stereotrack.config import set_path

    out: dict[str, Any] = {}
    for path, value in flat.items():
        set_path(out, path, value)
    return out


def cmd_eval_aruco(args: argparse.Namespace) -> int:
    _check_outputs(args)
    from stereotrack.config import from_dict
    from stereotrack.eval.aruco import evaluate_aruco, format_aruco_table, plot_aruco
    from stereotrack.eval.report import json_dumps

    config = from_dict(ArucoConfig, given(args), "eval aruco")
    result = evaluate_aruco(
        args.recording, config, depth=args.depth, frames=_frames_arg(args.frames), samples=args.samples
    )
    if args.plot:
        plot_aruco(result, args.plot)
        result["plot"] = str(args.plot)
    print(json_dumps(result) if args.json else format_aruco_table(result))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    _check_outputs(args)
    from stereotrack.config import from_dict, to_dict
    from stereotrack.eval.bench import bench_csv, format_bench_markdown, plot_bench, run_bench

    flat = given(args)
    data = to_dict(BenchConfig())
    for key, value in _nested(flat).items():
        data[key] = {**data[key], **value} if isinstance(value, dict) else value
    config = from_dict(BenchConfig, data, "bench")
    result = run_bench(config, progress=not args.quiet)
    _emit_tables(args, result, format_bench_markdown(result), bench_csv, plot_bench)
    return 0


def _frames_arg(text: str | None) -> Any:
    if text is None or text.startswith(("every:", "keyframes")):
        return text
    return [int(v) for v in text.replace("list:", "").split(",") if v]


def _seg_cases(args: argparse.Namespace) -> tuple[list[Any], list[str]]:
    """--case NAME GT PRED... (repeatable) or --gt with one or more --pred -> SegCases and run names."""
    from stereotrack.eval.seg_cases import SegCase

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
        pred_map: dict[str, str | Path] = {}
        gt_map: dict[str, str | Path] = {}
        for run, item in zip(names, preds, strict=False):
            pred, _, own_gt = item.partition("@")
            pred_map[run] = pred
            if own_gt:
                gt_map[run] = own_gt
        cases.append(SegCase(case_name, gt, pred_map, gt_map))
    return cases, names


def cmd_eval_seg(args: argparse.Namespace) -> int:
    _check_outputs(args)
    from stereotrack.eval.report import json_dumps
    from stereotrack.eval.seg import evaluate_segmentation, format_seg_table
    from stereotrack.eval.seg_cases import cases_csv, evaluate_cases, format_cases_markdown, plot_cases

    frames = _frames_arg(args.frames)
    only = [int(v) if v.strip().isdigit() else v.strip() for v in args.only.split(",")] if args.only else None
    single = not args.case and args.pred is not None and len(args.pred) == 1 and "@" not in args.pred[0]
    if single and not (args.csv or args.md or args.plot):
        # One run against one GT: the original per-object table / JSON (keys per_object, mean, ...).
        result = evaluate_segmentation(args.pred[0], args.gt, frames=frames, only=only, match=args.match)
        print(json_dumps(result) if args.json else format_seg_table(result))
        return 0
    cases, names = _seg_cases(args)
    table = evaluate_cases(cases, frames=frames, runs=names, only=only, match=args.match)
    if single:  # keep the single-run JSON keys alongside the table
        table.update(evaluate_segmentation(args.pred[0], args.gt, frames=frames, only=only, match=args.match))
    _emit_tables(args, table, format_cases_markdown(table), cases_csv, plot_cases)
    return 0


def _check_outputs(args: argparse.Namespace) -> None:
    """--md/--csv/--plot go into folders that exist, never through a symlink (checked before any work)."""
    from stereotrack.safe_io import require_parent

    for flag in ("md", "csv", "plot"):
        value = getattr(args, flag, None)
        if value:
            require_parent(Path(value), f"--{flag}")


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


def cmd_eval_depth(args: argparse.Namespace) -> int:
    from stereotrack.eval.depth import evaluate_depth, format_depth_table

    values = [float(v) for v in args.z_range.split(",")]
    if len(values) != 2:
        raise ValueError(f"--z-range {args.z_range!r}: expected two numbers MIN,MAX in metres, e.g. 0.2,1.0")
    z_range = (values[0], values[1])
    result = evaluate_depth(args.pred, args.gt, z_range=z_range, frames=_frames_arg(args.frames))
    print(json.dumps(result, indent=1) if args.json else format_depth_table(result))
    return 0


def _add_aruco_parser(esub: Any, fmt: Any) -> None:
    from stereotrack import registry

    e = esub.add_parser(
        "aruco",
        help="depth error against ArUco markers / ChArUco boards, binned by distance, with fitted curves",
        epilog=EPILOG_EVAL_ARUCO,
        formatter_class=fmt,
    )
    e.add_argument("recording", help="recording folder (left/, right/, camera.yaml; depth/ optional)")
    add_flags(e, ArucoConfig, ARUCO_FLAGS)
    e.add_argument(
        "--depth",
        default="auto",
        choices=["auto", *registry.names("depth")],
        help="depth under test: auto = the recording's depth/ when present, else SGBM (default: auto)",
    )
    e.add_argument("--frames", help="every:N, a list, or keyframes")
    e.add_argument("--plot", help="PNG of RMSE per bin with both fits")
    e.add_argument("--samples", action="store_true", help="include every point in the JSON")
    e.add_argument("--json", action="store_true", help="machine-readable output (see README)")
    e.set_defaults(fn=cmd_eval_aruco)


def add_parsers(sub: Any, fmt: Any) -> None:
    """The ``eval`` and ``bench`` subcommands."""
    from stereotrack import registry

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
    e.add_argument(
        "--match",
        default="overlap",
        choices=["overlap", "id"],
        help="pair predicted objects with GT objects by overlap (Hungarian on IoU; default) or by id number "
        "(runs prompted with GT ids)",
    )
    e.add_argument("--md", help="write the per-case table as markdown to this file")
    e.add_argument("--csv", help="write the per-case table as CSV to this file")
    e.add_argument("--plot", help="write IoU/BIoU bars per case to this PNG")
    e.add_argument("--json", action="store_true", help="machine-readable output (see README)")
    e.set_defaults(fn=cmd_eval_seg)
    e = esub.add_parser(
        "depth", help="depth errors vs ground truth", epilog=EPILOG_EVAL_DEPTH, formatter_class=fmt
    )
    e.add_argument(
        "--pred",
        required=True,
        help=f"folder with depth/ (run or recording), or a depth backend computed from --gt's pairs "
        f"({', '.join(n for n in registry.names('depth') if n not in ('camera', 'gt'))})",
    )
    e.add_argument("--gt", required=True, help="recording with gt/depth/")
    e.add_argument(
        "--z-range", default="0.2,1.0", help="metres, GT pixels outside are ignored (default 0.2,1.0)"
    )
    e.add_argument("--frames", help="every:N, or a list 0,5,10")
    e.add_argument("--json", action="store_true")
    e.set_defaults(fn=cmd_eval_depth)

    _add_aruco_parser(esub, fmt)

    p = sub.add_parser(
        "bench",
        help="FPS matrix of the full pipeline: refinement x resolution x tracked objects",
        epilog=EPILOG_BENCH,
        formatter_class=fmt,
    )
    add_flags(p, BenchConfig, BENCH_FLAGS)
    p.add_argument("--md", help="write the markdown tables to this file")
    p.add_argument("--csv", help="write one CSV row per cell to this file")
    p.add_argument("--plot", help="write FPS bars to this PNG")
    p.add_argument("--json", action="store_true", help="machine-readable output (see README)")
    p.add_argument("--quiet", action="store_true", help="no per-cell progress on stderr")
    p.set_defaults(fn=cmd_bench)
