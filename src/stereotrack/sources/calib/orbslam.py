"""ORB-SLAM2 / ORB-SLAM3 stereo settings files (``Examples/Stereo/EuRoC.yaml`` and friends).

Three layouts:

- ORB-SLAM3 v1 (``File.version: "1.0"``): ``Camera1.fx fy cx cy k1 k2 p1 p2 [k3]``, ``Camera2.*``,
  ``Camera.width/height`` and ``Stereo.T_c1_c2`` (4x4, camera 2 -> camera 1, i.e. the right camera's pose in
  the left frame). ``Camera.type: KannalaBrandt8`` is the fisheye model (``k1..k4``); ``Rectified`` has
  ``Camera1.*`` and ``Stereo.b`` (metres) only. Older ORB-SLAM3 fisheye files give ``Tlr`` (same meaning).
- ORB-SLAM2 with pre-rectification: ``LEFT.K/D/R/P``, ``RIGHT.K/D/R/P`` (+ ``LEFT.width/height``): the
  extrinsics come from the rectification as for ROS; ``Camera.bf`` is checked against ``RIGHT.P``.
- ORB-SLAM2 rectified only (KITTI): ``Camera.fx fy cx cy`` + ``Camera.bf`` (baseline x fx): a rectified
  rig with baseline bf / fx.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from stereotrack.sources.calib.model import (
    CalibrationWarning,
    StereoCalibration,
    check_left_right,
    derive_extrinsics,
)
from stereotrack.sources.calib.plausibility import warn_if_implausible
from stereotrack.sources.calib.tree import get, matrix, number

EXPECTS = "Camera1.fx.. + Camera2.fx.. + Stereo.T_c1_c2 (ORB-SLAM3), LEFT.K/D/R/P + RIGHT.* or Camera.fx.. + Camera.bf (ORB-SLAM2)"


def matches(tree: dict[str, Any]) -> bool:
    """True for an ORB-SLAM settings mapping (dotted Camera./Camera1./LEFT. keys)."""
    return any(k in tree for k in ("Camera.fx", "Camera1.fx", "LEFT.K"))


def _size(tree: dict[str, Any], where: str) -> tuple[int, int]:
    w, h = (
        get(tree, "Camera.width", "LEFT.width", "Camera1.width"),
        get(tree, "Camera.height", "LEFT.height", "Camera1.height"),
    )
    if w is None or h is None:
        raise ValueError(f"{where}: Camera.width / Camera.height missing")
    return int(number(w, where)), int(number(h, where))


def _pinhole(tree: dict[str, Any], prefix: str, fisheye: bool, where: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        fx, fy, cx, cy = (number(tree[f"{prefix}.{k}"], where) for k in ("fx", "fy", "cx", "cy"))
    except KeyError as err:
        raise ValueError(f"{where}: {err.args[0]} missing (expected {EXPECTS})") from err
    names = ("k1", "k2", "k3", "k4") if fisheye else ("k1", "k2", "p1", "p2", "k3")
    D = np.array([number(tree.get(f"{prefix}.{k}", 0.0), where) for k in names])
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]]), D


def _rectified(K: np.ndarray, baseline: float, size: tuple[int, int], where: str) -> StereoCalibration:
    return StereoCalibration(
        K, np.zeros(5), K, np.zeros(5), np.eye(3), np.array([-baseline, 0.0, 0.0]), *size, source=where
    )


def read_orbslam_tree(tree: dict[str, Any], where: str) -> StereoCalibration:
    """A ``StereoCalibration`` from an already-read ORB-SLAM settings tree (see module doc)."""
    size = _size(tree, where)
    cam_type = str(get(tree, "Camera.type") or "PinHole").strip().strip('"').lower()
    fisheye = cam_type == "kannalabrandt8"
    stored = None
    if "Camera1.fx" in tree:
        K1, D1 = _pinhole(tree, "Camera1", fisheye, where)
        if cam_type == "rectified":
            if "Stereo.b" not in tree:
                raise ValueError(f"{where}: Camera.type Rectified needs Stereo.b (baseline, metres)")
            calib = _rectified(K1, number(tree["Stereo.b"], where), size, where)
        else:
            T_c1_c2 = get(tree, "Stereo.T_c1_c2", "Tlr")
            if T_c1_c2 is None or "Camera2.fx" not in tree:
                raise ValueError(
                    f"{where}: ORB-SLAM3 stereo needs Camera2.fx.. and Stereo.T_c1_c2 (expected {EXPECTS})"
                )
            K2, D2 = _pinhole(tree, "Camera2", fisheye, where)
            M = matrix(T_c1_c2, (-1,), f"{where}: Stereo.T_c1_c2")
            if M.size not in (12, 16):
                raise ValueError(f"{where}: Stereo.T_c1_c2 must be 3x4 or 4x4, got {M.size} values")
            T44 = np.eye(4)
            T44[:3, :] = M[:12].reshape(3, 4)
            T_c2_c1 = np.linalg.inv(T44)
            model = "fisheye" if fisheye else "pinhole"
            calib = StereoCalibration(K1, D1, K2, D2, T_c2_c1[:3, :3], T_c2_c1[:3, 3], *size, model, where)
    elif "LEFT.K" in tree:
        mats = {}
        for side in ("LEFT", "RIGHT"):
            for k, shape in (("K", (3, 3)), ("D", (-1,)), ("R", (3, 3)), ("P", (3, 4))):
                if f"{side}.{k}" not in tree:
                    raise ValueError(
                        f"{where}: {side}.{k} missing (ORB-SLAM2 pre-rectification needs LEFT/RIGHT K D R P)"
                    )
                mats[side + k] = matrix(tree[f"{side}.{k}"], shape, f"{where}: {side}.{k}")
        R, T = derive_extrinsics(mats["LEFTR"], mats["RIGHTR"], mats["RIGHTP"], where)
        calib = StereoCalibration(
            mats["LEFTK"], mats["LEFTD"], mats["RIGHTK"], mats["RIGHTD"], R, T, *size, source=where
        )
        stored = (mats["LEFTR"], mats["RIGHTR"], mats["LEFTP"], mats["RIGHTP"])
        bf = get(tree, "Camera.bf")
        if bf is not None and not abs(number(bf, where) + mats["RIGHTP"][0, 3]) <= 0.01 * abs(
            mats["RIGHTP"][0, 3]
        ):
            warnings.warn(
                f"{where}: Camera.bf = {number(bf, where):.4f} but RIGHT.P gives {-mats['RIGHTP'][0, 3]:.4f} (fx x "
                "baseline); stereotrack uses LEFT/RIGHT",
                CalibrationWarning,
                stacklevel=3,
            )
    else:
        K, _ = _pinhole(tree, "Camera", False, where)
        if "Camera.bf" not in tree:
            raise ValueError(
                f"{where}: Camera.bf (stereo baseline x fx) missing: is this a monocular settings file?"
            )
        calib = _rectified(K, number(tree["Camera.bf"], where) / K[0, 0], size, where)
    check_left_right(calib, "Camera1 / LEFT", "Camera2 / RIGHT")
    warn_if_implausible(calib, stored)
    return calib
