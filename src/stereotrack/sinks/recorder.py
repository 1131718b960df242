"""The run folder (DESIGN.md §3), written frame by frame so a crash keeps every finished frame.

```
results.jsonl    one JSON line per frame (see ``result_to_record``)
masks/000000.png uint16 instance ids, 0 = background (same convention as gt/masks)
run.json         config, versions, summary (frames, mean FPS, per-stage ms)
depth/           optional: depth used for 3-D (refined when enabled), uint16 mm
objects/         optional: PLY point cloud per object and frame (000000_<id>.ply)
```
Order per frame: mask PNG (atomic rename), optional depth/PLY, then the results line; so every
line that parses has its mask on disk, whatever moment the process dies.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stereotrack.frame import FrameResult
from stereotrack.sources.recording import encode_depth


def mask_to_rle(mask: np.ndarray) -> dict[str, Any]:
    """COCO RLE (column-major, counts as a UTF-8 string), as pycocotools writes it."""
    from pycocotools import mask as mask_utils

    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(s) for s in rle["size"]], "counts": rle["counts"].decode("ascii")}


def rle_to_mask(rle: dict[str, Any]) -> np.ndarray:
    from pycocotools import mask as mask_utils

    return mask_utils.decode({"size": rle["size"], "counts": rle["counts"].encode("ascii")}).astype(bool)


def _num(x: float) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else round(float(x), 6)


def _vec(v: np.ndarray) -> list[float | None]:
    return [_num(x) for x in np.asarray(v, dtype=float).ravel()]


def result_to_record(result: FrameResult) -> dict[str, Any]:
    """One results.jsonl line: NaN becomes null so every line is strict JSON."""
    objects = []
    for obj in result.objects():
        objects.append(
            {
                "id": obj.id,
                "label": obj.label,
                "score": _num(obj.score),
                "present": obj.present,
                "bbox_xyxy": _vec(obj.bbox_xyxy),
                "mask_rle": mask_to_rle(obj.mask),
                "depth_median_m": _num(obj.depth_median_m),
                "centroid_m": _vec(obj.centroid_m),
                "extent_m": _vec(obj.extent_m),
                "normal": _vec(obj.normal),
                "n_points": obj.n_points,
            }
        )
    return {
        "index": int(result.index),
        "timestamp": float(result.timestamp),
        "timings_ms": {k: round(float(v), 3) for k, v in result.timings_ms.items()},
        "objects": objects,
    }


def _atomic_imwrite(path: Path, img: np.ndarray) -> None:
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    if not cv2.imwrite(str(tmp), img):
        raise OSError(f"could not write {tmp}")
    os.replace(tmp, path)


def versions() -> dict[str, str]:
    import stereotrack

    out = {
        "stereotrack": stereotrack.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    out["opencv"] = cv2.__version__
    for name in ("torch", "transformers"):
        mod = __import__("sys").modules.get(name)
        if mod is not None:
            out[name] = getattr(mod, "__version__", "?")
    return out


class RunRecorder:
    """Writes a run folder incrementally; ``close`` writes the summary into run.json."""

    def __init__(
        self,
        root: str | Path,
        config: dict[str, Any] | None = None,
        save_depth: bool = False,
        save_ply: bool = False,
        overwrite: bool = False,
    ) -> None:
        self.root = Path(root)
        if (self.root / "results.jsonl").exists() and not overwrite:
            raise FileExistsError(
                f"{self.root} already holds a run; choose another --out or pass --overwrite"
            )
        (self.root / "masks").mkdir(parents=True, exist_ok=True)
        self.save_depth, self.save_ply = save_depth, save_ply
        if save_depth:
            (self.root / "depth").mkdir(exist_ok=True)
        if save_ply:
            (self.root / "objects").mkdir(exist_ok=True)
        self.config = config or {}
        self._lines = (self.root / "results.jsonl").open("w")
        self._timings: dict[str, list[float]] = {}
        self._stamps: list[float] = []
        self._started = time.time()
        self.frames = 0
        self.summary_extra: dict[str, Any] = {}
        self._write_run_json(final=False)

    def write(self, result: FrameResult) -> None:
        name = f"{result.index:06d}"
        _atomic_imwrite(self.root / "masks" / f"{name}.png", result.instance_map())
        if self.save_depth and result.depth is not None:
            _atomic_imwrite(self.root / "depth" / f"{name}.png", encode_depth(result.depth))
        if (
            self.save_ply
            and result.depth is not None
            and result.masks is not None
            and result.frame is not None
        ):
            from stereotrack.sinks.ply import write_ply

            for obj_id, mask in zip(result.ids, result.masks, strict=True):
                points = result.frame.camera.backproject(result.depth, mask)
                if len(points):
                    colours = result.frame.left[mask & np.isfinite(result.depth) & (result.depth > 0)]
                    write_ply(self.root / "objects" / f"{name}_{int(obj_id)}.ply", points, colours)
        self._lines.write(json.dumps(result_to_record(result)) + "\n")
        self._lines.flush()
        self.frames += 1
        self._stamps.append(time.perf_counter())
        for k, v in result.timings_ms.items():
            self._timings.setdefault(k, []).append(float(v))

    def summary(self) -> dict[str, Any]:
        fps = float("nan")
        if len(self._stamps) > 1:
            fps = (len(self._stamps) - 1) / max(self._stamps[-1] - self._stamps[0], 1e-9)
        return {
            "frames": self.frames,
            "mean_fps": _num(fps),
            "stage_ms": {k: _num(float(np.mean(v))) for k, v in self._timings.items()},
            "wall_s": round(time.time() - self._started, 3),
            **self.summary_extra,
        }

    def _write_run_json(self, final: bool) -> None:
        data = {"config": self.config, "versions": versions(), "complete": final, "summary": self.summary()}
        tmp = self.root / "run.json.tmp"
        tmp.write_text(json.dumps(data, indent=1, default=str))
        os.replace(tmp, self.root / "run.json")

    def close(self) -> None:
        if not self._lines.closed:
            self._lines.close()
            self._write_run_json(final=True)


def read_results(root: str | Path) -> list[dict[str, Any]]:
    """Every complete line of a run folder's results.jsonl (a torn last line is skipped)."""
    path = Path(root) / "results.jsonl"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} not found: is {root} a run folder written by `stereotrack run --out`?"
        )
    out = []
    lines = path.read_text().splitlines()
    for i, line in enumerate(lines):
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            if i != len(lines) - 1:
                raise
    return out
