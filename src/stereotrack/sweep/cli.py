"""``stereotrack sweep SPEC.yaml`` / ``python -m stereotrack.sweep SPEC.yaml``: arguments and command."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

EPILOG = """examples:
  python -m stereotrack.sweep sweeps/demo.yaml --out runs/sweeps/demo          # local Ray, all cores
  python -m stereotrack.sweep sweeps/demo.yaml --out runs/sweeps/demo --ray none   # serial, same results
  python -m stereotrack.sweep sweeps/thesis.yaml --study table-5.1 --set frames=10 --dry-run
  python -m stereotrack.sweep sweeps/thesis.yaml --ray 10.0.0.5:6379 --out /shared/thesis --resume
"""


def _kv(text: str) -> tuple[str, Any]:
    import yaml

    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"--set {text!r}: expected KEY=VALUE, e.g. frames=6")
    return key.strip(), yaml.safe_load(value)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="sweep spec (YAML): base, grid, runs, eval, resources, table, studies")
    p.add_argument("--out", help="sweep folder (default: the spec's out:, else runs/sweeps/NAME)")
    p.add_argument(
        "--ray",
        default="local",
        metavar="none|local|ADDRESS",
        help="none: serial in this process; local (default): a local Ray started on demand (127.0.0.1, "
        "no dashboard); ADDRESS: an existing cluster, e.g. 10.0.0.5:6379",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="skip runs the sweep folder already finished (failed ones run again)",
    )
    p.add_argument("--overwrite", action="store_true", help="run every run again in an existing sweep folder")
    p.add_argument("--study", action="append", help="only this study of the spec (repeatable)")
    p.add_argument(
        "--set", action="append", type=_kv, default=[], metavar="KEY=VALUE", help="fix a run key in every run"
    )
    p.add_argument("--num-cpus", type=int, help="--ray local: CPUs the local Ray offers (default: all)")
    p.add_argument("--dry-run", action="store_true", help="list the runs and exit")
    p.add_argument("--json", action="store_true", help='print {"runs": [...], "table": [...]} (see README)')
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def cmd_sweep(args: argparse.Namespace) -> int:
    from stereotrack.eval.report import json_dumps
    from stereotrack.sweep.aggregate import format_markdown, label
    from stereotrack.sweep.driver import run_sweep
    from stereotrack.sweep.spec import load_spec

    spec = load_spec(args.spec, dict(args.set))
    if args.dry_run:
        from stereotrack.sweep.spec import expand_study

        runs = [r for s in spec.studies if not args.study or s.name in args.study for r in expand_study(s)]
        for r in runs:
            print(
                f"{r.study:12s} {r.run_id:48s} "
                + ", ".join(f"{k}={label(v)}" for k, v in r.overrides.items())
            )
        print(f"{len(runs)} runs", file=sys.stderr)
        return 0
    out = Path(args.out or spec.out or f"runs/sweeps/{spec.name}")
    if args.out and not out.is_dir():
        from stereotrack.safe_io import make_dirs

        make_dirs(out)  # the named folder only: a typo in --out does not build a tree of folders
    if args.json:
        from stereotrack.sources.synthetic.render import quiet_stdout

        with quiet_stdout():  # C libraries' banners must not corrupt the JSON on stdout
            result = run_sweep(
                spec, out, args.ray, args.resume, args.overwrite, not args.quiet, args.study, args.num_cpus
            )
        print(json_dumps({k: result[k] for k in ("runs", "table", "failed", "timing", "out")}))
    else:
        result = run_sweep(
            spec, out, args.ray, args.resume, args.overwrite, not args.quiet, args.study, args.num_cpus
        )
        for table in result["table"]:
            print(format_markdown(table) + "\n")
        t = result["timing"]
        print(
            f"{len(result['runs'])} runs ({t['skipped']} already done), {len(result['failed'])} failed, "
            f"{t['total_s']:.1f} s on {args.ray}; tables and per-run results in {out}/"
        )
    for f in result["failed"]:
        print(f"FAILED {f['run_id']} ({f['overrides']}): {f['error']}", file=sys.stderr)
    return 1 if result["failed"] else 0


def add_command(sub: Any, formatter: Any = argparse.RawDescriptionHelpFormatter) -> argparse.ArgumentParser:
    """Add ``sweep`` to the ``stereotrack`` command's subparsers (errors are printed by its main)."""
    p = sub.add_parser(
        "sweep",
        help="evaluation / benchmark sweeps: a grid of runs x evaluations, serial or on Ray",
        epilog=EPILOG.replace("python -m stereotrack.sweep", "stereotrack sweep"),
        formatter_class=formatter,
    )
    add_arguments(p)
    p.set_defaults(fn=cmd_sweep)
    return p


def main(argv: list[str] | None = None) -> int:
    """``python -m stereotrack.sweep ...`` = ``stereotrack sweep ...`` (same errors and exit codes: bad
    input 2, a failed run 1)."""
    from stereotrack.cli import main as stereotrack_main

    return stereotrack_main(["sweep", *(sys.argv[1:] if argv is None else argv)])
