"""Live Foxglove view: the MCAP sink's ROS 2 channels served over the foxglove-sdk WebSocket server.

Open Foxglove, connect to ``ws://127.0.0.1:8765`` and import ``foxglove_layout.json`` (shipped beside
this module; :func:`layout` builds it): left image with the instance mask over it, a 3-D view with the
object clouds and boxes, and the 3-D detections. The server binds 127.0.0.1 unless ``host`` says
otherwise. Clients may publish ``/clicked_point`` (geometry_msgs/PointStamped, what the 3-D panel's
"publish point" tool sends, CDR or JSON): the point is projected into the left image and added to the
pipeline as a one-point prompt for a new object, so a user adds an object by clicking.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from stereotrack import ros_codec
from stereotrack.camera import StereoCamera
from stereotrack.config import Range
from stereotrack.frame import FrameResult
from stereotrack.registry import register, require_extra
from stereotrack.sinks import ros_msgs

log = logging.getLogger(__name__)

CLICKED_POINT = "/clicked_point"
LAYOUT_PATH = Path(__file__).with_name("foxglove_layout.json")


@dataclass(frozen=True)
class FoxgloveConfig:
    """The live Foxglove view (``--viewer foxglove``)."""

    host: str = "127.0.0.1"
    """Interface the WebSocket server binds (``--viewer-host``); 0.0.0.0 exposes it to the network."""
    port: Annotated[int, Range(ge=0, le=65535)] = 8765
    """WebSocket port (``--viewer-port``); 0 picks a free one."""
    prefix: str = "/stereotrack"
    """Namespace of the topics (``/tf`` stays global)."""
    max_points: Annotated[int, Range(ge=1, le=10_000_000)] = 20000
    """Most points in the per-frame object cloud."""


class FoxgloveSink:
    """Serves every FrameResult live; ``on_click(x, y)`` (or an attached pipeline) gets clicked points."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8765,
        prefix: str = "/stereotrack",
        max_points: int = 20000,
        on_click: Callable[[float, float], Any] | None = None,
    ) -> None:
        fg = require_extra("foxglove", "foxglove", "the Foxglove view")
        self.topics = ros_msgs.Topics(prefix=prefix)
        self.max_points = max_points
        self.on_click = on_click
        self.camera: StereoCamera | None = None
        self._pose: np.ndarray | None = None
        self._lock = threading.Lock()
        self._client_channels: dict[tuple[int, int], tuple[str, str]] = {}
        self.clicks: list[tuple[float, float]] = []
        """Pixels of the clicked points that were turned into prompts, in order."""
        self._ctx = fg.Context()
        self._channels = {
            topic: fg.Channel(
                topic,
                schema=fg.Schema(name=msgtype, encoding="ros2msg", data=ros_codec.msgdef(msgtype).encode()),
                message_encoding="cdr",
                context=self._ctx,
            )
            for topic, msgtype in self.topics.channels().items()
        }
        try:
            self.server = fg.start_server(
                name="stereotrack",
                host=host,
                port=port,
                context=self._ctx,
                capabilities=[fg.Capability.ClientPublish],
                supported_encodings=["cdr", "json"],
                server_listener=_Listener(self, fg.ServerListener),
            )
        except RuntimeError as err:  # FoxgloveError: the port is taken or the host does not resolve
            raise OSError(
                f"Foxglove view: cannot serve on {host}:{port} ({err}); pick another --viewer-port or --viewer-host"
            ) from err
        self.port = int(self.server.port)
        self.layout_path = LAYOUT_PATH
        self.host = host
        self._closed = False

    def attach(self, pipeline: Any) -> None:
        """Clicked points become ``pipeline.add_prompt(points=[(x, y)])`` (a new object each)."""
        self.on_click = lambda x, y: pipeline.add_prompt(points=[(x, y)], label="clicked")

    def write(self, result: FrameResult) -> None:
        if result.frame is not None:
            with self._lock:
                self.camera, self._pose = result.frame.camera, result.frame.pose
        wanted = {topic for topic, ch in self._channels.items() if ch.has_sinks()}
        if not wanted:  # nobody is watching: build nothing
            return
        ns = max(0, round(float(result.timestamp) * 1e9))
        for topic, msg in ros_msgs.result_messages(result, self.topics, self.max_points, only=wanted):
            self._channels[topic].log(ros_codec.serialize(msg), log_time=ns)

    # ---- client publishing --------------------------------------------------------------------------
    def _advertised(self, client_id: int, channel: Any) -> None:
        self._client_channels[(client_id, int(channel.id))] = (str(channel.topic), str(channel.encoding))

    def _message(self, client_id: int, channel_id: int, data: bytes) -> None:
        topic, encoding = self._client_channels.get((client_id, channel_id), ("", ""))
        if topic != CLICKED_POINT:
            return
        try:
            point, frame_id = _parse_point(data, encoding)
        except Exception as err:  # a malformed client message must never take the server down
            log.warning("ignored %s message (%s): %s", CLICKED_POINT, encoding, err)
            return
        self.handle_point(point, frame_id)

    def handle_point(self, point: np.ndarray, frame_id: str) -> tuple[float, float] | None:
        """Project a clicked 3-D point (camera or world frame) into the left image and prompt with it."""
        with self._lock:
            camera, pose = self.camera, self._pose
        if camera is None:
            log.warning("clicked point before the first frame: ignored")
            return None
        p = np.asarray(point, dtype=np.float64)
        if frame_id == self.topics.world_frame and pose is not None:
            p = (np.linalg.inv(pose) @ np.append(p, 1.0))[:3]
        elif frame_id not in ("", self.topics.frame_id, self.topics.world_frame):
            log.warning("clicked point in frame %r: expected %r; ignored", frame_id, self.topics.frame_id)
            return None
        if p[2] <= 0:
            log.warning("clicked point %s is behind the camera: ignored", p.round(3).tolist())
            return None
        x, y = (float(v) for v in camera.project(p)[0])
        if not (0 <= x < camera.width and 0 <= y < camera.height):
            log.warning(
                "clicked point projects to (%.1f, %.1f), outside the %dx%d image: ignored",
                x,
                y,
                camera.width,
                camera.height,
            )
            return None
        self.clicks.append((x, y))
        if self.on_click is not None:
            self.on_click(x, y)
        return x, y

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.server.stop()


