"""Regression tests for the reliability "Found" items in the recording / run-folder writers and readers
(each failed on the code before the fix)."""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline_helpers import CAM, textured_frame, write_recording
from stereotrack.frame import FrameResult
from stereotrack.sinks.recorder import RunRecorder, read_results
from stereotrack.sinks.stats import RunningStat
from stereotrack.sources.recording import RecordingSource, RecordingWriter


def _result(i: int, ids: tuple[int, ...] = (1,), timestamp: float | None = None) -> FrameResult:
    frame = textured_frame(i)
    masks = (
        np.stack([frame.gt.masks == 1 for _ in ids]) if ids else np.zeros((0, CAM.height, CAM.width), bool)
    )
    return FrameResult(
        index=i,
        timestamp=frame.timestamp if timestamp is None else timestamp,
        ids=np.asarray(ids, np.int64),
        labels=["box"] * len(ids),
        masks=masks,
        scores=np.ones(len(ids)),
        present=np.ones(len(ids), bool),
        depth=frame.gt.depth,
        frame=frame,
        timings_ms={"track": 1.0 + i},
    )


# ---- recordings: killed mid-frame, poses, listing ---------------------------------------------------
def test_killed_recording_with_an_unlisted_half_written_frame_replays(tmp_path: Path, caplog) -> None:
    rec = write_recording(tmp_path / "rec", 3)
    # what a kill between the left and right image of frame 3 leaves: a left image and no line
    cv2.imwrite(str(rec / "left/000003.png"), np.zeros((CAM.height, CAM.width, 3), np.uint8))
    with caplog.at_level(logging.WARNING):
        src = RecordingSource(rec)
    assert src.indices == [0, 1, 2] and "not listed in frames.jsonl" in caplog.text


def test_poses_survive_a_writer_that_is_never_closed(tmp_path: Path) -> None:
    w = RecordingWriter(tmp_path / "rec", CAM)
    poses = []
    for i in range(3):
        f = textured_frame(i)
        pose = np.eye(4)
        pose[:3, 3] = [0.1 * i, -0.2, 0.9]
        poses.append(pose)
        w.write(type(f)(**{**f.__dict__, "pose": pose}))
    # no close(): the process was killed
    src = RecordingSource(tmp_path / "rec")
    for i, pose in enumerate(poses):
        np.testing.assert_allclose(src[i].pose, pose)


def test_writer_leaves_no_predictable_or_leftover_temp_files(tmp_path: Path) -> None:
    rec = write_recording(tmp_path / "rec", 2)
    assert not [p for p in rec.rglob("*") if ".tmp" in p.name]


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ('{"timestamp": 0.0}', "'index' must be a non-negative integer"),
        ("5", "expected a JSON object"),
        ('{"index": -1}', "non-negative"),
        ('{"index": 0, "timestamp": NaN}', "finite"),
        ('{"index": 0, "timestamp": "soon"}', "finite number"),
        ('{"index": 1.5}', "non-negative integer"),
    ],
)
def test_bad_frames_jsonl_lines_are_named(tmp_path: Path, line: str, match: str) -> None:
    rec = write_recording(tmp_path / "rec", 2)
    (rec / "frames.jsonl").write_text(line + "\n" + '{"index": 1, "timestamp": 0.1}\n')
    with pytest.raises(ValueError, match=match) as info:
        RecordingSource(rec)
    assert "frames.jsonl:1" in str(info.value)


