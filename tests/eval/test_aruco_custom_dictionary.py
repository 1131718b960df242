"""``eval aruco --dict FILE.yml``: custom dictionaries in cv2.aruco's readDictionary format."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from calib_helpers import FIXTURES
from stereotrack import GroundTruth, StereoCamera, StereoFrame
from stereotrack.eval.aruco import ArucoConfig, evaluate_aruco_frames
from stereotrack.eval.aruco_detect import load_dictionary

DICT = FIXTURES / "aruco_custom_4x4_8.yml"
BITS = [
    "0101001100101100",
    "1010111110001111",
    "0010000000111111",
    "0001001010010110",
]  # marker_0..3 of the file
CAM = StereoCamera.from_fov(640, 480, 600.0, 0.12)
Z, SIDE = 0.8, 0.06  # plane depth, marker side (m)


def _frame() -> StereoFrame:
    """Markers 0-3 of the file, drawn from the bit strings here (not by OpenCV), on a plane Z = 0.8 m."""
    img = np.full((CAM.height, CAM.width), 255, np.uint8)
    px = round(SIDE * CAM.fx / Z)  # marker side in pixels
    for i, bits in enumerate(BITS):
        cells = np.zeros((6, 6), np.uint8)  # black border + 4x4 bits
        cells[1:5, 1:5] = np.array([int(b) for b in bits], np.uint8).reshape(4, 4) * 255
        marker = cv2.resize(cells, (px, px), interpolation=cv2.INTER_NEAREST)
        x, y = 120 + (i % 2) * 260, 100 + (i // 2) * 200
        img[y : y + px, x : x + px] = marker
    rgb = np.repeat(img[..., None], 3, axis=2)
    gt = GroundTruth(np.full(img.shape, Z, np.float32), np.zeros(img.shape, np.uint16), {})
    return StereoFrame(rgb, rgb.copy(), CAM, index=0, timestamp=0.0, gt=gt)


def test_custom_dictionary_file_is_read_and_detected() -> None:
    d = load_dictionary(str(DICT))
    assert d.markerSize == 4 and d.maxCorrectionBits == 2 and len(d.bytesList) == 8
    result = evaluate_aruco_frames(
        [_frame()], CAM, ArucoConfig(dictionary=str(DICT), marker_size_m=SIDE), depth="gt"
    )
    assert sorted(t["target"] for t in result["targets"]) == [f"{DICT}:{i}" for i in range(4)]
    assert result["overall"]["n"] == 20  # 4 markers x (4 corners + centre)
    assert result["overall"]["rmse_m"] < 0.01 * Z  # marker pose vs the plane's true depth


def test_bad_dictionary_files_name_the_fix(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="ArUco dictionary file not found"):
        load_dictionary(str(tmp_path / "missing.yml"))
    with pytest.raises(
        ValueError,
        match=r"opencv_mm_T\.yml: not an ArUco dictionary file; expected cv2\.aruco's readDictionary",
    ):
        load_dictionary(str(FIXTURES / "opencv_mm_T.yml"))
    with pytest.raises(ValueError, match=r"DICT_4X4_5000.*or a dictionary file"):
        load_dictionary("DICT_4X4_5000")


def test_eval_aruco_cli_takes_a_dictionary_file(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    import json

    from stereotrack.cli import main
    from stereotrack.sources import RecordingWriter

    with RecordingWriter(tmp_path / "rec", CAM) as writer:
        writer.write(_frame())
    argv = [
        "eval",
        "aruco",
        str(tmp_path / "rec"),
        "--dict",
        str(DICT),
        "--marker-size",
        str(SIDE),
        "--depth",
        "gt",
    ]
    assert main([*argv, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert sorted(t["target"] for t in result["targets"]) == [f"{DICT}:{i}" for i in range(4)]
    assert result["overall"]["rmse_m"] < 0.01 * Z