def _parse_point(data: bytes, encoding: str) -> tuple[np.ndarray, str]:
    if encoding == "json":
        msg = json.loads(bytes(data))
        pt = msg.get("point", msg)
        return np.array([pt["x"], pt["y"], pt["z"]], dtype=np.float64), str(
            msg.get("header", {}).get("frame_id", "")
        )
    if encoding == "cdr":
        msg = ros_codec.deserialize(bytes(data), ros_codec.POINT_STAMPED)
        return np.array([msg.point.x, msg.point.y, msg.point.z]), str(msg.header.frame_id)
    raise ValueError(f"encoding {encoding!r} not supported (cdr or json)")


def _Listener(sink: FoxgloveSink, base: type) -> Any:
    class Listener(base):
        def on_client_advertise(self, client: Any, channel: Any) -> None:
            sink._advertised(int(client.id), channel)

        def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:
            sink._client_channels.pop((int(client.id), int(client_channel_id)), None)

        def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:
            sink._message(int(client.id), int(client_channel_id), data)

    return Listener()


def layout(topics: ros_msgs.Topics | None = None) -> str:
    """The Foxglove layout JSON: image + mask overlay, 3-D view (clouds, boxes, click to add), detections."""
    fl = require_extra("foxglove.layouts", "foxglove", "the Foxglove layout")
    topics = topics or ros_msgs.Topics()
    ch = list(topics.channels())
    image = fl.ImagePanel(
        title="left + masks",
        config=fl.ImageConfig(
            image_mode=fl.ImageModeConfig(
                image_topic=ch[0],
                calibration_topic=ch[1],
                overlay_topics=[fl.ImageOverlayTopicConfig(id="masks", topic=ch[2], opacity=0.5)],
            ),
        ),
    )
    three_d = fl.ThreeDeePanel(
        title="objects (click: publish point to add one)",
        config=fl.ThreeDeeConfig(
            follow_tf=topics.frame_id,
            topics={
                ch[5]: fl.BaseRendererPointCloudTopicSettings(
                    visible=True, color_mode="rgb", color_field="rgb", point_size=3
                ),
                ch[6]: fl.BaseRendererRosMarkerTopicSettings(visible=True),
            },
            publish=fl.ThreeDeePublishSettings(type="point", point_topic=CLICKED_POINT),
        ),
    )
    raw = fl.RawMessagesPanel(title="3-D detections", config=fl.RawMessagesConfig(topic_path=ch[4]))
    content = fl.SplitContainer(
        direction="row",
        items=[
            fl.SplitItem(proportion=1.0, content=image),
            fl.SplitItem(
                proportion=1.0,
                content=fl.SplitContainer(
                    direction="column",
                    items=[
                        fl.SplitItem(proportion=2.0, content=three_d),
                        fl.SplitItem(proportion=1.0, content=raw),
                    ],
                ),
            ),
        ],
    )
    return str(fl.Layout(content=content).to_json())


register(
    "sink",
    "foxglove",
    FoxgloveSink,
    help="live Foxglove view (WebSocket, 127.0.0.1:8765)",
    extra="foxglove",
    config=FoxgloveConfig,
)
