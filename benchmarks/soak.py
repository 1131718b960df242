"""Soak test: a long run must keep flat memory and flat latency (issue #13, "Long runs").

    python benchmarks/soak.py                         # 10,000 frames at 320x180 (the README figure)
    python benchmarks/soak.py --frames 2000 --depth gt --json

A short synthetic recording (``--loop`` frames of synth:apple at 320x180, rendered once into memory)
is replayed in a loop as one endless stream with increasing frame indices, through the classical
tracker and full-frame SGBM (``--depth``) with the run-folder sink on (masks and results.jsonl
written to a temporary folder, on the real disk). The source costs nothing, so the run measures the
pipeline and the recorder. Every ``--every`` frames: RSS (/proc/self/statm), the mean per-frame
latency (wall time of ``next(pipeline)``) over the window and the process CPU time per frame (all
threads; on a shared machine wall latency follows the load, CPU time much less). After ``--warmup`` frames, RSS growth is
the least-squares slope of RSS over frames (MB per 10,000 frames; robust to allocator jitter that
a first/last difference would pick up), and latency drift is the ratio of the last window's mean to
the first post-warm-up window's. The issue's targets: growth < 1 MB per 10,000 frames, latency flat.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from stereotrack.frame import StereoFrame


class LoopSource:
    """``frames`` replayed over and over as one recording-like stream of ``total`` frames."""

    is_live = False

    def __init__(self, frames: list[StereoFrame], total: int, fps: float = 30.0) -> None:
        self.frames, self.total, self.fps = frames, total, fps
        self.camera = frames[0].camera

    def __len__(self) -> int:
        return self.total

    def __iter__(self) -> Iterator[StereoFrame]:
        n = len(self.frames)
        for i in range(self.total):
            k = i % (2 * n - 2) if n > 1 else 0  # forth and back: the object never jumps
            base = self.frames[k if k < n else 2 * n - 2 - k]
            yield dataclasses.replace(base, index=i, timestamp=i / self.fps)

    def close(self) -> None:
        """Nothing to release."""


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def soak(frames: int, loop: int, depth: str, every: int, warmup: int, out: Path) -> dict[str, Any]:
    from stereotrack.pipeline import Pipeline, PipelineConfig
    from stereotrack.sinks.recorder import RunRecorder
    from stereotrack.sources.synthetic import SynthConfig, SyntheticSource

    with SyntheticSource(SynthConfig(scenario="apple", frames=loop, resolution=(320, 180))) as synth:
        clip = list(synth)
    masks = clip[0].gt.masks if clip[0].gt is not None else None
    assert masks is not None and (masks == 1).any(), "synth:apple frame 0 shows object 1"
    ys, xs = np.nonzero(masks == 1)
    box = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
    source = LoopSource(clip, frames)
    recorder = RunRecorder(out, {"benchmark": "soak"})
    pipeline = Pipeline(PipelineConfig(depth=depth), source=source, sinks=[recorder])
    pipeline.add_prompt(1, box=box, label="apple")
    samples: list[dict[str, float]] = []
    window: list[float] = []
    cpu0 = time.process_time()
    it = iter(pipeline)
    t_start = time.perf_counter()
    for i in range(frames):
        t = time.perf_counter()
        next(it)
        window.append((time.perf_counter() - t) * 1e3)
        if (i + 1) % every == 0:
            cpu = time.process_time()
            samples.append(
                {
                    "frame": i + 1,
                    "rss_mb": rss_mb(),
                    "latency_ms": float(np.mean(window)),
                    "cpu_ms": (cpu - cpu0) * 1e3 / every,
                }
            )
            window, cpu0 = [], cpu
    wall = time.perf_counter() - t_start
    pipeline.close()
    post = [s for s in samples if s["frame"] > warmup]
    x = np.array([s["frame"] for s in post], float)
    y = np.array([s["rss_mb"] for s in post], float)
    slope = float(np.polyfit(x, y, 1)[0]) if len(post) > 1 else float("nan")
    return {
        "frames": frames,
        "resolution": "320x180",
        "depth": depth,
        "warmup": warmup,
        "fps": frames / wall,
        "rss_mb_at_warmup": post[0]["rss_mb"] if post else None,
        "rss_mb_end": samples[-1]["rss_mb"],
        "rss_growth_mb_per_10k": slope * 10_000,
        "rss_growth_mb_first_to_last": (post[-1]["rss_mb"] - post[0]["rss_mb"]) if post else None,
        "latency_ms_first": post[0]["latency_ms"] if post else None,
        "latency_ms_last": post[-1]["latency_ms"] if post else None,
        "latency_drift": (post[-1]["latency_ms"] / post[0]["latency_ms"]) if post else None,
        "cpu_ms_first": post[0]["cpu_ms"] if post else None,
        "cpu_ms_last": post[-1]["cpu_ms"] if post else None,
        "cpu_ms_slope_per_10k": float(np.polyfit(x, [s["cpu_ms"] for s in post], 1)[0]) * 10_000
        if len(post) > 1
        else None,
        "results_lines": sum(1 for _ in (out / "results.jsonl").open()),
        "samples": samples,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--loop", type=int, default=30, help="frames of the looped clip")
    ap.add_argument("--depth", default="sgbm", help="depth backend (default sgbm; gt: no depth cost)")
    ap.add_argument("--every", type=int, default=500, help="sample RSS and latency every N frames")
    ap.add_argument("--warmup", type=int, default=1000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if not (args.frames > args.warmup + 2 * args.every and args.every > 0 and args.loop >= 2):
        ap.error("need --frames > --warmup + 2 * --every, --every > 0 and --loop >= 2")
    with tempfile.TemporaryDirectory(prefix="stereotrack-soak-") as tmp:
        r = soak(args.frames, args.loop, args.depth, args.every, args.warmup, Path(tmp) / "run")
    if args.json:
        print(json.dumps(r, indent=1))
        return 0
    print(
        f"soak: {r['frames']} frames at {r['resolution']}, classical tracker, depth {r['depth']}, run folder on"
    )
    print(
        "| frame | RSS MB | latency ms (window mean) | CPU ms per frame (all threads) |\n|---:|---:|---:|---:|"
    )
    for s in r["samples"]:
        print(f"| {s['frame']} | {s['rss_mb']:.2f} | {s['latency_ms']:.2f} | {s['cpu_ms']:.2f} |")
    print(
        f"\nRSS growth after {r['warmup']} warm-up frames: {r['rss_growth_mb_per_10k']:+.2f} MB per 10,000 "
        f"frames (slope; first-to-last {r['rss_growth_mb_first_to_last']:+.2f} MB); latency "
        f"{r['latency_ms_first']:.2f} -> {r['latency_ms_last']:.2f} ms ({r['latency_drift']:.2f}x), CPU per "
        f"frame {r['cpu_ms_first']:.2f} -> {r['cpu_ms_last']:.2f} ms (slope {r['cpu_ms_slope_per_10k']:+.2f} ms "
        "per 10,000 frames); "
        f"{r['fps']:.1f} FPS; {r['results_lines']} results lines"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
