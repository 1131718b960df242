"""GPU readiness in one offline call: SAM2 oracle on the device, the bf16 and compile paths, latency table.

    python benchmarks/gpu_check.py                          # CUDA: the full check, < 8 minutes on one GPU
    python benchmarks/gpu_check.py --device cpu --quick     # CPU: tiny model, a few frames (tests/ runs it)
    python benchmarks/gpu_check.py --json out.json          # also write the results as JSON

Nothing is downloaded (HF_HUB_OFFLINE=1): every model is a real SAM2.1 architecture with random weights,
saved to a temporary folder and loaded through ``from_pretrained`` like a checkpoint.

1. Oracle: our Sam2Tracker (policy="sam2") against transformers' own Sam2VideoModel streaming session,
   float32 on the device (TF32 off), on the tests' moving-ellipse scene: 3 objects prompted on frame 0
   (box, click, box + click), a 4th at frame 10, object 2 corrected at frame 20 (as
   tests/track/test_sam2_oracle.py). The tiny memory-sensitive model (tests' weights); passes at the
   CPU test's tolerance (worst mask IoU >= 0.99, object-score logits within 0.05).
2. bf16 autocast and bf16 + torch.compile (CUDA only; the engine refuses compile elsewhere): ours on the
   same scene against ours in float32: every step runs, logits are finite, masks agree (mean IoU >= 0.9).
3. Latency: full-size sam2.1-hiera-tiny (1024 px input, random weights), 1280x720 frames, 1, 2, 3 and 5
   objects; transformers' session (fp32, bf16 weights) and ours (fp32, bf16 autocast, bf16 + compile),
   interleaved per frame, timed after the memory is full (prompt + 6 recent frames), CUDA-synchronised.

``--quick`` uses the tiny model for the latency table too, 1 object, 1 timed frame. The exit
status is non-zero when a check fails; the time budget (``--budget-s``, default 470 s) skips what is
left, said so in the output, rather than overrun.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # random weights only: never reach for the network

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "track"))  # the oracle helpers


@dataclass
class Report:
    checks: list[dict[str, Any]] = field(default_factory=list)
    latency: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def check(self, name: str, ok: bool, **values: Any) -> None:
        self.checks.append({"check": name, "ok": bool(ok), **values})
        shown = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in values.items())
        print(f"[{'PASS' if ok else 'FAIL'}] {name}: {shown}", flush=True)

    @property
    def ok(self) -> bool:
        return all(c["ok"] for c in self.checks)


def _torch() -> Any:
    try:
        import torch
        import transformers  # noqa: F401
    except ImportError as err:
        raise SystemExit(
            f"gpu_check needs torch and transformers ({err.name} is missing): pip install 'stereotrack[models]'"
        ) from None
    return torch


def save_tiny(folder: Path) -> Path:
    from transformers import Sam2VideoModel

    from stereotrack.track.sam2.testing import randomize_weights, tiny_sam2_video_config

    model = Sam2VideoModel(tiny_sam2_video_config())
    randomize_weights(model, seed=0)
    model.save_pretrained(folder)
    return folder


def save_full_size(folder: Path) -> Path:
    """sam2.1-hiera-tiny's architecture (transformers' default config, 1024 px) with random weights."""
    torch = _torch()
    from transformers import Sam2VideoConfig, Sam2VideoModel

    torch.manual_seed(0)
    model = Sam2VideoModel(Sam2VideoConfig())
    with torch.no_grad():
        model.mask_decoder.pred_obj_score_head.proj_out.bias.add_(2.0)  # objects present: masks non-empty
    model.save_pretrained(folder)
    return folder


def _scene_prompts(gt: dict[int, np.ndarray]) -> dict[int, dict[str, np.ndarray]]:
    from _oracle import box_of, centre_of

    return {
        1: {"box": box_of(gt[1])},
        2: {"points": centre_of(gt[2]), "labels": np.array([1])},
        3: {"box": box_of(gt[3]), "points": centre_of(gt[3]), "labels": np.array([1])},
    }


def run_scene(
    steppers: dict[str, tuple[Callable[..., None], Callable[[np.ndarray], Any]]], frames: int
) -> dict[str, list[Any]]:
    """Feed every (add, step) pair the oracle scene's frames and prompts; outputs per name and frame."""
    from _oracle import box_of, default_scene

    scene = default_scene()
    out: dict[str, list[Any]] = {k: [] for k in steppers}
    for t in range(frames):
        rgb, gt = scene.frame(t)
        prompts = _scene_prompts(gt) if t == 0 else {}
        if t == 10:
            prompts = {4: {"box": box_of(gt[4])}}
        elif t == 20:
            prompts = {2: {"box": box_of(gt[2])}}
        for name, (add, step) in steppers.items():
            for obj_id, p in prompts.items():
                add(obj_id, rgb.shape[:2], **p)
            out[name].append(step(rgb))
    return out


