"""A synthetic recording -> distorted side-by-side video + ZED .conf / OpenCV YAML -> rectified source.

The raw views are made from the rectified synthetic pair by applying a known lens distortion and the
rig rotation that ``cv2.stereoRectify`` removes again, so the test fails if any step of parsing,
rectification or the camera derived from it is wrong (a wrong baseline, focal length or sign moves the
SGBM depth far beyond 2%).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereotrack.camera import StereoCamera
from stereotrack.depth.sgbm import SGBMDepth
from stereotrack.sources.base import open_source
from stereotrack.sources.calibration import StereoCalibration, write_opencv_yaml, write_zed_conf
from stereotrack.sources.record import record
from stereotrack.sources.recording import RecordingSource
from stereotrack.sources.stereo_video import StereoVideoSource

N_FRAMES = 3
CODEC = ("FFV1", ".mkv")  # lossless in OpenCV's FFmpeg here; MJPG/mp4v blur the texture SGBM matches


@pytest.fixture(scope="module")
def synth_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("pybullet")
    from stereotrack.sources.synthetic import SynthConfig, render_recording

    out = tmp_path_factory.mktemp("synth") / "rec"
    return render_recording(
        SynthConfig("fruit-1", frames=N_FRAMES, resolution=(640, 360)), out, progress=False
    )


def _raw_calibration(cam: StereoCamera) -> StereoCalibration:
    """A plausible unrectified rig whose rectified baseline equals the synthetic one."""
    K1 = np.array([[380.0, 0, 322.0], [0, 381.0, 178.0], [0, 0, 1]])
    K2 = np.array([[378.0, 0, 316.5], [0, 379.0, 183.0], [0, 0, 1]])
    D1 = np.array([-0.06, 0.01, 0.0008, -0.0004, 0.0])
    D2 = np.array([-0.05, 0.008, -0.0006, 0.0003, 0.0])
    R = cv2.Rodrigues(np.array([0.006, -0.01, 0.004]))[0]
    t = np.array([-1.0, 0.012, -0.02])
    T = t / np.linalg.norm(t) * cam.baseline_m
    return StereoCalibration(K1, D1, K2, D2, R, T, cam.width, cam.height)


def _make_raw(
    img: np.ndarray, K_raw: np.ndarray, D: np.ndarray, R_rect: np.ndarray, K_synth: np.ndarray
) -> np.ndarray:
    """What the raw (distorted, unrotated) camera saw: sample the rectified image at each raw pixel."""
    h, w = img.shape[:2]
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    src = cv2.undistortPoints(pts, K_raw, D, R=R_rect, P=K_synth).reshape(h, w, 2).astype(np.float32)
    return cv2.remap(img, src[..., 0], src[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _write_sbs_video(rec: RecordingSource, calib: StereoCalibration, path: Path) -> None:
    rect = calib.rectify()
    K_synth = rec.camera.K
    writer = cv2.VideoWriter(
        str(path), cv2.VideoWriter_fourcc(*CODEC[0]), 30.0, (2 * rec.camera.width, rec.camera.height)
    )
    assert writer.isOpened(), f"OpenCV here cannot write {CODEC}"
    for frame in rec:
        left = _make_raw(frame.left, calib.K1, calib.D1, rect.R1, K_synth)
        right = _make_raw(frame.right, calib.K2, calib.D2, rect.R2, K_synth)
        writer.write(cv2.cvtColor(np.hstack([left, right]), cv2.COLOR_RGB2BGR))
    writer.release()


def _gt_in(cam: StereoCamera, synth_cam: StereoCamera, gt: np.ndarray) -> np.ndarray:
    """GT depth resampled into the source's rectified camera (same orientation, other intrinsics)."""
    u, v = np.meshgrid(np.arange(cam.width, dtype=np.float32), np.arange(cam.height, dtype=np.float32))
    mx = synth_cam.fx * (u - cam.cx) / cam.fx + synth_cam.cx
    my = synth_cam.fy * (v - cam.cy) / cam.fy + synth_cam.cy
    return cv2.remap(gt, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)


