"""Kalibr camchains from real rigs: pinhole-equidistant (T265), imu-cam only (TUM-VI), %YAML:1.0 (OpenVINS),
and a RealSense IR pair whose cam0 is the right imager.

Expected matrices come from the fixtures through PyYAML and numpy in the test, not through the reader.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from calib_helpers import FIXTURES, K, rectified_geometry
from stereotrack.depth.sgbm import SGBMDepth
from stereotrack.sources.calibration import StereoCalibration, load_calibration, write_opencv_yaml


def _raw(name: str) -> dict:
    text = (FIXTURES / name).read_text()
    return yaml.safe_load(text.replace("%YAML:1.0", ""))


def _cam(c: dict) -> tuple[np.ndarray, np.ndarray]:
    fu, fv, pu, pv = c["intrinsics"]
    return K(fu, fv, pu, pv), np.asarray(c["distortion_coeffs"], dtype=np.float64)


def _plane_view(
    K_: np.ndarray,
    D: np.ndarray,
    R_wc: np.ndarray,
    C: np.ndarray,
    size: tuple[int, int],
    z: float,
    tex: np.ndarray,
) -> np.ndarray:
    """Raw fisheye image of a textured plane Z = z (left-camera frame); camera at C with rotation R_wc (cam->left)."""
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = cv2.fisheye.undistortPoints(np.stack([u, v], -1).reshape(-1, 1, 2), K_, D).reshape(-1, 2)
    d = np.column_stack([rays, np.ones(len(rays))]) @ R_wc.T
    theta = np.arctan(np.hypot(rays[:, 0], rays[:, 1]))
    t = (z - C[2]) / d[:, 2]
    P = C + t[:, None] * d
    texel = 0.002  # m per texture pixel
    mx = (P[:, 0] / texel + tex.shape[1] / 2).astype(np.float32).reshape(h, w)
    my = (P[:, 1] / texel + tex.shape[0] / 2).astype(np.float32).reshape(h, w)
    ok = ((theta < np.radians(75)) & (t > 0)).reshape(h, w)
    img = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    img[~ok] = 0
    return img


@pytest.mark.slow
def test_kalibr_pinhole_equidistant_rectifies_end_to_end() -> None:
    raw = _raw("kalibr_t265_equidistant-camchain.yaml")
    (K1, D1), (K2, D2) = _cam(raw["cam0"]), _cam(raw["cam1"])
    T44 = np.asarray(raw["cam1"]["T_cn_cnm1"])
    R, T = T44[:3, :3], T44[:3, 3]
    calib = load_calibration(FIXTURES / "kalibr_t265_equidistant-camchain.yaml")
    assert calib.model == "fisheye" and calib.size == (848, 800)
    assert (calib.K1[0, 0], calib.K1[0, 2], calib.K1[1, 2]) == (286.1807, 416.9482, 403.7511)
    assert calib.baseline_m == pytest.approx(np.linalg.norm(T), rel=1e-12)
    rect = calib.rectify()  # crashed: "matrix is not continuous" (strided slice of T_cn_cnm1)
    rows, depth_err = rectified_geometry(rect, K1, D1, K2, D2, R, T, calib.size, fisheye=True)
    assert rows < 0.05 and depth_err < 2e-3
    assert 0.5 * K1[0, 0] < rect.camera.fx < 1.5 * K1[0, 0]  # native pixel scale, not a squeezed 60 px
    # Synthetic fisheye images of a textured plane 1.2 m in front of the left camera -> rectify -> SGBM.
    rng = np.random.default_rng(3)
    tex = cv2.resize(
        rng.integers(0, 255, (300, 300), dtype=np.uint8), (1500, 1500), interpolation=cv2.INTER_CUBIC
    )
    tex = cv2.GaussianBlur(tex, (0, 0), 1.0)
    z = 1.2
    left = _plane_view(K1, D1, np.eye(3), np.zeros(3), calib.size, z, tex)
    right = _plane_view(K2, D2, R.T, -R.T @ T, calib.size, z, tex)
    rl, rr = rect(cv2.cvtColor(left, cv2.COLOR_GRAY2RGB), cv2.cvtColor(right, cv2.COLOR_GRAY2RGB))
    depth = SGBMDepth(rect.camera).depth(rl, rr)
    cam = rect.camera
    u, v = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    q = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u, dtype=float)], -1)
    gt = z / (q @ rect.R1)[..., 2]  # rectified ray q is R1^T q in the raw left frame; Z_left = z
    centre = np.zeros_like(depth, dtype=bool)
    centre[200:600, 200:650] = True
    ok = centre & np.isfinite(depth)
    assert ok.sum() > 0.5 * centre.sum()
    assert np.median(np.abs(depth[ok] - gt[ok]) / gt[ok]) < 0.02


def test_kalibr_imu_cam_chain_derives_stereo_extrinsics() -> None:
    raw = _raw("kalibr_tumvi_imucam-camchain.yaml")
    t0, t1 = (np.asarray(raw[c]["T_cam_imu"]) for c in ("cam0", "cam1"))
    T_c1_c0 = t1 @ np.linalg.inv(t0)
    (K1, D1), (K2, D2) = _cam(raw["cam0"]), _cam(raw["cam1"])
    calib = load_calibration(FIXTURES / "kalibr_tumvi_imucam-camchain.yaml")
    assert calib.model == "fisheye" and calib.size == (512, 512)
    np.testing.assert_allclose(calib.K1, K1)
    np.testing.assert_allclose(calib.R, T_c1_c0[:3, :3], atol=1e-12)
    np.testing.assert_allclose(calib.T, T_c1_c0[:3, 3], atol=1e-12)
    assert calib.baseline_m == pytest.approx(0.1011, abs=5e-4)
    rows, depth_err = rectified_geometry(
        calib.rectify(), K1, D1, K2, D2, T_c1_c0[:3, :3], T_c1_c0[:3, 3], (512, 512), True
    )
    assert rows < 0.05 and depth_err < 2e-3


def test_yaml_1_0_header_does_not_pick_the_reader() -> None:
    """OpenVINS' kalibr_imucam_chain.yaml starts with %YAML:1.0 and gives T_imu_cam only."""
    raw = _raw("openvins_kalibr_imucam_chain.yaml")
    t0, t1 = (np.asarray(raw[c]["T_imu_cam"]) for c in ("cam0", "cam1"))
    T_c1_c0 = np.linalg.inv(t1) @ t0
    (K1, D1), (K2, D2) = _cam(raw["cam0"]), _cam(raw["cam1"])
    calib = load_calibration(FIXTURES / "openvins_kalibr_imucam_chain.yaml")
    assert (calib.K1[0, 0], calib.K1[0, 2], calib.K1[1, 2]) == (458.654, 367.215, 248.375)
    assert calib.size == (752, 480) and calib.model == "pinhole"
    assert calib.baseline_m == pytest.approx(np.linalg.norm(T_c1_c0[:3, 3]), rel=1e-12)
    assert calib.baseline_m == pytest.approx(0.1101, abs=1e-4)  # EuRoC's cam0-cam1 distance
    rows, depth_err = rectified_geometry(
        calib.rectify(), K1, D1, K2, D2, T_c1_c0[:3, :3], T_c1_c0[:3, 3], (752, 480)
    )
    assert rows < 0.01 and depth_err < 1e-3


