"""ROS 2 message codec: the typestore, CDR bytes, headers, and images / camera infos both ways.

The bottom of everything ROS: the bag source and the ROS 2 input sync decode with it, the result
messages of the sinks (:mod:`stereotrack.sinks.ros_msgs`) encode with it, the ROS 2 node does both.
Messages are ``rosbags`` typestore dataclasses with the real ROS 2 Humble definitions (sensor_msgs,
geometry_msgs, visualization_msgs, tf2_msgs) plus vision_msgs 4.1 (Humble .. Jazzy), which rosbags
does not ship and is registered here from its .msg text. They serialize to CDR, the wire format of
ROS 2, MCAP (``ros2msg`` schemas) and Foxglove, so the node and the sinks share bytes. ``rosbags`` is
the ``ros`` extra, imported on first use.
"""

from __future__ import annotations

import functools
from typing import Any

import cv2
import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.registry import require_extra

# vision_msgs 4.1 (ROS 2 Humble, Iron, Jazzy), comments stripped.
VISION_MSGS: dict[str, str] = {
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y\n",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta\n",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/msg/Detection2D": (
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox2D bbox\nstring id\n"
    ),
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n",
    "vision_msgs/msg/Detection3D": (
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox3D bbox\nstring id\n"
    ),
    "vision_msgs/msg/Detection3DArray": "std_msgs/Header header\nvision_msgs/Detection3D[] detections\n",
}

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
CLOUD = "sensor_msgs/msg/PointCloud2"
DET2D = "vision_msgs/msg/Detection2DArray"
DET3D = "vision_msgs/msg/Detection3DArray"
MARKERS = "visualization_msgs/msg/MarkerArray"
TF = "tf2_msgs/msg/TFMessage"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"


@functools.lru_cache(maxsize=1)
def typestore() -> Any:
    """ROS 2 Humble typestore with vision_msgs registered."""
    typesys = require_extra("rosbags.typesys", "ros", "ROS message conversion")
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    if "vision_msgs/msg/Detection2D" not in store.types:
        types: dict[str, Any] = {}
        for name, text in VISION_MSGS.items():
            types.update(typesys.get_types_from_msg(text, name))
        store.register(types)
    return store


@functools.lru_cache(maxsize=64)
def msgdef(msgtype: str) -> str:
    """The ``ros2msg`` schema text (definition + dependencies) MCAP and Foxglove store for a type."""
    return str(typestore().generate_msgdef(msgtype, ros_version=2)[0])


def serialize(msg: Any) -> bytes:
    """CDR bytes of a typestore message (little endian, with the encapsulation header)."""
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__))


def deserialize(data: bytes | memoryview, msgtype: str) -> Any:
    return typestore().deserialize_cdr(data, msgtype)


def msg_class(name: str) -> Any:
    """The typestore class of a message type (``msg_class("std_msgs/msg/Header")(stamp=..., frame_id=...)``)."""
    return typestore().types[name]


