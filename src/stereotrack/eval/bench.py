"""FPS matrix of the full pipeline (thesis §4.4, Table 5.2): refinement x resolution x tracked objects.

For every cell the whole pipeline runs (capture from memory, depth beside tracking, tracking,
refinement, 3-D objects) on the same frames: a recording or a synthetic scenario, loaded once at the
largest resolution asked for and resized (cv2.INTER_AREA, the camera scaled with it) for the others,
so cells differ only in their configuration. Objects are prompted with the GT boxes of the largest
objects in the first frame. The first ``warmup`` frames of each cell are run but not timed
(allocations, model caches, the tracker's start-up segmentation).

Per cell: FPS from each timed frame's wall time (time between two results leaving the pipeline),
mean, std, min and max; mean and std of every stage's ms (``FrameResult.timings_ms``).

With ``tracker="sam2"`` and ``random_weights=True`` the model is the full-size architecture of the
checkpoint's config (default ``Sam2VideoConfig()`` = sam2.1-hiera-tiny at 1024 px) with random weights:
the same compute as real weights, no download; masks are meaningless, and the output says so.

JSON (``run_bench``'s return value, ``stereotrack bench --json``)::

    {"cells": [{"refine": "none", "resolution": "1280x720", "objects": 1, "frames": 10,
                "fps_mean": 4.1, "fps_std": 0.3, "fps_min": 3.6, "fps_max": 4.5,
                "stage_ms": {"capture": .., "depth": .., "detect": .., "track": .., "refine": .., "3d": ..,
                             "sinks": .., "total": .., "frame": ..},
                "stage_ms_std": {...}, "tracked": 1}, ...],
     "tracker": "classical", "model": null, "weights": "n/a", "device": "cpu", "depth": "sgbm",
     "source": "synth:fruit-1", "warmup": 2, "frames": 10, "threads": 2, "note": "...",
     "versions": {...}}

``stage_ms.frame`` is the mean wall time per frame (1000 / FPS averaged in time); ``tracked`` the number
of objects the tracker still reported on the last frame.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.frame import GroundTruth, StereoFrame, mask_box
from stereotrack.track.sam2_settings import DEFAULT_MODEL, Sam2Settings

__all__ = [
    "BenchConfig",
    "bench_csv",
    "format_bench_markdown",
    "load_bench_frames",
    "plot_bench",
    "random_sam2_model",
    "run_bench",
]

REFINE_METHODS = ("none", "thesis", "plane", "auto")
"""The matrix's refinement axis: none; thesis (RANSAC/WLS rule of the thesis); robust plane; auto."""
RESOLUTIONS = ((1280, 720), (1920, 1080))
OBJECT_COUNTS = (1, 2, 3)


@dataclass(frozen=True)
class BenchConfig:
    """The matrix and how each cell runs."""

    source: str = "synth:fruit-1"
    """Recording folder (with gt/masks/ for the prompts) or ``synth:SCENARIO``."""
    refine: tuple[str, ...] = REFINE_METHODS
    """Refinement methods (rows)."""
    resolutions: tuple[tuple[int, int], ...] = RESOLUTIONS
    """(width, height) per resolution."""
    objects: tuple[int, ...] = OBJECT_COUNTS
    """Numbers of tracked objects (columns)."""
    frames: int = 10
    """Timed frames per cell."""
    warmup: int = 2
    """Frames run before timing starts, per cell."""
    tracker: str = "classical"
    """Tracker backend (registry kind ``tracker``)."""
    random_weights: bool = False
    """SAM2: full-size model with random weights (no download; same compute as real weights)."""
    sam2: Sam2Settings = field(default_factory=Sam2Settings)
    """SAM2 checkpoint (its config gives the architecture when ``random_weights``), input size, precision,
    compile and memory length."""
    device: str = "cpu"
    """Torch device for SAM2."""
    depth: str = "sgbm"
    """Depth backend (registry kind ``depth``): sgbm, camera (recording's depth/), gt ..."""
    seed: int = 0
    """Synthetic scene seed."""

    def __post_init__(self) -> None:
        if self.frames < 1 or self.warmup < 0:
            raise ValueError(f"bench: frames must be >= 1 and warmup >= 0, got {self.frames}, {self.warmup}")
        if not self.refine or not self.resolutions or not self.objects:
            raise ValueError("bench: --refine, --resolutions and --objects each need at least one value")
        if min(self.objects) < 1:
            raise ValueError(f"bench: object counts must be >= 1, got {self.objects}")
        from stereotrack import registry

        for method in self.refine:
            if method != "none":
                registry.get("refiner", method)  # unknown names raise, listing the valid ones
        registry.get("tracker", self.tracker)
        registry.get("depth", self.depth)


