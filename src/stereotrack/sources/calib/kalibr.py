"""Kalibr camchains (``camchain.yaml``, ``camchain-imucam.yaml``) and the OpenVINS copies of them.

``cam0`` is the left camera, ``cam1`` the right one (further cameras are ignored). Lens models:
``pinhole`` + ``radtan`` / ``equidistant`` (fisheye) / ``none``. Refused: ``omni`` (Mei), ``ds``
(double sphere), ``eucm`` and the ``fov`` distortion, which OpenCV cannot rectify (recalibrate the rig
with ``pinhole-equidistant``).

Extrinsics, first found wins (all metres):

- ``cam1.T_cn_cnm1`` = T_cam1_cam0 (camchain.yaml);
- ``T_cam_imu`` on both cameras (imu-cam chains, e.g. TUM-VI): T_c1_c0 = T_c1_imu @ inv(T_c0_imu);
- ``T_imu_cam`` on both (OpenVINS configs, which start with ``%YAML:1.0``): T_c1_c0 = inv(T_imu_c1) @ T_imu_c0.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from stereotrack.sources.calib.model import StereoCalibration, check_left_right
from stereotrack.sources.calib.plausibility import warn_if_implausible
from stereotrack.sources.calib.tree import matrix, read_tree

EXPECTS = "cam0 and cam1 with intrinsics, distortion_coeffs, resolution and cam1.T_cn_cnm1 (or T_cam_imu / T_imu_cam)"
_REFUSED_MODELS = {
    "omni": "the omnidirectional (Mei) model",
    "ds": "the double-sphere model",
    "eucm": "the extended unified model",
}


def matches(tree: dict[str, Any]) -> bool:
    """True for a mapping with cam0 and cam1 camera entries."""
    return all(isinstance(tree.get(k), dict) and "intrinsics" in tree[k] for k in ("cam0", "cam1"))


def _transform(value: Any, where: str) -> np.ndarray:
    return matrix(value, (4, 4), where)


def _camera(c: dict[str, Any], key: str, where: str) -> tuple[np.ndarray, np.ndarray, tuple[int, int], str]:
    cm = str(c.get("camera_model", "pinhole")).lower()
    if cm != "pinhole":
        why = _REFUSED_MODELS.get(cm, f"camera_model {cm!r}")
        raise ValueError(
            f"{where}: {key} uses {why}, which OpenCV cannot rectify; recalibrate with Kalibr's "
            "pinhole-radtan or pinhole-equidistant model"
        )
    dm = str(c.get("distortion_model", "radtan")).lower()
    if dm not in ("radtan", "equidistant", "none"):
        raise ValueError(f"{where}: {key}.distortion_model {dm!r} unsupported; use radtan or equidistant")
    for k in ("intrinsics", "resolution"):
        if k not in c:
            raise ValueError(f"{where}: {key}.{k} is missing (a Kalibr camchain needs {EXPECTS})")
    fu, fv, pu, pv = matrix(c["intrinsics"], (4,), f"{where}: {key}.intrinsics")
    K = np.array([[fu, 0, pu], [0, fv, pv], [0, 0, 1]])
    D = matrix(c.get("distortion_coeffs", [0, 0, 0, 0]), (-1,), f"{where}: {key}.distortion_coeffs")
    res = matrix(c["resolution"], (2,), f"{where}: {key}.resolution")
    return K, D, (int(res[0]), int(res[1])), "fisheye" if dm == "equidistant" else "pinhole"


def _extrinsics(cam0: dict[str, Any], cam1: dict[str, Any], where: str) -> np.ndarray:
    if "T_cn_cnm1" in cam1:
        return _transform(cam1["T_cn_cnm1"], f"{where}: cam1.T_cn_cnm1")
    if "T_cam_imu" in cam0 and "T_cam_imu" in cam1:
        t0 = _transform(cam0["T_cam_imu"], f"{where}: cam0.T_cam_imu")
        t1 = _transform(cam1["T_cam_imu"], f"{where}: cam1.T_cam_imu")
        return t1 @ np.linalg.inv(t0)
    if "T_imu_cam" in cam0 and "T_imu_cam" in cam1:
        t0 = _transform(cam0["T_imu_cam"], f"{where}: cam0.T_imu_cam")
        t1 = _transform(cam1["T_imu_cam"], f"{where}: cam1.T_imu_cam")
        return np.linalg.inv(t1) @ t0
    raise ValueError(
        f"{where}: no stereo extrinsics: give cam1.T_cn_cnm1 (cam0 -> cam1), or T_cam_imu (or T_imu_cam) "
        "on both cam0 and cam1"
    )


def read_kalibr_tree(tree: dict[str, Any], where: str) -> StereoCalibration:
    """A ``StereoCalibration`` from an already-read camchain tree."""
    if not matches(tree):
        raise ValueError(f"{where}: a Kalibr camchain needs {EXPECTS}")
    (K1, D1, s1, m1), (K2, D2, s2, m2) = (_camera(tree[k], k, where) for k in ("cam0", "cam1"))
    if s1 != s2 or m1 != m2:
        raise ValueError(
            f"{where}: cam0 is {s1[0]}x{s1[1]} {m1} but cam1 is {s2[0]}x{s2[1]} {m2}; both must match"
        )
    T44 = _extrinsics(tree["cam0"], tree["cam1"], where)
    calib = StereoCalibration(K1, D1, K2, D2, T44[:3, :3], T44[:3, 3], *s1, model=m1, source=where)
    check_left_right(calib, "cam0", "cam1")
    warn_if_implausible(calib)
    return calib


def read_kalibr(path: str | Path) -> StereoCalibration:
    """Kalibr camchain.yaml / camchain-imucam.yaml (see module doc)."""
    return read_kalibr_tree(read_tree(path), str(path))


def write_kalibr(calib: StereoCalibration, path: str | Path) -> None:
    """Write a Kalibr camchain.yaml (radtan for pinhole, equidistant for fisheye)."""
    dm = "equidistant" if calib.model == "fisheye" else "radtan"

    def cam(K: np.ndarray, D: np.ndarray, topic: str) -> dict:
        return {
            "camera_model": "pinhole",
            "intrinsics": [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])],
            "distortion_model": dm,
            "distortion_coeffs": [float(v) for v in D[:4]],
            "resolution": [calib.width, calib.height],
            "rostopic": topic,
        }

    T44 = np.eye(4)
    T44[:3, :3], T44[:3, 3] = calib.R, calib.T
    cam1 = cam(calib.K2, calib.D2, "/cam1/image_raw")
    cam1["T_cn_cnm1"] = T44.tolist()
    data = {"cam0": cam(calib.K1, calib.D1, "/cam0/image_raw"), "cam1": cam1}
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))
