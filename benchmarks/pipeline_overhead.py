"""Pipeline overhead per frame: everything except the tracker's model, the stereo matcher, refinement
and sinks (queues, copies, FrameResult assembly, 3-D objects, bookkeeping).

A zero-cost tracker returns precomputed masks and the depth backend returns precomputed depth, so the
per-frame wall time left over is the pipeline's own cost. Prints a table per resolution and object count.

    python benchmarks/pipeline_overhead.py [--frames 60] [--resolutions 1280x720,1920x1080] [--objects 1,2,3]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator

import numpy as np

from stereotrack import StereoCamera, StereoFrame
from stereotrack.pipeline import Pipeline, PipelineConfig
from stereotrack.track.base import TrackOutput


class FixedTracker:
    """Returns the same masks every frame: no model cost."""

    def __init__(self, masks: np.ndarray) -> None:
        self.masks = masks
        self.ids = np.arange(1, len(masks) + 1)

    object_ids = property(lambda self: self.ids.tolist())

    def add_object(self, obj_id: int, **_: object) -> None: ...

    def remove_object(self, obj_id: int) -> None: ...

    def reset(self) -> None: ...

    def step(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> TrackOutput:
        n = len(self.ids)
        return TrackOutput(self.ids, self.masks, np.ones(n), np.full(n, np.nan), np.ones(n, bool))


class FixedDepth:
    def __init__(self, depth: np.ndarray) -> None:
        self.depth = depth

    def estimate(self, frame: StereoFrame) -> np.ndarray:
        return self.depth


class MemorySource:
    is_live = False

    def __init__(self, camera: StereoCamera, frames: int) -> None:
        self.camera, self.frames = camera, frames
        rng = np.random.default_rng(0)
        self.left = rng.integers(0, 256, (camera.height, camera.width, 3), dtype=np.uint8)

    def __len__(self) -> int:
        return self.frames

    def __iter__(self) -> Iterator[StereoFrame]:
        for i in range(self.frames):
            yield StereoFrame(self.left, self.left, self.camera, index=i, timestamp=i / 30)

    def close(self) -> None: ...


def scene(w: int, h: int, n_objects: int) -> tuple[np.ndarray, np.ndarray]:
    """Depth of a table at ~0.5 m with 20 % holes, and n ~50k-px (at 720p) disc masks."""
    rng = np.random.default_rng(1)
    depth = np.full((h, w), 0.5, np.float32) + rng.normal(0, 0.002, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.2] = np.nan
    yy, xx = np.mgrid[0:h, 0:w]
    r = 126 * w / 1280  # pi * 126^2 ~ 50k px at 1280x720
    masks = np.stack(
        [(xx - w * (i + 1) / (n_objects + 1)) ** 2 + (yy - h / 2) ** 2 < r**2 for i in range(n_objects)]
    )
    return depth, masks


def measure(w: int, h: int, n_objects: int, frames: int) -> dict[str, float]:
    cam = StereoCamera.from_fov(w, h, 700.0 * w / 1280, 0.063)
    depth, masks = scene(w, h, n_objects)
    pipe = Pipeline(
        PipelineConfig(),
        source=MemorySource(cam, frames),
        tracker=FixedTracker(masks),
        depth=FixedDepth(depth),
    )
    stamps, stages = [], {}
    for r in pipe:
        stamps.append(time.perf_counter())
        for k, v in r.timings_ms.items():
            stages.setdefault(k, []).append(v)
    warm = 5
    per_frame = np.diff(stamps[warm:]) * 1e3
    excluded = np.array(stages["track"]) + np.array(stages["depth"]) + np.array(stages["refine"])
    return {
        "frame_ms": float(np.median(per_frame)),
        "overhead_ms": float(np.median(per_frame - excluded[warm + 1 :])),
        "3d_ms": float(np.median(stages["3d"][warm:])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--resolutions", default="1280x720,1920x1080")
    ap.add_argument("--objects", default="1,2,3")
    args = ap.parse_args()
    print("| resolution | objects | frame ms (median) | overhead ms | of which 3-D ms |")
    print("|---|---|---|---|---|")
    for res in args.resolutions.split(","):
        w, h = (int(v) for v in res.split("x"))
        for n in (int(v) for v in args.objects.split(",")):
            m = measure(w, h, n, args.frames)
            print(f"| {w}x{h} | {n} | {m['frame_ms']:.2f} | {m['overhead_ms']:.2f} | {m['3d_ms']:.2f} |")


if __name__ == "__main__":
    main()