# ---- frames ----------------------------------------------------------------------------------------------
def _resize_frame(frame: StereoFrame, size: tuple[int, int], index: int) -> StereoFrame:
    w, h = size
    cam = frame.camera.resized(w, h) if frame.camera.size != size else frame.camera

    def img(a: np.ndarray) -> np.ndarray:
        return a if a.shape[1] == w and a.shape[0] == h else cv2.resize(a, size, interpolation=cv2.INTER_AREA)

    def nearest(a: np.ndarray | None) -> np.ndarray | None:
        if a is None or (a.shape[1] == w and a.shape[0] == h):
            return a
        return cv2.resize(a, size, interpolation=cv2.INTER_NEAREST)

    gt = frame.gt
    if gt is not None:
        gt = GroundTruth(depth=nearest(gt.depth), masks=nearest(gt.masks), labels=dict(gt.labels))
    return StereoFrame(
        left=img(frame.left),
        right=img(frame.right),
        camera=cam,
        index=index,
        timestamp=frame.timestamp,
        depth=nearest(frame.depth),
        gt=gt,
        pose=frame.pose,
    )


def load_bench_frames(config: BenchConfig) -> list[StereoFrame]:
    """warmup + frames frames at the largest requested resolution (synthetic: rendered at that size)."""
    n = config.warmup + config.frames
    largest = max(config.resolutions, key=lambda r: r[0] * r[1])
    if config.source.startswith("synth:"):
        from stereotrack.sources.synthetic import SynthConfig, SyntheticSource

        # supersample 1: the timing does not depend on anti-aliasing, and rendering is the slow part here.
        synth = SynthConfig(config.source[6:], frames=n, resolution=largest, seed=config.seed, supersample=1)
        with SyntheticSource(synth) as src:
            return [src[i] for i in range(n)]
    from stereotrack.sources.recording import RecordingSource

    rec = RecordingSource(config.source)
    if len(rec) < n:
        raise ValueError(
            f"{config.source} has {len(rec)} frames, the bench needs warmup + frames = {n}; "
            "lower --frames/--warmup or record a longer sequence"
        )
    return [_resize_frame(rec[i], largest, rec[i].index) for i in range(n)]


class MemorySource:
    """Frames already in memory, delivered in order (a recording: every frame, none dropped)."""

    is_live = False

    def __init__(self, frames: Sequence[StereoFrame]) -> None:
        self.frames = list(frames)
        self.camera: StereoCamera = self.frames[0].camera

    def __iter__(self) -> Iterator[StereoFrame]:
        return iter(self.frames)

    def __len__(self) -> int:
        return len(self.frames)

    def close(self) -> None:
        pass


def prompt_boxes(frame: StereoFrame, count: int) -> list[tuple[int, tuple[float, float, float, float]]]:
    """(GT id, box) of the ``count`` largest GT objects in ``frame`` (ids in ascending order)."""
    if frame.gt is None or frame.gt.masks is None:
        raise ValueError(
            "bench: the source has no ground-truth masks to place the prompts; use a synthetic scenario "
            "(synth:fruit-1) or a recording with gt/masks/"
        )
    masks = frame.gt.masks
    ids, areas = np.unique(masks[masks > 0], return_counts=True)
    if len(ids) < count:
        raise ValueError(
            f"bench: {count} objects asked for but the first frame shows {len(ids)}; use a scene with more "
            "objects (synth:fruit-1 has 4) or fewer --objects"
        )
    chosen = sorted(int(i) for i in ids[np.argsort(-areas, kind="stable")[:count]])
    boxes = []
    for obj in chosen:
        box = mask_box(masks == obj)
        assert box is not None  # chosen among the ids the mask holds
        boxes.append((obj, (float(box[0]), float(box[1]), float(box[2]), float(box[3]))))
    return boxes