def test_duplicate_frame_index_and_missing_image_are_refused(tmp_path: Path) -> None:
    rec = write_recording(tmp_path / "rec", 3)
    lines = (rec / "frames.jsonl").read_text().splitlines()
    (rec / "frames.jsonl").write_text("\n".join([*lines, lines[1]]) + "\n")
    with pytest.raises(ValueError, match="frame index 1 is listed twice"):
        RecordingSource(rec)
    (rec / "frames.jsonl").write_text("\n".join(lines) + "\n")
    (rec / "left/000002.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"frames.jsonl:3: frame 000002 has no left image"):
        RecordingSource(rec)


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("gt/objects.json", "[1, 2]", "expected"),
        ("gt/objects.json", '{"0": {"label": "a"}}', "outside 1..65535"),
        ("gt/objects.json", '{"x": "a"}', "not an integer"),
        ("gt/objects.json", '{"1": {"label": 3}}', "label must be a string"),
        ("meta.json", "[]", "expected a JSON object"),
        ("meta.json", '{"T_world_cam": {"0": [[1, 0], [0, 1]]}}', "4x4"),
        (
            "meta.json",
            '{"T_world_cam": {"0": [[NaN, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}}',
            "4x4",
        ),
        ("meta.json", "{not json", "not valid JSON"),
    ],
)
def test_bad_objects_and_meta_json_are_named(tmp_path: Path, name: str, content: str, match: str) -> None:
    rec = write_recording(tmp_path / "rec", 1)
    (rec / name).write_text(content)
    with pytest.raises(ValueError, match=match) as info:
        RecordingSource(rec)
    assert name.split("/")[-1] in str(info.value)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("baseline_m", ".inf", "finite"),
        ("cx", ".nan", "finite"),
        ("fx", "-175.0", "positive"),
        ("fx", ".nan", "finite"),
        ("doffs", "1000.0", "doffs"),
        ("depth_scale", "-0.001", "depth_scale"),
        ("depth_scale", ".nan", "depth_scale"),
        ("width", "0", "width/height"),
        ("width", "160.5", "whole number"),
        ("height", "yes", "number"),
    ],
)
def test_bad_camera_yaml_fields_are_refused(tmp_path: Path, field: str, value: str, match: str) -> None:
    rec = write_recording(tmp_path / "rec", 1)
    text = (rec / "camera.yaml").read_text()
    lines = [f"{field}: {value}" if ln.startswith(f"{field}:") else ln for ln in text.splitlines()]
    (rec / "camera.yaml").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=match) as info:
        RecordingSource(rec)
    assert "camera.yaml" in str(info.value)


def test_eight_bit_depth_png_is_refused(tmp_path: Path) -> None:
    rec = tmp_path / "rec"
    with RecordingWriter(rec, CAM) as w:
        f = textured_frame(0)
        w.write(type(f)(**{**f.__dict__, "depth": f.gt.depth}))
    cv2.imwrite(str(rec / "depth/000000.png"), np.full((CAM.height, CAM.width), 200, np.uint8))
    with pytest.raises(ValueError, match="16-bit"):
        RecordingSource(rec)[0]


def test_overwrite_clears_the_previous_recording(tmp_path: Path) -> None:
    rec = write_recording(tmp_path / "rec", 5)
    with RecordingWriter(rec, CAM, overwrite=True) as w:
        w.write(textured_frame(0))
    assert sorted(p.name for p in (rec / "left").iterdir()) == ["000000.png"]
    assert sorted(p.name for p in (rec / "gt/masks").iterdir()) == ["000000.png"]


# ---- run folders ----------------------------------------------------------------------------------------
def test_nan_timestamp_is_written_as_null_not_bare_nan(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "run")
    rec.write(_result(0, timestamp=math.nan))
    rec.write(_result(1, timestamp=math.inf))
    rec.close()
    for line in (tmp_path / "run/results.jsonl").read_text().splitlines():
        assert json.loads(line, parse_constant=lambda c: pytest.fail(f"bare {c}"))["timestamp"] is None


@pytest.mark.parametrize("obj_id", [0, -1, 65536, 70000])
def test_ids_outside_uint16_are_refused_not_wrapped(tmp_path: Path, obj_id: int) -> None:
    rec = RunRecorder(tmp_path / "run")
    with pytest.raises(ValueError, match=r"outside 1\.\.65535"):
        rec.write(_result(0, ids=(obj_id,)))
    rec.close()
    assert not list((tmp_path / "run/masks").iterdir())  # nothing written under a wrapped id


def test_id_65535_round_trips(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "run")
    rec.write(_result(0, ids=(65535,)))
    rec.close()
    mask = cv2.imread(str(tmp_path / "run/masks/000000.png"), cv2.IMREAD_UNCHANGED)
    assert set(np.unique(mask).tolist()) == {0, 65535}


def test_overwrite_removes_the_previous_runs_masks(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "run")
    for i in range(6):
        rec.write(_result(i))
    rec.close()
    rec = RunRecorder(tmp_path / "run", overwrite=True)
    rec.write(_result(0))
    rec.close()
    assert [p.name for p in (tmp_path / "run/masks").iterdir()] == ["000000.png"]
    assert len(read_results(tmp_path / "run")) == 1


@pytest.mark.parametrize("overwrite", [False, True])
@pytest.mark.parametrize("planted", ["results.jsonl", "results.jsonl-dangling", "masks", "run.json"])
def test_symlinks_planted_in_the_output_folder_are_never_followed(
    tmp_path: Path, planted: str, overwrite: bool
) -> None:
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "victim").write_text("precious")
    run = tmp_path / "run"
    run.mkdir()
    name = planted.removesuffix("-dangling")
    target = outside if name == "masks" else outside / ("new" if "dangling" in planted else "victim")
    os.symlink(target, run / name)
    try:
        rec = RunRecorder(run, overwrite=overwrite)
        rec.write(_result(0))
        rec.close()
    except OSError:
        pass  # refused: fine, as long as nothing outside changed
    assert (outside / "victim").read_text() == "precious" and sorted(os.listdir(outside)) == ["victim"]


