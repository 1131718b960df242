"""Implausible calibrations load, with warnings that name the file and the numbers."""

from __future__ import annotations

import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib_helpers import FIXTURES, K, rectified_geometry
from stereotrack.sources.calibration import CalibrationWarning, StereoCalibration, load_calibration

KL, KR = K(699.985, 699.76, 642.73, 357.056), K(699.43, 699.205, 640.565, 360.442)
DL = np.array([-0.172437, 0.0268205, 0.000174502, -0.000226524, 0.0])
DR = np.array([-0.171882, 0.0264073, 0.000121338, -0.000181402, 0.0])


def _messages(record: pytest.WarningsRecorder) -> str:
    return " | ".join(str(w.message) for w in record)


def test_ros_file_with_mistyped_square_size_is_warned_not_refused() -> None:
    """A ROS pair in circulation says 0.516 m for a 0.12 m ZED (board square size mistyped)."""
    left, right = FIXTURES / "ros_zed_left.yaml", FIXTURES / "ros_zed_right.yaml"
    with pytest.warns(CalibrationWarning) as record:
        calib = load_calibration(left, right=right)
    msg = _messages(record)
    assert f"{left} + {right}: baseline 0.516 m is large for a handheld rig" in msg and "square size" in msg
    fx_r, tx = 667.361712, -344.35953  # right projection_matrix P[0,0], P[0,3], typed from the file
    assert calib.baseline_m == pytest.approx(-tx / fx_r, rel=1e-6)
    assert (calib.K1[0, 0], calib.K1[0, 2], calib.K1[1, 2]) == (699.985, 642.73, 357.056)
    assert calib.size == (1280, 720)
    R = cv2.Rodrigues(np.array([0.0031, 0.0062, -0.0011]))[0]  # the rig the fixture was made from
    rows, depth_err = rectified_geometry(
        calib.rectify(), KL, DL, KR, DR, R, [-0.516, 0.0004, -0.0011], (1280, 720)
    )
    assert rows < 0.01 and depth_err < 1e-3


def _write(tmp_path: Path, name: str, calib: StereoCalibration, **extra: np.ndarray) -> Path:
    """An OpenCV stereo YAML as calibration scripts write it (K1 D1 K2 D2 R T [+ R1 R2 P1 P2])."""
    path = tmp_path / name
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", calib.width)
    fs.write("image_height", calib.height)
    for k in ("K1", "D1", "K2", "D2", "R"):
        fs.write(k, getattr(calib, k))
    fs.write("T", calib.T.reshape(3, 1))
    for k, v in extra.items():
        fs.write(k, v)
    fs.release()
    return path


def test_baseline_and_focal_length_out_of_range(tmp_path: Path) -> None:
    tiny = StereoCalibration(KL, DL, KR, DR, np.eye(3), [-0.0004, 0, 0], 1280, 720)
    with pytest.warns(CalibrationWarning, match=r"tiny\.yaml: baseline 0\.4 mm is outside 1 mm - 1 m"):
        back = load_calibration(_write(tmp_path, "tiny.yaml", tiny))
    assert back.baseline_m == pytest.approx(0.0004)
    wrong_size = StereoCalibration(KL, DL, KR, DR, np.eye(3), [-0.12, 0, 0], 128, 72)
    with pytest.warns(CalibrationWarning) as record:
        load_calibration(_write(tmp_path, "size.yaml", wrong_size))
    msg = _messages(record)
    assert "size.yaml: left fx 700.0 px is 5.47x the image width 128" in msg
    assert "size.yaml: right fx 699.4 px is 5.46x the image width 128" in msg


def test_stored_rectification_inconsistent_with_R_T(tmp_path: Path) -> None:
    R = cv2.Rodrigues(np.array([0.004, -0.003, 0.002]))[0]
    calib = StereoCalibration(KL, DL, KR, DR, R, [-0.12, 0.0003, -0.0008], 1280, 720)
    R1, R2, P1, P2, *_ = cv2.stereoRectify(
        KL, DL, KR, DR, (1280, 720), R, calib.T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationWarning)
        load_calibration(_write(tmp_path, "good.yaml", calib, R1=R1, R2=R2, P1=P1, P2=P2))
    shifted = P2.copy()
    shifted[1, 2] += 3.0  # right principal row 3 px off
    with pytest.warns(
        CalibrationWarning, match=r"rows\.yaml: the file's own rectification .* leaves rows 3\.0\d px apart"
    ):
        load_calibration(_write(tmp_path, "rows.yaml", calib, R1=R1, R2=R2, P1=P1, P2=shifted))
    longer = P2.copy()
    longer[0, 3] *= 1.2
    with pytest.warns(
        CalibrationWarning,
        match=r"p2\.yaml: the right projection P2 gives a baseline of 0\.1440 m but R/T give 0\.1200 m",
    ):
        load_calibration(_write(tmp_path, "p2.yaml", calib, R1=R1, R2=R2, P1=P1, P2=longer))


def test_ros_files_in_the_wrong_order_are_refused() -> None:
    left, right = FIXTURES / "ros_zed_left.yaml", FIXTURES / "ros_zed_right.yaml"
    with pytest.raises(ValueError, match=r"ros_zed_right\.yaml carries the baseline .* the other way round"):
        load_calibration(right, right=left)
