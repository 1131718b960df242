"""The live Foxglove view: a WebSocket client on 127.0.0.1 joins a running pipeline and gets every channel."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
from typing import Any

import numpy as np
import pytest

from pipeline_helpers import CAM, LiveSource, ReplayTracker, textured_frame
from stereotrack.depth import GroundTruthDepth
from stereotrack.pipeline import Pipeline, PipelineConfig, PromptSpec

websockets = pytest.importorskip("websockets")
pytest.importorskip("foxglove")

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
CLICK_PX = (100.0, 30.0)


def _point_cdr(p: np.ndarray, frame_id: str) -> bytes:
    """PointStamped CDR built with mcap_ros2's own encoder (not stereotrack's)."""
    from mcap_ros2._dynamic import serialize_dynamic

    from stereotrack.ros_codec import msgdef

    enc = serialize_dynamic("geometry_msgs/msg/PointStamped", msgdef("geometry_msgs/msg/PointStamped"))
    msg = {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame_id},
        "point": dict(zip("xyz", p.tolist(), strict=True)),
    }
    return enc["geometry_msgs/msg/PointStamped"](msg)


async def _client(port: int, frames_seen: int, got: dict[str, list[Any]], click: np.ndarray) -> None:
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
        info = json.loads(await ws.recv())
        assert info["op"] == "serverInfo" and "clientPublish" in info["capabilities"]
        channels: dict[int, dict] = {}
        while len(channels) < len(EXPECTED):
            msg = json.loads(await ws.recv())
            if msg["op"] == "advertise":
                channels.update({c["id"]: c for c in msg["channels"]})
        subs = [{"id": i, "channelId": cid} for i, cid in enumerate(channels)]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        by_sub = {s["id"]: channels[s["channelId"]] for s in subs}
        decoders = {
            sid: factory.decoder_for(
                "cdr", Schema(sid, c["schema"].encode(), c["schemaEncoding"], c["schemaName"])
            )
            for sid, c in by_sub.items()
        }
        await ws.send(
            json.dumps(
                {
                    "op": "advertise",
                    "channels": [
                        {
                            "id": 1,
                            "topic": "/clicked_point",
                            "encoding": "cdr",
                            "schemaName": "geometry_msgs/msg/PointStamped",
                        }
                    ],
                }
            )
        )
        clicked = False
        while min((len(v) for v in got.values()), default=0) < frames_seen or len(got) < len(EXPECTED):
            data = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(data, str):
                continue
            sid, _log_time = struct.unpack("<IQ", data[1:13])
            ch = by_sub[sid]
            got.setdefault(ch["topic"], []).append((ch["schemaName"], decoders[sid](data[13:])))
            if not clicked:  # the first frame is on screen: click
                await ws.send(
                    b"\x01" + struct.pack("<I", 1) + _point_cdr(click, "stereotrack_left_optical_frame")
                )
                clicked = True


def test_client_joins_a_run_receives_every_channel_and_clicks_an_object() -> None:
    from stereotrack.sinks.foxglove_sink import FoxgloveSink

    frames = [textured_frame(i) for i in range(40)]
    tracker = ReplayTracker(frames)
    sink = FoxgloveSink(port=0)
    assert sink.host == "127.0.0.1" and sink.port > 0
    cfg = PipelineConfig(prompts=(PromptSpec(1, box=(50, 40, 80, 70), label="box"),))
    pipe = Pipeline(
        cfg, source=LiveSource(frames, 0.05), tracker=tracker, depth=GroundTruthDepth(), sinks=[sink]
    )
    sink.attach(pipe)
    results: list = []
    runner = threading.Thread(target=lambda: results.extend(pipe))
    runner.start()
    try:
        z = 0.45
        click = np.array([(CLICK_PX[0] - CAM.cx) * z / CAM.fx, (CLICK_PX[1] - CAM.cy) * z / CAM.fy, z])
        got: dict[str, list[Any]] = {}
        asyncio.run(asyncio.wait_for(_client(sink.port, 3, got, click), 20))
    finally:
        pipe.stop()
        runner.join(10)
    assert results, "the run produced no frames"
    assert {t: v[0][0] for t, v in got.items()} == EXPECTED
    for topic, msgs in got.items():
        assert len(msgs) >= 3, topic
    img = got["/stereotrack/left/image_rect_color"][0][1]
    assert (img.width, img.height, img.encoding) == (CAM.width, CAM.height, "rgb8")
    det = got["/stereotrack/detections_3d"][-1][1]
    assert [d.id for d in det.detections][:1] == ["1"]
    # the click became a one-point prompt for a new object, at the pixel the 3-D point projects to
    assert sink.clicks and sink.clicks[0] == pytest.approx(CLICK_PX, abs=1e-6)
    clicked = [(obj, p) for obj, p in tracker.prompts if "points" in p]
    assert clicked and clicked[0][0] == 2 and np.allclose(clicked[0][1]["points"], [CLICK_PX])


def test_clicks_outside_or_behind_are_ignored() -> None:
    from stereotrack.sinks.foxglove_sink import FoxgloveSink

    calls: list = []
    sink = FoxgloveSink(port=0, on_click=lambda x, y: calls.append((x, y)))
    try:
        assert (
            sink.handle_point(np.array([0, 0, 1.0]), "stereotrack_left_optical_frame") is None
        )  # no frame yet
        sink.camera = CAM
        assert sink.handle_point(np.array([0, 0, -1.0]), "") is None  # behind
        assert sink.handle_point(np.array([5.0, 0, 1.0]), "") is None  # far right of the image
        assert sink.handle_point(np.array([0, 0, 1.0]), "some_other_frame") is None
        assert sink.handle_point(np.array([0, 0, 1.0]), "") == pytest.approx((CAM.cx, CAM.cy))
        sink._pose = np.eye(4)
        sink._pose[:3, 3] = [1.0, 0.0, 0.0]  # camera 1 m along world x
        assert sink.handle_point(np.array([1.0, 0, 1.0]), "world") == pytest.approx((CAM.cx, CAM.cy))
        assert len(calls) == 2
    finally:
        sink.close()


def test_shipped_layout_is_the_generated_one() -> None:
    from stereotrack.sinks.foxglove_sink import LAYOUT_PATH, layout

    shipped = json.loads(LAYOUT_PATH.read_text())
    assert shipped == json.loads(layout())
    text = LAYOUT_PATH.read_text()
    for topic in (
        "/stereotrack/left/image_rect_color",
        "/stereotrack/instance_mask",
        "/stereotrack/objects/points",
        "/clicked_point",
    ):
        assert topic in text


def test_port_in_use_is_one_clear_error() -> None:
    from stereotrack.sinks.foxglove_sink import FoxgloveSink

    first = FoxgloveSink(port=0)
    try:
        with pytest.raises(OSError, match=rf"127.0.0.1:{first.port}.*--viewer-port"):
            FoxgloveSink(port=first.port)
    finally:
        first.close()


def test_clicked_point_in_json_or_cdr() -> None:
    """Foxglove publishes in the encoding the server lists: JSON or CDR; both give the same point."""
    from stereotrack.sinks.foxglove_sink import _parse_point

    p = np.array([0.1, -0.2, 0.7])
    msg = {
        "header": {"frame_id": "world", "stamp": {"sec": 1, "nanosec": 2}},
        "point": {"x": 0.1, "y": -0.2, "z": 0.7},
    }
    for data, enc in ((json.dumps(msg).encode(), "json"), (_point_cdr(p, "world"), "cdr")):
        point, frame_id = _parse_point(data, enc)
        assert np.allclose(point, p) and frame_id == "world"
    with pytest.raises(ValueError, match="cdr or json"):
        _parse_point(b"", "protobuf")


def test_nothing_is_built_without_a_client(monkeypatch: pytest.MonkeyPatch) -> None:
    from stereotrack.frame import FrameResult
    from stereotrack.sinks import foxglove_sink, ros_msgs

    calls: list = []
    monkeypatch.setattr(ros_msgs, "result_messages", lambda *a, **k: calls.append(a) or [])
    sink = foxglove_sink.FoxgloveSink(port=0)
    try:
        sink.write(FrameResult(0, 0.0, frame=textured_frame(0)))
        assert calls == [] and sink.camera == CAM  # the camera is kept for clicks all the same
    finally:
        sink.close()