def test_run_json_says_incomplete_until_closed_and_why_it_stopped(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "run")
    rec.write(_result(0))
    info = json.loads((tmp_path / "run/run.json").read_text())
    assert info["complete"] is False and "running" in info["stop_reason"]
    rec.finish("source failed: corrupt PNG", complete=False, skipped=0)
    rec.close()
    info = json.loads((tmp_path / "run/run.json").read_text())
    assert info["complete"] is False and info["stop_reason"] == "source failed: corrupt PNG"


def test_running_stats_match_numpy_and_stay_bounded() -> None:
    rng = np.random.default_rng(0)
    values = rng.gamma(2.0, 3.0, 50_000)
    stat = RunningStat(reservoir=1000)
    for v in values:
        stat.add(v)
    assert stat.n == len(values) and len(stat.sample) == 1000
    assert stat.mean == pytest.approx(values.mean(), rel=1e-9)
    assert stat.std == pytest.approx(values.std(ddof=1), rel=1e-9)
    assert stat.min == values.min() and stat.max == values.max()
    # a uniform sample of 1000: the median within a few percent of the true one
    assert stat.percentile(50) == pytest.approx(np.median(values), rel=0.08)
    assert stat.percentile(95) == pytest.approx(np.percentile(values, 95), rel=0.08)


@pytest.mark.parametrize("damage", ["truncated", "resized", "eight_bit_depth"])
def test_bad_frame_mid_stream_stops_or_is_skipped_and_counted(tmp_path: Path, damage: str) -> None:
    rec = tmp_path / "rec"
    with RecordingWriter(rec, CAM) as w:
        for i in range(4):
            f = textured_frame(i)
            w.write(type(f)(**{**f.__dict__, "depth": f.gt.depth}))
    if damage == "truncated":
        data = (rec / "left/000002.png").read_bytes()
        (rec / "left/000002.png").write_bytes(data[: len(data) // 3])
    elif damage == "resized":
        cv2.imwrite(str(rec / "right/000002.png"), np.zeros((10, 10, 3), np.uint8))
    else:
        cv2.imwrite(str(rec / "depth/000002.png"), np.full((CAM.height, CAM.width), 9, np.uint8))
    with pytest.raises((OSError, ValueError), match="000002"):
        list(RecordingSource(rec))
    src = RecordingSource(rec, on_bad_frame="skip")
    assert [f.index for f in src] == [0, 1, 3]
    assert src.skipped == 1 and "000002" in src.stats["bad_frames"][0]


def test_calibration_option_on_a_recording_is_named(tmp_path: Path) -> None:
    rec = write_recording(tmp_path / "rec", 1)
    with pytest.raises(ValueError, match="takes no option calib"):
        RecordingSource(rec, calib="x.yaml")


def test_strict_record_fails_when_the_source_fails_and_keeps_the_frames(tmp_path: Path) -> None:
    from stereotrack.sources.record import SourceFailedError, record

    class Failing:
        is_live, camera = False, CAM

        def __iter__(self):  # type: ignore[no-untyped-def]
            for i in range(3):
                yield textured_frame(i)
            raise OSError("corrupt PNG")

        def close(self) -> None:
            pass

    with pytest.raises(SourceFailedError, match="source failed: OSError: corrupt PNG after 3 frames"):
        record(Failing(), tmp_path / "rec", progress=False, strict=True)  # type: ignore[arg-type]
    meta = json.loads((tmp_path / "rec/meta.json").read_text())["scene"]["record"]
    assert meta["complete"] is False and "corrupt PNG" in meta["stop_reason"]
    assert RecordingSource(tmp_path / "rec").indices == [0, 1, 2]


@pytest.mark.parametrize("k", [(0, 0), (1, 1)])
def test_negative_focal_length_in_a_calibration_is_refused(k: tuple[int, int]) -> None:
    from stereotrack.sources.calib import StereoCalibration

    K = np.array([[175.0, 0, 80], [0, 175.0, 60], [0, 0, 1]])
    bad = K.copy()
    bad[k] = -175.0
    with pytest.raises(ValueError, match=r"focal lengths .* must be positive"):
        StereoCalibration(bad, np.zeros(5), K, np.zeros(5), np.eye(3), np.array([-0.06, 0, 0]), 160, 120)
    StereoCalibration(K, np.zeros(5), K, np.zeros(5), np.eye(3), np.array([-0.06, 0, 0]), 160, 120)
