"""ROS I/O cost per frame: reading a ZED-style bag, building the ROS 2 messages, the MCAP sink.

A textured stereo pair with depth at the chosen resolution is written as a ZED-wrapper-style bag
(bgra8 images, 32FC1 depth, camera infos) in sqlite3 and MCAP storage; ``read`` is the bag source's
time per delivered StereoFrame (deserialize + pair + convert). A FrameResult with ``--objects``
square masks is then converted (``messages``: every channel's message + CDR serialization), written
to an MCAP file (``mcap sink``, per chunk compression, on the calling thread: in a run this work
happens on the sink's own thread). (The Foxglove sink costs ``messages`` for the
channels a client subscribes to, nothing without one.) Wall-clock medians over ``--frames``; take them as indications on a shared machine.

    python benchmarks/ros_io.py                       # 1280x720, 30 frames, 3 objects
    python benchmarks/ros_io.py --width 640 --height 360 --frames 10
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from ros_helpers import ZED, write_bag
from stereotrack import FrameResult, StereoCamera, StereoFrame, ros_codec
from stereotrack.sinks import ros_msgs
from stereotrack.sinks.mcap_sink import McapSink
from stereotrack.sources.bag import open_bag


def frames(cam: StereoCamera, n: int) -> list[StereoFrame]:
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (cam.height, cam.width, 3), dtype=np.uint8)
    depth = np.full((cam.height, cam.width), 0.8, np.float32)
    return [StereoFrame(left, np.roll(left, -8, axis=1), cam, i, i / 30, depth=depth) for i in range(n)]


def result_of(frame: StereoFrame, n_obj: int) -> FrameResult:
    h, w = frame.camera.height, frame.camera.width
    masks = np.zeros((n_obj, h, w), bool)
    for k in range(n_obj):
        s = h // 5
        masks[k, s : 2 * s, (k + 1) * s : (k + 2) * s] = True
    ids = np.arange(1, n_obj + 1)
    return FrameResult(
        index=frame.index,
        timestamp=frame.timestamp,
        ids=ids,
        labels=[f"obj{i}" for i in ids],
        masks=masks,
        scores=np.ones(n_obj),
        present=np.ones(n_obj, bool),
        depth=frame.depth,
        centroids_m=np.tile([0.0, 0.0, 0.8], (n_obj, 1)),
        extents_m=np.full((n_obj, 3), 0.05),
        frame=frame,
    )


def median_ms(fn, items) -> tuple[float, float]:
    """(median wall ms, mean process CPU ms) per item: CPU time is steadier on a shared machine."""
    fn(items[0])  # warm-up (lazy imports, first allocations), not timed
    times = []
    c0 = time.process_time()
    for item in items:
        t = time.perf_counter()
        fn(item)
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times), (time.process_time() - c0) * 1e3 / len(items)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=720)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--objects", type=int, default=3)
    args = ap.parse_args()
    cam = StereoCamera.from_fov(args.width, args.height, 0.9 * args.width, 0.12)
    fs = frames(cam, args.frames)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for storage in ("sqlite3", "mcap"):
            bag = write_bag(Path(tmp) / storage, fs, ZED, storage)
            src = open_bag(str(bag))
            it = iter(src)
            t, c0 = time.perf_counter(), time.process_time()
            n = max(1, sum(1 for _ in it))
            rows.append(
                (
                    f"read ({storage} bag)",
                    ((time.perf_counter() - t) * 1e3 / n, (time.process_time() - c0) * 1e3 / n),
                )
            )
            src.close()
        results = [result_of(f, args.objects) for f in fs]
        rows.append(
            (
                "messages (all channels + CDR)",
                median_ms(
                    lambda r: [ros_codec.serialize(m) for _, m in ros_msgs.result_messages(r)], results
                ),
            )
        )
        for codec in ("zstd", "lz4", "none"):
            sink = McapSink(Path(tmp) / f"{codec}.mcap", compression=codec, background=False)
            rows.append((f"mcap sink convert + write ({codec})", median_ms(sink.write, results)))
            sink.close()
        size_mb = (Path(tmp) / "zstd.mcap").stat().st_size / 1e6
    print(
        f"{args.width}x{args.height}, {args.frames} frames, {args.objects} objects; zstd MCAP {size_mb / args.frames:.2f} MB/frame"
    )
    print(f"| {'step':<34} | wall ms/frame (median) | CPU ms/frame |\n|{'-' * 36}|---:|---:|")
    for name, (ms, cpu) in rows:
        print(f"| {name:<34} | {ms:8.1f} | {cpu:8.1f} |")


if __name__ == "__main__":
    main()
