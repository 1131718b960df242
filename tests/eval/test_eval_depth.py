"""evaluate_depth on a tiny recording with known errors, from a depth/ folder and from (fake and real) SGBM."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from stereotrack.camera import StereoCamera
from stereotrack.eval.depth import evaluate_depth, format_depth_table
from stereotrack.frame import GroundTruth, StereoFrame
from stereotrack.sources.recording import RecordingWriter, encode_depth, write_uint16

H, W = 60, 80
CAM = StereoCamera.from_fov(W, H, fx=70.0, baseline_m=0.063)


def gt_frame() -> tuple[np.ndarray, np.ndarray]:
    """GT depth and masks: background 0.8 m, apple (1) 20x30 px at 0.5 m, far box (2) 10x10 px at 1.5 m
    (outside z_range), row 0 unknown."""
    depth = np.full((H, W), 0.8, np.float32)
    masks = np.zeros((H, W), np.uint16)
    depth[10:30, 10:40], masks[10:30, 10:40] = 0.5, 1
    depth[40:50, 60:70], masks[40:50, 60:70] = 1.5, 2
    depth[0] = np.nan
    return depth, masks


def pred_frame(t: int) -> np.ndarray:
    """Prediction: background +2 mm with row 59 unknown; apple +10 mm in frame 0, -4 mm in frame 1."""
    depth = np.full((H, W), 0.802, np.float32)
    depth[10:30, 10:40] = 0.510 if t == 0 else 0.496
    depth[40:50, 60:70] = 1.5
    depth[59] = np.nan
    return depth


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    root = tmp_path / "rec"
    rng = np.random.default_rng(0)
    depth, masks = gt_frame()
    with RecordingWriter(root, CAM) as writer:
        for t in range(2):
            left = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
            frame = StereoFrame(
                left, left.copy(), CAM, index=t, gt=GroundTruth(depth, masks, {1: "apple", 2: "box"})
            )
            writer.write(frame)
    return root


def write_pred(root: Path, frames: range) -> Path:
    (root / "depth").mkdir(parents=True)
    for t in frames:
        write_uint16(root / "depth" / f"{t:06d}.png", encode_depth(pred_frame(t)))
    return root


def test_known_errors_overall_and_per_object(recording: Path, tmp_path: Path) -> None:
    run = write_pred(tmp_path / "run", range(2))
    r = evaluate_depth(run, recording)
    assert r["frames"] == 2 and r["frame_indices"] == [0, 1] and r["z_range"] == [0.2, 1.0]
    o = r["overall"]
    # Per frame: 4800 px - row 0 (unknown) - the far box (outside z_range) = 4620 GT px; pred unknown on
    # row 59 (80 px). Compared: 2 x 3940 background px at +2 mm, 600 apple px at +10 mm, 600 at -4 mm.
    assert (o["n_gt"], o["n"]) == (9240, 9080)
    assert o["valid_fraction"] == pytest.approx(9080 / 9240)
    assert o["mae_m"] == pytest.approx((7880 * 0.002 + 600 * 0.010 + 600 * 0.004) / 9080, abs=1e-6)
    assert o["bias_m"] == pytest.approx((7880 * 0.002 + 600 * 0.010 - 600 * 0.004) / 9080, abs=1e-6)
    assert o["rmse_m"] == pytest.approx(math.sqrt((7880 * 4e-6 + 600 * 1e-4 + 600 * 1.6e-5) / 9080), abs=1e-6)
    assert o["median_abs_m"] == pytest.approx(0.002, abs=1e-6)
    apple, box = r["per_object"]
    assert (apple["id"], apple["label"], box["id"], box["label"]) == (1, "apple", 2, "box")
    assert (apple["n"], apple["n_gt"], apple["valid_fraction"]) == (1200, 1200, 1.0)
    assert apple["mae_m"] == pytest.approx(0.007, abs=1e-6) and apple["bias_m"] == pytest.approx(
        0.003, abs=1e-6
    )
    assert apple["median_abs_m"] == pytest.approx(0.007, abs=1e-6)  # halfway between 4 mm and 10 mm
    # The far box lies outside z_range: listed, nothing compared, errors null.
    assert box["n_gt"] == 0 and box["mae_m"] is None and box["valid_fraction"] is None
    json.dumps(r, allow_nan=False)
    table = format_depth_table(r)
    assert "| 1 | apple | 7.0 | " in table and "| 2 | box | - |" in table

    wide = evaluate_depth(run, recording, z_range=None)  # the box counts now, with zero error
    assert wide["per_object"][1]["n"] == 200 and wide["per_object"][1]["mae_m"] == 0.0
    assert wide["overall"]["n_gt"] == 9240 + 200
    assert evaluate_depth(run, recording, frames="1")["per_object"][0]["bias_m"] == pytest.approx(
        -0.004, abs=1e-6
    )


def test_missing_frames_and_errors(recording: Path, tmp_path: Path) -> None:
    run = write_pred(tmp_path / "run", range(1))
    r = evaluate_depth(run, recording)
    assert r["frame_indices"] == [0] and r["skipped"]["missing_in_pred"] == [1]
    assert r["per_object"][0]["mae_m"] == pytest.approx(0.010, abs=1e-6)
    with pytest.raises(FileNotFoundError, match=r"depth/ .*'sgbm'"):
        evaluate_depth(tmp_path, recording)
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="ground-truth depth"):
        evaluate_depth(run, tmp_path / "empty")
    with pytest.raises(FileNotFoundError, match="ground-truth folder not found"):
        evaluate_depth(run, tmp_path / "nope")
    bad = tmp_path / "bad"
    (bad / "depth").mkdir(parents=True)
    write_uint16(bad / "depth" / "000000.png", np.full((30, 40), 800, np.uint16))
    with pytest.raises(ValueError, match=r"40x30 .* 80x60"):
        evaluate_depth(bad, recording)


def test_recording_camera_depth_without_gt_folder(tmp_path: Path) -> None:
    # A folder without gt/ has its GT in depth/; its own camera.yaml depth_scale is honoured.
    gt_root = tmp_path / "plain"
    (gt_root / "depth").mkdir(parents=True)
    CAM.save(gt_root / "camera.yaml", depth_scale=0.0005)
    write_uint16(gt_root / "depth" / "000000.png", np.full((H, W), 1200, np.uint16))  # 0.6 m
    run = tmp_path / "run"
    (run / "depth").mkdir(parents=True)
    write_uint16(run / "depth" / "000000.png", np.full((H, W), 610, np.uint16))  # 0.61 m at 1 mm
    r = evaluate_depth(run, gt_root)
    assert r["overall"]["n"] == H * W and r["overall"]["bias_m"] == pytest.approx(0.010, abs=1e-6)
    assert r["per_object"] == []


def test_backend_mode_uses_the_recording_pairs(recording: Path) -> None:
    """Any registered depth backend is evaluated on --gt's stereo pairs (here a fake one)."""
    from stereotrack import registry

    calls: list[tuple[StereoCamera, np.ndarray]] = []

    class FakeDepth:
        def __init__(self, camera: StereoCamera) -> None:
            self.camera = camera

        def estimate(self, frame: StereoFrame) -> np.ndarray:
            calls.append((self.camera, frame.left))
            return np.full(frame.left.shape[:2], 0.805, np.float32)

    registry.register("depth", "test-fake-eval", FakeDepth)
    r = evaluate_depth("test-fake-eval", recording)
    assert r["pred"] == "test-fake-eval" and len(calls) == 2 and calls[0][0] == CAM
    assert calls[0][1].shape == (H, W, 3)
    assert r["per_object"][0]["mae_m"] == pytest.approx(0.305, abs=1e-6)
    assert r["overall"]["valid_fraction"] == 1.0


def test_real_sgbm_on_a_shifted_texture(tmp_path: Path) -> None:
    # Fronto-parallel plane: right = left shifted by 12 px, so Z = fx * B / 12 = 140 * 0.063 / 12 = 0.735 m.
    cam = StereoCamera.from_fov(160, 120, fx=140.0, baseline_m=0.063)
    rng = np.random.default_rng(3)
    # 2x2-px random texture: SGBM needs texture, and blocks keep it matchable at block size 3-5.
    left = np.kron(rng.integers(0, 256, (60, 80, 3)), np.ones((2, 2, 1))).astype(np.uint8)
    right = np.roll(left, -12, axis=1)
    depth = np.full((120, 160), 0.735, np.float32)
    with RecordingWriter(tmp_path / "plane", cam) as writer:
        writer.write(StereoFrame(left, right, cam, index=0, gt=GroundTruth(depth=depth)))
    r = evaluate_depth("sgbm", tmp_path / "plane")
    o = r["overall"]
    assert o["valid_fraction"] > 0.5, o
    assert o["median_abs_m"] < 0.005, o
