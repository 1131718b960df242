"""ROS ``camera_info`` YAML, one file per camera (camera_calibration / camera_info_manager output)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from stereotrack.sources.calib.model import StereoCalibration, check_left_right, derive_extrinsics
from stereotrack.sources.calib.plausibility import warn_if_implausible
from stereotrack.sources.calib.tree import get, matrix, number, read_tree

EXPECTS = (
    "camera_matrix, distortion_coefficients, rectification_matrix, projection_matrix (one file per camera)"
)


def matches(tree: dict[str, Any]) -> bool:
    """True for a camera_info mapping."""
    return "camera_matrix" in tree and "projection_matrix" in tree


def _camera(tree: dict[str, Any], where: Path) -> dict[str, Any]:
    if not matches(tree):
        raise ValueError(f"{where}: not a ROS camera_info YAML (needs {EXPECTS})")
    model = str(tree.get("distortion_model", "plumb_bob")).lower()
    if model not in ("plumb_bob", "rational_polynomial", "equidistant"):
        raise ValueError(
            f"{where}: distortion_model {model!r} unsupported; use plumb_bob, rational_polynomial or equidistant"
        )
    w, h = get(tree, "image_width", "width"), get(tree, "image_height", "height")
    if w is None or h is None:
        raise ValueError(f"{where}: image_width / image_height missing")
    rect = tree.get("rectification_matrix")
    return {
        "K": matrix(tree["camera_matrix"], (3, 3), f"{where}: camera_matrix"),
        "D": matrix(
            tree.get("distortion_coefficients", {"data": []}), (-1,), f"{where}: distortion_coefficients"
        ),
        "R": np.eye(3) if rect is None else matrix(rect, (3, 3), f"{where}: rectification_matrix"),
        "P": matrix(tree["projection_matrix"], (3, 4), f"{where}: projection_matrix"),
        "size": (int(number(w, str(where))), int(number(h, str(where)))),
        "model": "fisheye" if model == "equidistant" else "pinhole",
    }


def read_ros_camera_info(left: str | Path, right: str | Path) -> StereoCalibration:
    """Left + right ROS camera_info YAML files.

    The extrinsics come from the rectification: X_rect_r = X_rect_l + (Tx, 0, 0) with
    Tx = P2[0, 3] / P2[0, 0], so R = R2^T R1 and T = R2^T (Tx, 0, 0).
    """
    lc, rc = (_camera(read_tree(p), Path(p)) for p in (left, right))
    where = f"{left} + {right}"
    if lc["size"] != rc["size"]:
        raise ValueError(f"{left} is {lc['size']} but {right} is {rc['size']}; both cameras must match")
    if rc["P"][0, 3] > 0 and lc["P"][0, 3] == 0:
        raise ValueError(
            f"{right}: projection_matrix P[0,3] = {rc['P'][0, 3]:+.4g} is positive, so this camera sits to the LEFT "
            f"of {left}: pass the left camera's file first (--calib left.yaml,right.yaml)"
        )
    if rc["P"][0, 3] == 0 and lc["P"][0, 3] < 0:
        raise ValueError(
            f"{left} carries the baseline (P[0,3] < 0): it is the right camera; pass the files the other way round"
        )
    R, T = derive_extrinsics(lc["R"], rc["R"], rc["P"], str(right))
    (w, h), model = lc["size"], lc["model"]
    calib = StereoCalibration(lc["K"], lc["D"], rc["K"], rc["D"], R, T, w, h, model=model, source=where)
    check_left_right(calib, str(left), str(right))
    warn_if_implausible(calib, (lc["R"], rc["R"], lc["P"], rc["P"]))
    return calib


def write_ros_camera_info(
    calib: StereoCalibration, left: str | Path, right: str | Path, names: tuple[str, str] = ("left", "right")
) -> None:
    """Write the two ROS camera_info YAMLs (rectification from ``calib.rectify()``)."""
    rect = calib.rectify()
    dist_model = "equidistant" if calib.model == "fisheye" else "plumb_bob"
    for path, name, K, D, Rr, P in (
        (left, names[0], calib.K1, calib.D1, rect.R1, rect.P1),
        (right, names[1], calib.K2, calib.D2, rect.R2, rect.P2),
    ):
        data = {
            "image_width": calib.width,
            "image_height": calib.height,
            "camera_name": name,
            "camera_matrix": {"rows": 3, "cols": 3, "data": K.ravel().tolist()},
            "distortion_model": dist_model,
            "distortion_coefficients": {"rows": 1, "cols": len(D), "data": D.tolist()},
            "rectification_matrix": {"rows": 3, "cols": 3, "data": Rr.ravel().tolist()},
            "projection_matrix": {"rows": 3, "cols": 4, "data": P.ravel().tolist()},
        }
        Path(path).write_text(yaml.safe_dump(data, sort_keys=False))