def test_unrecognised_file_names_every_format_tried(tmp_path) -> None:
    path = tmp_path / "settings.yaml"
    path.write_text("%YAML:1.0\n---\nfocal: 400\nbaseline: 0.1\n")
    with pytest.raises(ValueError) as info:
        load_calibration(path)
    msg = str(info.value)
    assert str(path) in msg and "focal, baseline" in msg and "\n" not in msg
    for fmt in (
        "ZED .conf",
        "Kalibr camchain",
        "ORB-SLAM2/3",
        "OpenCV stereo",
        "ROS camera_info",
        "T_cn_cnm1",
        "K1/M1",
    ):
        assert fmt in msg


def test_cam0_right_imager_is_refused_with_the_fix(tmp_path) -> None:
    with pytest.raises(
        ValueError, match=r"cam0 is the RIGHT imager \(cam1 sits 5\.0 cm to its left.*swap cam0 and cam1"
    ):
        load_calibration(FIXTURES / "kalibr_realsense_ir_cam0_is_right-camchain.yaml")
    good = StereoCalibration(
        K(380, 380, 320, 240),
        np.zeros(5),
        K(380, 380, 320, 240),
        np.zeros(5),
        np.eye(3),
        [-0.05, 0, 0],
        640,
        480,
    )
    write_opencv_yaml(good.swapped(), tmp_path / "swapped.yaml")  # camera 1 is the right one: T[0] > 0
    with pytest.raises(ValueError, match=r"swapped\.yaml: camera 1 \(K1\) is the RIGHT imager"):
        load_calibration(tmp_path / "swapped.yaml")
    back = good.swapped().swapped()
    np.testing.assert_allclose(back.T, good.T)
    assert back.rectify().camera.baseline_m == pytest.approx(0.05)
