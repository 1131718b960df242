"""CPU per frame of the run-folder recorder (the sink thread's work) at 1280x720 with 3 objects: the
full-frame encoders it used before (pycocotools' encode of a Fortran copy of each whole mask,
``FrameResult.instance_map``) against the box-wise ones (``sinks/mask_codec.py``), interleaved in one
process (round-robin blocks, the same frames for both), then what each part of a frame costs and the
mask PNG's CPU / size at other zlib settings.

Synthetic tracker-like masks (ellipses 180-420 px tall, ragged edges: 30 % of a 5 px band flipped) moving across the frame;
``--depth``: a camera-like full depth map saved too (``--save-depth``; ``encode_depth`` before / now). process_time of the writing
thread, so other processes' load inflates it only through shared caches; files go to a temp folder.

    python benchmarks/recorder_cpu.py [--frames 60] [--block 10] [--depth]
    python benchmarks/recorder_cpu.py --pipeline [--frames 40] [--reps 4] [--variant gt]

``--pipeline``: end to end instead, realtime_cpu.py's pipeline (synth:fruit-1, 1280x720, 3 objects,
classical tracker, run-folder sink on; ``--variant`` gt = camera depth, or sgbm-roi) with the
recorder's encoders before and now, whole runs alternating (not frame by frame: a frame's write runs
on the sink thread during the next frame, so it would land in the other run's time): FPS, process CPU
ms per frame, and the recorder's own CPU on its sink thread (thread_time around ``write``).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from pycocotools import mask as mask_utils

from stereotrack.formats import encode_depth, read_uint16
from stereotrack.frame import FrameResult
from stereotrack.safe_io import encode_image, strict_dumps
from stereotrack.sinks import mask_codec, png16, recorder
from stereotrack.sinks.recorder import RunRecorder

W, H = 1280, 720


def _result(i: int, rng: np.random.Generator, depth: bool) -> FrameResult:
    masks = np.zeros((3, H, W), dtype=np.uint8)
    for k, (cx, cy, r) in enumerate([(300, 360, 120), (640, 400, 160), (1000, 300, 90)]):
        cv2.ellipse(masks[k], (cx + 6 * i % 200, cy + 2 * i % 40), (r, int(r * 1.3)), 15.0 * k, 0, 360, 1, -1)
    kernel = np.ones((5, 5), np.uint8)
    band = np.stack([cv2.dilate(mk, kernel) ^ cv2.erode(mk, kernel) for mk in masks]).astype(bool)
    m = masks.astype(bool) ^ (band & (rng.random((3, H, W)) < 0.3))  # ragged edges
    d = None
    if depth:
        yy, xx = np.mgrid[0:H, 0:W]  # a tilted table with 2 mm noise, 5 % holes
        d = (0.6 + 0.4 * yy / H + 0.05 * xx / W + 0.002 * rng.standard_normal((H, W))).astype(np.float32)
        d[rng.random((H, W)) < 0.05] = np.nan
    return FrameResult(
        index=i, timestamp=i / 30, ids=np.array([1, 2, 3]), labels=["a", "b", "c"], masks=m,
        present=np.ones(3, bool), depth=d,
    )  # fmt: skip


def _full_frame_rle(mask: np.ndarray, box: Any = None) -> dict[str, Any]:
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(s) for s in rle["size"]], "counts": rle["counts"].decode("ascii")}


def _full_frame_map(ids: np.ndarray, masks: np.ndarray, shape: tuple[int, int], boxes: Any) -> np.ndarray:
    out = np.zeros(shape, dtype=np.uint16)
    for obj_id, m in zip(ids, masks, strict=True):
        out[m] = obj_id
    return out


def _old_encode_depth(depth: np.ndarray, depth_scale: float = 0.001) -> np.ndarray:
    units = np.asarray(depth, dtype=np.float64) / depth_scale
    units = np.where(np.isfinite(units) & (units > 0), np.rint(units), 0)
    return np.clip(units, 0, 65535).astype(np.uint16)


def _cv2_png(img: np.ndarray, bands: Any) -> bytes:
    return encode_image(Path("x.png"), img)


ENCODERS: dict[str, tuple[Callable[..., Any], ...]] = {  # RLE, instance map, mask PNG, depth units
    "full frame (before)": (_full_frame_rle, _full_frame_map, _cv2_png, _old_encode_depth),
    "boxes, cv2 PNG": (mask_codec.mask_to_rle, mask_codec.instance_map, _cv2_png, encode_depth),
    "boxes, banded PNG (now)": (
        mask_codec.mask_to_rle,
        mask_codec.instance_map,
        png16.encode_png16,
        encode_depth,
    ),
}


class _TimedRecorder(RunRecorder):
    """A recorder using one ENCODERS entry, noting its sink-thread CPU per frame (one pipeline at a time)."""

    def __init__(self, *args: Any, encoders: str, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.encoders, self.cpu_ms = ENCODERS[encoders], []  # type: list[float]

    def write(self, result: FrameResult) -> None:
        recorder.mask_to_rle, recorder.instance_map = self.encoders[:2]  # type: ignore[assignment]
        recorder.encode_png16, recorder.encode_depth = self.encoders[2:]  # type: ignore[assignment]
        t0 = time.thread_time()
        super().write(result)
        self.cpu_ms.append((time.thread_time() - t0) * 1e3)


def pipeline_ab(frames_n: int, variant: str, reps: int) -> None:
    import realtime_cpu as rt  # benchmarks/ is this script's folder

    from stereotrack.eval.bench import MemorySource, prompt_boxes
    from stereotrack.pipeline import Pipeline, PipelineConfig, PromptSpec

    warmup = 2
    frames = rt.render("fruit-1", frames_n + warmup, (W, H))
    prompts = prompt_boxes(frames[0], 3)
    names = ["full frame (before)", "boxes, banded PNG (now)"]
    cfg = PipelineConfig(
        source="bench:memory",
        tracker="classical",
        prompts=tuple(PromptSpec(obj_id=i, box=b) for i, b in prompts),
    )
    fps: dict[str, list[float]] = {n: [] for n in names}
    cpu: dict[str, list[float]] = {n: [] for n in names}
    rec_cpu: dict[str, list[float]] = {n: [] for n in names}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(reps):
            for k, n in enumerate(names if rep % 2 == 0 else names[::-1]):
                rec = _TimedRecorder(Path(tmp) / f"run{k}", {}, encoders=n, overwrite=True)
                depth = rt.make_depth(variant, frames[0].camera)
                pipe = Pipeline(cfg, source=MemorySource(frames), depth=depth, sinks=[rec])
                it = iter(pipe)
                for _ in range(warmup):
                    next(it)
                t0, c0 = time.perf_counter(), time.process_time()
                done = sum(1 for _ in it)
                pipe.close()  # the last frame's write included
                fps[n].append(done / (time.perf_counter() - t0))
                cpu[n].append((time.process_time() - c0) * 1e3 / done)
                rec_cpu[n].extend(rec.cpu_ms[warmup:])
    print(f"end to end, synth:fruit-1 {W}x{H}, 3 objects, classical tracker, depth {variant}, run-folder sink on "
          f"(overlapped loop, the recorder on its sink thread); {frames_n} timed frames after {warmup}, "
          f"{reps} runs each alternating (ABBA...), medians over runs")  # fmt: skip
    print(
        f"{'recorder encoders':24s} {'FPS':>6s} {'process CPU ms/frame':>21s} {'recorder CPU ms (sink thread)':>30s}"
    )
    for n in names:
        print(
            f"{n:24s} {statistics.median(fps[n]):6.1f} {statistics.median(cpu[n]):21.1f} "
            f"{statistics.mean(rec_cpu[n]):30.2f}"
        )


def _cpu_ms(fn: Callable[[], Any], reps: int) -> float:
    t0 = time.process_time()
    for _ in range(reps):
        fn()
    return (time.process_time() - t0) / reps * 1e3


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=60, help="frames per encoder")
    ap.add_argument("--block", type=int, default=10, help="frames per interleaved block")
    ap.add_argument("--depth", action="store_true", help="save a full depth map per frame as well")
    ap.add_argument("--pipeline", action="store_true", help="end to end through the pipeline instead")
    ap.add_argument("--variant", default="gt", choices=("gt", "sgbm-roi"), help="--pipeline: depth")
    ap.add_argument("--reps", type=int, default=4, help="--pipeline: runs per encoder set")
    args = ap.parse_args(argv)
    if args.pipeline:
        pipeline_ab(args.frames, args.variant, args.reps)
        return 0
    rng = np.random.default_rng(0)
    results = [_result(i, rng, args.depth) for i in range(args.frames)]
    cpu: dict[str, list[float]] = {name: [] for name in ENCODERS}
    with tempfile.TemporaryDirectory() as tmp:
        recs = {
            name: RunRecorder(Path(tmp) / f"run{k}", {}, save_depth=args.depth)
            for k, name in enumerate(ENCODERS)
        }
        for start in range(0, args.frames, args.block):
            for name, (rle, imap, png, units) in ENCODERS.items():
                recorder.mask_to_rle, recorder.instance_map = rle, imap  # type: ignore[assignment]
                recorder.encode_png16, recorder.encode_depth = png, units  # type: ignore[assignment]
                for r in results[start : start + args.block]:
                    t0 = time.process_time()
                    recs[name].write(r)
                    cpu[name].append((time.process_time() - t0) * 1e3)
        for rec in recs.values():
            rec.close()
        runs = [Path(tmp) / f"run{k}" for k in range(len(ENCODERS))]
        lines_same = all(
            (r / "results.jsonl").read_bytes() == (runs[0] / "results.jsonl").read_bytes() for r in runs
        )
        depth_same = all(
            (r / "depth" / f"{i:06d}.png").read_bytes() == (runs[0] / "depth" / f"{i:06d}.png").read_bytes()
            for r in runs
            for i in range(args.frames if args.depth else 0)
        )
        masks_same = all(
            np.array_equal(
                read_uint16(r / "masks" / f"{i:06d}.png"), read_uint16(runs[0] / "masks" / f"{i:06d}.png")
            )
            for r in runs
            for i in range(args.frames)
        )
        sizes = {
            name: sum(f.stat().st_size for f in (r / "masks").iterdir()) / args.frames
            for name, r in zip(ENCODERS, runs, strict=True)
        }
    print(f"recorder write(), {W}x{H}, 3 objects{', depth saved' if args.depth else ''}, {args.frames} frames "
          f"each, interleaved blocks of {args.block}; results.jsonl byte-identical: {lines_same}, mask PNGs "
          f"decode identical: {masks_same}{f', depth PNGs byte-identical: {depth_same}' if args.depth else ''}")  # fmt: skip
    print(f"{'encoders':24s} {'CPU ms/frame median':>20s} {'mean':>8s} {'mask PNG bytes':>15s}")
    for name, v in cpu.items():
        print(f"{name:24s} {statistics.median(v):20.2f} {statistics.mean(v):8.2f} {sizes[name]:15.0f}")

    r = results[0]
    boxes = r.bboxes_xyxy()
    assert r.masks is not None
    imap = r.instance_map()
    reps = 20
    parts = {
        "boxes (FrameResult.bboxes_xyxy)": lambda: r.bboxes_xyxy(),
        "RLE x3, full frame": lambda: [_full_frame_rle(m) for m in r.masks],  # type: ignore[union-attr]
        "RLE x3, from boxes": lambda: [
            mask_codec.mask_to_rle(m, b) for m, b in zip(r.masks, boxes, strict=True)
        ],  # type: ignore[arg-type]
        "instance map, full frame": lambda: r.instance_map(),
        "instance map, from boxes": lambda: mask_codec.instance_map(r.ids, r.masks, r.shape, boxes),
        "mask PNG encode (cv2 default)": lambda: cv2.imencode(".png", imap),
        "mask PNG encode (banded)": lambda: png16.encode_png16(imap, [(int(b[1]), int(b[3])) for b in boxes]),
        "results line (record + JSON)": lambda: strict_dumps(recorder.result_to_record(r)),
    }
    if r.depth is not None:
        depth = r.depth
        parts["encode_depth (before)"] = lambda: _old_encode_depth(depth)
        parts["encode_depth (now)"] = lambda: encode_depth(depth)
        parts["depth PNG encode (cv2 default)"] = lambda: cv2.imencode(".png", encode_depth(depth))
    print(f"\n{'part of a frame':36s} {'CPU ms':>8s}")
    for name, fn in parts.items():
        print(f"{name:36s} {_cpu_ms(fn, reps):8.2f}")

    print("\nmask PNG (uint16 instance map) at other settings; all decode to the same array")
    print(f"{'setting':44s} {'CPU ms':>8s} {'bytes':>9s}")
    settings: dict[str, list[int]] = {
        "cv2 default (level 1, SUB filter, RLE)": [],
        "level 1, no filter, default strategy": [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER,
                                                 cv2.IMWRITE_PNG_FILTER_NONE, cv2.IMWRITE_PNG_STRATEGY,
                                                 cv2.IMWRITE_PNG_STRATEGY_DEFAULT],
        "level 1, UP filter, RLE": [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER,
                                    cv2.IMWRITE_PNG_FILTER_UP, cv2.IMWRITE_PNG_STRATEGY,
                                    cv2.IMWRITE_PNG_STRATEGY_RLE],
        "level 1, adaptive filters": [cv2.IMWRITE_PNG_COMPRESSION, 1],
        "level 0 (stored), no filter": [cv2.IMWRITE_PNG_COMPRESSION, 0, cv2.IMWRITE_PNG_FILTER,
                                        cv2.IMWRITE_PNG_FILTER_NONE],
    }  # fmt: skip
    for name, params in settings.items():
        ok, buf = cv2.imencode(".png", imap, params)
        assert ok and np.array_equal(cv2.imdecode(buf, cv2.IMREAD_UNCHANGED), imap)
        print(
            f"{name:44s} {_cpu_ms(lambda p=params: cv2.imencode('.png', imap, p), reps):8.2f} {len(buf):9d}"
        )  # type: ignore[misc]
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