# ---- SAM2 ------------------------------------------------------------------------------------------------
def random_sam2_model(model: str = DEFAULT_MODEL, device: str = "cpu", image_size: int | None = None) -> Any:
    """A full-size SAM2 video model with random weights (no download).

    The architecture comes from ``model``'s config when it is available locally, else from
    ``Sam2VideoConfig()`` (transformers' default is sam2.1-hiera-tiny). Weights are re-initialised so
    object scores are positive and masks non-empty: the per-object work is then what real weights do.
    """
    import torch
    from transformers import Sam2VideoConfig, Sam2VideoModel

    from stereotrack.track.sam2.loading import load_config, resize_config
    from stereotrack.track.sam2.testing import randomize_weights

    try:
        config = load_config(model, local_files_only=True)
        source = f"{model} config"
    except Exception:  # not in the cache: the default config is the same hiera-tiny architecture
        config = Sam2VideoConfig()
        source = "transformers Sam2VideoConfig() (sam2.1-hiera-tiny)"
    if image_size is not None:
        config = resize_config(config, image_size)
    torch.manual_seed(0)
    net = Sam2VideoModel(config)  # type: ignore[arg-type]  # load_config returns the Sam2VideoConfig it read
    randomize_weights(net, seed=0)
    net = net.to(torch.device(device)).eval()  # type: ignore[arg-type]  # transformers types .to() oddly
    net.stereotrack_architecture = source
    return net


def _sam2_factory(config: BenchConfig) -> tuple[Any, str]:
    from stereotrack.track.sam2 import Sam2Tracker

    settings = config.sam2
    if config.random_weights:
        net = random_sam2_model(settings.model, config.device, settings.image_size)
        weights = f"random (full-size architecture from {net.stereotrack_architecture}; timings valid, masks meaningless)"
        return (lambda: Sam2Tracker(net, **settings.engine_kwargs())), weights
    tracker = Sam2Tracker.from_pretrained(
        settings.model, device=config.device, image_size=settings.image_size, **settings.engine_kwargs()
    )
    net = tracker.model
    return (lambda: Sam2Tracker(net, **settings.engine_kwargs())), f"pretrained {settings.model}"


# ---- running ---------------------------------------------------------------------------------------------
def _stats(values: Sequence[float]) -> tuple[float, float]:
    a = np.asarray(values, np.float64)
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0


def run_cell(
    frames: Sequence[StereoFrame],
    refine: str,
    objects: int,
    config: BenchConfig,
    make_tracker: Any = None,
) -> dict[str, Any]:
    """Time one configuration on ``frames`` (already at the cell's resolution)."""
    from stereotrack.pipeline import Pipeline, PipelineConfig
    from stereotrack.prompt import Prompt

    prompts = tuple(Prompt(i, box=b) for i, b in prompt_boxes(frames[0], objects))
    pcfg = PipelineConfig(
        source="bench:memory",
        tracker=config.tracker,
        sam2=config.sam2,
        device=config.device,
        depth=config.depth,
        refine=refine,
        prompts=prompts,
    )
    tracker = make_tracker() if make_tracker is not None else None
    timings: list[dict[str, float]] = []
    walls: list[float] = []
    tracked = 0
    with Pipeline(pcfg, source=MemorySource(frames), tracker=tracker) as pipe:
        last = time.perf_counter()
        for k, result in enumerate(pipe):
            now = time.perf_counter()
            if k >= config.warmup:
                timings.append(dict(result.timings_ms))
                walls.append((now - last) * 1e3)
            tracked = int(np.count_nonzero(result.present)) if result.present is not None else 0
            last = now
    if not walls:
        raise RuntimeError(f"bench cell refine={refine} objects={objects}: no timed frame (source too short)")
    fps = [1000.0 / w for w in walls]
    stages = sorted({s for t in timings for s in t})
    stage_ms, stage_std = {}, {}
    for s in stages:
        stage_ms[s], stage_std[s] = _stats([t.get(s, 0.0) for t in timings])
    stage_ms["frame"], stage_std["frame"] = _stats(walls)
    fps_mean, fps_std = _stats(fps)
    w, h = frames[0].camera.size
    return {
        "refine": refine,
        "resolution": f"{w}x{h}",
        "objects": objects,
        "frames": len(walls),
        # Time-averaged FPS (frames / time) is what a robot sees; per-frame FPS gives the spread.
        "fps_mean": 1000.0 / stage_ms["frame"],
        "fps_frame_mean": fps_mean,
        "fps_std": fps_std,
        "fps_min": float(min(fps)),
        "fps_max": float(max(fps)),
        "stage_ms": stage_ms,
        "stage_ms_std": stage_std,
        "tracked": tracked,
    }


