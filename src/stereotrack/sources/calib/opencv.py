"""OpenCV FileStorage stereo calibrations (YAML or XML), as calibration scripts write them.

Read:

- ``K1 D1 K2 D2 R T`` with the aliases scripts use (``M1``/``cameraMatrix1``..., ``distCoeffs1``...);
- ``T`` as an ``!!opencv-matrix`` or a plain list; in metres, or millimetres with ``T_units: mm``; without
  a units key a |T| above 1 is taken as millimetres, with a warning (a >1 m baseline on a handheld rig is
  far less likely than a mm file; a 0.5-1 m one is kept in metres and warned about);
- ``M1 D1 M2 D2 R1 R2 P1 P2 [Q]`` without ``R``/``T``: the extrinsics come from the rectification, as for ROS;
- OpenCV's ``stereo_calib`` sample output: ``intrinsics.yml`` (M1 D1 M2 D2) + ``extrinsics.yml``
  (R T R1 R2 P1 P2 Q), passed as two files (merged before reading);
- the image size from ``image_width``/``image_height``, ``width``/``height`` or ``image_size``/``imageSize``/
  ``size``; when the file has none (``stereo_calib`` writes none) it is taken from the source's frames,
  with a warning saying so.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stereotrack.sources.calib.model import (
    CalibrationWarning,
    StereoCalibration,
    check_left_right,
    derive_extrinsics,
)
from stereotrack.sources.calib.plausibility import warn_if_implausible
from stereotrack.sources.calib.tree import get, matrix, number, read_tree, size_pair

ALIASES: dict[str, tuple[str, ...]] = {
    "K1": ("K1", "M1", "cameraMatrix1", "camera_matrix_left", "K_l", "K_left", "CameraMatrix1"),
    "D1": ("D1", "distCoeffs1", "dist_coeffs_left", "D_l", "D_left", "DistCoeffs1"),
    "K2": ("K2", "M2", "cameraMatrix2", "camera_matrix_right", "K_r", "K_right", "CameraMatrix2"),
    "D2": ("D2", "distCoeffs2", "dist_coeffs_right", "D_r", "D_right", "DistCoeffs2"),
}
EXPECTS = "K1/M1/cameraMatrix1, D1, K2/M2, D2 and either R + T or R1 R2 P1 P2"

_MM = ("mm", "millimetre", "millimeter", "millimetres", "millimeters")
_M = ("m", "metre", "meter", "metres", "meters")


def matches(tree: dict[str, Any]) -> bool:
    """True when the tree has the two camera matrices of an OpenCV stereo file."""
    return get(tree, *ALIASES["K1"]) is not None and get(tree, *ALIASES["K2"]) is not None


def _units_scale(T: np.ndarray, units: str, where: str) -> float:
    """Factor taking the file's T to metres."""
    units = units.strip().lower()
    if units in _MM:
        return 1e-3
    if units in _M:
        return 1.0
    if units:
        raise ValueError(f"{where}: T_units {units!r} unknown; use 'm' or 'mm'")
    if np.linalg.norm(T) > 1.0:
        warnings.warn(
            f"{where}: |T| = {np.linalg.norm(T):.4g} with no units key: taken as millimetres (a baseline of "
            f"{np.linalg.norm(T) / 1000:.4g} m); add 'T_units: m' to the file if it really is metres",
            CalibrationWarning,
            stacklevel=4,
        )
        return 1e-3
    return 1.0


def image_size_from(
    tree: dict[str, Any], where: str, image_size: tuple[int, int] | None, prefixes: tuple[str, ...] = ("",)
) -> tuple[int, int]:
    """The file's image size, else ``image_size`` (the source's frames) with a warning, else an error."""
    for p in prefixes:
        w = get(tree, f"{p}image_width", f"{p}width")
        h = get(tree, f"{p}image_height", f"{p}height")
        if w is not None and h is not None and not isinstance(w, dict | list | np.ndarray):
            return int(number(w, where)), int(number(h, where))
        pair = get(tree, f"{p}image_size", f"{p}imageSize", f"{p}size", f"{p}resolution")
        if pair is not None:
            return size_pair(pair, where)
    if image_size is None:
        raise ValueError(
            f"{where}: no image size in the file; add image_width and image_height (or read it through a source, "
            "which supplies the size of its frames)"
        )
    warnings.warn(
        f"{where}: no image size in the file; using the source's frames, {image_size[0]}x{image_size[1]} "
        "(if the calibration was made at another resolution, every intrinsic is off by that ratio)",
        CalibrationWarning,
        stacklevel=4,
    )
    return int(image_size[0]), int(image_size[1])


