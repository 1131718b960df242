"""What durability costs: the run-folder recorder and the recording writer at 320x180 with their per-frame
files and log made durable every frame, every SYNC_EVERY frames (the default) or never (close excluded).

Interleaved A/B in one process (round-robin blocks of ``--block`` frames, the same frames for every
setting) on the real disk; wall and CPU time per frame (fsync waits on the disk: wall time is the
cost that matters; on a shared machine it follows the others' I/O as well).

    python benchmarks/fsync_cost.py [--frames 300] [--block 30] [--dir PATH]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from stereotrack import safe_io
from stereotrack.camera import StereoCamera
from stereotrack.frame import FrameResult, StereoFrame
from stereotrack.sinks.recorder import RunRecorder
from stereotrack.sources.recording import RecordingWriter

W, H = 320, 180
NEVER = 10**9
SETTINGS = {  # name -> (frames between syncs, syncfs(2) allowed)
    "never (close only)": (NEVER, True),
    f"every {safe_io.SYNC_EVERY} frames (default)": (safe_io.SYNC_EVERY, True),
    "every frame": (1, True),
    "every frame, fsync per file (no syncfs)": (1, False),
}


def _result(i: int, rng: np.random.Generator) -> FrameResult:
    masks = np.zeros((2, H, W), bool)
    for k in range(2):
        x, y = 30 + 90 * k + i % 20, 40 + (i * 3) % 50
        masks[k, y : y + 60, x : x + 70] = True
    depth = rng.uniform(0.4, 1.2, (H, W)).astype(np.float32)
    return FrameResult(
        index=i, timestamp=i / 30, ids=np.array([1, 2]), labels=["a", "b"], masks=masks, depth=depth
    )


def _frame(i: int, cam: StereoCamera, rng: np.random.Generator) -> StereoFrame:
    img = rng.integers(0, 255, (H, W, 3), np.uint8)
    depth = rng.uniform(0.4, 1.2, (H, W)).astype(np.float32)
    return StereoFrame(
        index=i, timestamp=i / 30, left=img, right=np.roll(img, 4, axis=1), camera=cam, depth=depth
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=300, help="frames per setting and writer")
    ap.add_argument("--block", type=int, default=30, help="frames per interleaved block")
    ap.add_argument("--dir", type=Path, help="folder on the disk to measure (default: a temp folder there)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    cam = StereoCamera.from_fov(W, H, 70.0, 0.06)
    results = [_result(i, rng) for i in range(args.frames)]
    frames = [_frame(i, cam, rng) for i in range(args.frames)]
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        root = Path(tmp)
        writers: dict[str, dict[str, object]] = {"run folder (mask + depth PNG, results line)": {},
                                                 "recording (left, right, depth PNG, frames line)": {}}  # fmt: skip
        for name, (every, _) in SETTINGS.items():
            k = list(SETTINGS).index(name)
            rr = RunRecorder(root / f"run{k}", {}, save_depth=True)
            rr._durable.every = every
            rw = RecordingWriter(root / f"rec{k}", cam)
            rw._durable.every = every
            writers["run folder (mask + depth PNG, results line)"][name] = rr
            writers["recording (left, right, depth PNG, frames line)"][name] = rw
        syncfs = safe_io._syncfs
        has_syncfs = syncfs() is not None

        def no_syncfs() -> None:
            return None

        wall: dict[tuple[str, str], list[float]] = {}
        cpu: dict[tuple[str, str], list[float]] = {}
        for start in range(0, args.frames, args.block):
            for kind, by_setting in writers.items():
                for name, writer in by_setting.items():
                    safe_io._syncfs = syncfs if SETTINGS[name][1] else no_syncfs  # type: ignore[assignment]
                    t, c = time.perf_counter(), time.process_time()
                    for i in range(start, min(start + args.block, args.frames)):
                        if isinstance(writer, RunRecorder):
                            writer.write(results[i])
                        else:
                            writer.write(frames[i])  # type: ignore[attr-defined]
                    n = min(start + args.block, args.frames) - start
                    wall.setdefault((kind, name), []).append((time.perf_counter() - t) / n)
                    cpu.setdefault((kind, name), []).append((time.process_time() - c) / n)
        safe_io._syncfs = syncfs  # type: ignore[assignment]
        for by_setting in writers.values():
            for writer in by_setting.values():
                writer.close()  # type: ignore[attr-defined]
    print(f"{W}x{H}, {args.frames} frames per cell, interleaved blocks of {args.block}; "
          f"syncfs(2) available: {'yes' if has_syncfs else 'no (fsync per file)'}\n")  # fmt: skip
    print("| writer | durable | wall ms/frame (median block) | wall max block | CPU ms/frame |")
    print("|---|---|---:|---:|---:|")
    for kind, name in wall:
        w, c = wall[(kind, name)], cpu[(kind, name)]
        print(f"| {kind} | {name} | {1e3 * statistics.median(w):.2f} | {1e3 * max(w):.2f} | "
              f"{1e3 * statistics.mean(c):.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()
