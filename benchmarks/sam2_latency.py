"""Per-frame latency of Sam2Tracker vs transformers' Sam2VideoModel streaming session (prints tables).

Full-size random-weight sam2.1-hiera-tiny (transformers' default Sam2VideoConfig), saved and loaded through
``from_pretrained``. On every frame all variants run one after another (interleaved) so machine noise hits
them alike; only frames after the memory is full (prompt + 6 recent) are timed. "vs theirs" is the ratio of
means; "paired" the median [quartiles] of per-frame ratios, which a slow spell of the machine cannot skew.
Gated variants accept every frame (thresholds off) so they carry their full memory: the worst case cost.

    python benchmarks/sam2_latency.py                      # CPU, 2 threads, 1/3/2 objects
    python benchmarks/sam2_latency.py --device cuda        # + a torch.compile row
    python benchmarks/sam2_latency.py --memory 500         # RSS growth, tiny model, 3 objects, ours vs theirs
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "track"))  # the oracle helpers

from _oracle import Oracle, Scene, Shape, box_of

from stereotrack.track.sam2 import MemoryConfig, Sam2Tracker
from stereotrack.track.sam2.testing import randomize_weights, tiny_sam2_video_config

OPEN = MemoryConfig(min_object_score=-1e9, min_iou=0.0)  # gated, but every frame valid: full memory


@dataclass
class Variant:
    name: str
    add: Callable[[int, np.ndarray, tuple[int, int]], None]
    step: Callable[[np.ndarray], object]
    sync: Callable[[], None]
    times: list[float] = field(default_factory=list)


def scene(n_objects: int, width: int = 640, height: int = 480) -> Scene:
    shapes = [
        Shape(160, 160, 60, 45, 2.0, 0.6, (200, 60, 60)),
        Shape(440, 200, 55, 70, -1.6, 1.0, (60, 200, 80)),
        Shape(300, 360, 80, 40, 1.2, -0.8, (70, 90, 220)),
    ]
    return Scene(width=width, height=height, shapes=shapes[:n_objects])


def make_variants(model_dir: Path, device: str, only: list[str] | None = None) -> list[Variant]:
    from transformers import Sam2VideoModel

    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    variants: list[Variant] = []
    theirs = Sam2VideoModel.from_pretrained(model_dir).to(device).eval()

    def add_theirs_factory() -> Variant:
        holder: dict[str, Oracle] = {}

        def add(i: int, box: np.ndarray, hw: tuple[int, int]) -> None:
            holder.setdefault("o", Oracle(theirs, torch.float32, device=device)).add(i, hw, box=box)

        return Variant("transformers session", add, lambda rgb: holder["o"].step(rgb), sync)

    variants.append(add_theirs_factory())

    def ours(name: str, **kw: object) -> Variant:
        if only and not any(o in name for o in only):
            return Variant("", lambda i, box, hw: None, lambda rgb: None, lambda: None)
        tr = Sam2Tracker.from_pretrained(model_dir, device=device, **kw)  # type: ignore[arg-type]
        return Variant(name, lambda i, box, hw: tr.add_object(i, box=box), tr.step, sync)

    variants.append(ours("ours, policy=sam2 (equal settings)", memory=MemoryConfig(policy="sam2")))
    variants.append(
        ours("ours, gated, num_recent=3", memory=MemoryConfig(**{**OPEN.__dict__, "num_recent": 3}))
    )
    variants.append(
        ours("ours, gated, num_recent=2", memory=MemoryConfig(**{**OPEN.__dict__, "num_recent": 2}))
    )
    variants.append(ours("ours, 512 px, gated, num_recent=6", memory=OPEN, image_size=512))
    variants.append(
        ours(
            "ours, 512 px, gated, num_recent=3",
            memory=MemoryConfig(**{**OPEN.__dict__, "num_recent": 3}),
            image_size=512,
        )
    )
    # on CPU bf16 pays where the cores have AMX / AVX512-BF16 (matmuls and attention in bf16)
    variants.append(
        ours(
            "ours, sam2 policy, bf16 autocast",
            memory=MemoryConfig(policy="sam2"),
            autocast_dtype=torch.bfloat16,
        )
    )
    if device == "cuda":
        variants.append(
            ours(
                "ours, sam2 policy, bf16 + compile",
                memory=MemoryConfig(policy="sam2"),
                autocast_dtype=torch.bfloat16,
                compile=True,
            )
        )
    return variants


def latency(args: argparse.Namespace) -> None:
    from transformers import Sam2VideoConfig, Sam2VideoModel

    torch.manual_seed(0)
    model = Sam2VideoModel(Sam2VideoConfig())  # = sam2.1-hiera-tiny architecture, random weights
    with torch.no_grad():
        model.mask_decoder.pred_obj_score_head.proj_out.bias.add_(2.0)  # objects present: masks non-empty
    model_dir = Path(tempfile.mkdtemp(prefix="sam2_bench_"))
    model.save_pretrained(model_dir)
    del model
    print(
        f"# sam2.1-hiera-tiny (random weights), {args.device}, {torch.get_num_threads()} threads, 640x480 frames"
    )
    print(
        f"# warm-up {args.warmup} frames (memory fills), then {args.frames} timed frames, variants interleaved"
    )
    for n in args.objects:
        variants = [v for v in make_variants(model_dir, args.device, args.only) if v.name]
        sc = scene(n)
        _, gt = sc.frame(0)
        for v in variants:
            for i in range(1, n + 1):
                v.add(i, box_of(gt[i]), (sc.height, sc.width))
        for t in range(args.warmup + args.frames):
            rgb, _ = sc.frame(t)
            order = variants if t % 2 == 0 else variants[::-1]  # alternate who goes first
            for v in order:
                v.sync()
                t0 = time.perf_counter()
                v.step(rgb)
                v.sync()
                if t >= args.warmup:
                    v.times.append(time.perf_counter() - t0)
        base = np.asarray(variants[0].times)
        print(f"\n{n} object(s)")
        print(f"{'variant':40s} {'ms/frame':>10s} {'std':>8s} {'vs theirs':>10s} {'paired':>16s}")
        for v in variants:
            times = np.asarray(v.times)
            m, s = float(times.mean()) * 1e3, float(times.std()) * 1e3
            # per-frame ratios of back-to-back runs: robust to the VM's slow spells lasting many frames
            ratio = times / base
            lo, hi = np.percentile(ratio, [25, 75])
            paired = f"{np.median(ratio):.2f}x [{lo:.2f}-{hi:.2f}]"
            print(f"{v.name:40s} {m:10.0f} {s:8.0f} {m / 1e3 / base.mean():9.2f}x {paired:>16s}")
        sys.stdout.flush()
        del variants
        gc.collect()


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def memory(frames: int) -> None:
    from transformers import Sam2VideoModel

    model = Sam2VideoModel(tiny_sam2_video_config())
    randomize_weights(model, seed=0)
    model_dir = Path(tempfile.mkdtemp(prefix="sam2_tiny_"))
    model.save_pretrained(model_dir)
    sc = Scene(
        shapes=[
            Shape(40, 40, 14, 12, 0.2, 0.1, (200, 60, 60)),
            Shape(110, 50, 14, 16, -0.2, 0.1, (60, 200, 80)),
            Shape(80, 90, 18, 10, 0.1, -0.1, (70, 90, 220)),
        ]
    )
    cached = [sc.frame(t)[0] for t in range(50)]
    _, gt = sc.frame(0)
    print(f"# RSS growth, tiny model (128 px), 3 objects, {frames} frames after 100 warm-up frames")
    runs: list[tuple[str, Callable[[], Variant]]] = [
        ("ours, gated", lambda: _ours_variant(model_dir, MemoryConfig(min_iou=0.0))),
        ("ours, policy=sam2", lambda: _ours_variant(model_dir, MemoryConfig(policy="sam2"))),
        ("transformers session", lambda: _theirs_variant(model_dir)),
    ]
    for name, make in runs:
        v = make()
        for i in (1, 2, 3):
            v.add(i, box_of(gt[i]), (sc.height, sc.width))
        for t in range(100):
            v.step(cached[t % 50])
        gc.collect()
        before = rss_mb()
        for t in range(frames):
            v.step(cached[t % 50])
        gc.collect()
        growth = rss_mb() - before
        print(f"{name:24s} +{growth:8.1f} MB  ({growth * 1024 / frames:7.1f} KB/frame)")
        sys.stdout.flush()
        del v
        gc.collect()


def _ours_variant(model_dir: Path, mem: MemoryConfig) -> Variant:
    tr = Sam2Tracker.from_pretrained(model_dir, memory=mem)
    return Variant("ours", lambda i, box, hw: tr.add_object(i, box=box), tr.step, lambda: None)


def _theirs_variant(model_dir: Path) -> Variant:
    from transformers import Sam2VideoModel

    o = Oracle(Sam2VideoModel.from_pretrained(model_dir).eval(), torch.float32)
    return Variant("theirs", lambda i, box, hw: o.add(i, hw, box=box), o.step, lambda: None)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--objects", type=int, nargs="+", default=[1, 3, 2])
    p.add_argument("--warmup", type=int, default=7, help="untimed frames: prompt + 6 recent fill the memory")
    p.add_argument("--frames", type=int, default=3, help="timed frames per object count")
    p.add_argument("--only", nargs="+", help="run only ours' variants whose name contains one of these")
    p.add_argument("--memory", type=int, default=0, metavar="FRAMES", help="run the RSS comparison instead")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    if args.memory:
        memory(args.memory)
    else:
        latency(args)


if __name__ == "__main__":
    main()
