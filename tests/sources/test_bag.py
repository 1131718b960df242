"""The ROS bag source: a synthetic recording written as camera-wrapper bags replays like the folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline_helpers import CAM, textured_frame
from ros_helpers import REALSENSE, ZED, _store, frame_messages, write_bag
from stereotrack import StereoFrame
from stereotrack.depth import CameraDepth, SGBMDepth
from stereotrack.eval.depth import evaluate_depth
from stereotrack.eval.seg import evaluate_segmentation
from stereotrack.pipeline import Pipeline, PipelineConfig, PromptSpec
from stereotrack.sinks.recorder import RunRecorder
from stereotrack.sources import RecordingSource, RecordingWriter
from stereotrack.sources.bag import BagConfig, BagSource, BagTopicError, open_bag
from stereotrack.track.base import TrackOutput

pytest.importorskip("rosbags")

N = 6


def _recording(root: Path) -> Path:
    """textured_frame stream with a measured depth (GT + 3 mm ripple, stored in mm like a camera's)."""
    with RecordingWriter(root, CAM) as w:
        for i in range(N):
            f = textured_frame(i)
            ripple = 0.003 * np.sin(np.arange(CAM.width) / 7.0)[None, :].astype(np.float32)
            w.write(
                StereoFrame(f.left, f.right, CAM, f.index, f.timestamp, depth=f.gt.depth + ripple, gt=f.gt)
            )
    return root


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _recording(tmp_path_factory.mktemp("bag") / "rec")


class DepthBandTracker:
    """A deterministic tracker that depends on the input: pixels within 3 cm of the prompt box's median depth.

    (The classical tracker is not bit-reproducible run to run, so it cannot show "identical" results.)
    """

    uses_depth = True

    def __init__(self) -> None:
        self.boxes: dict[int, np.ndarray] = {}
        self.z: dict[int, float] = {}

    @property
    def object_ids(self) -> list[int]:
        return sorted(self.boxes)

    def add_object(self, obj_id: int, box: np.ndarray | None = None, **_: object) -> None:
        assert box is not None
        self.boxes[obj_id] = box

    def remove_object(self, obj_id: int) -> None:
        self.boxes.pop(obj_id, None)

    def reset(self) -> None:
        self.boxes.clear()

    def step(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> TrackOutput:
        assert depth is not None
        masks = []
        for i in self.object_ids:
            x0, y0, x1, y1 = self.boxes[i].astype(int)
            self.z.setdefault(i, float(np.nanmedian(depth[y0:y1, x0:x1])))
            with np.errstate(invalid="ignore"):
                masks.append(np.abs(depth - self.z[i]) < 0.03)
        ids = np.array(self.object_ids, dtype=np.int64)
        m = np.stack(masks) if masks else np.zeros((0, *rgb.shape[:2]), bool)
        n = len(ids)
        return TrackOutput(ids, m, np.ones(n), np.full(n, np.nan), m.any(axis=(1, 2)))


def _run(source: object, out: Path, depth: str) -> None:
    cfg = PipelineConfig(prompts=(PromptSpec(1, box=(50, 40, 80, 70), label="box"),))
    estimator = SGBMDepth(CAM, 0.2, 2.0) if depth == "sgbm" else CameraDepth(CAM)
    sinks = [RunRecorder(out, save_depth=True)]
    with Pipeline(cfg, source=source, tracker=DepthBandTracker(), depth=estimator, sinks=sinks) as pipe:  # type: ignore[arg-type]
        pipe.run()


@pytest.mark.parametrize("storage", ["sqlite3", "mcap", "ros1"])
def test_zed_bag_replays_like_the_recording_folder(recording: Path, tmp_path: Path, storage: str) -> None:
    frames = list(RecordingSource(recording))
    bag = write_bag(tmp_path / ("take.bag" if storage == "ros1" else "take"), frames, ZED, storage)
    src = open_bag(str(bag))
    assert isinstance(src, BagSource) and src.roles["depth"] == ZED["depth"] and src.rectified_input
    assert src.camera == CAM  # fx, cx, cy from P; baseline from the right P[0,3]
    replayed = list(src)
    assert [f.index for f in replayed] == list(range(N)) and src.dropped == 0
    for a, b in zip(frames, replayed, strict=True):
        assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
        assert np.allclose(a.depth, b.depth, equal_nan=True, atol=0, rtol=0)
        assert b.timestamp == pytest.approx(a.timestamp, abs=1e-9)
    for depth in ("sgbm", "camera"):
        _run(RecordingSource(recording), tmp_path / f"folder-{depth}", depth)
        _run(open_bag(str(bag)), tmp_path / f"bag-{depth}", depth)
        seg_f = evaluate_segmentation(tmp_path / f"folder-{depth}", recording)
        seg_b = evaluate_segmentation(tmp_path / f"bag-{depth}", recording)
        assert seg_f["frames"] == seg_b["frames"] == list(range(N))
        assert seg_b["per_object"] == seg_f["per_object"] and seg_b["per_object"][0]["iou"] > 0.5
        dep_f = evaluate_depth(tmp_path / f"folder-{depth}", recording)
        dep_b = evaluate_depth(tmp_path / f"bag-{depth}", recording)
        assert dep_b["overall"] == dep_f["overall"] and dep_b["overall"]["n"] > 0


def test_realsense_compressed_bag_with_mm_depth_and_a_dropped_left(recording: Path, tmp_path: Path) -> None:
    frames = list(RecordingSource(recording))
    lost = frames[2].timestamp + 0.5 / 30  # a left image between frames 2 and 3 whose right twin never came
    bag = write_bag(tmp_path / "rs.mcap.d", frames, REALSENSE, "mcap", extra=[(lost, "left")])
    mcap_file = next(bag.glob("*.mcap"))
    src = open_bag(str(mcap_file))  # a bare .mcap file, no metadata.yaml needed
    assert src.roles == REALSENSE
    replayed = list(src)
    assert len(replayed) == N and src.dropped == 1 and src.dropped_by_role["left"] == 1
    for a, b in zip(frames, replayed, strict=True):
        assert np.array_equal(a.left, b.left)  # PNG is lossless
        assert np.array_equal(np.isnan(a.depth), np.isnan(b.depth))
        assert np.nanmax(np.abs(a.depth - b.depth)) < 1e-6  # 16UC1 mm back to metres


def test_stamp_tolerance_pairs_and_drops(recording: Path, tmp_path: Path) -> None:
    frames = list(RecordingSource(recording))
    late = [StereoFrame(f.left, f.right, CAM, f.index, f.timestamp + 0.003) for f in frames]
    # right images 3 ms after their left: paired at 5 ms tolerance, all dropped at 1 ms.
    topics = {k: v for k, v in ZED.items() if k != "depth"}
    from rosbags.rosbag2 import StoragePlugin, Writer

    bag = tmp_path / "lr"
    ts = _store(False)
    rows = []
    for f, g in zip(frames, late, strict=True):
        rows += [
            (round(f.timestamp * 1e9), m) for m in frame_messages(ts, f, topics, False) if "left" in m[0]
        ]
        rows += [
            (round(g.timestamp * 1e9), m) for m in frame_messages(ts, g, topics, False) if "right" in m[0]
        ]
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns: dict[str, object] = {}
        for t, (topic, typ, msg) in sorted(rows, key=lambda r: r[0]):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            w.write(conns[topic], t, ts.serialize_cdr(msg, typ))
    assert len(list(BagSource(BagConfig(str(bag), tolerance_s=0.005)))) == N
    strict = BagSource(BagConfig(str(bag), tolerance_s=0.001))
    assert list(strict) == [] and strict.dropped == 2 * N


def test_missing_right_image_is_a_clear_error(recording: Path, tmp_path: Path) -> None:
    frames = list(RecordingSource(recording))[:2]
    no_right = {k: v for k, v in ZED.items() if not k.startswith("right")}
    bag = write_bag(tmp_path / "noright", frames, no_right, "sqlite3")
    with pytest.raises(BagTopicError) as err:
        open_bag(str(bag))
    msg = str(err.value)
    assert "right image is missing" in msg and ZED["right"] in msg  # what it looked for
    assert f"{ZED['left']} [sensor_msgs/msg/Image]" in msg  # what the bag has
    assert "--topics left=" in msg  # how to fix it


def test_bag_without_stereo_topics_lists_topics_and_expected_types(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(tmp_path / "odd", version=9) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        w.write(c, 1, ts.serialize_cdr(ts.types["std_msgs/msg/String"](data="x"), "std_msgs/msg/String"))
    with pytest.raises(BagTopicError, match=r"/chatter \[std_msgs/msg/String\].*sensor_msgs/msg/Image"):
        open_bag(str(tmp_path / "odd"))
    with pytest.raises(ValueError, match="unknown role"):
        open_bag(str(tmp_path / "odd"), topics="middle=/x")


def test_given_topics_override_detection(recording: Path, tmp_path: Path) -> None:
    frames = list(RecordingSource(recording))[:2]
    custom = {
        "left": "/a/img",
        "right": "/b/img",
        "left_info": "/a/info",
        "right_info": "/b/info",
        "depth": "/d",
    }
    bag = write_bag(tmp_path / "custom", frames, custom, "sqlite3")
    with pytest.raises(BagTopicError):
        open_bag(str(bag))
    src = open_bag(str(bag), topics="left=/a/img,right=/b/img,left_info=/a/info,right_info=/b/info,depth=")
    got = list(src)
    assert len(got) == 2 and got[0].depth is None and np.array_equal(got[1].right, frames[1].right)


def test_raw_pair_is_rectified_with_the_infos_k_d_r_p(recording: Path, tmp_path: Path) -> None:
    """Raw images made by distorting the rectified pair (D = k1 0.08, small R) come back rectified."""
    import cv2

    frames = list(RecordingSource(recording))[:2]
    K = CAM.K
    D = np.array([0.08, 0.0, 0.0, 0.0, 0.0])
    R = cv2.Rodrigues(np.array([0.0, 0.01, 0.0]))[0]  # rectified-from-raw rotation, as stereoRectify gives
    h, w = CAM.height, CAM.width
    uv = np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1).reshape(-1, 1, 2).astype(np.float64)
    # raw pixel -> where it lands in the rectified image (the inverse of the map image_proc builds)
    rect_uv = cv2.undistortPoints(uv, K, D, R=R, P=K).reshape(h, w, 2).astype(np.float32)

    def distort(img: np.ndarray) -> np.ndarray:
        return cv2.remap(img, rect_uv[..., 0], rect_uv[..., 1], cv2.INTER_LINEAR)

    raw = [StereoFrame(distort(f.left), distort(f.right), CAM, f.index, f.timestamp) for f in frames]
    topics = {k: v for k, v in ZED.items() if k != "depth"}
    bag = write_bag(tmp_path / "raw", raw, topics, "sqlite3", info_dr=(D, R))
    src = open_bag(str(bag))
    assert not src.rectified_input
    got = list(src)
    inner = (slice(15, h - 15), slice(15, w - 15))  # borders lose pixels to the two resamplings

    def smooth(img: np.ndarray) -> np.ndarray:  # the texture is per-pixel noise: compare its low frequencies
        return cv2.GaussianBlur(img.astype(np.float32), (0, 0), 2.0)[inner]

    for f, r, g in zip(frames, raw, got, strict=True):
        for side in ("left", "right"):
            truth = smooth(getattr(f, side))
            err_raw = np.abs(smooth(getattr(r, side)) - truth).mean()
            err = np.abs(smooth(getattr(g, side)) - truth).mean()
            assert err < 0.25 * err_raw, (side, err, err_raw)


def test_librealsense_recording_goes_to_the_realsense_backend(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A .bag written by librealsense (topics under /device_0/) is not a camera-wrapper bag."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.typesys import Stores, get_typestore

    import stereotrack.sources.realsense as rs

    ts = get_typestore(Stores.ROS1_NOETIC)
    with Writer1(tmp_path / "rs.bag") as w:
        c = w.add_connection("/device_0/sensor_0/Infrared_1/image/data", "std_msgs/msg/String", typestore=ts)
        w.write(c, 1, ts.serialize_ros1(ts.types["std_msgs/msg/String"](data="x"), "std_msgs/msg/String"))
    calls: list = []
    monkeypatch.setattr(rs, "open_realsense", lambda arg, **o: calls.append((arg, o)) or "realsense source")
    assert open_bag(str(tmp_path / "rs.bag"), stream="ir") == "realsense source"
    assert calls == [(str(tmp_path / "rs.bag"), {"stream": "ir"})]


def test_string_options_from_the_cli(recording: Path, tmp_path: Path) -> None:
    frames = list(RecordingSource(recording))[:2]
    bag = write_bag(tmp_path / "opts", frames, ZED, "sqlite3")
    src = open_bag(str(bag), tolerance_s="0.002", use_depth="false", rectify="auto")
    assert src.config.tolerance_s == 0.002 and "depth" not in src.roles and src.rectified_input
    with pytest.raises(ValueError, match="unknown option"):
        open_bag(str(bag), stream="ir")
    with pytest.raises(ValueError, match="use true, false"):
        open_bag(str(bag), rectify="maybe")


def test_open_source_dispatches_bags(recording: Path, tmp_path: Path) -> None:
    """--source take.mcap / bag_dir/ / take.bag open with the bag source; a recording folder stays one."""
    from stereotrack.sources import open_source

    frames = list(RecordingSource(recording))[:2]
    folder = write_bag(tmp_path / "take", frames, ZED, "mcap")
    ros1 = write_bag(tmp_path / "take.bag", frames, ZED, "ros1")
    for spec in (str(folder), str(next(folder.glob("*.mcap"))), str(ros1), f"bag:{ros1}"):
        src = open_source(spec)
        assert isinstance(src, BagSource), spec
        assert len(list(src)) == 2
    assert isinstance(open_source(str(recording)), RecordingSource)


def test_topic_detection_keeps_the_namespace() -> None:
    from stereotrack.sources.bag import detect_topics

    img, info = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"
    ns = "/left/zed/zed_node/"  # a namespace that itself says "left/"
    available = {
        ns + "left/image_rect_color": img,
        ns + "right/image_rect_color": img,
        ns + "left/camera_info": info,
        ns + "right/camera_info": info,
        ns + "depth/depth_registered": img,
        ns + "rgb/image_rect_color": img,
    }
    roles = detect_topics(available, {}, "bag")
    assert roles == {
        "left": ns + "left/image_rect_color",
        "right": ns + "right/image_rect_color",
        "left_info": ns + "left/camera_info",
        "right_info": ns + "right/camera_info",
        "depth": ns + "depth/depth_registered",
    }


def test_zed_wrapper_5_topic_names() -> None:
    """ZED wrapper 5.x (2025-10) renamed ~/left/image_rect_color to ~/left/color/rect/image."""
    from stereotrack.sources.bag import detect_topics

    img, info = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"
    ns = "/zed/zed_node/"
    available = {
        ns + t: img for t in ("left/color/rect/image", "right/color/rect/image", "depth/depth_registered")
    }
    available |= {ns + t: info for t in ("left/color/rect/camera_info", "right/color/rect/camera_info")}
    assert detect_topics(available, {}, "bag") == {
        "left": ns + "left/color/rect/image",
        "right": ns + "right/color/rect/image",
        "left_info": ns + "left/color/rect/camera_info",
        "right_info": ns + "right/color/rect/camera_info",
        "depth": ns + "depth/depth_registered",
    }


def test_truncated_image_buffer_is_an_error() -> None:
    from types import SimpleNamespace

    from stereotrack.ros_codec import image_to_rgb

    msg = SimpleNamespace(
        encoding="rgb8", height=4, width=4, step=12, is_bigendian=0, data=np.zeros(40, np.uint8)
    )
    with pytest.raises(ValueError, match="too short"):
        image_to_rgb(msg)
    msg.data = np.arange(48, dtype=np.uint8)
    assert image_to_rgb(msg).reshape(-1).tolist() == list(range(48))
