"""The MCAP sink, read back with the independent ``mcap`` + ``mcap_ros2`` decoder."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline_helpers import ReplayTracker, textured_frame, write_recording
from stereotrack.depth import GroundTruthDepth
from stereotrack.pipeline import Pipeline, PipelineConfig, PromptSpec
from stereotrack.sinks.recorder import RunRecorder, read_results
from stereotrack.sources import RecordingSource

mcap_ros2_reader = pytest.importorskip("mcap_ros2.reader")

N = 5
EXPECTED = {
    "/stereotrack/left/image_rect_color": "sensor_msgs/msg/Image",
    "/stereotrack/left/camera_info": "sensor_msgs/msg/CameraInfo",
    "/stereotrack/instance_mask": "sensor_msgs/msg/Image",
    "/stereotrack/detections_2d": "vision_msgs/msg/Detection2DArray",
    "/stereotrack/detections_3d": "vision_msgs/msg/Detection3DArray",
    "/stereotrack/objects/points": "sensor_msgs/msg/PointCloud2",
    "/stereotrack/objects/markers": "visualization_msgs/msg/MarkerArray",
    "/tf": "tf2_msgs/msg/TFMessage",
}


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    from stereotrack.sinks.mcap_sink import McapSink

    root = tmp_path_factory.mktemp("mcap")
    rec = write_recording(root / "rec", N)
    source = RecordingSource(rec)
    cfg = PipelineConfig(
        prompts=(
            PromptSpec(1, box=(50, 40, 80, 70), label="box"),
            PromptSpec(2, box=(0, 0, 20, 20), label="bg"),
        )
    )
    sinks = [RunRecorder(root / "run"), McapSink(root / "out.mcap")]
    with Pipeline(
        cfg, source=source, tracker=ReplayTracker(list(source)), depth=GroundTruthDepth(), sinks=sinks
    ) as p:
        p.run()
    return rec, root / "run", root / "out.mcap"


def test_every_channel_once_per_frame_with_ros2_schemas(run: tuple[Path, Path, Path]) -> None:
    from mcap.reader import make_reader

    _, _, path = run
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    channels = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    assert {t: s.name for t, s in channels.items()} == EXPECTED
    assert all(s.encoding == "ros2msg" for s in channels.values())
    assert all(c.message_encoding == "cdr" for c in summary.channels.values())
    counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    assert counts == {t: N for t in EXPECTED}


def test_messages_decode_and_match_the_run_folder(run: tuple[Path, Path, Path]) -> None:
    rec, run_dir, path = run
    lines = {line["index"]: line for line in read_results(run_dir)}
    frames = list(RecordingSource(rec))
    by_topic: dict[str, list] = {}
    for m in mcap_ros2_reader.read_ros2_messages(str(path)):
        by_topic.setdefault(m.channel.topic, []).append(m.ros_msg)
    for i in range(N):
        objs = {o["id"]: o for o in lines[i]["objects"]}
        det3d = by_topic["/stereotrack/detections_3d"][i]
        assert det3d.header.frame_id == "stereotrack_left_optical_frame"
        got = {int(d.id): d for d in det3d.detections}
        assert set(got) == {k for k, o in objs.items() if o["centroid_m"][0] is not None}
        for k, d in got.items():
            c = d.bbox.center.position
            assert [c.x, c.y, c.z] == pytest.approx(objs[k]["centroid_m"], abs=1e-6)
            assert [d.bbox.size.x, d.bbox.size.y, d.bbox.size.z] == pytest.approx(
                objs[k]["extent_m"], abs=1e-6
            )
            assert d.results[0].hypothesis.class_id == objs[k]["label"]
        det2d = {int(d.id): d for d in by_topic["/stereotrack/detections_2d"][i].detections}
        for k, d in det2d.items():
            x0, y0, x1, y1 = objs[k]["bbox_xyxy"]
            b = d.bbox
            assert (b.center.position.x, b.center.position.y, b.size_x, b.size_y) == pytest.approx(
                ((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0)
            )
        mask = by_topic["/stereotrack/instance_mask"][i]
        assert mask.encoding == "mono16"
        ids = np.frombuffer(bytes(mask.data), "<u2").reshape(mask.height, mask.width)
        png = cv2.imread(str(run_dir / "masks" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(ids, png)
        img = by_topic["/stereotrack/left/image_rect_color"][i]
        rgb = np.frombuffer(bytes(img.data), np.uint8).reshape(img.height, img.width, 3)
        assert img.encoding == "rgb8" and np.array_equal(rgb, frames[i].left)
        info = by_topic["/stereotrack/left/camera_info"][i]
        assert list(info.k) == pytest.approx(frames[i].camera.K.ravel().tolist())
        cloud = by_topic["/stereotrack/objects/points"][i]
        names = [f.name for f in cloud.fields]
        assert names == ["x", "y", "z", "rgb", "id"]
        dtype = np.dtype(
            {
                "names": names,
                "formats": ["<f4", "<f4", "<f4", "<u4", "<u4"],
                "offsets": [f.offset for f in cloud.fields],
                "itemsize": cloud.point_step,
            }
        )
        pts = np.frombuffer(bytes(cloud.data), dtype)
        for k in objs:
            n_valid = objs[k]["n_points"]
            assert int((pts["id"] == k).sum()) == n_valid  # all points kept below max_points
        markers = by_topic["/stereotrack/objects/markers"][i].markers
        assert markers[0].action == 3 and {m.id for m in markers[1:] if m.type == 1} == {2 * k for k in got}
        tf = by_topic["/tf"][i].transforms[0]
        assert (tf.header.frame_id, tf.child_frame_id) == ("world", "stereotrack_left_optical_frame")


def test_refuses_to_overwrite_and_symlinks(tmp_path: Path) -> None:
    from stereotrack.sinks.mcap_sink import McapSink

    (tmp_path / "a.mcap").write_bytes(b"x")
    with pytest.raises(FileExistsError, match="already exists"):
        McapSink(tmp_path / "a.mcap")
    (tmp_path / "b.mcap").symlink_to(tmp_path / "elsewhere.mcap")
    with pytest.raises(FileExistsError, match="symlink"):
        McapSink(tmp_path / "b.mcap", overwrite=True)
    assert not (tmp_path / "elsewhere.mcap").exists()
    with pytest.raises(FileNotFoundError, match="does not exist"):  # #13: no folders built for a typo
        McapSink(tmp_path / "no" / "such" / "c.mcap")
    assert not (tmp_path / "no").exists()


def test_rosbags_reads_it_as_a_rosbag2_mcap(run: tuple[Path, Path, Path]) -> None:
    """rosbags (rosbag2's file formats in pure Python) opens the bare file and decodes every message."""
    from rosbags.highlevel import AnyReader

    _, _, path = run
    with AnyReader([path]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == EXPECTED
        n = sum(1 for c, _t, raw in reader.messages() if reader.deserialize(raw, c.msgtype) is not None)
    assert n == N * len(EXPECTED)


def test_cloud_points_are_the_cameras_backprojection() -> None:
    """The cloud's per-object points equal StereoCamera.backproject of the mask (the cropped fast path)."""
    from stereotrack.frame import FrameResult
    from stereotrack.sinks import ros_msgs

    f = textured_frame(3)
    depth = f.gt.depth.copy()
    depth[45:50, 60:70] = np.nan  # holes inside the mask are skipped
    masks = np.stack([f.gt.masks == 1, np.zeros_like(f.gt.masks, bool)])
    masks[1, 100:110, 5:9] = True
    r = FrameResult(3, 0.1, ids=np.array([4, 9]), labels=["a", "b"], masks=masks, depth=depth, frame=f)
    cloud = ros_msgs.point_cloud(r, "cam")
    rec = np.frombuffer(bytes(cloud.data), ros_msgs._CLOUD_DTYPE)
    for k, m in zip((4, 9), masks, strict=True):
        want = f.camera.backproject(depth, m).astype(np.float32)
        got = rec[rec["id"] == k]
        assert np.array_equal(np.stack([got["x"], got["y"], got["z"]], 1), want)


def test_background_writer_keeps_order_and_reports_failures(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mcap.reader import make_reader

    from stereotrack.frame import FrameResult
    from stereotrack.sinks import mcap_sink, ros_msgs

    sink = mcap_sink.McapSink(tmp_path / "bg.mcap", queue_size=1)
    for i in range(6):
        sink.write(FrameResult(i, i / 30, frame=textured_frame(i)))
    sink.close()
    with (tmp_path / "bg.mcap").open("rb") as f:
        stamps = [m.log_time for _s, c, m in make_reader(f).iter_messages(topics=["/tf"])]
    assert stamps == [round(i / 30 * 1e9) for i in range(6)]

    def broken(*args: object, **kwargs: object) -> list:
        raise RuntimeError("disk full")

    sink = mcap_sink.McapSink(tmp_path / "fail.mcap")
    monkeypatch.setattr(ros_msgs, "result_messages", broken)
    sink.write(FrameResult(0, 0.0, frame=textured_frame(0)))
    with pytest.raises(OSError, match="writing failed: RuntimeError: disk full"):
        sink.close()
