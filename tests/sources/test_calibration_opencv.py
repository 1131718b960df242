"""OpenCV FileStorage stereo files as scripts in the wild write them (EuRoC's rig in each layout).

Expected numbers are typed from the fixtures; the rectification is checked on points imaged through
EuRoC's true rig (sensor.yaml T_BS of cam0 and cam1).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from calib_helpers import FIXTURES, K, rectified_geometry
from stereotrack.sources.calibration import CalibrationWarning, load_calibration
from stereotrack.sources.stereo_video import open_stereo_video

K1 = K(458.654, 457.296, 367.215, 248.375)
K2 = K(457.587, 456.134, 379.999, 255.238)
D1 = np.array([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0])
D2 = np.array([-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05, 0.0])
R_TRUE = np.array(
    [
        [0.9999972564778812, 0.0023120671924238847, 0.0003760081024155938],
        [-0.0023171357232812354, 0.9998980485066438, 0.014089835846648196],
        [-0.0003433931205241621, -0.01409066845271459, 0.9999006626377283],
    ]
)
T_TRUE = np.array([-0.11007380812718678, 0.00039912154701414806, -0.0008537025033580449])
SIZE = (752, 480)
# the rectification stored in the fixtures (R1, R2, P2 rounded to 10 digits)
R1 = np.array(
    [
        0.9999663475,
        -0.001422739139,
        0.008079580483,
        0.001365741835,
        0.9999741761,
        0.007055629199,
        -0.008089410157,
        -0.007044357139,
        0.9999424676,
    ]
).reshape(3, 3)
R2 = np.array(
    [
        0.9999633526,
        -0.003625811872,
        0.00775544366,
        0.003680398547,
        0.9999684753,
        -0.007035845251,
        -0.007729688521,
        0.007064130529,
        0.9999451735,
    ]
).reshape(3, 3)
FX_RECT, TX_RECT = 436.2442956, -48.02083073


def _check(calib, t_atol: float = 1e-12, rows_max: float = 0.01) -> None:
    assert calib.size == SIZE and calib.model == "pinhole"
    assert (calib.K1[0, 0], calib.K1[0, 2], calib.K1[1, 2]) == (K1[0, 0], K1[0, 2], K1[1, 2])
    np.testing.assert_allclose(calib.K2, K2)
    np.testing.assert_allclose(calib.D1[:5], D1, atol=1e-15)
    np.testing.assert_allclose(calib.T, T_TRUE, atol=t_atol)
    assert calib.baseline_m == pytest.approx(np.linalg.norm(T_TRUE), abs=max(t_atol, 1e-12) * 2)
    rows, depth_err = rectified_geometry(calib.rectify(), K1, D1, K2, D2, R_TRUE, T_TRUE, SIZE)
    assert rows < rows_max and depth_err < 1e-3


def test_plain_list_T_and_yaml_1_0_header() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationWarning)
        _check(load_calibration(FIXTURES / "opencv_plain_list_T.yaml"))


def test_T_in_millimetres_without_units_key(tmp_path) -> None:
    with pytest.warns(
        CalibrationWarning, match=r"opencv_mm_T\.yml: \|T\| = 110\.1 with no units key: taken as millimetres"
    ):
        calib = load_calibration(FIXTURES / "opencv_mm_T.yml")
    _check(calib, t_atol=1e-15)
    labelled = tmp_path / "mm_labelled.yml"
    labelled.write_text((FIXTURES / "opencv_mm_T.yml").read_text() + 'T_units: "mm"\n')
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationWarning)
        _check(load_calibration(labelled), t_atol=1e-15)


def test_rectified_projections_without_R_T() -> None:
    calib = load_calibration(FIXTURES / "opencv_rectified_only.yml")
    np.testing.assert_allclose(calib.R, R2.T @ R1, atol=1e-12)
    np.testing.assert_allclose(calib.T, R2.T @ [TX_RECT / FX_RECT, 0, 0], atol=1e-12)
    _check(calib, t_atol=2e-6, rows_max=0.05)


def test_stereo_calib_two_files_without_image_size() -> None:
    intr, extr = FIXTURES / "stereo_calib" / "intrinsics.yml", FIXTURES / "stereo_calib" / "extrinsics.yml"
    with pytest.raises(ValueError, match="no image size in the file"):
        load_calibration(intr, right=extr)
    with pytest.warns(CalibrationWarning) as record:
        calib = load_calibration(f"{intr},{extr}", image_size=SIZE)
    messages = " | ".join(str(w.message) for w in record)
    assert "no image size in the file; using the source's frames, 752x480" in messages
    assert "taken as millimetres" in messages  # stereo_calib's T is in board-square units (here mm)
    assert "rows" not in messages and "P2" not in messages  # its own R1/R2/P1/P2 agree with R/T
    _check(calib, t_atol=1e-15)
    assert len(calib.D1) == 8
    # the other order works too (the files share no keys)
    with pytest.warns(CalibrationWarning):
        _check(load_calibration(extr, right=intr, image_size=SIZE), t_atol=1e-15)


def test_stereo_video_source_takes_two_calibration_files(tmp_path) -> None:
    import cv2

    video = tmp_path / "sbs.mkv"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 10.0, (2 * SIZE[0], SIZE[1]))
    assert writer.isOpened()
    rng = np.random.default_rng(0)
    for _ in range(2):
        writer.write(rng.integers(0, 255, (SIZE[1], 2 * SIZE[0], 3), dtype=np.uint8))
    writer.release()
    calib = f"{FIXTURES / 'stereo_calib' / 'intrinsics.yml'},{FIXTURES / 'stereo_calib' / 'extrinsics.yml'}"
    with pytest.warns(CalibrationWarning) as record:
        src = open_stereo_video(str(video), calib=calib)
    assert any("using the source's frames, 752x480" in str(w.message) for w in record)
    try:
        assert src.camera.baseline_m == pytest.approx(np.linalg.norm(T_TRUE), rel=1e-12)
        assert src.camera.size == SIZE
    finally:
        src.close()


def test_orbslam2_left_right_rectification_layout() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationWarning)
        calib = load_calibration(FIXTURES / "orbslam2_EuRoC.yaml")  # 'data:[' that PyYAML cannot parse
    np.testing.assert_allclose(calib.R, R2.T @ R1, atol=1e-12)
    assert calib.baseline_m == pytest.approx(-TX_RECT / FX_RECT, rel=1e-9)  # R2 rounded to 10 digits
    _check(calib, t_atol=2e-6, rows_max=0.05)


def test_orbslam3_camera1_camera2_layout() -> None:
    T_c1_c2 = np.array(
        [
            [0.999997256477797, -0.002317135723275, -0.000343393120620, 0.110074137800478],
            [0.002312067192432, 0.999898048507103, -0.014090668452683, -0.000156612054392],
            [0.000376008102320, 0.014089835846691, 0.999900662638081, 0.000889382785432],
            [0, 0, 0, 1.0],
        ],
    )
    expected = np.linalg.inv(T_c1_c2)
    calib = load_calibration(FIXTURES / "orbslam3_EuRoC.yaml")
    np.testing.assert_allclose(calib.T, expected[:3, 3], atol=1e-12)
    np.testing.assert_allclose(calib.D1, D1, atol=1e-15)  # k1 k2 p1 p2, k3 = 0
    _check(calib, t_atol=1e-6, rows_max=0.05)


def test_orbslam2_rectified_only_kitti() -> None:
    with pytest.warns(CalibrationWarning, match=r"KITTI00-02\.yaml: baseline 0\.537 m is large"):
        calib = load_calibration(FIXTURES / "orbslam2_KITTI00-02.yaml")  # a car rig: warned about, still read
    assert calib.size == (1241, 376)
    cam = calib.rectify().camera
    assert (cam.fx, cam.cx, cam.cy) == pytest.approx((718.856, 607.1928, 185.2157), rel=1e-6)
    assert cam.baseline_m == pytest.approx(386.1448 / 718.856, rel=1e-12)


def test_orbslam3_kannala_brandt_fisheye_layout() -> None:
    """ORB-SLAM3's RealSense_T265.yaml layout: KannalaBrandt8 (k1..k4 = OpenCV fisheye) + Stereo.T_c1_c2."""
    T_c1_c2 = np.array(
        [
            [0.999990035, 0.001195480, 0.004301243, 0.064017813],
            [-0.001204510, 0.999997075, 0.002097411, -0.000257762],
            [-0.004298723, -0.002102571, 0.999988550, -0.000584822],
            [0, 0, 0, 1.0],
        ]
    )
    expected = np.linalg.inv(T_c1_c2)
    k1, d1 = (
        K(286.1807, 286.3845, 416.9482, 403.7511),
        np.array([-0.00112354, 0.0395214, -0.0373361, 0.00621548]),
    )
    k2, d2 = (
        K(285.8761, 286.0214, 421.3307, 401.0927),
        np.array([-0.00310577, 0.0431922, -0.0402218, 0.00703109]),
    )
    calib = load_calibration(FIXTURES / "orbslam3_RealSense_T265.yaml")
    assert calib.model == "fisheye" and calib.size == (848, 800)
    np.testing.assert_allclose(calib.K1, k1)
    np.testing.assert_allclose(calib.D2, d2)
    np.testing.assert_allclose(calib.T, expected[:3, 3], atol=1e-12)
    assert calib.baseline_m == pytest.approx(0.0640, abs=1e-4)
    rows, depth_err = rectified_geometry(
        calib.rectify(), k1, d1, k2, d2, expected[:3, :3], expected[:3, 3], (848, 800), fisheye=True
    )
    assert rows < 0.05 and depth_err < 2e-3
