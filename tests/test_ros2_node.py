"""The ROS 2 node's wiring, against a minimal stand-in for rclpy (ROS 2 itself is not installed here).

The stand-in records what the node subscribes to, publishes and serves; the test feeds it CDR messages
built by rosbags (as a ZED wrapper would publish them), decodes what it publishes with mcap_ros2's
decoder, and calls its services and parameter callback the way rclpy would.
"""

from __future__ import annotations

import importlib
import sys
import time
import types
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import Any, ClassVar

import numpy as np
import pytest

from pipeline_helpers import ReplayTracker, textured_frame
from ros_helpers import ZED, _store, frame_messages
from stereotrack import StereoFrame
from stereotrack.depth import CameraDepth
from stereotrack.pipeline import PipelineConfig

pytest.importorskip("rosbags")
mcap_ros2_decoder = pytest.importorskip("mcap_ros2.decoder")

SENSOR_QOS = object()  # rclpy.qos.qos_profile_sensor_data stand-in
SRV_DIR = Path(__file__).parents[1] / "ros2" / "stereotrack_interfaces" / "srv"


class FakePublisher:
    def __init__(self, msg_type: type, topic: str) -> None:
        self.msg_type, self.topic, self.sent = msg_type, topic, []

    def publish(self, msg: Any) -> None:
        assert isinstance(msg, bytes), "the node publishes serialized CDR (rclpy: publish_raw)"
        self.sent.append(msg)


class FakeNode:
    overrides: ClassVar[dict[str, Any]] = {}

    def __init__(self, name: str) -> None:
        self.name = name
        self.params: dict[str, Any] = {}
        self.pubs: dict[str, FakePublisher] = {}
        self.subs: dict[str, tuple[type, Any, bool]] = {}
        self.services: dict[str, tuple[type, Any]] = {}
        self.param_callbacks: list[Any] = []
        self.logged: list[str] = []

    def declare_parameter(self, name: str, default: Any) -> None:
        self.params[name] = self.overrides.get(name, default)

    def get_parameter(self, name: str) -> SimpleNamespace:
        return SimpleNamespace(name=name, value=self.params[name])

    def create_publisher(self, msg_type: type, topic: str, qos: int) -> FakePublisher:
        self.pubs[topic] = FakePublisher(msg_type, topic)
        return self.pubs[topic]

    def create_subscription(
        self, msg_type: type, topic: str, cb: Any, qos: object, raw: bool = False
    ) -> object:
        assert qos is SENSOR_QOS, "camera topics are subscribed best effort (matches reliable publishers too)"
        self.subs[topic] = (msg_type, cb, raw)
        return object()

    def create_service(self, srv_type: type, name: str, cb: Any) -> object:
        self.services[name] = (srv_type, cb)
        return object()

    def add_on_set_parameters_callback(self, cb: Any) -> None:
        self.param_callbacks.append(cb)

    def get_logger(self) -> SimpleNamespace:
        return SimpleNamespace(info=self.logged.append, warning=self.logged.append, error=self.logged.append)

    def get_name(self) -> str:
        return self.name

    def destroy_node(self) -> None:
        pass


def _interface(name: str) -> type:
    return type(name.rsplit("/", 1)[-1], (), {"type_name": name})


def _service(name: str) -> type:
    """Request/Response classes with the fields of the shipped .srv file (or std_srvs/Trigger)."""
    if name == "std_srvs/srv/Trigger":
        req, resp = [], ["success", "message"]
    else:
        text = (SRV_DIR / (name.rsplit("/", 1)[-1] + ".srv")).read_text()
        halves = [
            [ln.split("#")[0].split()[1] for ln in part.splitlines() if ln.split("#")[0].strip()]
            for part in text.split("---")
        ]
        req, resp = halves
    return type(
        name,
        (),
        {
            "Request": lambda: SimpleNamespace(**dict.fromkeys(req)),
            "Response": lambda: SimpleNamespace(**dict.fromkeys(resp)),
            "fields": (req, resp),
        },
    )