def oracle_check(report: Report, model_dir: Path, device: str, frames: int) -> None:
    torch = _torch()
    tf32 = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = False  # the oracle compares float32 with float32
    torch.backends.cudnn.allow_tf32 = False
    try:
        _oracle_run(report, model_dir, device, frames)
    finally:  # the latency table runs at the library defaults
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = tf32


def _oracle_run(report: Report, model_dir: Path, device: str, frames: int) -> None:
    torch = _torch()
    from _oracle import Oracle, iou
    from transformers import Sam2VideoModel

    from stereotrack.track.sam2 import MemoryConfig, Sam2Tracker

    ours = Sam2Tracker.from_pretrained(model_dir, device=device, memory=MemoryConfig(policy="sam2"))
    ref_model = Sam2VideoModel.from_pretrained(model_dir).to(device).eval()
    oracle = Oracle(ref_model, torch.float32, device=device)
    scores: list[float] = []

    def our_step(rgb: np.ndarray) -> Any:
        out = ours.step(rgb)
        assert ours.last_details is not None
        return out, ours.last_details.score_logits.detach().float().cpu()

    res = run_scene(
        {
            "ours": (lambda i, hw, **p: ours.add_object(i, **p), our_step),
            "theirs": (lambda i, hw, **p: oracle.add(i, hw, **p), oracle.step),
        },
        frames,
    )
    worst_iou, ids_equal = 1.0, True
    for (mine, score), ref in zip(res["ours"], res["theirs"], strict=True):
        ids_equal &= mine.ids.tolist() == ref.ids
        worst_iou = min(worst_iou, *(iou(mine.masks[i], ref.masks[i]) for i in range(len(mine))))
        scores.append(float((score - ref.score_logits.float()).abs().max()))
    worst_score = max(scores)
    report.check(
        f"oracle fp32 on {device} vs transformers' session ({frames} frames)",
        ids_equal and worst_iou >= 0.99 and worst_score <= 0.05,
        min_iou=worst_iou,
        max_score_logit_diff=worst_score,
    )