def run_bench(config: BenchConfig, progress: bool = False) -> dict[str, Any]:
    """Run the whole matrix; see the module docstring for the returned (JSON-able) dict."""
    t0 = time.perf_counter()
    base = load_bench_frames(config)
    make_tracker, weights = (None, "n/a (classical tracker needs none)")
    if config.tracker == "sam2":
        make_tracker, weights = _sam2_factory(config)
    cells = []
    n_cells = len(config.resolutions) * len(config.refine) * len(config.objects)
    for res in config.resolutions:
        frames = [_resize_frame(f, res, f.index) for f in base]
        for refine in config.refine:
            for objects in config.objects:
                cell = run_cell(frames, refine, objects, config, make_tracker)
                cells.append(cell)
                if progress:
                    import sys

                    print(
                        f"[{len(cells)}/{n_cells}] {cell['resolution']} refine={refine} objects={objects}: "
                        f"{cell['fps_mean']:.2f} FPS",
                        file=sys.stderr,
                        flush=True,
                    )
    return {
        "cells": cells,
        "tracker": config.tracker,
        "model": config.sam2.model if config.tracker == "sam2" else None,
        "weights": weights,
        "device": config.device,
        "depth": config.depth,
        "source": config.source,
        "warmup": config.warmup,
        "frames": config.frames,
        "threads": _threads(),
        "wall_s": time.perf_counter() - t0,
        "note": _note(config, weights),
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(config).items()},
        "versions": _versions(),
    }


def _threads() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _note(config: BenchConfig, weights: str) -> str:
    note = (
        f"full pipeline ({config.depth} depth, {config.tracker} tracker"
        + (
            f" on {config.device}, {_sam2_summary(config.sam2)}, weights: {weights}"
            if config.tracker == "sam2"
            else ""
        )
        + f"), {config.frames} timed frames per cell after {config.warmup} warm-up frames, {_threads()} CPU threads"
    )
    return note


def _sam2_summary(settings: Sam2Settings) -> str:
    size = f"{settings.image_size} px input" if settings.image_size else "model's input size"
    extra = ", compiled" if settings.compile else ""
    return f"{size}, {settings.precision}, {settings.num_recent} recent memories{extra}"


def _versions() -> dict[str, str]:
    import platform

    out = {"python": platform.python_version(), "numpy": np.__version__, "opencv": cv2.__version__}
    try:
        import torch

        out["torch"] = torch.__version__
    except ImportError:
        pass
    return out


# ---- output ----------------------------------------------------------------------------------------------
def _range(cell: dict[str, Any]) -> str:
    return f"{cell['fps_mean']:.2f} ± {cell['fps_std']:.2f}"


