"""Calibration parsers: round trips per format, a hand-written ZED file, and rectification geometry."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from stereotrack.sources.calibration import (
    StereoCalibration,
    load_calibration,
    read_kalibr,
    read_opencv_yaml,
    read_ros_camera_info,
    read_zed_conf,
    write_kalibr,
    write_opencv_yaml,
    write_ros_camera_info,
    write_zed_conf,
)


def _calib(model: str = "pinhole") -> StereoCalibration:
    K1 = np.array([[520.0, 0, 322.0], [0, 518.0, 181.0], [0, 0, 1]])
    K2 = np.array([[515.0, 0, 317.0], [0, 516.0, 178.0], [0, 0, 1]])
    if model == "fisheye":
        D1, D2 = np.array([0.01, -0.02, 0.003, 0.0]), np.array([0.012, -0.01, 0.001, 0.0])
    else:
        D1, D2 = np.array([-0.12, 0.05, 0.001, -0.0005, 0.0]), np.array([-0.1, 0.03, -0.001, 0.0004, 0.0])
    R = cv2.Rodrigues(np.array([0.004, -0.012, 0.003]))[0]
    return StereoCalibration(K1, D1, K2, D2, R, [-0.063, 0.0004, -0.0011], 640, 360, model=model)


def _assert_same(a: StereoCalibration, b: StereoCalibration, atol: float = 1e-9) -> None:
    assert a.size == b.size and a.model == b.model
    for key in ("K1", "K2", "R", "T"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), atol=atol, err_msg=key)
    for key in ("D1", "D2"):
        x, y = getattr(a, key), getattr(b, key)
        n = max(len(x), len(y))
        np.testing.assert_allclose(np.pad(x, (0, n - len(x))), np.pad(y, (0, n - len(y))), atol=atol)


def test_opencv_yaml_round_trip(tmp_path: Path) -> None:
    c = _calib()
    write_opencv_yaml(c, tmp_path / "stereo.yaml")
    _assert_same(read_opencv_yaml(tmp_path / "stereo.yaml"), c)
    _assert_same(load_calibration(tmp_path / "stereo.yaml"), c)


@pytest.mark.parametrize("suffix", ["xml", "json"])
def test_opencv_filestorage_xml_and_json_round_trip(tmp_path: Path, suffix: str) -> None:
    c = _calib()
    write_opencv_yaml(c, tmp_path / f"stereo.{suffix}")  # FileStorage picks XML / JSON by the suffix
    _assert_same(load_calibration(tmp_path / f"stereo.{suffix}"), c)


def test_zed_conf_with_utf8_bom(tmp_path: Path) -> None:
    path = tmp_path / "SN1.conf"
    path.write_text("\ufeff" + ZED_CONF, encoding="utf-8")
    assert read_zed_conf(path, "HD").K1[0, 0] == 700.25


def test_opencv_yaml_millimetres_and_aliases(tmp_path: Path) -> None:
    c = _calib()
    fs = cv2.FileStorage(str(tmp_path / "mm.yml"), cv2.FILE_STORAGE_WRITE)
    for k, v in (("M1", c.K1), ("distCoeffs1", c.D1), ("M2", c.K2), ("distCoeffs2", c.D2), ("R", c.R)):
        fs.write(k, v)
    fs.write("T", c.T.reshape(3, 1) * 1000)
    fs.write("T_units", "mm")
    fs.write("size", np.array([[640, 360]], dtype=np.float64))
    fs.release()
    _assert_same(read_opencv_yaml(tmp_path / "mm.yml"), c)


def test_opencv_yaml_missing_key_names_it(tmp_path: Path) -> None:
    fs = cv2.FileStorage(str(tmp_path / "bad.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.write("K1", np.eye(3))
    fs.release()
    with pytest.raises(ValueError, match="no D1"):
        read_opencv_yaml(tmp_path / "bad.yaml")


@pytest.mark.parametrize("model", ["pinhole", "fisheye"])
def test_ros_camera_info_round_trip(tmp_path: Path, model: str) -> None:
    c = _calib(model)
    write_ros_camera_info(c, tmp_path / "left.yaml", tmp_path / "right.yaml")
    back = read_ros_camera_info(tmp_path / "left.yaml", tmp_path / "right.yaml")
    _assert_same(back, c, atol=1e-7)
    assert load_calibration(
        tmp_path / "left.yaml", right=tmp_path / "right.yaml"
    ).baseline_m == pytest.approx(c.baseline_m)
    with pytest.raises(ValueError, match="right camera's file"):
        load_calibration(tmp_path / "left.yaml")


@pytest.mark.parametrize("model", ["pinhole", "fisheye"])
def test_kalibr_round_trip(tmp_path: Path, model: str) -> None:
    c = _calib(model)
    if model == "pinhole":  # Kalibr radtan has 4 coefficients
        c = StereoCalibration(c.K1, c.D1[:4], c.K2, c.D2[:4], c.R, c.T, c.width, c.height)
    write_kalibr(c, tmp_path / "camchain.yaml")
    _assert_same(read_kalibr(tmp_path / "camchain.yaml"), c)
    _assert_same(load_calibration(tmp_path / "camchain.yaml"), c)


ZED_CONF = """\
[LEFT_CAM_2K]
fx=1400.5
fy=1400.5
cx=1110.2
cy=620.1
k1=-0.17
k2=0.027
p1=0.0001
p2=-0.0002
k3=0.0

[RIGHT_CAM_2K]
fx=1399.0
fy=1399.0
cx=1105.0
cy=630.5
k1=-0.172
k2=0.028
p1=0.0
p2=0.0
k3=0.0

