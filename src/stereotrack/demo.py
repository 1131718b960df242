"""`stereotrack demo`: every synthetic scenario through the full pipeline, with a results table.

Uses SAM2 + GroundingDINO when both checkpoints are already on this machine (never downloads);
otherwise the classical CPU tracker, prompted like a user would: a box on each object when it first
comes into view (taken from the scene's ground truth, so late arrivals get prompted too). It writes,
per scenario, a run folder and an annotated video, and prints IoU, boundary IoU, depth error inside
the objects, 3-D centroid error against ground truth, FPS and per-stage milliseconds.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stereotrack.frame import FrameResult, StereoFrame, mask_box
from stereotrack.prompt import Prompt
from stereotrack.track.sam2_settings import DEFAULT_MODEL

SAM2_ID = DEFAULT_MODEL
GDINO_ID = "IDEA-Research/grounding-dino-tiny"
MIN_PROMPT_PIXELS = 150
"""An object gets its scene prompt once this many of its pixels are visible (and it is off the border)."""


class ScenePrompter:
    """Prompts each GT object with its box when it first becomes visible; GT ids become object ids.

    A :class:`stereotrack.prompt.Prompter`: the demo passes it as ``Pipeline(prompter=...)``.
    """

    reads_2d_only = True  # previous is not read at all (the pipeline need not wait for its 3-D stage)

    def __init__(self) -> None:
        self.prompted: set[int] = set()

    def reset(self) -> None:
        self.prompted.clear()

    def prompts(self, frame: StereoFrame, previous: FrameResult | None) -> list[Prompt]:
        if frame.gt is None or frame.gt.masks is None:
            raise ValueError(
                "the scene prompter needs ground-truth masks (a synthetic scene or annotated recording)"
            )
        out = []
        masks = frame.gt.masks
        h, w = masks.shape
        for obj_id in np.unique(masks):
            if obj_id == 0 or int(obj_id) in self.prompted:
                continue
            ys, xs = np.nonzero(masks == obj_id)
            touches_border = xs.min() == 0 or ys.min() == 0 or xs.max() == w - 1 or ys.max() == h - 1
            if len(xs) < MIN_PROMPT_PIXELS or touches_border:
                continue
            self.prompted.add(int(obj_id))
            x0, y0, x1, y1 = (float(v) for v in mask_box(masks == obj_id))  # type: ignore[union-attr]  # non-empty
            box = (x0, y0, x1, y1)
            out.append(Prompt(int(obj_id), box=box, label=frame.gt.labels.get(int(obj_id), ""), kind="new"))
        return out

    def remove_object(self, obj_id: int) -> None:
        """A removed object is not prompted again."""
        self.prompted.add(int(obj_id))


@dataclass
class ScenarioScore:
    """Accumulates per-object metrics of one scenario against ground truth."""

    scenario: str
    tracker: str
    frames: int = 0
    iou: list[float] = field(default_factory=list)
    biou: list[float] = field(default_factory=list)
    depth_abs_m: list[float] = field(default_factory=list)
    centroid_err_m: list[float] = field(default_factory=list)
    stage_ms: dict[str, list[float]] = field(default_factory=dict)

    def add(self, result: FrameResult) -> None:
        from stereotrack.eval.metrics import boundary_iou, iou
        from stereotrack.summaries import objects_3d

        frame = result.frame
        assert frame is not None and frame.gt is not None and frame.gt.masks is not None
        self.frames += 1
        for k, v in result.timings_ms.items():
            self.stage_ms.setdefault(k, []).append(v)
        gt_ids = [int(i) for i in np.unique(frame.gt.masks) if i != 0]
        pred = (
            {int(i): m for i, m in zip(result.ids, result.masks, strict=True)}
            if result.masks is not None
            else {}
        )
        gt_depth = frame.gt.depth
        for obj_id in sorted(set(gt_ids) | set(pred)):
            gt_mask = frame.gt.masks == obj_id
            p_mask = pred.get(obj_id, np.zeros_like(gt_mask))
            if not gt_mask.any() and not p_mask.any():
                continue
            self.iou.append(iou(p_mask, gt_mask))
            self.biou.append(boundary_iou(p_mask, gt_mask))
        if result.depth is not None and gt_depth is not None:
            for obj_id in gt_ids:
                gt_mask = frame.gt.masks == obj_id
                ok = gt_mask & np.isfinite(result.depth) & np.isfinite(gt_depth)
                self.depth_abs_m.extend(np.abs(result.depth[ok] - gt_depth[ok]).tolist()[:5000])
            # 3-D centroid of what was tracked vs the centroid of the true object from true depth.
            for obj in result.objects():
                if obj.id not in gt_ids or not math.isfinite(obj.centroid_m[0]):
                    continue
                truth = objects_3d(gt_depth, (frame.gt.masks == obj.id)[None], frame.camera).centroids_m[0]
                if np.isfinite(truth).all():
                    self.centroid_err_m.append(float(np.linalg.norm(obj.centroid_m - truth)))

    def row(self) -> dict[str, Any]:
        def mean(v: list[float]) -> float | None:
            return round(float(np.mean(v)), 4) if v else None

        total = self.stage_ms.get("total", [])
        return {
            "scenario": self.scenario,
            "tracker": self.tracker,
            "frames": self.frames,
            "iou": mean(self.iou),
            "biou": mean(self.biou),
            "depth_mae_mm": None
            if not self.depth_abs_m
            else round(1e3 * float(np.mean(self.depth_abs_m)), 2),
            "centroid_err_mm": None
            if not self.centroid_err_m
            else round(1e3 * float(np.median(self.centroid_err_m)), 2),
            "fps": None if not total else round(1e3 / float(np.mean(total)), 2),
            "stage_ms": {k: round(float(np.mean(v)), 1) for k, v in self.stage_ms.items() if k != "capture"},
        }


def models_missing() -> str | None:
    """Why the model path cannot run here (None when SAM2 and GroundingDINO are installed and cached)."""
    missing = [m for m in ("torch", "transformers") if importlib.util.find_spec(m) is None]
    if missing:
        return f"{' and '.join(missing)} not installed (pip install 'stereotrack[models]')"
    from huggingface_hub import try_to_load_from_cache

    absent = [
        repo
        for repo in (SAM2_ID, GDINO_ID)
        if not isinstance(try_to_load_from_cache(repo, "config.json"), str)
    ]
    if absent:
        return "weights not in the local cache (" + " + ".join(f"`hf download {r}`" for r in absent) + ")"
    return None


def models_available() -> bool:
    """True when SAM2 and GroundingDINO checkpoints are in the local Hugging Face cache."""
    return models_missing() is None


def format_table(rows: list[dict[str, Any]]) -> str:
    def f(v: Any, digits: int = 3) -> str:
        return "-" if v is None else (f"{v:.{digits}f}" if isinstance(v, float) else str(v))

    head = "| scenario | tracker | frames | IoU | BIoU | depth MAE mm | centroid err mm | FPS | ms depth / track / refine / 3d |"
    lines = [head, "|" + "|".join(["---"] * 9) + "|"]
    for r in rows:
        ms = r["stage_ms"]
        stages = " / ".join(f(ms.get(k), 0) for k in ("depth", "track", "refine", "3d"))
        lines.append(
            f"| {r['scenario']} | {r['tracker']} | {r['frames']} | {f(r['iou'])} | {f(r['biou'])} | "
            f"{f(r['depth_mae_mm'], 1)} | {f(r['centroid_err_mm'], 1)} | {f(r['fps'], 1)} | {stages} |"
        )
    return "\n".join(lines)


def run_demo(
    scenarios: list[str] | None = None,
    out: Path = Path("runs/demo"),
    frames: int = 20,
    resolution: tuple[int, int] = (640, 360),
    as_json: bool = False,
    overwrite: bool = True,
) -> int:
    from tqdm import tqdm

    from stereotrack.pipeline import Pipeline, PipelineConfig
    from stereotrack.sinks.base import Sink
    from stereotrack.sinks.recorder import RunRecorder
    from stereotrack.sinks.video import VideoSink
    from stereotrack.sources.synthetic import SynthConfig, SyntheticSource, list_scenarios
    from stereotrack.sources.synthetic.aruco_scene import SCENARIOS as FIDUCIAL_SCENES

    # Fiducial scenes are for `eval aruco`: paper sheets, nothing to track.
    names = scenarios or [name for name, _ in list_scenarios() if name not in FIDUCIAL_SCENES]
    missing = models_missing()
    use_models = missing is None
    tracker = "sam2" if use_models else "classical"
    log = sys.stderr
    if use_models:
        print(f"demo: {SAM2_ID} and {GDINO_ID} found locally: SAM2 tracker with text prompts", file=log)
    else:
        print(
            f"demo: the model path (SAM2 + GroundingDINO) needs what is missing here: {missing}; using the "
            "classical CPU tracker, prompted with a box per object from the scene when it comes into view.",
            file=log,
        )
    rows = []
    if (out / "summary.md").exists():
        print(f"demo: replacing the previous demo results in {out} (pass --out DIR to keep them)", file=log)
    out.mkdir(parents=True, exist_ok=True)
    for name in names:
        source = SyntheticSource(SynthConfig(name, frames=frames, resolution=resolution))
        labels = sorted({lab for lab in source.labels.values()}) if hasattr(source, "labels") else []
        config = PipelineConfig(
            source=f"synth:{name}",
            tracker=tracker,
            text=(". ".join(labels) + ".") if use_models and labels else None,
            detector="grounding-dino",
        )
        run_dir = out / name
        sinks: list[Sink] = [
            RunRecorder(run_dir, {"demo": config.to_dict()}, overwrite=overwrite),
            VideoSink(run_dir / "annotated.mp4"),
        ]
        pipeline = Pipeline(
            config, source=source, sinks=sinks, prompter=None if use_models else ScenePrompter()
        )
        score = ScenarioScore(name, tracker)
        t0 = time.perf_counter()
        with pipeline:
            for result in tqdm(pipeline, total=frames, desc=name, unit="frame", file=log, leave=False):
                score.add(result)
        row = score.row()
        row["wall_s"] = round(time.perf_counter() - t0, 1)
        rows.append(row)
        print(f"{name}: IoU {row['iou']}, {row['wall_s']} s -> {run_dir}/annotated.mp4", file=log)
    (out / "summary.json").write_text(json.dumps(rows, indent=1))
    table = format_table(rows)
    (out / "summary.md").write_text(table + "\n")
    if as_json:
        print(json.dumps(rows, indent=1))
    else:
        print(table)
        print(
            f"\nFPS counts the pipeline's work per frame (depth, tracking, refinement, 3-D); rendering the scene "
            f"is excluded. Outputs: {out}/<scenario>/ (results.jsonl, masks/, annotated.mp4), {out}/summary.md"
        )
    return 0
