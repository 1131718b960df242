"""Generated damage to calibration files of every format (ZED .conf, OpenCV YAML, Kalibr, ROS
camera_info pair): one number replaced by NaN, inf, a negative, zero, a huge value, text, or the line
deleted, then read the way the stereo-video source reads it (``load_calibration`` + ``rectify``).
Every file either gives a finite rectified camera with positive focal lengths, or is refused with a
ValueError / FileNotFoundError naming the file; never another exception (a traceback), never NaN (#13)."""

from __future__ import annotations

import math
import re
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from test_bad_input_properties import PROFILE

from stereotrack.sources.calib import (
    StereoCalibration,
    load_calibration,
    write_kalibr,
    write_opencv_yaml,
    write_ros_camera_info,
    write_zed_conf,
)

K = np.array([[700.0, 0, 640], [0, 700.0, 360], [0, 0, 1]])
CALIB = StereoCalibration(K, np.zeros(5), K, np.zeros(5), np.eye(3), np.array([-0.12, 0.0, 0.0]), 1280, 720)
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?![\w.])")
REPLACEMENT = st.sampled_from(
    [".nan", "nan", ".inf", "inf", "-700", "0", "1e309", "abc", "", "-1", "3", "700.5"]
)


def _write(fmt: str, folder: Path) -> tuple[Path, Path | None]:
    if fmt == "zed":
        path = folder / "SN1.conf"
        write_zed_conf({"HD": CALIB}, path)
        return path, None
    if fmt == "opencv":
        path = folder / "stereo.yml"
        write_opencv_yaml(CALIB, path)
        return path, None
    if fmt == "kalibr":
        path = folder / "camchain.yaml"
        write_kalibr(CALIB, path)
        return path, None
    left, right = folder / "left.yaml", folder / "right.yaml"
    write_ros_camera_info(CALIB, left, right)
    return left, right


@pytest.mark.slow
@PROFILE
@given(
    st.sampled_from(["zed", "opencv", "kalibr", "ros"]),
    st.integers(0, 10_000),
    REPLACEMENT,
    st.booleans(),
)
def test_damaged_calibration_files(fmt: str, pick: int, replacement: str, delete_line: bool) -> None:
    with tempfile.TemporaryDirectory(prefix="stereotrack-hyp-calib-") as tmp:
        path, right = _write(fmt, Path(tmp))
        target = right if right is not None and pick % 2 else path
        text = target.read_text()
        numbers = list(NUMBER.finditer(text))
        assert numbers
        m = numbers[pick % len(numbers)]
        if delete_line:
            start, end = text.rfind("\n", 0, m.start()) + 1, text.find("\n", m.end())
            text = text[:start] + text[end if end >= 0 else len(text) :]
        else:
            text = text[: m.start()] + replacement + text[m.end() :]
        target.write_text(text)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                calib = load_calibration(path, right=right, image_size=(1280, 720))
                camera = calib.rectify().camera
        except (ValueError, FileNotFoundError) as err:
            names = {path.name, target.name, str(path), str(target), Path(tmp).name}
            assert any(n in str(err) for n in names), f"{fmt}: the message does not name the file: {err}"
            return
        values = [camera.fx, camera.fy, camera.cx, camera.cy, camera.baseline_m, camera.doffs]
        assert all(math.isfinite(v) for v in values), (fmt, camera)
        assert camera.fx > 0 and camera.fy > 0 and camera.baseline_m > 0


@pytest.mark.parametrize("fmt", ["zed", "opencv", "kalibr", "ros"])
def test_undamaged_calibrations_round_trip(fmt: str, tmp_path: Path) -> None:
    path, right = _write(fmt, tmp_path)
    camera = load_calibration(path, right=right, image_size=(1280, 720)).rectify().camera
    assert camera.fx == pytest.approx(700, rel=0.02) and camera.baseline_m == pytest.approx(0.12, rel=1e-3)
