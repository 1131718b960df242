"""Bounded memory over long streams (RSS), ours vs what transformers' session accumulates."""

from __future__ import annotations

import gc
import os
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")

from _oracle import Scene, Shape, box_of

from stereotrack.track.sam2 import MemoryConfig, Sam2Tracker


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def three_objects() -> Scene:
    return Scene(
        shapes=[
            Shape(40, 40, 14, 12, 0.2, 0.1, (200, 60, 60)),
            Shape(110, 50, 14, 16, -0.2, 0.1, (60, 200, 80)),
            Shape(80, 90, 18, 10, 0.1, -0.1, (70, 90, 220)),
        ]
    )


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs /proc for RSS")
def test_rss_growth_over_2000_frames(tiny_model_dir: Path) -> None:
    """(~60-100 s; the default run covers boundedness cheaply in test_sam2_memory's constant-bank-size test.)
    benchmarks/sam2_latency.py --memory N compares with transformers' session on the same stream."""
    policy = "gated"
    tracker = Sam2Tracker.from_pretrained(tiny_model_dir, memory=MemoryConfig(min_iou=0.0))
    scene = three_objects()
    frames = [scene.frame(t)[0] for t in range(50)]
    _, gt = scene.frame(0)
    for i in (1, 2, 3):
        tracker.add_object(i, box=box_of(gt[i]))
    for t in range(100):  # warm-up: banks full, allocator caches settled
        tracker.step(frames[t % 50])
    gc.collect()
    before = rss_mb()
    for t in range(2000):
        tracker.step(frames[t % 50])
    gc.collect()
    growth = rss_mb() - before
    print(f"{policy}: RSS growth over 2000 frames, 3 objects: {growth:.1f} MB")
    assert growth < 50, f"RSS grew by {growth:.1f} MB"
