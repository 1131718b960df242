"""Depth evaluation of a folder of depth maps (or SGBM on the fly) against a recording's GT depth.

GT depth comes from ``gt_dir/gt/depth/`` (``gt_dir/depth/`` when the folder has no ``gt/``), decoded
with ``gt_dir/camera.yaml``'s depth_scale. The prediction is either a folder holding ``depth/`` (a run
folder's refined depth, or a recording's camera depth; its own camera.yaml's depth_scale when it has
one, else 0.001 m per unit) or the string ``"sgbm"``: depth computed from ``gt_dir``'s stereo pairs by
``stereotrack.depth.SGBMDepth``.

Errors are pooled over all evaluated frames (every pixel weighs the same), over GT pixels whose depth
lies in ``z_range``: once over the whole image and once per GT object (its ``gt/masks`` pixels).

JSON format (``evaluate_depth``'s return value, also ``stereotrack eval depth --json``)::

    {"overall": {"mae_m": 0.004, "rmse_m": 0.011, "median_abs_m": 0.002, "bias_m": 0.001,
                 "valid_fraction": 0.93, "n": 1234567, "n_gt": 1327492},
     "per_object": [{"id": 1, "label": "apple", "mae_m": ..., ..., "n_gt": ...}, ...],
     "frames": 20, "frame_indices": [0, 1, ...], "z_range": [0.2, 1.0],
     "skipped": {"missing_in_pred": [...], "missing_in_gt": [...]},
     "pred": "sgbm" | "<folder>/depth", "gt_dir": "<folder>/gt/depth"}

``n_gt`` counts the GT pixels in z_range (in the object), ``n`` those where the prediction is valid
too; error values are null where no pixel could be compared (``n == 0``). Every object of gt/masks
in the evaluated frames gets a row, even one wholly outside z_range.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from stereotrack.eval.metrics import DepthErrors, errors_from_residuals
from stereotrack.eval.report import fmt_value
from stereotrack.eval.selection import FramesArg, frame_stems, read_labels, select_frames
from stereotrack.formats import DEFAULT_DEPTH_SCALE, check_depth_scale, decode_depth, read_uint16

__all__ = ["evaluate_depth", "format_depth_table"]


def _depth_scale(root: Path) -> float:
    path = root / "camera.yaml"
    if not path.is_file():
        return DEFAULT_DEPTH_SCALE
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        return DEFAULT_DEPTH_SCALE
    return check_depth_scale(data.get("depth_scale", DEFAULT_DEPTH_SCALE), str(path))


def _backend_name(pred: str | Path) -> str | None:
    """``pred`` as a registered depth backend computed on --gt's frames (sgbm, bm ...), else None (a folder)."""
    from stereotrack import registry

    if not isinstance(pred, str) or Path(pred).is_dir():
        return None
    name = pred.lower()
    return name if name in registry.names("depth") else None


def _gt_depth_dir(gt_dir: Path) -> Path:
    if not gt_dir.is_dir():
        raise FileNotFoundError(f"ground-truth folder not found: {gt_dir}")
    folder = gt_dir / "gt/depth" if (gt_dir / "gt").is_dir() else gt_dir / "depth"
    if not frame_stems(folder):
        raise FileNotFoundError(
            f"{folder} holds no depth PNGs: --gt must be a recording with ground-truth depth "
            "(stereotrack synth writes gt/depth/) or a folder holding depth/"
        )
    return folder


def _pred_depth_dir(pred: Path) -> Path:
    if not pred.is_dir():
        raise FileNotFoundError(f"prediction folder not found: {pred} (or pass 'sgbm' to compute depth)")
    folder = pred / "depth"
    if not frame_stems(folder):
        raise FileNotFoundError(
            f"{folder} holds no depth PNGs: --pred must be a folder holding depth/ (a run folder with "
            "refined depth, or a recording with camera depth) or 'sgbm' to compute SGBM depth from --gt's pairs"
        )
    return folder


class _Pool:
    """Residuals pred - gt (float32, NaN where pred is unknown) of one region's considered pixels,
    pooled over frames: 4 bytes per GT pixel, so 100 frames at 1280x720 take <= 370 MB."""

    def __init__(self) -> None:
        self.residuals: list[np.ndarray] = []
        self.n_gt = 0

    def add(self, residuals: np.ndarray) -> None:
        self.residuals.append(residuals)
        self.n_gt += residuals.size

    def errors(self) -> DepthErrors:
        res = np.concatenate(self.residuals) if self.residuals else np.empty(0, np.float32)
        return errors_from_residuals(res, self.n_gt)