@pytest.fixture(scope="module")
def video_and_calibs(synth_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    rec = RecordingSource(synth_recording)
    calib = _raw_calibration(rec.camera)
    out = tmp_path_factory.mktemp("video")
    _write_sbs_video(rec, calib, out / ("sbs" + CODEC[1]))
    write_opencv_yaml(calib, out / "stereo.yaml")
    # A ZED file describes the 2x resolution (HD); the 640x360 video is that mode halved.
    write_zed_conf({"HD": calib.scaled(1280, 720)}, out / "SN1234.conf")
    return {"video": out / ("sbs" + CODEC[1]), "yaml": out / "stereo.yaml", "conf": out / "SN1234.conf"}


def _table_error(source_frames: list, rec: RecordingSource) -> tuple[float, float]:
    cam = source_frames[0].camera
    sgbm = SGBMDepth(cam)
    errs, valid = [], []
    for frame, truth in zip(source_frames, rec, strict=True):
        depth = sgbm.depth(frame.left, frame.right)
        gt = _gt_in(cam, rec.camera, truth.gt.depth)
        table = _gt_in(cam, rec.camera, (truth.gt.masks == 0).astype(np.float32)) > 0.5
        ok = table & np.isfinite(gt) & np.isfinite(depth)
        errs.append(np.abs(depth[ok] - gt[ok]) / gt[ok])
        valid.append(ok.sum() / max(1, (table & np.isfinite(gt)).sum()))
    return float(np.median(np.concatenate(errs))), float(np.mean(valid))


@pytest.mark.slow
@pytest.mark.parametrize("calib_key", ["conf", "yaml"])
def test_sbs_video_reproduces_recording_geometry(
    video_and_calibs: dict[str, Path], synth_recording: Path, calib_key: str
) -> None:
    rec = RecordingSource(synth_recording)
    src = open_source(str(video_and_calibs["video"]), calib=str(video_and_calibs[calib_key]))
    assert isinstance(src, StereoVideoSource) and not src.is_live
    frames = list(src)
    src.close()
    assert len(frames) == N_FRAMES and src.stop_reason == "end of file"
    assert frames[0].camera.baseline_m == pytest.approx(rec.camera.baseline_m, rel=1e-6)
    assert [f.index for f in frames] == list(range(N_FRAMES))
    median, density = _table_error(frames, rec)
    print(f"{calib_key}: SGBM median |dz|/z on the table = {median:.4f}, density {density:.2f}")
    assert median < 0.02
    assert density > 0.5


def test_raw_video_without_rectification_is_measurably_wrong(
    video_and_calibs: dict[str, Path], synth_recording: Path
) -> None:
    """Control: the same video read as if already rectified misses the 2% bound, so the test above can fail."""
    rec = RecordingSource(synth_recording)
    src = StereoVideoSource(
        video_and_calibs["video"], calib=rec.camera
    )  # a camera.yaml-like object: no remap
    frames = list(src)
    src.close()
    median, _ = _table_error(frames, rec)
    assert median > 0.02


def test_video_without_calibration_names_the_fix(video_and_calibs: dict[str, Path]) -> None:
    with pytest.raises(ValueError, match="--calib"):
        open_source(str(video_and_calibs["video"]))


def test_truncated_video_ends_cleanly(video_and_calibs: dict[str, Path], tmp_path: Path) -> None:
    data = video_and_calibs["video"].read_bytes()
    cut = tmp_path / ("cut" + CODEC[1])
    cut.write_bytes(data[: len(data) * 3 // 5])
    src = StereoVideoSource(cut, calib=video_and_calibs["yaml"])
    frames = list(src)
    src.close()
    assert 0 < len(frames) < N_FRAMES
    assert all(f.left.shape == (360, 640, 3) for f in frames)
    assert src.stop_reason is not None and "truncated" in src.stop_reason
    # recording the cut file keeps every frame the source delivered
    src = StereoVideoSource(cut, calib=video_and_calibs["yaml"])
    assert record(src, tmp_path / "rec", progress=False) == len(frames)
    src.close()
    rec = RecordingSource(tmp_path / "rec")
    assert len(rec) == len(frames) and rec.camera == frames[0].camera
    np.testing.assert_array_equal(rec[len(frames) - 1].left, frames[-1].left)
    assert (
        "truncated" in json.loads((tmp_path / "rec/meta.json").read_text())["scene"]["record"]["stop_reason"]
    )


def test_spec_dispatch_and_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    with pytest.raises(FileNotFoundError, match=r"nothing\.mkv"):
        open_source(str(tmp_path / "nothing.mkv"), calib="x.yaml")
    monkeypatch.setitem(sys.modules, "pyzed", None)
    monkeypatch.setitem(sys.modules, "pyzed.sl", None)
    with pytest.raises(ImportError, match="ZED SDK"):
        open_source(str(tmp_path / "take.svo2"))
    with pytest.raises(ValueError, match="no calibration"):
        open_source("uvc:0")


def _split_video(sbs: Path, out: Path) -> tuple[Path, Path]:
    cap = cv2.VideoCapture(str(sbs))
    paths = (out / ("left" + CODEC[1]), out / ("right" + CODEC[1]))
    writers = None
    while True:
        ok, img = cap.read()
        if not ok:
            break
        half = img.shape[1] // 2
        if writers is None:
            fourcc = cv2.VideoWriter_fourcc(*CODEC[0])
            writers = [cv2.VideoWriter(str(p), fourcc, 30.0, (half, img.shape[0])) for p in paths]
        writers[0].write(np.ascontiguousarray(img[:, :half]))
        writers[1].write(np.ascontiguousarray(img[:, half:]))
    for w in writers or []:
        w.release()
    return paths


def test_two_files_give_the_same_frames_as_side_by_side(
    video_and_calibs: dict[str, Path], tmp_path: Path
) -> None:
    left, right = _split_video(video_and_calibs["video"], tmp_path)
    pair = open_source(f"{left},{right}", calib=str(video_and_calibs["yaml"]))
    sbs = open_source(str(video_and_calibs["video"]), calib=str(video_and_calibs["yaml"]))
    for a, b in zip(pair, sbs, strict=True):
        np.testing.assert_array_equal(a.left, b.left)
        np.testing.assert_array_equal(a.right, b.right)
    assert pair.config.layout == "pair"
    pair.close()
    sbs.close()


def test_device_path_runs_live_and_stops_cleanly_when_the_stream_dies(
    video_and_calibs: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The UVC code path, fed by a file posing as a device: at its end the 'device' is gone for good."""
    import stereotrack.sources.stereo_video as sv
    from stereotrack.sources.live import LiveConfig

    video = str(video_and_calibs["video"])
    monkeypatch.setattr(sv, "is_device", lambda spec: str(spec) == video)
    opens = []
    real_open = sv._open_capture

    def open_once(spec: object, cfg: object, pair: bool) -> cv2.VideoCapture:
        opens.append(spec)
        if len(opens) > 1:
            raise OSError(f"cannot open video device {spec!r}")  # unplugged: it does not come back
        return real_open(spec, cfg, pair)

    monkeypatch.setattr(sv, "_open_capture", open_once)
    cfg = sv.StereoVideoConfig(live=LiveConfig(reconnect_attempts=1, backoff_s=0.01))
    src = StereoVideoSource(video, calib=video_and_calibs["yaml"], config=cfg)
    assert src.is_live
    frames = list(src)  # newest-frame semantics: some frames may be dropped, never an exception
    src.close()
    stats = src.stats
    assert len(frames) >= 1 and stats.delivered == len(frames)
    assert (
        stats.disconnects >= 1 and stats.stop_reason and "reconnection attempts failed" in stats.stop_reason
    )
    assert frames[0].camera.size == (640, 360) and len(opens) == 2