# ---- encoding ----------------------------------------------------------------------------------------
def header(stamp_s: float, frame_id: str) -> Any:
    ns = round(float(stamp_s) * 1e9)
    stamp = msg_class("builtin_interfaces/msg/Time")(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    return msg_class("std_msgs/msg/Header")(stamp=stamp, frame_id=frame_id)


def stamp_of(hdr: Any) -> float:
    """Seconds of a std_msgs/Header (or a ROS 1 header, whose stamp has the same fields in rosbags)."""
    return float(hdr.stamp.sec) + float(hdr.stamp.nanosec) * 1e-9


def image(pixels: np.ndarray, stamp_s: float, frame_id: str, encoding: str | None = None) -> Any:
    """sensor_msgs/Image: (H, W, 3) uint8 -> rgb8, (H, W) uint16 -> mono16, (H, W) float32 -> 32FC1."""
    arr = np.ascontiguousarray(pixels)
    if encoding is None:
        encoding = {
            ("uint8", 3): "rgb8",
            ("uint8", 4): "rgba8",
            ("uint16", 1): "mono16",
            ("float32", 1): "32FC1",
        }.get((arr.dtype.name, arr.shape[2] if arr.ndim == 3 else 1), "")
        if not encoding:
            raise ValueError(f"no ROS image encoding for a {arr.shape} {arr.dtype} array")
    h, w = arr.shape[:2]
    return msg_class(IMAGE)(
        header=header(stamp_s, frame_id),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=arr.strides[0],
        data=arr.view(np.uint8).reshape(-1),
    )


def camera_info(camera: StereoCamera, stamp_s: float, frame_id: str, right: bool = False) -> Any:
    """sensor_msgs/CameraInfo of the rectified left (or right: P[3] = -fx * baseline) camera."""
    c = camera
    cx = c.cx + (c.doffs if right else 0.0)
    tx = -c.fx * c.baseline_m if right else 0.0
    k = np.array([c.fx, 0, cx, 0, c.fy, c.cy, 0, 0, 1], dtype=np.float64)
    p = np.array([c.fx, 0, cx, tx, 0, c.fy, c.cy, 0, 0, 0, 1, 0], dtype=np.float64)
    roi = msg_class("sensor_msgs/msg/RegionOfInterest")(
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    return msg_class(CAMERA_INFO)(
        header=header(stamp_s, frame_id),
        height=c.height,
        width=c.width,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=k,
        r=np.eye(3).reshape(-1),
        p=p,
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


# ---- decoding ----------------------------------------------------------------------------------------
_BGR_ORDER = {"bgr8": cv2.COLOR_BGR2RGB, "bgra8": cv2.COLOR_BGRA2RGB, "rgba8": cv2.COLOR_RGBA2RGB}


def _pixels(msg: Any, dtype: str, channels: int) -> np.ndarray:
    """The image buffer as (H, W[, C]) honouring ``step`` (rows may be padded) and endianness."""
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    buf = np.frombuffer(bytes(msg.data), np.uint8)
    if msg.step < msg.width * channels * dt.itemsize or buf.size < msg.height * msg.step:
        raise ValueError(
            f"{msg.encoding} image {msg.width}x{msg.height}: {buf.size} bytes with step {msg.step} is too short"
        )
    row = buf[: msg.height * msg.step].reshape(msg.height, msg.step)
    row = row[:, : msg.width * channels * dt.itemsize]
    arr = np.ascontiguousarray(row).view(dt).reshape(msg.height, msg.width, channels)
    return arr.astype(dt.newbyteorder("="))


def image_to_rgb(msg: Any) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8/8UC1) or CompressedImage."""
    if not hasattr(msg, "encoding"):  # CompressedImage: JPEG / PNG bytes
        bgr = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(
                f"CompressedImage with format {msg.format!r} could not be decoded (JPEG/PNG expected)"
            )
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    enc = msg.encoding.lower()
    if enc in ("mono8", "8uc1"):
        return np.repeat(_pixels(msg, "u1", 1), 3, axis=2)
    if enc == "rgb8":
        return _pixels(msg, "u1", 3)
    if enc in ("bgr8", "8uc3"):
        return cv2.cvtColor(_pixels(msg, "u1", 3), cv2.COLOR_BGR2RGB)
    if enc in ("bgra8", "rgba8", "8uc4"):
        return cv2.cvtColor(_pixels(msg, "u1", 4), _BGR_ORDER.get(enc, cv2.COLOR_BGRA2RGB))
    raise ValueError(
        f"image encoding {msg.encoding!r} is not supported for colour input; use rgb8, bgr8, rgba8, bgra8 or mono8"
    )


def depth_to_metres(msg: Any) -> np.ndarray:
    """(H, W) float32 metres, NaN unknown, from 32FC1 (metres, ZED) or 16UC1/mono16 (millimetres, RealSense)."""
    enc = msg.encoding.lower()
    if enc == "32fc1":
        z = _pixels(msg, "f4", 1)[..., 0].astype(np.float32)
    elif enc in ("16uc1", "mono16"):
        z = _pixels(msg, "u2", 1)[..., 0].astype(np.float32) * np.float32(0.001)
    else:
        raise ValueError(f"depth encoding {msg.encoding!r} is not supported; use 32FC1 (m) or 16UC1 (mm)")
    with np.errstate(invalid="ignore"):
        z[~(np.isfinite(z) & (z > 0))] = np.nan
    return z


def info_matrices(info: Any) -> dict[str, Any]:
    """K (3x3), D, R (3x3), P (3x4), size and distortion model of a CameraInfo (ROS 2 or ROS 1 field names)."""

    def get(name: str) -> np.ndarray:
        return np.asarray(
            getattr(info, name) if hasattr(info, name) else getattr(info, name.upper()), dtype=np.float64
        )

    return {
        "K": get("k").reshape(3, 3),
        "D": get("d").reshape(-1),
        "R": get("r").reshape(3, 3),
        "P": get("p").reshape(3, 4),
        "size": (int(info.width), int(info.height)),
        "model": str(info.distortion_model),
    }
