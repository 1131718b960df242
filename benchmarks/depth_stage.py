"""The sgbm-roi depth stage alone: one after another vs side by side, same frames, interleaved.

    python benchmarks/depth_stage.py                                   # fruit-1, 1280x720, 3 objects
    python benchmarks/depth_stage.py --observe apart --objects 3       # three regions far apart
    python benchmarks/depth_stage.py --full                            # full-frame SGBM (sgbm backend)
    python benchmarks/depth_stage.py --ab right_scale=1                # defaults vs sgbm-roi.right_scale=1

Each variant gets its own ``SGBMRoiDepth`` (or ``SGBMDepth`` with ``--full``) and the same in-memory
frames of a synthetic scene; after each frame it is told where the objects are (``observe``) from the
GT masks of the ``--objects`` largest objects (``--observe gt``: 3 fruit-1 objects merge into one
region) or from boxes of their size spread across the frame (``--observe apart``: one region each).
Variants run frame by frame in turn, so load on a shared machine hits them alike. ``seq`` (the
defaults): regions, their passes and the coarse full pass one after another; ``par``: regions on 2
threads (``workers=2``), the right-view pass beside the left (``sgbm.side_by_side``), the coarse pass
beside the boxes. ``--ab KEY=VALUE,...``: instead, ``default`` (today's defaults) against ``KEY=VALUE``
(those ``SGBMRoiConfig`` fields changed), for changes that trade depth for CPU. Per variant and kind of
frame (boxes only / coarse full pass / full pass): median wall ms and mean CPU ms per frame (process
CPU, all threads), the median |z - z_gt| inside the GT masks of the observed objects (mm, where both
are known) and whether every variant's depth was bit-identical to the first's on every frame.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from stereotrack.frame import FrameResult, StereoFrame


def render(scenario: str, frames: int, resolution: tuple[int, int]) -> list[StereoFrame]:
    from stereotrack.sources.synthetic.source import SyntheticSource

    with SyntheticSource.from_spec(scenario, frames=frames, resolution=resolution) as src:
        return [src[i] for i in range(frames)]


def observations(frames: Sequence[StereoFrame], objects: int, mode: str) -> list[FrameResult]:
    """Per frame, what the tracker would report: GT masks of the ``objects`` largest, or boxes of their
    size spread evenly across the frame (``apart``)."""
    from stereotrack.eval.bench import prompt_boxes

    ids = [i for i, _ in prompt_boxes(frames[0], objects)]
    out = []
    for f in frames:
        assert f.gt is not None and f.gt.masks is not None
        masks = np.stack([f.gt.masks == i for i in ids])
        if mode == "apart":
            H, W = masks.shape[1:]
            boxes = np.zeros_like(masks)
            for k, m in enumerate(masks):
                side = max(8, int(np.sqrt(m.sum())))
                cx, cy = int((k + 0.5) * W / len(ids)), H // 2 + (k % 2 * 2 - 1) * H // 5
                boxes[k, cy - side // 2 : cy + side // 2, cx - side // 2 : cx + side // 2] = True
            masks = boxes
        present = masks.any(axis=(1, 2))
        out.append(FrameResult(f.index, 0.0, ids=np.asarray(ids, np.int64), masks=masks, present=present))
    return out


def variants(camera: Any, full: bool, ab: str | None = None) -> dict[str, Any]:
    from stereotrack.depth import SGBMConfig, SGBMDepth
    from stereotrack.depth.sgbm_roi import SGBMRoiConfig, SGBMRoiDepth

    if ab is not None:
        from stereotrack.config import options, parse_assignment

        pairs = dict(parse_assignment(kv, "--ab") for kv in ab.split(","))
        changed = options(SGBMRoiConfig, pairs, "depth_stage --ab")
        return {"default": SGBMRoiDepth(camera), ab: SGBMRoiDepth(camera, config=changed)}

    seq, par = SGBMConfig(side_by_side=False), SGBMConfig(side_by_side=True)
    if full:
        return {"seq": SGBMDepth(camera, config=seq), "par": SGBMDepth(camera, config=par)}
    return {
        "seq": SGBMRoiDepth(camera, config=SGBMRoiConfig(workers=1, sgbm=seq)),
        "par": SGBMRoiDepth(camera, config=SGBMRoiConfig(workers=2, sgbm=par)),
    }


def run(
    frames: Sequence[StereoFrame], obs: Sequence[FrameResult], depths: dict[str, Any]
) -> list[dict[str, Any]]:
    tally: dict[tuple[str, str], list[tuple[float, float]]] = {}
    errors: dict[tuple[str, str], list[np.ndarray]] = {}
    same = {name: True for name in depths}
    for frame, seen in zip(frames, obs, strict=True):
        first: np.ndarray | None = None
        for name, d in depths.items():
            t0, c0 = time.perf_counter(), time.process_time()
            z = d.estimate(frame)
            wall, cpu = (time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3
            if hasattr(d, "observe"):
                d.observe(seen)
                kind = "boxes" if not d.stats.full else ("coarse" if d.stats.regions else "full")
                kind = kind if kind == "boxes" else f"{kind} ({d.stats.reason})"
            else:
                kind = "full"
            if first is None:
                first = z
            else:
                same[name] &= bool(np.array_equal(z, first, equal_nan=True))
            tally.setdefault((name, kind), []).append((wall, cpu))
            assert frame.gt is not None and frame.gt.depth is not None and seen.masks is not None
            inside = seen.masks.any(axis=0) & np.isfinite(z) & np.isfinite(frame.gt.depth)
            errors.setdefault((name, kind), []).append(np.abs(z - frame.gt.depth)[inside])
    rows = []
    for (name, kind), v in sorted(tally.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        a = np.asarray(v)
        rows.append(
            {
                "variant": name,
                "frames": kind,
                "n": len(a),
                "wall_ms": round(float(np.median(a[:, 0])), 1),
                "cpu_ms": round(float(np.mean(a[:, 1])), 1),
                "depth_err_mm": round(1e3 * float(np.median(np.concatenate(errors[name, kind]))), 3),
                "same": same[name],
            }
        )
    return rows


def _size(text: str) -> tuple[int, int]:
    w, _, h = text.partition("x")
    if not (w.isdigit() and h.isdigit()):
        raise argparse.ArgumentTypeError(f"--resolution {text!r}: expected WxH, e.g. 1280x720")
    return int(w), int(h)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="fruit-1")
    p.add_argument("--resolution", type=_size, default=(1280, 720))
    p.add_argument("--frames", type=int, default=42, help="frames rendered (the first is a full pass)")
    p.add_argument("--objects", type=int, default=3)
    p.add_argument("--observe", choices=("gt", "apart"), default="gt")
    p.add_argument("--full", action="store_true", help="full-frame SGBM instead of sgbm-roi")
    p.add_argument("--ab", default=None, help="KEY=VALUE,...: sgbm-roi defaults vs these fields changed")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.frames < 1 or args.objects < 1:
        print("depth_stage: --frames and --objects must be >= 1")
        return 2
    import cv2

    frames = render(args.scenario, args.frames, args.resolution)
    try:
        obs = observations(frames, args.objects, args.observe)
    except ValueError as e:
        print(f"depth_stage: {e}")
        return 2
    load0 = os.getloadavg()[0]
    try:
        depths = variants(frames[0].camera, args.full, args.ab)
    except ValueError as e:
        print(f"depth_stage: {e}")
        return 2
    rows = run(frames, obs, depths)
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print("| frames | variant | n | wall ms (median) | CPU ms | depth err mm | depth = first variant's |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['frames']} | {r['variant']} | {r['n']} | {r['wall_ms']} | {r['cpu_ms']} | "
            f"{r['depth_err_mm']} | {r['same']} |"
        )
    w, h = args.resolution
    print(
        f"\nsynth:{args.scenario} {w}x{h}, {args.objects} objects observed as {args.observe}, "
        f"{'sgbm' if args.full else 'sgbm-roi'}; OpenCV threads {cv2.getNumThreads()}; 1-min load "
        f"{load0:.2f} at the start, {os.getloadavg()[0]:.2f} at the end ({os.cpu_count()} CPUs)."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