def precision_checks(report: Report, model_dir: Path, device: str, frames: int) -> None:
    torch = _torch()
    from _oracle import iou

    from stereotrack.track.sam2 import MemoryConfig, Sam2Tracker

    variants: dict[str, dict[str, Any]] = {"bf16": {"autocast_dtype": torch.bfloat16}}
    if device == "cuda":
        variants["bf16+compile"] = {"autocast_dtype": torch.bfloat16, "compile": True}
    else:
        try:
            Sam2Tracker.from_pretrained(model_dir, device=device, compile=True)
            report.check("compile refused off CUDA", False, note="compile=True was accepted on " + device)
        except ValueError as err:
            report.check("compile refused off CUDA (one clear error)", "CUDA" in str(err), message=str(err))
    trackers = {
        "fp32": Sam2Tracker.from_pretrained(model_dir, device=device, memory=MemoryConfig(policy="sam2"))
    }
    for name, kw in variants.items():
        trackers[name] = Sam2Tracker.from_pretrained(
            model_dir, device=device, memory=MemoryConfig(policy="sam2"), **kw
        )

    def stepper(tr: Any) -> tuple[Callable[..., None], Callable[[np.ndarray], Any]]:
        def step(rgb: np.ndarray) -> Any:
            out = tr.step(rgb)
            return out, tr.last_details.score_logits.detach().float().cpu()

        return (lambda i, hw, **p: tr.add_object(i, **p)), step

    t0 = time.perf_counter()
    res = run_scene({k: stepper(v) for k, v in trackers.items()}, frames)
    elapsed = time.perf_counter() - t0
    for name in variants:
        ious, finite = [], True
        for (ref, _), (mine, score) in zip(res["fp32"], res[name], strict=True):
            finite &= bool(torch.isfinite(score).all())
            ious.extend(iou(mine.masks[i], ref.masks[i]) for i in range(len(mine)))
        mean_iou = float(np.mean(ious))
        report.check(
            f"{name} on {device} runs, agrees with fp32 ({frames} frames)",
            finite and mean_iou >= 0.9,
            mean_iou=mean_iou,
            min_iou=float(np.min(ious)),
            finite=finite,
        )
    report.notes.append(f"precision paths: {elapsed:.1f} s for {len(trackers)} trackers x {frames} frames")


def latency_table(
    report: Report,
    model_dir: Path,
    device: str,
    objects: list[int],
    warmup: int,
    frames: int,
    size: tuple[int, int],
    deadline: float,
) -> None:
    torch = _torch()
    from _oracle import Oracle, Scene, Shape, box_of
    from transformers import Sam2VideoModel

    from stereotrack.track.sam2 import MemoryConfig, Sam2Tracker

    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    w, h = size
    s = w / 640
    shapes = [
        Shape(160 * s, 160 * s, 60 * s, 45 * s, 2.0, 0.6, (200, 60, 60)),
        Shape(440 * s, 200 * s, 55 * s, 70 * s, -1.6, 1.0, (60, 200, 80)),
        Shape(300 * s, 360 * s, 80 * s, 40 * s, 1.2, -0.8, (70, 90, 220)),
        Shape(540 * s, 380 * s, 40 * s, 40 * s, -1.0, -0.5, (230, 220, 60)),
        Shape(100 * s, 400 * s, 50 * s, 30 * s, 1.5, -0.2, (220, 120, 220)),
    ]
    theirs32 = Sam2VideoModel.from_pretrained(model_dir).to(device).eval()
    theirs16 = Sam2VideoModel.from_pretrained(model_dir, dtype=torch.bfloat16).to(device).eval()
    kinds: list[tuple[str, dict[str, Any] | None, Any]] = [
        ("transformers session, fp32", None, torch.float32),
        ("transformers session, bf16", None, torch.bfloat16),
        ("ours, fp32", {}, None),
        ("ours, bf16 autocast", {"autocast_dtype": torch.bfloat16}, None),
    ]
    if device == "cuda":
        kinds.append(("ours, bf16 + compile", {"autocast_dtype": torch.bfloat16, "compile": True}, None))
    # One tracker per variant for every object count (reset between): the compiled encoder compiles once.
    ours = {
        name: Sam2Tracker.from_pretrained(model_dir, device=device, memory=MemoryConfig(policy="sam2"), **kw)
        for name, kw, _ in kinds
        if kw is not None
    }
    for n in objects:
        if time.perf_counter() > deadline:
            report.notes.append(f"latency: {n} objects skipped (time budget spent)")
            continue
        scene = Scene(width=w, height=h, shapes=shapes[:n])
        cached = [scene.frame(t)[0] for t in range(warmup + frames)]
        _, gt = scene.frame(0)
        runs: list[
            tuple[str, Callable[[int, np.ndarray], None], Callable[[np.ndarray], Any], list[float]]
        ] = []
        for name, kw, dtype in kinds:
            if kw is None:
                oracle = Oracle(theirs32 if dtype == torch.float32 else theirs16, dtype, device=device)
                runs.append((name, lambda i, b, o=oracle: o.add(i, (h, w), box=b), oracle.step, []))
            else:
                tr = ours[name]
                tr.reset()
                runs.append((name, lambda i, b, t=tr: t.add_object(i, box=b), tr.step, []))
        for _, add, _, _ in runs:
            for i in range(1, n + 1):
                add(i, box_of(gt[i]))
        first_ms: dict[str, float] = {}
        for t, rgb in enumerate(cached):
            order = runs if t % 2 == 0 else runs[::-1]  # alternate who goes first
            for name, _, step, times in order:
                sync()
                t0 = time.perf_counter()
                step(rgb)
                sync()
                dt = (time.perf_counter() - t0) * 1e3
                if t == 0:
                    first_ms[name] = dt  # the compiled variant compiles on its first frame ever
                if t >= warmup:
                    times.append(dt)
        base = float(np.mean(runs[0][3]))
        for name, _, _, times in runs:
            m = float(np.mean(times))
            report.latency.append(
                {
                    "objects": n,
                    "variant": name,
                    "ms": round(m, 2),
                    "std_ms": round(float(np.std(times)), 2),
                    "vs_theirs_fp32": round(m / base, 3),
                    "first_frame_ms": round(first_ms[name], 1),
                }
            )
        print(f"latency: {n} object(s) done", flush=True)


