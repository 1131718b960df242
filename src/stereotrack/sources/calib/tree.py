"""Read any YAML / OpenCV FileStorage / XML / JSON calibration file into plain Python values.

Format detection works on the keys a file holds, never on its header, so every file is first read
into one tree of dicts, lists, numbers and numpy arrays:

- PyYAML (safe) with the ``%YAML:1.0`` directive (OpenCV, OpenVINS, hand-edited Kalibr files) removed
  and ``!!opencv-matrix`` nodes turned into arrays;
- when PyYAML cannot parse the text (OpenCV's own YAML dialect allows ``data:[1, 2]``), and for XML,
  ``cv2.FileStorage`` walked node by node.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml


class _Loader(yaml.SafeLoader):
    """SafeLoader that knows OpenCV's matrix tags."""


def _opencv_matrix(loader: yaml.SafeLoader, node: yaml.Node) -> np.ndarray:
    m = loader.construct_mapping(node, deep=True)
    data = np.asarray([float(v) for v in m.get("data", [])], dtype=np.float64)
    rows, cols = int(m.get("rows", 1)), int(m.get("cols", data.size))
    if data.size != rows * cols:
        raise yaml.YAMLError(f"opencv-matrix has {data.size} values, rows x cols = {rows}x{cols}")
    return data.reshape(rows, cols)


for _tag in ("tag:yaml.org,2002:opencv-matrix", "!opencv-matrix"):
    _Loader.add_constructor(_tag, _opencv_matrix)

_DIRECTIVE = re.compile(r"^\s*%YAML[ :]?[0-9.]*\s*$", re.MULTILINE)


def _fs_value(node: cv2.FileNode) -> Any:
    if node.isMap():
        keys = list(node.keys())
        if {"rows", "cols", "data"} <= set(keys):
            return np.asarray(node.mat(), dtype=np.float64)
        return {k: _fs_value(node.getNode(k)) for k in keys}
    if node.isSeq():
        return [_fs_value(node.at(i)) for i in range(node.size())]
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    if node.isString():
        return node.string()
    return None


def _read_filestorage(path: Path, yaml_error: str = "") -> Any:
    def fail(reason: str) -> ValueError:
        also = f"; as YAML: {' '.join(yaml_error.split())[:200]}" if yaml_error else ""
        return ValueError(f"{path}: cannot parse it as OpenCV FileStorage ({reason}){also}")

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as err:
        cause = err.__cause__ if isinstance(err, SystemError) and err.__cause__ else err
        lines = [ln for ln in str(cause).strip().splitlines() if ln.strip()]
        raise fail(lines[-1][:200] if lines else type(cause).__name__) from err
    try:
        if not fs.isOpened():
            raise fail("cv2.FileStorage cannot open it")
        return _fs_value(fs.root())
    finally:
        fs.release()


def read_tree(path: str | Path) -> dict[str, Any]:
    """The file's top-level mapping (ValueError naming the file when it is not one)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file not found: {path}")
    text = path.read_text(errors="replace")
    if not text.strip():
        raise ValueError(f"{path}: the file is empty")
    data: Any
    if path.suffix.lower() == ".xml" or text.lstrip().startswith("<?xml"):
        data = _read_filestorage(path)
    elif path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON ({err})") from err
    else:
        try:
            data = yaml.load(_DIRECTIVE.sub("", text, count=1), Loader=_Loader)
        except yaml.YAMLError as err:  # OpenCV's own YAML dialect (``data:[1, 2]``), or not YAML at all
            mark = getattr(err, "problem_mark", None)
            where = f"line {mark.line + 1}: " if mark is not None else ""
            data = _read_filestorage(path, f"{where}{getattr(err, 'problem', None) or err}")
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping of calibration keys, got {type(data).__name__}")
    return data


def get(tree: dict[str, Any], *names: str) -> Any:
    """The value of the first of ``names`` present in ``tree`` (exact key), or None."""
    for name in names:
        if name in tree and tree[name] is not None:
            return tree[name]
    return None


def number(value: Any, where: str) -> float:
    """A float from a YAML/FileStorage scalar (PyYAML leaves '1e-5' as a string)."""
    try:
        out = float(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: expected a number, got {value!r}") from err
    if not math.isfinite(out):  # NaN/inf in a calibration: never a valid size, focal length or offset
        raise ValueError(f"{where}: expected a finite number, got {value!r}")
    return out


def matrix(value: Any, shape: tuple[int, ...], where: str) -> np.ndarray:
    """An array of ``shape`` from an ndarray, a flat or nested list, or a {rows, cols, data} mapping.

    ``shape`` (-1,) accepts any length (distortion vectors).
    """
    if isinstance(value, dict):
        if "data" not in value:
            raise ValueError(
                f"{where}: expected a matrix ({{rows, cols, data}} or a list), got keys {sorted(value)}"
            )
        value = value["data"]
    try:
        arr = np.asarray(value, dtype=np.float64)
        if arr.dtype == object:
            raise TypeError
        arr = np.array([float(v) for v in np.ravel(arr)], dtype=np.float64)  # '1e-5' strings too
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: expected a numeric matrix, got {str(value)[:60]!r}") from err
    n = int(np.prod(shape)) if -1 not in shape else arr.size
    if arr.size != n:
        raise ValueError(f"{where}: expected {'x'.join(map(str, shape))} values, got {arr.size}")
    return arr.reshape(shape)


def size_pair(value: Any, where: str) -> tuple[int, int]:
    """(width, height) from [w, h], a 1x2 / 2x1 matrix or {width, height}."""
    if isinstance(value, dict) and "width" in value and "height" in value:
        return int(number(value["width"], where)), int(number(value["height"], where))
    vals = matrix(value, (-1,), where)
    if vals.size != 2:
        raise ValueError(f"{where}: image size must be [width, height], got {vals.tolist()}")
    return int(vals[0]), int(vals[1])
