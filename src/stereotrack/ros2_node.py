"""The ROS 2 node (``stereotrack ros2 --ros-args ...``): stereo topics in, the MCAP sink's topics out.

Importable only where ``rclpy`` is (a sourced ROS 2 Humble / Jazzy environment). The node is thin:
images arrive serialized (``raw=True`` subscriptions) and are decoded, paired and rectified by the
same code as the bag source (:mod:`stereotrack.sources.stereo_sync`); results are published as the
CDR bytes :mod:`stereotrack.sinks.ros_msgs` builds for the MCAP sink and the Foxglove view.

Parameters: ``left_topic``, ``right_topic`` (ZED wrapper defaults), ``left_info_topic`` /
``right_info_topic`` (default: the image's sibling ``camera_info``), ``depth_topic`` ('' = none),
``compressed`` (CompressedImage inputs), ``tolerance_s``, ``prefix``, ``refinement`` (on/off, settable
at runtime) and ``refine_method``. Services: ``~/add_object`` and ``~/remove_object``
(stereotrack_interfaces, in ``ros2/`` of the repository), ``~/reset`` (std_srvs/Trigger).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

try:
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from rosidl_runtime_py.utilities import get_message, get_service
except ImportError as err:  # pragma: no cover - exercised only without ROS 2
    raise ImportError(
        f"`stereotrack ros2` needs ROS 2's rclpy ({err}): source /opt/ros/humble/setup.bash (or jazzy) and the "
        "workspace with stereotrack_interfaces built; see README 'ROS 2 node'"
    ) from err

from stereotrack import ros_codec
from stereotrack.frame import FrameResult, StereoFrame
from stereotrack.pipeline import Pipeline
from stereotrack.pipeline_config import PipelineConfig
from stereotrack.sinks import ros_msgs
from stereotrack.sources.bag import info_topic_of
from stereotrack.sources.stereo_sync import FrameBuilder, Pair, StereoSync

ADD_SRV = "stereotrack_interfaces/srv/AddObject"
REMOVE_SRV = "stereotrack_interfaces/srv/RemoveObject"
RESET_SRV = "std_srvs/srv/Trigger"

PARAMETERS: dict[str, Any] = {
    "left_topic": "/zed/zed_node/left/image_rect_color",
    "right_topic": "/zed/zed_node/right/image_rect_color",
    "left_info_topic": "",
    "right_info_topic": "",
    "depth_topic": "",
    "compressed": False,
    "tolerance_s": 0.005,
    "prefix": "/stereotrack",
    "refinement": False,
    "refine_method": "auto",
}
"""Node parameters and their defaults."""


class TopicSource:
    """A live Source fed by the subscriptions: keeps the newest pairs (drops counted), builds frames."""

    is_live = True

    def __init__(self, build: FrameBuilder, maxsize: int = 2) -> None:
        self.build = build
        self.camera = build.camera
        self.dropped = 0
        self._q: queue.Queue[Pair] = queue.Queue(maxsize=maxsize)
        self._closed = threading.Event()
        self._index = 0

    def put(self, pair: Pair) -> None:
        while True:
            try:
                self._q.put_nowait(pair)
                return
            except queue.Full:
                try:
                    self._q.get_nowait()
                    self.dropped += 1
                except queue.Empty:
                    pass

    def __iter__(self) -> Iterator[StereoFrame]:
        while not self._closed.is_set():
            try:
                pair = self._q.get(timeout=0.1)
            except queue.Empty:
                continue
            yield self.build(self._index, pair)
            self._index += 1

    def close(self) -> None:
        self._closed.set()


class PublisherSink:
    """Publishes every FrameResult on the MCAP sink's topics (serialized CDR)."""

    def __init__(self, publishers: dict[str, Any], topics: ros_msgs.Topics) -> None:
        self.publishers, self.topics = publishers, topics
        self.frames = 0

    def write(self, result: FrameResult) -> None:
        for topic, msg in ros_msgs.result_messages(result, self.topics):
            self.publishers[topic].publish(ros_codec.serialize(msg))
        self.frames += 1

    def close(self) -> None:
        """Publishers belong to the node."""