@pytest.fixture
def node_module(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    rclpy = types.ModuleType("rclpy")
    rclpy.init = lambda args=None: None  # type: ignore[attr-defined]
    rclpy.shutdown = lambda: None  # type: ignore[attr-defined]
    rclpy_qos = types.ModuleType("rclpy.qos")
    rclpy_qos.qos_profile_sensor_data = SENSOR_QOS  # type: ignore[attr-defined]
    rclpy_node = types.ModuleType("rclpy.node")
    rclpy_node.Node = FakeNode  # type: ignore[attr-defined]
    rosidl = types.ModuleType("rosidl_runtime_py")
    utilities = types.ModuleType("rosidl_runtime_py.utilities")
    utilities.get_message = _interface  # type: ignore[attr-defined]
    utilities.get_service = _service  # type: ignore[attr-defined]
    rcl = types.ModuleType("rcl_interfaces")
    rcl_msg = types.ModuleType("rcl_interfaces.msg")
    rcl_msg.SetParametersResult = lambda successful, reason: SimpleNamespace(
        successful=successful, reason=reason
    )  # type: ignore[attr-defined]
    for name, mod in {
        "rclpy": rclpy,
        "rclpy.node": rclpy_node,
        "rclpy.qos": rclpy_qos,
        "rosidl_runtime_py": rosidl,
        "rosidl_runtime_py.utilities": utilities,
        "rcl_interfaces": rcl,
        "rcl_interfaces.msg": rcl_msg,
    }.items():
        monkeypatch.setitem(sys.modules, name, mod)
    monkeypatch.delitem(sys.modules, "stereotrack.ros2_node", raising=False)
    monkeypatch.setattr(FakeNode, "overrides", {"depth_topic": ZED["depth"]})
    return importlib.import_module("stereotrack.ros2_node")


def _decode(pub: FakePublisher, msgtype: str, i: int = -1) -> Any:
    from mcap.records import Schema

    from stereotrack.ros_codec import msgdef

    dec = mcap_ros2_decoder.DecoderFactory().decoder_for(
        "cdr", Schema(1, msgdef(msgtype).encode(), "ros2msg", msgtype)
    )
    return dec(pub.sent[i])


def _wait(cond: Any, timeout: float = 10.0) -> None:
    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < timeout, "timed out"
        time.sleep(0.005)


def test_node_subscribes_publishes_and_serves_the_pipeline(node_module: ModuleType) -> None:
    frames = []
    for i in range(8):
        f = textured_frame(i)
        frames.append(StereoFrame(f.left, f.right, f.camera, i, f.timestamp, depth=f.gt.depth, gt=f.gt))
    tracker = ReplayTracker(frames)
    node = node_module.StereotrackNode(
        PipelineConfig(), stage_objects={"tracker": tracker, "depth": CameraDepth()}
    )
    try:
        # what it subscribes to: the ZED wrapper's stereo pair, their infos, the depth; all serialized
        assert set(node.subs) == set(ZED.values())
        assert {t: (m.type_name, raw) for t, (m, _cb, raw) in node.subs.items()} == {
            ZED["left"]: ("sensor_msgs/msg/Image", True),
            ZED["right"]: ("sensor_msgs/msg/Image", True),
            ZED["left_info"]: ("sensor_msgs/msg/CameraInfo", True),
            ZED["right_info"]: ("sensor_msgs/msg/CameraInfo", True),
            ZED["depth"]: ("sensor_msgs/msg/Image", True),
        }
        from stereotrack.sinks.ros_msgs import Topics

        channels = Topics().channels()
        assert {t: p.msg_type.type_name for t, p in node.pubs.items()} == channels
        assert set(node.services) == {"~/add_object", "~/remove_object", "~/reset"}
        assert node.services["~/add_object"][0].__name__ == "stereotrack_interfaces/srv/AddObject"

        ts = _store(False)
        published = node.pubs["/stereotrack/detections_3d"].sent

        def after(n: int) -> Any:
            return lambda: len(published) > n

        def feed(i: int, skip_infos: bool = False) -> None:
            for topic, typ, msg in frame_messages(ts, frames[i], ZED, ros1=False):
                if skip_infos and typ.endswith("CameraInfo"):
                    continue
                node.subs[topic][1](bytes(ts.serialize_cdr(msg, typ)))

        feed(0, skip_infos=True)  # images before any camera_info: nothing to rectify with yet
        assert node.pipeline is None and node.waiting_dropped == 3
        add = node.services["~/add_object"][1]
        srv = node.services["~/add_object"][0]
        resp = add(
            SimpleNamespace(id=0, label="box", box=[50, 40, 80, 70], points=[], point_labels=[], text=""),
            srv.Response(),
        )
        assert not resp.success and "camera_info" in resp.message
        feed(1)  # its images came before its right camera_info: waiting too
        assert node.pipeline is not None and node.source.camera == frames[0].camera
        assert node.waiting_dropped == 5
        feed(2)
        _wait(lambda: len(published) >= 1)
        resp = add(
            SimpleNamespace(id=0, label="box", box=[50, 40, 80, 70], points=[], point_labels=[], text=""),
            srv.Response(),
        )
        assert resp.success and resp.id == 1
        text_only = add(
            SimpleNamespace(id=0, label="", box=[], points=[], point_labels=[], text="apple."), srv.Response()
        )
        assert not text_only.success and "text prompts need a detector" in text_only.message
        bad = add(
            SimpleNamespace(id=0, label="", box=[], points=[1.0, 2.0, 3.0], point_labels=[], text=""),
            srv.Response(),
        )
        assert not bad.success and "pairs" in bad.message
        for i in (3, 4):
            feed(i)
            _wait(after(len(published)))
        det = _decode(node.pubs["/stereotrack/detections_3d"], "vision_msgs/msg/Detection3DArray")
        (d,) = det.detections
        assert d.id == "1" and d.results[0].hypothesis.class_id == "box"
        gt = frames[4].gt
        pts = frames[4].camera.backproject(gt.depth, gt.masks == 1)
        assert d.bbox.center.position.z == pytest.approx(float(np.median(pts[:, 2])), abs=0.01)
        assert tracker.prompts[-1][0] == 1 and tracker.prompts[-1][1]["box"].tolist() == [50, 40, 80, 70]
        for topic in channels:
            assert node.pubs[topic].sent, topic

        remove = node.services["~/remove_object"]
        assert remove[1](SimpleNamespace(id=1), remove[0].Response()).success
        feed(5)
        _wait(after(len(published)))
        assert (
            _decode(node.pubs["/stereotrack/detections_3d"], "vision_msgs/msg/Detection3DArray").detections
            == []
        )
        assert tracker.object_ids == []

        # refinement on through the parameter, then reset through the service
        (on_set,) = node.param_callbacks
        assert on_set([SimpleNamespace(name="refinement", value=True)]).successful
        assert not on_set([SimpleNamespace(name="left_topic", value="/x")]).successful
        add(
            SimpleNamespace(id=5, label="", box=[], points=[60.0, 50.0], point_labels=[], text=""),
            srv.Response(),
        )
        feed(6)
        _wait(after(len(published)))
        assert node.pipeline.refine_method == "auto" and tracker.object_ids == [5]
        reset = node.services["~/reset"]
        assert reset[1](SimpleNamespace(), reset[0].Response()).success
        feed(7)
        _wait(after(len(published)))
        assert tracker.object_ids == [] and node.pipeline.labels == {}
    finally:
        node.shutdown()


class PhrasePrompter:
    """A text prompter stand-in: records the phrases the add_object service hands it."""

    def __init__(self) -> None:
        self.phrases: list[str] = ["cup"]

    def prompts(self, frame: object, previous: object) -> list:
        return []

    def reset(self) -> None:
        pass

    def remove_object(self, obj_id: int) -> None:
        pass


def test_add_object_with_text_extends_the_detector_phrases(node_module: ModuleType) -> None:
    frames = [textured_frame(0)]
    prompter = PhrasePrompter()
    stages = {"tracker": ReplayTracker(frames), "depth": CameraDepth(), "prompter": prompter}
    node = node_module.StereotrackNode(PipelineConfig(), stage_objects=stages)
    try:
        ts = _store(False)
        for topic, typ, msg in frame_messages(ts, frames[0], ZED, ros1=False):
            if typ.endswith("CameraInfo"):
                node.subs[topic][1](bytes(ts.serialize_cdr(msg, typ)))
        srv, add = node.services["~/add_object"]
        req = SimpleNamespace(
            id=0, label="", box=[], points=[], point_labels=[], text="apple. single banana."
        )
        resp = add(req, srv.Response())
        assert resp.success and prompter.phrases == ["cup", "apple", "single banana"]
    finally:
        node.shutdown()


def test_without_rclpy_the_import_error_says_what_to_source(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "rclpy", None)
    monkeypatch.delitem(sys.modules, "stereotrack.ros2_node", raising=False)
    with pytest.raises(ImportError, match=r"source /opt/ros/humble/setup.bash"):
        importlib.import_module("stereotrack.ros2_node")
