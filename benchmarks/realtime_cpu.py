"""Real time without a GPU: today's path (full-frame SGBM) against object-focused stereo (sgbm-roi).

    python benchmarks/realtime_cpu.py                                  # 1280x720 + 640x360, 1 and 3 objects
    python benchmarks/realtime_cpu.py --resolutions 640x360 --objects 1 --frames 10
    python benchmarks/realtime_cpu.py --accuracy                       # every demo scenario, both paths
    python benchmarks/realtime_cpu.py --json
    python benchmarks/realtime_cpu.py --resolutions 1280x720 --objects 3 --variants gt:1,gt:2  # tracker threads

Speed table: the same in-memory frames (synth:fruit-1, 4 objects; the ``n`` largest prompted with
their GT boxes on frame 0) go through one pipeline per variant, classical tracker, run-folder sink on
(masks and results.jsonl written to a temporary folder). The variants are interleaved frame by frame
(variant A's frame k, B's frame k, ...) so that load on a shared machine hits them alike. Per variant:
FPS = timed frames / their wall time (each frame's wall time is the time ``next(pipeline)`` took:
capture queue, depth, tracking, 3-D, sinks); per-stage ms (``FrameResult.timings_ms``); CPU cores
busy = process CPU time / wall time over the timed frames; CPU ms per frame, all threads and (in
brackets) the calling thread's own: the work the worker threads do not take off the critical path, the
figure to compare on a loaded machine, where wall time says little; IoU vs GT (mean over prompted objects and
frames); depth error = median |z - z_gt| over the pixels of the prompted objects' GT masks where both
are known, with density = fraction of those pixels that have depth.

Variants: ``sgbm`` (today: full-frame SGBM), ``sgbm-roi`` (object-focused; full pass on frame 0,
when objects change or one is lost, every 30 frames), ``gt`` (the camera's own depth as a ZED or
RealSense would give it; here the synthetic GT depth, so depth costs nothing). ``VARIANT:N`` runs it
with ``classical.workers=N`` (1: flow and GrabCuts on the calling thread), to A/B the tracker's threads.
``VARIANT/seq`` runs it without ``overlap`` (each frame's 3-D stage after its tracking, on the calling
thread), to A/B the overlapped frame loop (frame t's 3-D stage beside frame t+1's depth and tracking);
``--overlap both`` adds the /seq twin of every variant. With overlap, nothing of a pipeline runs between
two ``next`` calls (its 3-D stage starts inside the call and is joined before it returns), so the
interleaved variants do not run on each other's time. Stage ms: ``3d_wait`` is the part of the 3-D stage
the calling thread waited for (all of it without overlap), ``interval`` the time between two results.

Accuracy table (``--accuracy``): every demo scenario (``stereotrack demo``'s prompting: each object
gets its GT box when it comes into view) at 640x360, 20 frames, full-frame SGBM vs sgbm-roi: mean IoU
(stereotrack.demo.ScenarioScore) and the median depth error inside the GT masks, averaged over
``--seeds`` OpenCV RNG seeds (GrabCut's k-means draws) set before each frame. The classical tracker
now seeds OpenCV's RNG itself on every frame (and per object on its workers), so its runs repeat
exactly and extra seeds give the same rows: the default is 1.

The pipeline itself tells sgbm-roi where the objects are (``observe`` after each frame) and asks the
prompter before depth, so a frame that brings a new object gets a full pass; the run-folder recorder
writes each frame on a sink thread while the next one is processed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.eval.bench import MemorySource
from stereotrack.frame import FrameResult, StereoFrame


def make_depth(name: str, camera: StereoCamera) -> Any:
    from stereotrack.depth import GroundTruthDepth, SGBMDepth
    from stereotrack.depth.sgbm_roi import SGBMRoiDepth

    return {"sgbm": SGBMDepth, "sgbm-roi": SGBMRoiDepth, "gt": GroundTruthDepth}[name](camera)


@dataclass
class Tally:
    """Per-variant measurements over the timed frames."""

    name: str
    walls: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    main_cpu: list[float] = field(default_factory=list)
    stages: dict[str, list[float]] = field(default_factory=dict)
    ious: list[float] = field(default_factory=list)
    depth_err: list[np.ndarray] = field(default_factory=list)
    depth_px: int = 0
    depth_valid: int = 0
    full_passes: int = 0
    computed: list[float] = field(default_factory=list)

    def add(
        self, result: FrameResult, wall_ms: float, cpu_ms: tuple[float, float], objects: Sequence[int]
    ) -> None:
        """``cpu_ms``: (process, calling thread) CPU time of the frame."""
        from stereotrack.eval.metrics import iou

        self.walls.append(wall_ms)
        self.cpu.append(cpu_ms[0])
        self.main_cpu.append(cpu_ms[1])
        for k, v in result.timings_ms.items():
            self.stages.setdefault(k, []).append(v)
        frame = result.frame
        assert frame is not None and frame.gt is not None and frame.gt.masks is not None
        pred = {int(i): m for i, m in zip(result.ids, result.masks, strict=True)} if len(result) else {}
        gt_depth = frame.gt.depth
        for obj in objects:
            gt = frame.gt.masks == obj
            if not gt.any() and obj not in pred:
                continue
            self.ious.append(iou(pred.get(obj, np.zeros_like(gt)), gt))
            if result.depth is not None and gt_depth is not None:
                known = gt & np.isfinite(gt_depth)
                ok = known & np.isfinite(result.depth)
                self.depth_px += int(known.sum())
                self.depth_valid += int(ok.sum())
                self.depth_err.append(np.abs(result.depth[ok] - gt_depth[ok]))

    def row(self) -> dict[str, Any]:
        wall_s = sum(self.walls) / 1e3
        err = np.concatenate(self.depth_err) if self.depth_err else np.zeros(0)
        return {
            "variant": self.name,
            "frames": len(self.walls),
            "fps": round(len(self.walls) / wall_s, 2) if wall_s else None,
            "frame_ms": round(float(np.mean(self.walls)), 1),
            "cores": round(sum(self.cpu) / sum(self.walls), 2) if self.walls else None,
            "cpu_ms": round(float(np.mean(self.cpu)), 1) if self.cpu else None,
            "main_cpu_ms": round(float(np.mean(self.main_cpu)), 1) if self.main_cpu else None,
            "stage_ms": {k: round(float(np.mean(v)), 1) for k, v in self.stages.items()},
            "iou": round(float(np.mean(self.ious)), 4) if self.ious else None,
            "depth_err_mm": round(1e3 * float(np.median(err)), 3) if len(err) else None,
            "density": round(self.depth_valid / self.depth_px, 4) if self.depth_px else None,
            "full_passes": self.full_passes,
            # share of the frame's pixels the depth stage computed (1.0 for a full-frame backend)
            "computed": round(float(np.mean(self.computed)), 4) if self.computed else None,
        }


def render(scenario: str, frames: int, resolution: tuple[int, int], seed: int = 0) -> list[StereoFrame]:
    from stereotrack.sources.synthetic.source import SyntheticSource

    with SyntheticSource.from_spec(scenario, frames=frames, resolution=resolution, seed=seed) as src:
        return [src[i] for i in range(frames)]


def _pipeline(
    frames: Sequence[StereoFrame],
    depth: Any,
    out: Path,
    prompts: Sequence[tuple[int, tuple[float, float, float, float]]] = (),
    prompter: Any = None,
    workers: int | None = None,
    overlap: bool = True,
) -> Any:
    from stereotrack.pipeline import Pipeline, PipelineConfig, PromptSpec
    from stereotrack.sinks.recorder import RunRecorder
    from stereotrack.track.classical import ClassicalTrackerConfig

    cfg = PipelineConfig(
        source="bench:memory",
        tracker="classical",
        prompts=tuple(PromptSpec(obj_id=i, box=b) for i, b in prompts),
        classical=ClassicalTrackerConfig() if workers is None else ClassicalTrackerConfig(workers=workers),
        overlap=overlap,
    )
    sinks: list[Any] = [RunRecorder(out, {"benchmark": "realtime_cpu"}, overwrite=True)]
    return Pipeline(cfg, source=MemorySource(frames), depth=depth, sinks=sinks, prompter=prompter)


def interleave(
    pipes: dict[str, Any],
    warmup: int,
    on_result: Callable[[str, FrameResult, float, tuple[float, float]], None],
    seed: int = 0,
) -> None:
    """Advance every pipeline one frame in turn until all end; time each ``next``.

    OpenCV's RNG (GrabCut's k-means) is per thread and every pipeline tracks on this one: it is
    reseeded before each frame so that each variant sees the same random draws as if it ran alone.
    """
    import cv2

    its = {name: iter(p) for name, p in pipes.items()}
    k = 0
    try:
        while its:
            for name in list(its):
                cv2.setRNGSeed(seed * 100_003 + k)
                t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
                try:
                    result = next(its[name])
                except StopIteration:
                    del its[name]
                    continue
                wall = (time.perf_counter() - t0) * 1e3
                cpu = ((time.process_time() - c0) * 1e3, (time.thread_time() - m0) * 1e3)
                if k >= warmup:
                    on_result(name, result, wall, cpu)
            k += 1
    finally:
        for p in pipes.values():
            p.close()


def speed_cell(
    frames: Sequence[StereoFrame], objects: int, variants: Sequence[str], warmup: int, tmp: Path
) -> list[dict[str, Any]]:
    from stereotrack.eval.bench import prompt_boxes

    prompts = prompt_boxes(frames[0], objects)
    ids = [i for i, _ in prompts]
    depths = {v: make_depth(_backend(v), frames[0].camera) for v in variants}
    # each frame's depth stats (with overlap the backend's own are already the next frame's)
    stats = {v: _log_stats(d) for v, d in depths.items()}
    pipes = {
        v: _pipeline(
            frames,
            depths[v],
            tmp / f"{v.replace(':', '-w').replace('/', '-')}-{objects}",
            prompts,
            workers=_workers(v),
            overlap=not v.endswith("/seq"),
        )
        for v in variants
    }
    tallies = {v: Tally(v) for v in variants}

    def on_result(name: str, result: FrameResult, wall: float, cpu: tuple[float, float]) -> None:
        tallies[name].add(result, wall, cpu, ids)
        st = stats[name].get(result.index)
        tallies[name].full_passes += int(bool(st and st.full))
        tallies[name].computed.append(st.computed_fraction if st is not None else 1.0)

    interleave(pipes, warmup, on_result)
    w, h = frames[0].camera.size
    return [{"resolution": f"{w}x{h}", "objects": objects, **t.row()} for t in tallies.values()]


def accuracy_rows(
    scenarios: Sequence[str], frames: int, resolution: tuple[int, int], tmp: Path, seeds: int = 1
) -> list[dict[str, Any]]:
    """Per scenario and variant: IoU and median depth error per OpenCV RNG seed (GrabCut's k-means
    draws; the classical tracker is chaotic on some scenes, so one seed can mislead)."""
    from stereotrack.demo import ScenarioScore, ScenePrompter

    rows = []
    for name in scenarios:
        seq = render(name, frames, resolution)
        for seed in range(seeds):
            scores: dict[str, ScenarioScore] = {}
            pipes = {}
            for v in ("sgbm", "sgbm-roi"):
                prompter = ScenePrompter()
                depth = make_depth(v, seq[0].camera)
                pipes[v] = _pipeline(seq, depth, tmp / f"acc-{name}-{v}", prompter=prompter)
                scores[v] = ScenarioScore(name, "classical")
            interleave(pipes, 0, lambda v, r, _w, _c, s=scores: s[v].add(r), seed=seed)
            for v, sc in scores.items():
                row = sc.row()
                err = sc.depth_abs_m
                rows.append(
                    {
                        "scenario": name,
                        "variant": v,
                        "seed": seed,
                        "frames": row["frames"],
                        "iou": row["iou"],
                        "depth_err_mm": round(1e3 * float(np.median(err)), 3) if err else None,
                    }
                )
        print(f"done {name}", file=sys.stderr)
    return rows


def _log_stats(depth: Any) -> dict[int, Any]:
    """frame index -> the depth backend's ``stats`` right after its ``estimate`` of that frame."""
    log: dict[int, Any] = {}
    if not hasattr(depth, "stats"):
        return log
    estimate = depth.estimate

    def logged(frame: StereoFrame) -> np.ndarray:
        out = estimate(frame)
        log[frame.index] = depth.stats
        return out

    depth.estimate = logged
    return log