class StereotrackNode(Node):
    """Subscribes to a stereo pair (+ depth), runs a Pipeline on it, publishes results, serves prompts."""

    def __init__(
        self,
        config: PipelineConfig | None = None,
        *,
        node_name: str = "stereotrack",
        make_pipeline: Callable[..., Pipeline] | None = None,
        stage_objects: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(node_name)
        self.config = config or PipelineConfig()
        self._make_pipeline = make_pipeline or Pipeline
        self._stage_objects = dict(stage_objects or {})  # tracker= / depth= objects (tests, Python API)
        for name, default in PARAMETERS.items():
            self.declare_parameter(name, default)
        p = {name: self.get_parameter(name).value for name in PARAMETERS}
        self.params = p
        self.topics = ros_msgs.Topics(prefix=str(p["prefix"]))
        self.roles = {"left": str(p["left_topic"]), "right": str(p["right_topic"])}
        self.roles["left_info"] = str(p["left_info_topic"]) or info_topic_of(self.roles["left"])
        self.roles["right_info"] = str(p["right_info_topic"]) or info_topic_of(self.roles["right"])
        if p["depth_topic"]:
            self.roles["depth"] = str(p["depth_topic"])
        self.sync = StereoSync(float(p["tolerance_s"]), has_depth="depth" in self.roles)
        self.pipeline: Pipeline | None = None
        self.source: TopicSource | None = None
        self.waiting_dropped = 0
        """Images that arrived before both camera infos (nothing to rectify them with yet)."""
        self._infos: dict[str, dict[str, Any]] = {}
        self._lock = threading.Lock()
        self._worker: threading.Thread | None = None

        self.publishers_by_topic = {
            topic: self.create_publisher(get_message(msgtype), topic, 10)
            for topic, msgtype in self.topics.channels().items()
        }
        image_type = ros_codec.COMPRESSED if p["compressed"] else ros_codec.IMAGE
        self.subscriptions_by_role = {}
        for role, topic in self.roles.items():
            msgtype = (
                ros_codec.CAMERA_INFO
                if role.endswith("_info")
                else ros_codec.IMAGE
                if role == "depth"
                else image_type
            )
            self.subscriptions_by_role[role] = self.create_subscription(
                # best effort matches both reliable and best-effort camera drivers
                get_message(msgtype),
                topic,
                self._callback(role, msgtype),
                qos_profile_sensor_data,
                raw=True,
            )
        self.create_service(get_service(ADD_SRV), "~/add_object", self._add_object)
        self.create_service(get_service(REMOVE_SRV), "~/remove_object", self._remove_object)
        self.create_service(get_service(RESET_SRV), "~/reset", self._reset)
        self.add_on_set_parameters_callback(self._on_parameters)

    # ---- inputs ------------------------------------------------------------------------------------
    def _callback(self, role: str, msgtype: str) -> Callable[[bytes], None]:
        def on_message(data: bytes) -> None:
            msg = ros_codec.deserialize(bytes(data), msgtype)
            if role.endswith("_info"):
                self._on_info(role, msg)
            else:
                self._on_image(role, msg)

        return on_message

    def _on_info(self, role: str, msg: Any) -> None:
        with self._lock:
            if self.pipeline is not None or role in self._infos:
                return
            self._infos[role] = ros_codec.info_matrices(msg)
            if len(self._infos) < 2:
                return
            build = FrameBuilder.from_infos(
                self._infos["left_info"], self._infos["right_info"], None, self.roles, self.get_name()
            )
            self.source = TopicSource(build)
            self.pipeline = self._start_pipeline(self.source)
        self.get_logger().info(
            f"camera {build.camera.width}x{build.camera.height}, fx {build.camera.fx:.1f}, baseline "
            f"{build.camera.baseline_m:.4f} m ({'rectifying' if build.maps is not None else 'rectified input'})"
        )

    def _start_pipeline(self, source: TopicSource) -> Pipeline:
        cfg = self.config
        if self.params["refinement"]:
            cfg = replace(cfg, refine=str(self.params["refine_method"]))
        sink = PublisherSink(self.publishers_by_topic, self.topics)
        pipe = self._make_pipeline(cfg, source=source, sinks=[sink], **self._stage_objects)
        self._worker = threading.Thread(target=self._run, args=(pipe,), name="stereotrack-node", daemon=True)
        self._worker.start()
        return pipe

    def _run(self, pipe: Pipeline) -> None:
        try:
            pipe.run()
        except Exception as err:  # report, do not take the executor down
            self.get_logger().error(f"pipeline stopped: {type(err).__name__}: {err}")

    def _on_image(self, role: str, msg: Any) -> None:
        if self.source is None:
            self.waiting_dropped += 1
            return
        for pair in self.sync.push(role, ros_codec.stamp_of(msg.header), msg):
            self.source.put(pair)

    # ---- services and parameters -------------------------------------------------------------------
    def _add_object(self, request: Any, response: Any) -> Any:
        pipe = self.pipeline
        try:
            if pipe is None:
                raise RuntimeError("no camera yet (waiting for both camera_info topics)")
            text = str(getattr(request, "text", "") or "")
            box: Sequence[float] = list(request.box)
            pts = np.asarray(list(request.points), dtype=np.float64)
            if text and not len(box) and not len(pts):
                phrases = getattr(pipe.prompter, "phrases", None)
                if not isinstance(phrases, list):
                    raise ValueError(
                        "text prompts need a detector: start the node with a text prompt (--text)"
                    )
                from stereotrack.detect.base import parse_text_prompt

                phrases.extend(parse_text_prompt(text))  # the next detection round looks for them too
                response.id = 0
            else:
                if len(pts) % 2:
                    raise ValueError(f"points must be x, y pairs; got {len(pts)} numbers")
                labels = list(request.point_labels) or None
                response.id = pipe.add_prompt(
                    int(request.id) or None,
                    box=box or None,
                    points=pts.reshape(-1, 2) if len(pts) else None,
                    labels=labels,
                    label=str(request.label or text),
                )
            response.success, response.message = True, ""
        except Exception as err:
            response.success, response.message = False, str(err)
        return response

    def _remove_object(self, request: Any, response: Any) -> Any:
        if self.pipeline is None:
            response.success, response.message = False, "no camera yet (waiting for both camera_info topics)"
        else:
            self.pipeline.remove_object(int(request.id))
            response.success, response.message = True, ""
        return response

    def _reset(self, request: Any, response: Any) -> Any:
        if self.pipeline is not None:
            self.pipeline.reset()
        response.success, response.message = True, "" if self.pipeline is not None else "nothing to reset yet"
        return response

    def _on_parameters(self, parameters: list[Any]) -> Any:
        from rcl_interfaces.msg import SetParametersResult

        for param in parameters:
            if param.name in ("refinement", "refine_method"):
                self.params[param.name] = param.value
                if self.pipeline is not None:
                    on = bool(self.params["refinement"])
                    self.pipeline.set_refinement(str(self.params["refine_method"]) if on else "none")
            elif param.name in PARAMETERS:
                return SetParametersResult(successful=False, reason=f"{param.name} is fixed at start-up")
        return SetParametersResult(successful=True, reason="")

    def shutdown(self) -> None:
        """Stop the pipeline and wait for it (the source first: the capture thread waits on it)."""
        if self.source is not None:
            self.source.close()
        if self.pipeline is not None:
            self.pipeline.stop()
        if self._worker is not None:
            self._worker.join(timeout=5)


def main(args: list[str] | None = None, config: PipelineConfig | None = None) -> int:
    """``stereotrack ros2 [--ros-args ...]``: spin the node until Ctrl-C."""
    rclpy.init(args=args)
    node = StereotrackNode(config)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