def read_opencv_tree(
    tree: dict[str, Any], where: str, image_size: tuple[int, int] | None = None
) -> StereoCalibration:
    """A ``StereoCalibration`` from an already-read OpenCV stereo tree (see module doc)."""
    mats: dict[str, np.ndarray] = {}
    for key, names in ALIASES.items():
        value = get(tree, *names)
        if value is None:
            raise ValueError(
                f"{where}: no {key} (tried {list(names)}); an OpenCV stereo file needs {EXPECTS}"
            )
        mats[key] = matrix(value, (3, 3) if key.startswith("K") else (-1,), f"{where}: {key}")
    width, height = image_size_from(tree, where, image_size)
    model = str(get(tree, "model", "distortion_model") or "pinhole").lower()
    model = "fisheye" if model in ("fisheye", "equidistant", "kannala_brandt") else model
    stored = None
    if all(get(tree, k) is not None for k in ("R1", "R2", "P1", "P2")):
        stored = tuple(
            matrix(tree[k], (3, 3) if k.startswith("R") else (3, 4), f"{where}: {k}")
            for k in ("R1", "R2", "P1", "P2")
        )
    R_node, T_node = get(tree, "R"), get(tree, "T")
    if R_node is not None and T_node is not None:
        R = matrix(R_node, (3, 3), f"{where}: R")
        T = matrix(T_node, (-1,), f"{where}: T")
        if T.size != 3:
            raise ValueError(f"{where}: T must have 3 values, got {T.size}")
        scale = _units_scale(T, str(get(tree, "T_units", "units") or ""), where)
        T = T * scale
    elif stored is not None:
        R1, R2, _P1, P2 = stored
        P2 = P2.copy()
        scale = _units_scale(
            np.array([P2[0, 3] / P2[0, 0], 0, 0]), str(get(tree, "T_units", "units") or ""), where
        )
        P2[0, 3] *= scale
        R, T = derive_extrinsics(R1, R2, P2, where)
        stored = None  # R/T come from it: consistent by construction
    else:
        raise ValueError(f"{where}: no R/T and no R1 R2 P1 P2: an OpenCV stereo file needs {EXPECTS}")
    if stored is not None:
        P2s = stored[3].copy()
        P2s[0, 3] *= scale
        stored = (stored[0], stored[1], stored[2], P2s)
    calib = StereoCalibration(
        mats["K1"], mats["D1"], mats["K2"], mats["D2"], R, T, width, height, model, where
    )
    check_left_right(calib, "camera 1 (K1)", "camera 2 (K2)")
    warn_if_implausible(calib, stored)
    return calib


def read_opencv_yaml(
    path: str | Path, extra: str | Path | None = None, image_size: tuple[int, int] | None = None
) -> StereoCalibration:
    """OpenCV stereo YAML/XML; ``extra``: a second file merged in (stereo_calib's extrinsics.yml)."""
    tree = read_tree(path)
    where = str(path)
    if extra is not None:
        tree = {**read_tree(extra), **tree}
        where = f"{path} + {extra}"
    return read_opencv_tree(tree, where, image_size)


def write_opencv_yaml(calib: StereoCalibration, path: str | Path) -> None:
    """Write K1 D1 K2 D2 R T (metres) and the image size with cv2.FileStorage."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        fs.write("image_width", calib.width)
        fs.write("image_height", calib.height)
        fs.write("model", calib.model)
        fs.write("T_units", "m")
        for key in ("K1", "D1", "K2", "D2", "R"):
            arr = getattr(calib, key)
            fs.write(key, arr.reshape(1, -1) if arr.ndim == 1 else arr)
        fs.write("T", calib.T.reshape(3, 1))
    finally:
        fs.release()