def _backend(variant: str) -> str:
    """The depth backend of a ``BACKEND[:N][/seq]`` variant name."""
    return variant.removesuffix("/seq").partition(":")[0]


def _workers(variant: str) -> int | None:
    """N of a ``VARIANT:N`` name (the classical tracker's workers), None without one."""
    _, _, n = variant.removesuffix("/seq").partition(":")
    return int(n) if n else None


def _fmt(v: Any, digits: int = 1) -> str:
    if v is None:
        return "-"
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def speed_markdown(rows: Sequence[dict[str, Any]]) -> str:
    head = (
        "| resolution | objects | depth | FPS | frame ms | depth / track / 3d (waited) / sinks ms | cores | "
        "CPU ms (main thread) | IoU | depth err mm (density) | px computed | full passes |"
    )
    lines = [head, "|" + "|".join(["---"] * 12) + "|"]
    for r in rows:
        ms = r["stage_ms"]
        stages = " / ".join(_fmt(ms.get(k), 0) for k in ("depth", "track"))
        stages += f" / {_fmt(ms.get('3d'), 0)} ({_fmt(ms.get('3d_wait'), 0)}) / {_fmt(ms.get('sinks'), 0)}"
        err = f"{_fmt(r['depth_err_mm'], 2)} ({_fmt(r['density'], 3)})"
        lines.append(
            f"| {r['resolution']} | {r['objects']} | {r['variant']} | {_fmt(r['fps'])} | {_fmt(r['frame_ms'], 0)} | "
            f"{stages} | {_fmt(r['cores'], 2)} | {_fmt(r['cpu_ms'], 0)} ({_fmt(r['main_cpu_ms'], 0)}) | "
            f"{_fmt(r['iou'], 3)} | {err} | {_fmt(r['computed'], 3)} | {r['full_passes']}/{r['frames']} |"
        )
    return "\n".join(lines)