def latency_markdown(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| objects | variant | ms/frame | std | vs theirs fp32 | first frame ms |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['objects']} | {r['variant']} | {r['ms']:.1f} | {r['std_ms']:.1f} | {r['vs_theirs_fp32']:.2f}x | "
            f"{r['first_frame_ms']:.0f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda", help="cuda (default) or cpu")
    p.add_argument("--quick", action="store_true", help="tiny model everywhere, a few frames (the CPU test)")
    p.add_argument("--objects", default=None, help="latency object counts, comma-separated (default 1,2,3,5)")
    p.add_argument("--budget-s", type=float, default=470.0, help="skip what is left after this many seconds")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = p.parse_args(argv)
    torch = _torch()
    if args.device not in ("cuda", "cpu"):
        print(f"gpu_check: --device must be cuda or cpu, got {args.device!r}")
        return 2
    if args.device == "cuda" and not torch.cuda.is_available():
        print(
            "gpu_check: --device cuda but torch sees no CUDA device; on a CPU machine use --device cpu --quick"
        )
        return 2
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    deadline = start + args.budget_s
    report = Report()
    env = f"torch {torch.__version__}"
    if args.device == "cuda":
        env += f", {torch.cuda.get_device_name(0)}, CUDA {torch.version.cuda}"
    print(f"# gpu_check on {args.device} ({env}){' --quick' if args.quick else ''}", flush=True)
    with tempfile.TemporaryDirectory(prefix="gpu_check_") as tmp:
        tiny = save_tiny(Path(tmp) / "tiny")
        oracle_check(report, tiny, args.device, 4 if args.quick else 30)
        precision_checks(report, tiny, args.device, 3 if args.quick else 30)
        if args.quick:
            big, objects, warmup, frames, size = tiny, [1], 1, 1, (320, 180)
        else:
            big = save_full_size(Path(tmp) / "full")
            objects, warmup, frames, size = [1, 2, 3, 5], 7, 10, (1280, 720)
        if args.objects:
            objects = [int(v) for v in args.objects.split(",")]
        latency_table(report, big, args.device, objects, warmup, frames, size, deadline)
    elapsed = time.perf_counter() - start
    model = (
        "tiny test model (128 px)"
        if args.quick
        else "sam2.1-hiera-tiny architecture, random weights, 1024 px"
    )
    print(f"\n## SAM2 latency, {args.device}, {model}, {size[0]}x{size[1]} frames, {frames} timed frames\n")
    print(latency_markdown(report.latency))
    for note in report.notes:
        print(f"note: {note}")
    print(f"\ngpu_check: {'all checks passed' if report.ok else 'FAILED'} in {elapsed:.0f} s")
    if args.json:
        args.json.write_text(
            json.dumps({"device": args.device, "env": env, "elapsed_s": elapsed, **report.__dict__}, indent=1)
        )
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
