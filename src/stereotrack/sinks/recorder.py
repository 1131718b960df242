"""The run folder (DESIGN.md §3), written frame by frame so a crash keeps every finished frame.

```
results.jsonl    one JSON line per frame (see ``result_to_record``)
masks/000000.png uint16 instance ids, 0 = background (same convention as gt/masks)
run.json         config, versions, summary (frames, mean FPS, per-stage ms)
depth/           optional: depth used for 3-D (refined when enabled), uint16 mm
objects/         optional: PLY point cloud per object and frame (000000_<id>.ply)
```
Order per frame: mask PNG, optional depth/PLY (each written to a temporary name and renamed), then
the results line; so every line has its mask on disk, whatever moment the process dies. Every
``SYNC_EVERY`` frames and at close the files, then the lines, are fsynced (safe_io.DurableBatch):
a power cut loses at most the frames since the last sync; run.json is fsynced on every write. A failed
write (full disk) leaves no torn line and no temporary file, and run.json says how the run ended:
``complete`` is false until ``close`` after a full run, with ``stop_reason``. Per-stage timings are
running statistics (bounded memory however long the run).
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import platform
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stereotrack.formats import check_object_id, encode_depth
from stereotrack.frame import FrameResult
from stereotrack.registry import register
from stereotrack.safe_io import (
    AppendLog,
    DurableBatch,
    OutputError,
    atomic_imwrite,
    atomic_path,
    atomic_write_bytes,
    atomic_write_json,
    clear_outputs,
    describe_os_error,
    make_dirs,
)
from stereotrack.sinks.mask_codec import instance_map, mask_to_rle
from stereotrack.sinks.png16 import encode_png16
from stereotrack.sinks.stats import RunningStat


def rle_to_mask(rle: dict[str, Any]) -> np.ndarray:
    from pycocotools import mask as mask_utils

    return mask_utils.decode({"size": rle["size"], "counts": rle["counts"].encode("ascii")}).astype(bool)


def _num(x: float) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else round(float(x), 6)


def _vec(v: np.ndarray) -> list[float | None]:
    return [_num(x) for x in np.asarray(v, dtype=float).ravel()]


def result_to_record(result: FrameResult) -> dict[str, Any]:
    """One results.jsonl line: NaN becomes null so every line is strict JSON."""
    return _record(result)[0]


def _record(result: FrameResult) -> tuple[dict[str, Any], np.ndarray]:
    """The results line and the (N, 4) mask boxes it holds (the instance map reuses them)."""
    objects = []
    boxes = np.full((len(result), 4), np.nan)
    for row, obj in enumerate(result.objects()):
        boxes[row] = obj.bbox_xyxy
        objects.append(
            {
                "id": obj.id,
                "label": obj.label,
                "score": _num(obj.score),
                "present": obj.present,
                "bbox_xyxy": _vec(obj.bbox_xyxy),
                "mask_rle": mask_to_rle(obj.mask, obj.bbox_xyxy),
                "depth_median_m": _num(obj.depth_median_m),
                "centroid_m": _vec(obj.centroid_m),
                "extent_m": _vec(obj.extent_m),
                "normal": _vec(obj.normal),
                "n_points": obj.n_points,
                **(result.objects3d.record(row) if result.objects3d is not None else {}),
            }
        )
        zed = (result.zed_objects or {}).get(obj.id)
        if zed is not None:
            objects[-1]["zed"] = zed.to_dict()
    record = {
        "index": int(result.index),
        "timestamp": _num(result.timestamp),
        "timings_ms": {k: round(float(v), 3) for k, v in result.timings_ms.items()},
        "objects": objects,
        "plane": result.objects3d.plane_record() if result.objects3d is not None else None,
    }
    return record, boxes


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


RUN_FILES = ("results.jsonl", "run.json", "masks", "depth", "objects")
"""What a RunRecorder writes (and ``overwrite`` removes first, so no stale mask is scored later)."""
_RUN_JSON_EVERY_S = 2.0


@register("sink", "recorder", help="run folder: results.jsonl, masks/, run.json")
class RunRecorder:
    """Writes a run folder incrementally; ``close`` writes the summary into run.json.

    ``finish(stop_reason, complete=...)`` (called by whoever knows why the run ended) records how it
    ended; without it a closed run counts as complete. A failed write marks the run incomplete.
    """

    def __init__(
        self,
        root: str | Path,
        config: dict[str, Any] | None = None,
        save_depth: bool = False,
        save_ply: bool = False,
        overwrite: bool = False,
    ) -> None:
        self.root = Path(root)
        results = self.root / "results.jsonl"
        if results.exists() or results.is_symlink():
            if not overwrite:
                raise FileExistsError(
                    f"{self.root} already holds a run; choose another --out or pass --overwrite"
                )
            clear_outputs(self.root, RUN_FILES)
        self.save_depth, self.save_ply = save_depth, save_ply
        make_dirs(self.root, "masks", *(["depth"] if save_depth else []), *(["objects"] if save_ply else []))
        self.config = config or {}
        self._started = time.time()
        self.frames = 0
        self.summary_extra: dict[str, Any] = {}
        self._stats: dict[str, RunningStat] = {}
        self._first_stamp: float | None = None
        self._last_stamp: float | None = None
        self._stop_reason: str | None = None
        self._complete: bool | None = None
        self._failure: str | None = None
        self._last_json = 0.0
        self._write_run_json(final=False)
        self._lines = AppendLog(results, self.root)
        self._durable = DurableBatch(self._lines)

    def finish(self, stop_reason: str | None, complete: bool, **extra: Any) -> None:
        """Why the run ended (``complete``: every frame the user asked for was processed)."""
        self._stop_reason, self._complete = stop_reason, complete
        self.summary_extra.update(extra)

    def write(self, result: FrameResult) -> None:
        try:
            self._write(result)
        except OSError as err:
            self._failure = describe_os_error(err, self.root)
            raise OutputError(
                err.errno or errno.EIO,
                f"run folder {self.root}: writing frame {result.index} failed ({self._failure}); "
                f"the {self.frames} frames before it are saved",
            ) from err

    def _write(self, result: FrameResult) -> None:
        for obj_id in np.asarray(result.ids).tolist():
            check_object_id(obj_id, f"frame {result.index}")
        name = f"{result.index:06d}"
        written = [self.root / "masks" / f"{name}.png"]
        record, boxes = _record(result)  # the masks' boxes, found once: the RLE, map and PNG use only them
        ids_map = instance_map(result.ids, result.masks, result.shape, boxes)
        bands = [(int(b[1]), int(b[3])) for b in boxes if np.all(np.isfinite(b))]
        atomic_write_bytes(written[0], encode_png16(ids_map, bands), self.root, durable=False)
        if self.save_depth and result.depth is not None:
            written.append(self.root / "depth" / f"{name}.png")
            atomic_imwrite(written[-1], encode_depth(result.depth), self.root)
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
                    path = self.root / "objects" / f"{name}_{int(obj_id)}.ply"
                    with atomic_path(path, self.root) as tmp:
                        write_ply(tmp, points, colours)
                    written.append(path)
        self._lines.append(record)
        self._durable.added(*written)  # every SYNC_EVERY frames: the files, then the lines, durable
        self.frames += 1
        now = time.perf_counter()
        self._first_stamp = now if self._first_stamp is None else self._first_stamp
        self._last_stamp = now
        for k, v in result.timings_ms.items():
            self._stats.setdefault(k, RunningStat()).add(v)
        if now - self._last_json > _RUN_JSON_EVERY_S:  # progress for a run that gets killed
            self._write_run_json(final=False)

    def summary(self) -> dict[str, Any]:
        fps = float("nan")
        if self.frames > 1 and self._first_stamp is not None and self._last_stamp is not None:
            fps = (self.frames - 1) / max(self._last_stamp - self._first_stamp, 1e-9)
        return {
            "frames": self.frames,
            "mean_fps": _num(fps),
            "stage_ms": {k: _num(s.mean) for k, s in self._stats.items()},
            "stage_stats_ms": {k: s.as_dict() for k, s in self._stats.items()},
            "wall_s": round(time.time() - self._started, 3),
            **self.summary_extra,
        }

    def _write_run_json(self, final: bool) -> None:
        if final:
            complete = self._failure is None and self._complete is not False
            reason = f"writing failed: {self._failure}" if self._failure else self._stop_reason
        else:
            complete, reason = (
                False,
                "running (the process has not finished: still running, killed or crashed)",
            )
        data = {
            "config": self.config,
            "versions": versions(),
            "complete": complete,
            "stop_reason": reason,
            "summary": self.summary(),
        }
        self._last_json = time.perf_counter()
        atomic_write_json(self.root / "run.json", data, self.root)

    def close(self) -> None:
        if not self._lines.closed:
            with contextlib.suppress(OSError):  # a full disk: the write that failed was reported
                self._durable.sync()
            self._lines.close()
            try:
                self._write_run_json(final=True)
            except OSError as err:
                if self._failure is None:  # the run itself went fine: the user must hear of it
                    raise OutputError(
                        err.errno or errno.EIO,
                        f"run folder {self.root}: could not write run.json ({describe_os_error(err, self.root)}); "
                        f"results.jsonl holds all {self.frames} frames",
                    ) from err
                # else: the write failure was already raised; run.json keeps saying complete=false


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