def format_bench_markdown(result: dict[str, Any]) -> str:
    """Table 5.2 layout: a row per (resolution, refinement), a column per object count (FPS mean ± std),
    then a per-stage table (ms) for every cell."""
    from stereotrack.eval.report import markdown_table

    cells = result["cells"]
    objects = sorted({c["objects"] for c in cells})
    index = {(c["resolution"], c["refine"], c["objects"]): c for c in cells}
    rows = []
    for res in dict.fromkeys(c["resolution"] for c in cells):
        for ref in dict.fromkeys(c["refine"] for c in cells):
            rows.append(
                [res, ref]
                + [(_range(index[(res, ref, o)]) if (res, ref, o) in index else "-") for o in objects]
            )
    header = ["resolution", "refinement"] + [f"{o} object{'s' if o > 1 else ''} (FPS)" for o in objects]
    main = markdown_table(header, rows, ["l", "l"] + ["r"] * len(objects))
    stages = [
        s
        for s in ("depth", "detect", "track", "refine", "3d", "total", "frame")
        if any(s in c["stage_ms"] for c in cells)
    ]
    srows = [
        [c["resolution"], c["refine"], str(c["objects"])]
        + [f"{c['stage_ms'].get(s, math.nan):.1f}" for s in stages]
        for c in cells
    ]
    detail = markdown_table(
        ["resolution", "refinement", "objects", *[f"{s} ms" for s in stages]],
        srows,
        ["l", "l", "r"] + ["r"] * len(stages),
    )
    return "\n".join([f"FPS matrix: {result['note']}", "", main, "", "Per-stage mean ms:", "", detail])


def bench_csv(result: dict[str, Any]) -> str:
    """One CSV row per cell: configuration, FPS statistics, every stage's mean ms."""
    from stereotrack.eval.report import csv_table

    stages = sorted({s for c in result["cells"] for s in c["stage_ms"]})
    header = ["resolution", "refine", "objects", "frames", "fps_mean", "fps_std", "fps_min", "fps_max"]
    header += [f"{s}_ms" for s in stages]
    rows = [
        [c["resolution"], c["refine"], c["objects"], c["frames"]]
        + [f"{c[k]:.4f}" for k in ("fps_mean", "fps_std", "fps_min", "fps_max")]
        + [f"{c['stage_ms'].get(s, math.nan):.3f}" for s in stages]
        for c in result["cells"]
    ]
    return csv_table(header, rows)


def plot_bench(result: dict[str, Any], path: str | Path) -> Path:
    """PNG: FPS bars (mean, std as error bars) per configuration, one panel per resolution."""
    from stereotrack.eval.report import pyplot, save_figure

    plt = pyplot()

    cells = result["cells"]
    resolutions = list(dict.fromkeys(c["resolution"] for c in cells))
    refines = list(dict.fromkeys(c["refine"] for c in cells))
    objects = sorted({c["objects"] for c in cells})
    fig, axes = plt.subplots(
        1, len(resolutions), figsize=(4.8 * len(resolutions), 3.6), squeeze=False, sharey=True
    )
    width = 0.8 / len(objects)
    for ax, res in zip(axes[0], resolutions, strict=True):
        x = np.arange(len(refines))
        for k, o in enumerate(objects):
            sel = [
                next(
                    (c for c in cells if c["resolution"] == res and c["refine"] == r and c["objects"] == o),
                    None,
                )
                for r in refines
            ]
            ax.bar(
                x + (k - (len(objects) - 1) / 2) * width,
                [c["fps_mean"] if c else 0 for c in sel],
                width,
                yerr=[c["fps_std"] if c else 0 for c in sel],
                capsize=2,
                label=f"{o} obj",
            )
        ax.set_xticks(x, refines)
        ax.set_title(res)
        ax.set_ylabel("FPS")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"{result['tracker']} tracker, {result['depth']} depth", fontsize=10)
    return save_figure(fig, path)


def parse_resolutions(text: str) -> tuple[tuple[int, int], ...]:
    """``"1280x720,1920x1080"`` -> ((1280, 720), (1920, 1080))."""
    out = []
    for item in text.split(","):
        w, _, h = item.strip().lower().partition("x")
        try:
            out.append((int(w), int(h)))
        except ValueError:
            raise ValueError(f"resolution {item!r}: expected WIDTHxHEIGHT, e.g. 1280x720") from None
    return tuple(out)