[LEFT_CAM_HD]
fx=700.25
fy=700.25
cx=640.6
cy=359.05
k1=-0.17
k2=0.027
p1=0.0001
p2=-0.0002
k3=0.0

[RIGHT_CAM_HD]
fx=699.5
fy=699.5
cx=636.0
cy=364.3
k1=-0.172
k2=0.028
p1=0.0
p2=0.0
k3=0.0

[STEREO]
Baseline=63.05
TY=0.21
TZ=-0.35
CV_2K=0.0021
CV_HD=0.0021
RX_2K=-0.0012
RX_HD=-0.0012
RZ_2K=0.0004
RZ_HD=0.0004

[MISC]
Sensor_ID=1
"""


def test_zed_conf_reads_the_chosen_resolution(tmp_path: Path) -> None:
    path = tmp_path / "SN12345.conf"
    path.write_text(ZED_CONF)
    hd = read_zed_conf(path, "720p")
    assert hd.size == (1280, 720)
    assert hd.K1[0, 0] == 700.25 and hd.K2[1, 2] == 364.3
    # Stereolabs rectifies with T = (Baseline, TY, TZ): the right camera on the right is -(Baseline, TY, TZ)
    np.testing.assert_allclose(hd.T, [-0.06305, -0.00021, 0.00035])
    np.testing.assert_allclose(cv2.Rodrigues(hd.R)[0].ravel(), [-0.0012, 0.0021, 0.0004], atol=1e-12)
    two_k = load_calibration(path, image_size=(2208, 1242))
    assert two_k.K1[0, 0] == 1400.5 and two_k.size == (2208, 1242)
    with pytest.raises(ValueError, match=r"this file has 2K 2208x1242, HD 1280x720"):
        read_zed_conf(path, "VGA")
    cam = hd.rectify().camera
    assert cam.baseline_m == pytest.approx(np.linalg.norm(hd.T), rel=1e-9)
    assert cam.size == (1280, 720)


def test_zed_conf_round_trip(tmp_path: Path) -> None:
    c = _calib()
    hd = c.scaled(1280, 720)
    vga = hd.scaled(672, 376)
    write_zed_conf({"HD": hd, "VGA": vga}, tmp_path / "a.conf")
    _assert_same(read_zed_conf(tmp_path / "a.conf", "HD"), hd)
    _assert_same(read_zed_conf(tmp_path / "a.conf", image_size=(672, 376)), vga)


def test_rectification_aligns_rows_and_gives_metric_depth() -> None:
    """Points seen through the distorted, rotated raw cameras land on one row with the right disparity."""
    c = _calib()
    rect = c.rectify()
    cam = rect.camera
    rng = np.random.default_rng(0)
    pts = np.column_stack(
        [rng.uniform(-0.2, 0.2, 200), rng.uniform(-0.1, 0.1, 200), rng.uniform(0.4, 1.5, 200)]
    )
    raw_l = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), c.K1, c.D1)[0]
    raw_r = cv2.projectPoints(pts, cv2.Rodrigues(c.R)[0], c.T, c.K2, c.D2)[0]
    ul = cv2.undistortPoints(raw_l, c.K1, c.D1, R=rect.R1, P=rect.P1).reshape(-1, 2)
    ur = cv2.undistortPoints(raw_r, c.K2, c.D2, R=rect.R2, P=rect.P2).reshape(-1, 2)
    np.testing.assert_allclose(ul[:, 1], ur[:, 1], atol=1e-3)
    z_rect = (rect.R1 @ pts.T).T[:, 2]
    np.testing.assert_allclose(cam.depth_from_disparity(ul[:, 0] - ur[:, 0]), z_rect, rtol=1e-4)
    # the remap tables agree with the point mapping: sampling the raw pixel of a rectified one
    lx, ly = rect.maps[0], rect.maps[1]
    u, v = np.round(ul[0]).astype(int)
    back = cv2.undistortPoints(np.array([[[lx[v, u], ly[v, u]]]]), c.K1, c.D1, R=rect.R1, P=rect.P1)
    np.testing.assert_allclose(back.ravel(), [u, v], atol=0.05)


def test_scaled_and_bad_inputs() -> None:
    c = _calib()
    s = c.scaled(1280, 720)
    assert s.K1[0, 0] == pytest.approx(1040.0) and s.K1[0, 2] == pytest.approx((322.0 + 0.5) * 2 - 0.5)
    with pytest.raises(ValueError, match="aspect ratio"):
        c.scaled(640, 480)
    with pytest.raises(ValueError, match="baseline"):
        StereoCalibration(c.K1, c.D1, c.K2, c.D2, c.R, [0, 0, 0], 640, 360)
    swapped = StereoCalibration(c.K1, c.D1, c.K2, c.D2, c.R, -c.T, 640, 360)
    with pytest.raises(ValueError, match="swap the left and right"):
        swapped.rectify()


@pytest.mark.parametrize(
    ("name", "content", "says"),
    [
        ("empty.yaml", b"", "the file is empty"),
        ("list.yaml", b"- 1\n- 2\n", "expected a mapping of calibration keys, got list"),
        ("text.yml", b"hello world\n", "expected a mapping of calibration keys, got str"),
        ("binary.yaml", bytes(range(1, 40)) * 5, "cannot parse it as OpenCV FileStorage"),
        ("nosections.conf", b"fx=700\n", "not a ZED calibration INI file"),
        ("one_cam.conf", b"[LEFT_CAM_HD]\nfx=700\n", "lacks fy, cx, cy"),
    ],
)
def test_unreadable_files_are_one_line_naming_the_file(
    tmp_path: Path, name: str, content: bytes, says: str
) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ValueError) as info:
        load_calibration(path)
    msg = str(info.value)
    assert msg.startswith(str(path)) and says in msg and "\n" not in msg
