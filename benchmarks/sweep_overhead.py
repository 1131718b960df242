"""Sweep overhead: one 16-run sweep serially (--ray none) and on a local Ray (--ray local), and what
Ray adds: its one-time start (reported on its own), and per run: task start (submit -> the run starts
in its worker, incl. a new worker's start-up and imports), data transfer (the run's end -> its record
at the driver), writing the record, aggregation (the tables, shared out over the runs).

Runs are the size of a real evaluation run (default 30 frames at 640x360 through the classical tracker
with seg/depth/timing evaluation: a few seconds each), not a toy. The recordings are rendered once
before either sweep (both sweeps read the same pixels), so the two timings compare running the runs.
Serial runs use every core (threads = cores, as `stereotrack eval` does); Ray runs one run per core
with one thread each (cv2.setNumThreads, torch.set_num_threads, OMP_NUM_THREADS set in the worker;
the threads each run really used are read back from its record). Parallelism is measured from the
runs' own start/end times (busy run-seconds / wall seconds of the runs phase, and how many ran at
once). Quality metrics must be identical between the two. On a shared machine wall times follow the
others' load: the 1-minute load average is printed before and after.

    python benchmarks/sweep_overhead.py [--frames 30] [--resolution 640x360] [--num-cpus N]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from stereotrack.sweep.backends import render_serial
from stereotrack.sweep.driver import _synths, run_sweep
from stereotrack.sweep.spec import parse_spec


def spec(frames: int, resolution: str) -> dict[str, Any]:
    return {
        "name": "overhead",
        "base": {"tracker": "classical", "frames": frames, "resolution": resolution, "prompts": "gt"},
        "grid": {
            "scenario": ["apple", "bottle", "fruit-1", "cup-dark"],
            "refine": ["none", "plane"],
            "seed": [0, 1],
        },
        "eval": ["seg", "depth", "timing"],
        "resources": {"cpus": 1, "retries": 1},
        "table": {
            "rows": ["scenario"],
            "columns": ["refine"],
            "metrics": ["iou", "biou", "depth_obj_mae_mm"],
        },
    }


def _ms(values: list[float]) -> str:
    return f"{1e3 * statistics.mean(values):.1f} ms (max {1e3 * max(values):.1f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--resolution", default="640x360")
    ap.add_argument("--num-cpus", type=int, help="CPUs the local Ray offers (default: all cores)")
    args = ap.parse_args()
    sweep = parse_spec(spec(args.frames, args.resolution))
    runs = sweep.expand()
    root = Path(tempfile.mkdtemp(prefix="sweep-overhead-"))
    load0 = os.getloadavg()[0]
    try:
        t = time.perf_counter()
        render_serial(list(_synths(runs).values()), root / "serial" / "recordings")
        render_s = time.perf_counter() - t
        shutil.copytree(root / "serial" / "recordings", root / "ray" / "recordings")
        serial = run_sweep(sweep, root / "serial", ray="none", progress=False)
        local = run_sweep(sweep, root / "ray", ray="local", progress=False, num_cpus=args.num_cpus)
        records = _records(root / "ray")
        serial_records = _records(root / "serial")
    finally:
        shutil.rmtree(root, ignore_errors=True)

    def quality(r: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in r["metrics"].items() if not k.startswith(("fps", "ms_"))}

    same = all(quality(a) == quality(b) for a, b in zip(serial["runs"], local["runs"], strict=True))
    failed = len(serial["failed"]) + len(local["failed"])
    st, lt = serial["timing"], local["timing"]
    run_s = [r["duration_s"] for r in records]
    start = [r["started"] - r["submitted"] for r in records]
    transfer = [r["received"] - r["finished"] for r in records]
    write = [r["write_s"] for r in records]
    agg = lt["aggregate_s"] / len(records)
    per_run = [s + x + w + agg for s, x, w in zip(start, transfer, write, strict=True)]
    share = [o / d for o, d in zip(per_run, run_s, strict=True)]
    cores = os.cpu_count()
    ray_start = lt.get("ray_start_s", 0.0)
    busy = sum(run_s) / lt["runs_s"]  # mean number of runs in progress during the runs phase
    events = sorted([(r["started"], 1) for r in records] + [(r["finished"], -1) for r in records])
    at_once = peak = 0
    for _, step in events:
        at_once += step
        peak = max(peak, at_once)
    pids = len({(r["node"], r["pid"]) for r in records})
    used = sorted({json.dumps(r.get("threads_used", {}), sort_keys=True) for r in records})
    used_serial = sorted({json.dumps(r.get("threads_used", {}), sort_keys=True) for r in serial_records})
    ray_total = lt["total_s"]
    print(
        f"16-run sweep, {args.resolution}, {args.frames} frames per run, {cores} cores, load average "
        f"{load0:.1f} before / {os.getloadavg()[0]:.1f} after; recordings rendered once: {render_s:.1f} s\n"
    )
    print("| | serial (--ray none) | Ray (--ray local) |")
    print("|---|---:|---:|")
    print(f"| runs phase (16 runs) | {st['runs_s']:.1f} s | {lt['runs_s']:.1f} s |")
    print(f"| Ray start (once; not in the runs phase) | - | {ray_start:.1f} s |")
    print(f"| sweep total (incl. Ray start, aggregation) | {st['total_s']:.1f} s | {ray_total:.1f} s |")
    serial_run = statistics.mean(r["duration_s"] for r in serial_records)
    print(f"| mean run time | {serial_run:.2f} s | {statistics.mean(run_s):.2f} s |")
    print(
        f"| threads per run (set; used, read back) | {cores}; {', '.join(used_serial)} | 1; {', '.join(used)} |"
    )
    print(f"| runs in parallel (mean busy; peak; worker processes) | 1 | {busy:.2f}; {peak}; {pids} |")
    print(f"| speed-up of the runs phase | 1.00x | {st['runs_s'] / lt['runs_s']:.2f}x |")
    print(f"| speed-up of the whole sweep | 1.00x | {st['total_s'] / ray_total:.2f}x |")
    print()
    print("| Ray overhead per run | mean (max) |")
    print("|---|---:|")
    print(f"| task start (submit -> run starts) | {_ms(start)} |")
    print(f"| data transfer (run ends -> record at driver) | {_ms(transfer)} |")
    print(f"| writing the run's record | {_ms(write)} |")
    print(f"| aggregation (tables / 16) | {1e3 * agg:.1f} ms |")
    print(f"| total per run | {_ms(per_run)} |")
    print(
        f"| share of the run's time | {100 * statistics.mean(share):.2f} % (max {100 * max(share):.2f} %) |"
    )
    print(
        f"| Ray's one-time start shared over the 16 runs | {1e3 * ray_start / len(records):.0f} ms per run |"
    )
    print()
    print(
        f"per-run overhead <= 5 % of a run: {statistics.mean(share) <= 0.05}; Ray sweep (incl. its start) "
        f"no slower than serial: {ray_total <= st['total_s']}; identical quality metrics serial vs Ray: "
        f"{same}; failed runs: {failed}"
    )


def _records(folder: Path) -> list[dict[str, Any]]:
    """The driver's records (with the time it took to write each one's result file)."""
    return json.loads((folder / "summary.json").read_text())["records"]


if __name__ == "__main__":
    main()
