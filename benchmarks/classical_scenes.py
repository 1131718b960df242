"""Classical tracker on every synthetic scenario: IoU, boundary IoU and time per frame.

Each object is prompted with its ground-truth box (tight box of the GT mask, grown by ``--box-pad``)
on the first frame where it is visible (frame 0 for all but objects that enter later), depth is SGBM
on the rendered stereo pair, realism (noise, blur, JPEG) at the synthetic source's defaults.

Scoring follows ``stereotrack.eval.seg``: an object is scored on every frame from its prompt on where
the GT or the prediction holds it (both empty = skipped, one empty = 0), averaged per object, then
over objects. ``ms/frame`` is the tracker's ``step`` alone, wall clock (SGBM is listed apart); ``CPU
ms`` is the process CPU time of ``step`` (all threads), steadier than wall time on a shared machine.

    python benchmarks/classical_scenes.py                       # all scenarios, 30 frames, 640x360
    python benchmarks/classical_scenes.py apple fruit-1 --frames 10 --cache /tmp/st_cache
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.depth import SGBMDepth
from stereotrack.eval import iou
from stereotrack.track.classical import ClassicalTracker, ClassicalTrackerConfig

try:  # a colleague's module; the column is left out when it is missing
    from stereotrack.eval import boundary_iou
except ImportError:  # pragma: no cover
    boundary_iou = None

SCENARIOS = ["apple", "bottle", "controller-dark", "cup-dark", "fruit-1", "fruit-2", "fruit-3", "occlusion"]
MIN_PROMPT_AREA = 150  # px at 640x360; an object entering the view is prompted once this much shows


@dataclass
class Sequence:
    name: str
    camera: StereoCamera
    left: np.ndarray  # (N, H, W, 3) uint8
    depth: np.ndarray  # (N, H, W) float32 SGBM depth, NaN unknown
    gt: np.ndarray  # (N, H, W) uint16 instance ids
    labels: dict[int, str]
    sgbm_ms: float


def load_sequence(name: str, frames: int, resolution: tuple[int, int], cache: Path | None) -> Sequence:
    """Render (or read from ``cache``) a scenario and its SGBM depth."""
    from stereotrack.sources.synthetic import SyntheticSource

    path = None if cache is None else cache / f"{name}_{frames}_{resolution[0]}x{resolution[1]}.npz"
    if path is not None and path.exists():
        z = np.load(path, allow_pickle=False)
        cam = StereoCamera(*z["camera"][:5].tolist(), int(z["camera"][5]), int(z["camera"][6]))
        labels = dict(zip(z["label_ids"].tolist(), z["label_names"].tolist(), strict=True))
        return Sequence(name, cam, z["left"], z["depth"], z["gt"], labels, float(z["sgbm_ms"]))
    left, depth, gt, t_sgbm = [], [], [], 0.0
    with SyntheticSource.from_spec(name, frames=frames, resolution=resolution) as src:
        cam, labels = src.camera, dict(src.labels)
        sgbm = SGBMDepth(cam)
        for f in src:
            t0 = time.perf_counter()
            depth.append(sgbm.depth(f.left, f.right))
            t_sgbm += time.perf_counter() - t0
            left.append(f.left)
            assert f.gt is not None and f.gt.masks is not None
            gt.append(f.gt.masks)
    seq = Sequence(name, cam, np.stack(left), np.stack(depth), np.stack(gt), labels, 1000 * t_sgbm / frames)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        camv = [cam.fx, cam.fy, cam.cx, cam.cy, cam.baseline_m, cam.width, cam.height]
        ids = sorted(labels)
        np.savez_compressed(
            path,
            left=seq.left,
            depth=seq.depth,
            gt=seq.gt,
            camera=np.asarray(camv),
            label_ids=np.asarray(ids),
            label_names=np.asarray([labels[i] for i in ids]),
            sgbm_ms=seq.sgbm_ms,
        )
    return seq


def gt_box(mask: np.ndarray, pad: float) -> np.ndarray:
    """Tight [x0, y0, x1, y1] box of a mask (pixel extents), grown by ``pad`` of its size per side."""
    ys, xs = np.nonzero(mask)
    x0, y0, x1, y1 = xs.min(), ys.min(), xs.max(), ys.max()
    dx, dy = pad * (x1 - x0 + 1), pad * (y1 - y0 + 1)
    h, w = mask.shape
    return np.array([max(x0 - dx, 0), max(y0 - dy, 0), min(x1 + dx, w - 1), min(y1 + dy, h - 1)])


@dataclass
class Result:
    name: str
    frames: int
    objects: int
    iou: float
    biou: float
    per_object: dict[int, float]
    ms: float
    cpu_ms: float
    sgbm_ms: float
    present_frames: dict[int, list[bool]]


def run_sequence(
    seq: Sequence, config: ClassicalTrackerConfig | None = None, box_pad: float = 0.05, use_depth: bool = True
) -> Result:
    tracker = ClassicalTracker(seq.camera, config)
    ids = [i for i in sorted(seq.labels) if (seq.gt == i).any()]
    start: dict[int, int] = {}
    scores: dict[int, list[tuple[float, float]]] = {i: [] for i in ids}
    present: dict[int, list[bool]] = {i: [] for i in ids}
    t_step = c_step = 0.0
    n = len(seq.left)
    for k in range(n):
        for i in ids:
            if i not in start and np.count_nonzero(seq.gt[k] == i) >= MIN_PROMPT_AREA:
                tracker.add_object(i, box=gt_box(seq.gt[k] == i, box_pad))
                start[i] = k
        t0, c0 = time.perf_counter(), time.process_time()
        out = tracker.step(seq.left[k], seq.depth[k] if use_depth else None)
        t_step += time.perf_counter() - t0
        c_step += time.process_time() - c0
        rows = {int(j): r for r, j in enumerate(out.ids)}
        for i in start:
            g = seq.gt[k] == i
            p = out.masks[rows[i]] if i in rows else np.zeros_like(g)
            present[i].append(bool(out.present[rows[i]]) if i in rows else False)
            if g.any() or p.any():
                b = boundary_iou(p, g) if boundary_iou is not None else float("nan")
                scores[i].append((iou(p, g), b))
    per_obj = {i: float(np.mean([s[0] for s in v])) for i, v in scores.items() if v}
    per_obj_b = [float(np.mean([s[1] for s in v])) for v in scores.values() if v]
    return Result(
        seq.name,
        n,
        len(per_obj),
        float(np.mean(list(per_obj.values()))) if per_obj else float("nan"),
        float(np.mean(per_obj_b)) if per_obj_b else float("nan"),
        per_obj,
        1000 * t_step / n,
        1000 * c_step / n,
        seq.sgbm_ms,
        present,
    )


def format_table(results: list[Result]) -> str:
    head = f"{'scenario':<16} {'frames':>6} {'objects':>7} {'mean IoU':>8} {'BIoU':>6} {'worst obj':>9} {'ms/frame':>8} {'CPU ms':>6} {'SGBM ms':>7}"
    lines = [head, "-" * len(head)]
    for r in results:
        worst = min(r.per_object.values()) if r.per_object else float("nan")
        lines.append(
            f"{r.name:<16} {r.frames:>6} {r.objects:>7} {r.iou:>8.3f} {r.biou:>6.3f} {worst:>9.3f} {r.ms:>8.1f} {r.cpu_ms:>6.1f} {r.sgbm_ms:>7.1f}"
        )
    valid = [r for r in results if np.isfinite(r.iou)]
    if valid:
        lines.append("-" * len(head))
        lines.append(
            f"{'mean':<16} {'':>6} {sum(r.objects for r in valid):>7} {np.mean([r.iou for r in valid]):>8.3f} "
            f"{np.mean([r.biou for r in valid]):>6.3f} {'':>9} {np.mean([r.ms for r in valid]):>8.1f} {np.mean([r.cpu_ms for r in valid]):>6.1f}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenarios", nargs="*", default=SCENARIOS, help="scenario names (default: all)")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--resolution", default="640x360", help="WxH")
    ap.add_argument(
        "--box-pad", type=float, default=0.05, help="GT box growth per side, fraction of its size"
    )
    ap.add_argument("--no-depth", action="store_true", help="track on colour alone (ablation)")
    ap.add_argument("--cache", type=Path, default=None, help="folder to keep rendered frames + SGBM depth in")
    ap.add_argument("--per-object", action="store_true", help="also print per-object IoU")
    ap.add_argument("--json", action="store_true", help="print JSON instead of the table")
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.resolution.lower().split("x"))
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    results = []
    for name in args.scenarios:
        seq = load_sequence(name, args.frames, (w, h), args.cache)
        r = run_sequence(seq, box_pad=args.box_pad, use_depth=not args.no_depth)
        results.append(r)
        if args.per_object and not args.json:
            objs = ", ".join(f"{i}:{seq.labels[i]}={v:.3f}" for i, v in r.per_object.items())
            print(f"{name}: {objs}", file=sys.stderr)
    if args.json:
        print(
            json.dumps(
                [
                    {
                        "scenario": r.name,
                        "frames": r.frames,
                        "objects": r.objects,
                        "iou": r.iou,
                        "biou": r.biou,
                        "per_object_iou": r.per_object,
                        "ms_per_frame": r.ms,
                        "cpu_ms_per_frame": r.cpu_ms,
                        "sgbm_ms": r.sgbm_ms,
                    }
                    for r in results
                ],
                indent=1,
            )
        )
    else:
        print(format_table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
