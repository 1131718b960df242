"""File formats shared by sources, sinks and eval: depth encoding, 16-bit PNGs, object ids, JSON lines.

One neutral module (bottom layer) so the run recorder, the recording reader/writer and the eval
tools read and write the same bytes with the same checks, and none of them imports another stage.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stereotrack.safe_io import atomic_imwrite

log = logging.getLogger(__name__)

DEFAULT_DEPTH_SCALE = 0.001
"""Metres per depth unit of uint16 depth PNGs (millimetres)."""
MAX_OBJECT_ID = 65535
"""Instance ids live in uint16 mask PNGs: 1..65535 (0 is background)."""


def check_depth_scale(value: Any, source: str) -> float:
    """depth_scale (metres per depth unit) must be a finite number in (0, 1]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= 1:
        raise ValueError(
            f"{source}: depth_scale must be a number in (0, 1] metres per unit (0.001 = millimetres), "
            f"got {value!r}"
        )
    return float(value)


def check_object_id(value: Any, source: str) -> int:
    """An object id that fits the uint16 instance masks: an integer 1..65535."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        try:
            ok = isinstance(value, str) and str(int(value)) == value.strip()
        except ValueError:
            ok = False
        if not ok:
            raise ValueError(f"{source}: object id {value!r} is not an integer 1..{MAX_OBJECT_ID}")
        value = int(value)
    if not 1 <= int(value) <= MAX_OBJECT_ID:
        raise ValueError(
            f"{source}: object id {value} is outside 1..{MAX_OBJECT_ID} (ids are stored in uint16 masks, "
            "0 = background)"
        )
    return int(value)


def encode_depth(depth: np.ndarray, depth_scale: float = DEFAULT_DEPTH_SCALE) -> np.ndarray:
    """Metric depth (m, NaN unknown) -> uint16 in depth_scale units, 0 = unknown (saturates at 65535)."""
    units: np.ndarray = np.divide(
        np.asarray(depth), depth_scale, dtype=np.float64
    )  # then in place: 2x less CPU
    np.rint(units, out=units)
    units[~(units < np.inf)] = 0  # NaN and +inf: unknown (-inf and <= 0 clip to 0 below)
    np.clip(units, 0, 65535, out=units)
    return units.astype(np.uint16)


def decode_depth(units: np.ndarray, depth_scale: float = DEFAULT_DEPTH_SCALE) -> np.ndarray:
    """uint16 depth image -> float32 metres, NaN where 0."""
    depth = units.astype(np.float32) * np.float32(depth_scale)
    depth[units == 0] = np.nan
    return depth


def read_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise OSError(f"could not read image {path} (missing, truncated or not PNG/JPEG)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_uint16(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise OSError(f"could not read image {path} (missing, truncated or not a PNG)")
    if img.ndim != 2 or img.dtype != np.uint16:
        raise ValueError(
            f"{path}: expected a single-channel 16-bit PNG, got {img.dtype} with shape {img.shape} "
            "(an 8-bit or colour image would be read as wrong depths/ids)"
        )
    return img


def write_rgb(path: Path, rgb: np.ndarray, jpeg_quality: int = 95, root: Path | None = None) -> None:
    """Atomic: the image appears complete under its name or not at all."""
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if path.suffix in (".jpg", ".jpeg") else []
    atomic_imwrite(path, bgr, root, params)


def write_uint16(path: Path, img: np.ndarray, root: Path | None = None) -> None:
    atomic_imwrite(path, np.ascontiguousarray(img, dtype=np.uint16), root)


def read_jsonl(path: Path) -> list[tuple[int, Any]]:
    """(line number, value) of every non-empty line of a JSON-lines file (frames.jsonl, results.jsonl).

    The one error policy: a truncated last line (what a crash mid-write leaves) is skipped with a
    warning; any other bad line is an error naming the file and line.
    """
    try:
        lines = Path(path).read_text().splitlines()
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file (one JSON object per line expected)") from None
    out: list[tuple[int, Any]] = []
    for lineno, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            out.append((lineno, json.loads(line)))
        except json.JSONDecodeError as err:
            if lineno == len(lines):
                log.warning("%s:%d: truncated last line ignored (the writer was interrupted)", path, lineno)
                break
            raise ValueError(f"{path}:{lineno}: not valid JSON ({err}); fix or delete the line") from None
    return out
