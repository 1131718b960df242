"""Detector latency on this CPU: full-size random GroundingDINO-tiny and OWLv2-base at 480p and 800p.

Random weights have the published architectures (stereotrack.detect.testing, size="full"), so the
timing is the real cost without downloading anything. GroundingDINO resizes the frame so its short side
is 480 or 800 px (its default is 800); OWLv2 always pads to a square and resizes to 960x960, so for it the
frame size only changes preprocessing. Each cell: one warm-up, then --runs timed ``detect`` calls
(preprocessing + model + post-processing) on a 16:9 frame, text "apple. single banana.".

    python benchmarks/detector_latency.py            # ~2-3 min on 2 cores
    python benchmarks/detector_latency.py --runs 1 --json
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import sys
import time

import numpy as np
import torch

from stereotrack.detect.grounding_dino import GroundingDinoDetector
from stereotrack.detect.owlv2 import Owlv2Detector
from stereotrack.detect.testing import grounding_dino_parts, owlv2_parts

TEXT = "apple. single banana."
FRAMES = {"480p": (854, 480), "800p": (1422, 800)}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _measure(
    model: torch.nn.Module, detect, rgb: np.ndarray, runs: int
) -> tuple[tuple[int, int], list[float], list[float]]:  # type: ignore[no-untyped-def]
    """(model input h, w), wall ms and process CPU s per timed run; the first call is the warm-up."""
    seen: list[tuple[int, int]] = []
    hook = model.register_forward_pre_hook(
        lambda _m, _a, kw: seen.append(tuple(kw["pixel_values"].shape[-2:])), with_kwargs=True
    )
    detect(rgb, TEXT)  # warm-up (first call allocates) and records the model input size
    hook.remove()
    wall, cpu = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        detect(rgb, TEXT)
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append(time.process_time() - c0)
    return seen[0], wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=2, help="timed runs per cell after one warm-up (default 2)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON instead of a table")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    rows = []

    t0 = time.perf_counter()
    gd_parts = grounding_dino_parts("full")
    _log(f"built GroundingDINO in {time.perf_counter() - t0:.0f} s")
    n_gd = sum(p.numel() for p in gd_parts[0].parameters())
    for name, (w, h) in FRAMES.items():
        det = GroundingDinoDetector.from_parts(*gd_parts, shortest_edge=h, longest_edge=1333)
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        hw, ms, cpu = _measure(det.model, det.detect, rgb, args.runs)
        rows.append(("grounding-dino (tiny, Swin-T)", n_gd, name, f"{w}x{h}", f"{hw[1]}x{hw[0]}", ms, cpu))
        _log(f"grounding-dino {name}: {[round(m) for m in ms]} ms")
    del gd_parts, det
    gc.collect()

    t0 = time.perf_counter()
    owl_parts = owlv2_parts("full")
    _log(f"built OWLv2 in {time.perf_counter() - t0:.0f} s")
    n_owl = sum(p.numel() for p in owl_parts[0].parameters())
    det = Owlv2Detector.from_parts(*owl_parts)
    for name, (w, h) in FRAMES.items():
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        hw, ms, cpu = _measure(det.model, det.detect, rgb, args.runs)
        rows.append(("owlv2 (base, ViT-B/16)", n_owl, name, f"{w}x{h}", f"{hw[1]}x{hw[0]}", ms, cpu))
        _log(f"owlv2 {name}: {[round(m) for m in ms]} ms")

    load = os.getloadavg()[0]
    if args.json:
        keys = ("detector", "params", "frame", "frame_px", "model_input_px", "wall_ms", "cpu_s")
        out = {
            "load_avg_1min": load,
            "threads": args.threads,
            "rows": [dict(zip(keys, r, strict=True)) for r in rows],
        }
        print(json.dumps(out, indent=1))
        return
    print(
        f"torch {torch.__version__}, {args.threads} threads, {args.runs} timed run(s) after 1 warm-up, "
        f"text {TEXT!r}, 1-min load average {load:.1f} on {os.cpu_count()} cores"
    )
    print("cpu s = process CPU time per call (all threads); wall well above cpu s / threads means other load")
    print(
        f"| {'detector':<30} | {'params':>6} | {'frame':<14} | {'model input':<11} | {'median ms':>9} "
        f"| {'min ms':>7} | {'cpu s':>5} |"
    )
    print(f"|{'-' * 32}|{'-' * 8}|{'-' * 16}|{'-' * 13}|{'-' * 11}|{'-' * 9}|{'-' * 7}|")
    for det_name, n, frame, px, inp, ms, cpu in rows:
        print(
            f"| {det_name:<30} | {n / 1e6:>5.0f}M | {frame + ' ' + px:<14} | {inp:<11} | "
            f"{statistics.median(ms):>9.0f} | {min(ms):>7.0f} | {statistics.median(cpu):>5.1f} |"
        )


if __name__ == "__main__":
    main()
