import json

import numpy as np
import pytest

from stereotrack import GroundTruth, StereoCamera, StereoFrame
from stereotrack.sources import RecordingSource, RecordingWriter, open_source
from stereotrack.sources.recording import decode_depth, encode_depth

CAM = StereoCamera.from_fov(64, 48, 50.0, 0.063)


def make_frame(i: int, rng: np.random.Generator, with_depth: bool = True) -> StereoFrame:
    depth = rng.uniform(0.2, 2.0, (48, 64)).astype(np.float32)
    depth[rng.random((48, 64)) < 0.1] = np.nan
    masks = np.zeros((48, 64), np.uint16)
    masks[10:20, 5:15] = 1
    masks[30:40, 40:60] = 7
    pose = np.eye(4)
    pose[2, 3] = 0.9 - 0.01 * i
    return StereoFrame(
        left=rng.integers(0, 256, (48, 64, 3), dtype=np.uint8),
        right=rng.integers(0, 256, (48, 64, 3), dtype=np.uint8),
        camera=CAM,
        index=i,
        timestamp=i / 30,
        depth=depth if with_depth else None,
        gt=GroundTruth(depth=depth * 1.01, masks=masks, labels={1: "apple", 7: "single banana"}),
        pose=pose,
    )


def test_depth_encoding_round_trip() -> None:
    depth = np.array([[0.2, np.nan], [1.234, 70.0]], np.float32)
    units = encode_depth(depth)
    assert units.dtype == np.uint16 and units.tolist() == [[200, 0], [1234, 65535]]  # 70 m saturates
    back = decode_depth(units)
    assert np.isnan(back[0, 1]) and back[0, 0] == pytest.approx(0.2)


def test_round_trip_preserves_everything(tmp_path) -> None:
    rng = np.random.default_rng(1)
    frames = [make_frame(i, rng) for i in range(4)]
    with RecordingWriter(tmp_path, CAM, scene={"scenario": "unit"}) as w:
        for f in frames:
            w.write(f)
    src = RecordingSource(tmp_path)
    assert len(src) == 4 and src.camera == CAM and src.indices == [0, 1, 2, 3]
    for f, g in zip(frames, src, strict=True):
        np.testing.assert_array_equal(f.left, g.left)
        np.testing.assert_array_equal(f.right, g.right)
        assert g.timestamp == pytest.approx(f.timestamp)
        np.testing.assert_allclose(g.depth, f.depth, atol=5e-4, equal_nan=True)
        np.testing.assert_allclose(g.gt.depth, f.gt.depth, atol=5e-4, equal_nan=True)
        np.testing.assert_array_equal(g.gt.masks, f.gt.masks)
        assert g.gt.labels == {1: "apple", 7: "single banana"}
        np.testing.assert_allclose(g.pose, f.pose)
    assert json.loads((tmp_path / "meta.json").read_text())["scene"] == {"scenario": "unit"}
    assert isinstance(open_source(str(tmp_path)), RecordingSource)


def test_jpeg_recording_and_no_depth(tmp_path) -> None:
    rng = np.random.default_rng(2)
    with RecordingWriter(tmp_path, CAM, image_format="jpg") as w:
        w.write(make_frame(0, rng, with_depth=False))
    src = RecordingSource(tmp_path)
    assert (tmp_path / "left/000000.jpg").is_file()
    assert src[0].depth is None and src[0].left.shape == (48, 64, 3)


def test_refuses_to_overwrite(tmp_path) -> None:
    rng = np.random.default_rng(3)
    with RecordingWriter(tmp_path, CAM) as w:
        w.write(make_frame(0, rng))
    with pytest.raises(FileExistsError, match="overwrite"):
        RecordingWriter(tmp_path, CAM)


def test_crash_midway_keeps_finished_frames(tmp_path) -> None:
    rng = np.random.default_rng(4)
    w = RecordingWriter(tmp_path, CAM)
    for i in range(3):
        w.write(make_frame(i, rng))
    # Simulate a crash: the writer is never closed and the last line is cut short.
    with (tmp_path / "frames.jsonl").open("a") as fh:
        fh.write('{"index": 3, "times')
    src = RecordingSource(tmp_path)
    assert len(src) == 3 and src[2].index == 2


def test_missing_camera_yaml_is_named(tmp_path) -> None:
    (tmp_path / "left").mkdir()
    with pytest.raises(FileNotFoundError, match=r"camera\.yaml"):
        RecordingSource(tmp_path)


def test_left_without_right_twin_is_named(tmp_path) -> None:
    rng = np.random.default_rng(5)
    with RecordingWriter(tmp_path, CAM) as w:
        w.write(make_frame(0, rng))
        w.write(make_frame(1, rng))
    (tmp_path / "right/000001.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"left/000001\.png has no right twin"):
        RecordingSource(tmp_path)


def test_size_mismatch_is_named(tmp_path) -> None:
    rng = np.random.default_rng(6)
    with RecordingWriter(tmp_path, CAM) as w:
        w.write(make_frame(0, rng))
    CAM.resized(32, 24).save(tmp_path / "camera.yaml")
    with pytest.raises(ValueError, match=r"left/000000\.png is 64x48 but .*camera\.yaml says 32x24"):
        RecordingSource(tmp_path)


def test_frame_rejects_wrong_image_shape() -> None:
    with pytest.raises(ValueError, match="left image"):
        StereoFrame(np.zeros((10, 10, 3), np.uint8), np.zeros((48, 64, 3), np.uint8), CAM)


def test_unknown_source_spec_lists_schemes(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="synth:"):
        open_source(str(tmp_path / "nope"))