def accuracy_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """Means over seeds; the IoU range over seeds in brackets when there are several."""
    lines = [
        "| scenario | IoU sgbm | IoU sgbm-roi | ΔIoU | depth err mm sgbm | sgbm-roi | Δ mm |",
        "|---|---|---|---|---|---|---|",
    ]

    def agg(name: str, variant: str, key: str) -> tuple[float | None, str]:
        vals = [
            r[key] for r in rows if r["scenario"] == name and r["variant"] == variant and r[key] is not None
        ]
        if not vals:
            return None, "-"
        m = float(np.mean(vals))
        spread = f" [{min(vals):.3f}-{max(vals):.3f}]" if len(vals) > 1 and key == "iou" else ""
        return m, f"{m:.3f}{spread}" if key == "iou" else f"{m:.2f}"

    for name in dict.fromkeys(r["scenario"] for r in rows):
        ia, sa = agg(name, "sgbm", "iou")
        ib, sb = agg(name, "sgbm-roi", "iou")
        ea, sea = agg(name, "sgbm", "depth_err_mm")
        eb, seb = agg(name, "sgbm-roi", "depth_err_mm")
        d_iou = None if ia is None or ib is None else ib - ia
        d_err = None if ea is None or eb is None else eb - ea
        lines.append(f"| {name} | {sa} | {sb} | {_fmt(d_iou, 3)} | {sea} | {seb} | {_fmt(d_err, 2)} |")
    return "\n".join(lines)