def evaluate_depth(
    pred: str | Path,
    gt_dir: str | Path,
    z_range: tuple[float, float] | None = (0.2, 1.0),
    frames: FramesArg = None,
) -> dict[str, Any]:
    """Depth errors of ``pred`` (a folder holding depth/, or "sgbm") against ``gt_dir``'s GT depth.

    ``z_range`` = (z_min, z_max) metres on the GT depth (None = every valid GT pixel); ``frames`` as in
    ``stereotrack.eval.seg.select_frames``. Returns the JSON-able dict of the module docstring.
    """
    if z_range is not None:
        z_range = tuple(z_range)  # type: ignore[assignment]  # a 2-sequence, checked below
        if (
            len(z_range) != 2
            or not all(math.isfinite(v) for v in z_range)
            or not 0 <= z_range[0] < z_range[1]
        ):
            raise ValueError(
                f"--z-range {','.join(str(v) for v in z_range)}: give two finite metres ZMIN,ZMAX with "
                "0 <= ZMIN < ZMAX, e.g. 0.2,1.0"
            )
    gt_dir = Path(gt_dir)
    gt_folder = _gt_depth_dir(gt_dir)
    gt_files = frame_stems(gt_folder)
    gt_scale = _depth_scale(gt_dir)
    backend = _backend_name(pred)

    if backend is not None:
        from stereotrack.depth import make_depth  # lazy: depth/ is a stage, eval tools sit above it
        from stereotrack.sources.recording import RecordingSource

        source = RecordingSource(gt_dir)
        position = {index: i for i, index in enumerate(source.indices)}
        selected, skipped = select_frames(
            position, gt_files, frames, f"{gt_dir} (stereo pairs)", str(gt_folder)
        )
        estimator = make_depth(backend, source.camera)
        pred_name = backend

        def predicted(index: int) -> np.ndarray:
            return np.asarray(estimator.estimate(source[position[index]]), dtype=np.float32)

    else:
        pred_root = Path(pred)
        pred_folder = _pred_depth_dir(pred_root)
        pred_files = frame_stems(pred_folder)
        pred_scale = _depth_scale(pred_root)
        selected, skipped = select_frames(pred_files, gt_files, frames, str(pred_folder), str(gt_folder))
        pred_name = str(pred_folder)

        def predicted(index: int) -> np.ndarray:
            return decode_depth(read_uint16(pred_files[index]), pred_scale)

    labels = read_labels(gt_dir)
    mask_dir = gt_dir / "gt/masks"
    overall = _Pool()
    objects: dict[int, _Pool] = {}
    for index in selected:
        gt = decode_depth(read_uint16(gt_files[index]), gt_scale)
        depth = predicted(index)
        if depth.shape != gt.shape:
            raise ValueError(
                f"frame {index}: predicted depth ({pred_name}) is {depth.shape[1]}x{depth.shape[0]} but "
                f"{gt_files[index]} is {gt.shape[1]}x{gt.shape[0]}; evaluate depth at the recording's resolution"
            )
        considered = np.isfinite(gt) & (gt > 0)
        if z_range is not None:
            considered &= (gt >= z_range[0]) & (gt <= z_range[1])
        # Residuals in float64 then stored as float32: small numbers, so ~1e-9 m precision is kept.
        pred_v = depth[considered].astype(np.float64)
        res = np.where(np.isfinite(pred_v) & (pred_v > 0), pred_v - gt[considered], np.nan).astype(np.float32)
        overall.add(res)
        mask_path = mask_dir / f"{index:06d}.png"
        if mask_path.is_file():
            masks = read_uint16(mask_path)
            if masks.shape != gt.shape:
                raise ValueError(f"{mask_path} is {masks.shape[1]}x{masks.shape[0]}, GT depth is {gt.shape}")
            # Every GT object gets a row, even one wholly outside z_range (n_gt 0, errors null).
            ids = masks[considered]
            for obj in np.unique(masks):
                if obj != 0:
                    objects.setdefault(int(obj), _Pool()).add(res[ids == obj])

    per_object = [
        {"id": obj, "label": labels.get(obj), **objects[obj].errors().to_dict()} for obj in sorted(objects)
    ]
    return {
        "overall": overall.errors().to_dict(),
        "per_object": per_object,
        "frames": len(selected),
        "frame_indices": selected,
        "skipped": skipped,
        "z_range": None if z_range is None else [float(z_range[0]), float(z_range[1])],
        "pred": pred_name,
        "gt_dir": str(gt_folder),
    }


def _mm(v: float | None) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v * 1000:.1f}"


def format_depth_table(result: dict[str, Any]) -> str:
    """Markdown table of an ``evaluate_depth`` result (errors in mm): overall, then one row per object."""
    z = result.get("z_range")
    zr = f"{z[0]:g}-{z[1]:g} m" if z else "all depths"
    lines = [
        f"Depth errors of {result.get('pred', '?')} over {result['frames']} frames, GT in {zr}",
        "",
        "| region | label | MAE mm | RMSE mm | median mm | bias mm | valid | pixels |",
        "|:-------|:------|-------:|--------:|----------:|--------:|------:|-------:|",
    ]
    rows = [("all", "-", result["overall"])] + [
        (str(o["id"]), o["label"] or "-", o) for o in result["per_object"]
    ]
    for region, label, e in rows:
        lines.append(
            f"| {region} | {label} | {_mm(e['mae_m'])} | {_mm(e['rmse_m'])} | {_mm(e['median_abs_m'])} | "
            f"{_mm(e['bias_m'])} | {fmt_value(e['valid_fraction'])} | {e['n']} |"
        )
    return "\n".join(lines)