def _sizes(text: str) -> list[tuple[int, int]]:
    out = []
    for part in text.split(","):
        w, _, h = part.partition("x")
        if not (w.isdigit() and h.isdigit()):
            raise argparse.ArgumentTypeError(f"--resolutions {text!r}: expected WxH[,WxH...], e.g. 1280x720")
        out.append((int(w), int(h)))
    return out


def _ints(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--resolutions", type=_sizes, default=[(1280, 720), (640, 360)])
    p.add_argument("--objects", type=_ints, default=[1, 3])
    p.add_argument("--variants", default="sgbm,sgbm-roi,gt", help="depth variants, comma-separated")
    p.add_argument(
        "--overlap",
        choices=("on", "off", "both"),
        default="on",
        help="the overlapped frame loop: on, off (every variant /seq), both (each variant and its /seq twin)",
    )
    p.add_argument("--frames", type=int, default=40, help="timed frames per cell")
    p.add_argument("--warmup", type=int, default=2, help="frames run before timing (start-up segmentation)")
    p.add_argument("--scenario", default="fruit-1")
    p.add_argument("--accuracy", action="store_true", help="accuracy table over every demo scenario instead")
    p.add_argument("--accuracy-frames", type=int, default=20)
    p.add_argument("--seeds", type=int, default=1, help="accuracy: OpenCV RNG seeds per scenario")
    p.add_argument("--scenarios", default=None, help="accuracy: comma-separated scenarios (default: all)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    variants = [v.strip() for v in args.variants.split(",")]
    if args.overlap != "on":
        seq = [v if v.endswith("/seq") else f"{v}/seq" for v in variants]
        variants = (
            seq if args.overlap == "off" else [x for pair in zip(variants, seq, strict=True) for x in pair]
        )
    variants = list(dict.fromkeys(variants))
    bad = [
        v
        for v in variants
        if _backend(v) not in ("sgbm", "sgbm-roi", "gt")
        or (
            ":" in v and not ((n := v.removesuffix("/seq").partition(":")[2]).isdigit() and 1 <= int(n) <= 16)
        )
    ]
    if bad or args.frames < 1 or args.warmup < 0:
        print(
            f"realtime_cpu: variants must be sgbm, sgbm-roi, gt, each optionally :N with N tracker workers "
            f"1-16 and /seq without overlap (got {bad}); frames >= 1, warmup >= 0"
        )
        return 2
    import cv2

    with tempfile.TemporaryDirectory(prefix="realtime_cpu-") as tmp_name:
        tmp = Path(tmp_name)
        if args.accuracy:
            from stereotrack.sources.synthetic import list_scenarios
            from stereotrack.sources.synthetic.aruco_scene import SCENARIOS as FIDUCIAL

            names = (
                args.scenarios.split(",")
                if args.scenarios
                else [n for n, _ in list_scenarios() if n not in FIDUCIAL]
            )
            rows = accuracy_rows(names, args.accuracy_frames, (640, 360), tmp, args.seeds)
            print(json.dumps(rows, indent=1) if args.json else accuracy_markdown(rows))
            return 0
        rows = []
        load0 = os.getloadavg()[0]
        for res in args.resolutions:
            seq = render(args.scenario, args.warmup + args.frames, res)
            for n in args.objects:
                rows.extend(speed_cell(seq, n, variants, args.warmup, tmp))
                print(f"done {res[0]}x{res[1]} objects={n}", file=sys.stderr)
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(speed_markdown(rows))
        print(
            f"\nsynth:{args.scenario}, classical tracker, run-folder sink on, {args.frames} timed frames after "
            f"{args.warmup} warm-up, variants interleaved frame by frame; OpenCV threads {cv2.getNumThreads()}; "
            f"1-min load average {load0:.2f} at the start, {os.getloadavg()[0]:.2f} at the end "
            f"({os.cpu_count()} CPUs)."
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
