"""Write stereo frames as ROS bags the way the camera wrappers publish them (tests of the bag source).

Independent of the source under test: images and infos are built here field by field from the frame
and its StereoCamera with rosbags' own message classes (ROS 2 Humble / ROS 1 Noetic typestores).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from stereotrack import StereoFrame

ZED = {
    "left": "/zed/zed_node/left/image_rect_color",
    "right": "/zed/zed_node/right/image_rect_color",
    "left_info": "/zed/zed_node/left/camera_info",
    "right_info": "/zed/zed_node/right/camera_info",
    "depth": "/zed/zed_node/depth/depth_registered",
}
REALSENSE = {
    "left": "/camera/camera/infra1/image_rect_raw/compressed",
    "right": "/camera/camera/infra2/image_rect_raw/compressed",
    "left_info": "/camera/camera/infra1/camera_info",
    "right_info": "/camera/camera/infra2/camera_info",
    "depth": "/camera/camera/depth/image_rect_raw",
}


def _store(ros1: bool):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def _header(ts, stamp: float, frame_id: str, ros1: bool):
    ns = round(stamp * 1e9)
    t = ts.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    if ros1:
        return ts.types["std_msgs/msg/Header"](seq=0, stamp=t, frame_id=frame_id)
    return ts.types["std_msgs/msg/Header"](stamp=t, frame_id=frame_id)


def _info(ts, frame: StereoFrame, right: bool, ros1: bool, dr: tuple | None = None):
    c = frame.camera
    cx = c.cx + (c.doffs if right else 0.0)
    k = np.array([c.fx, 0, cx, 0, c.fy, c.cy, 0, 0, 1.0])
    p = np.array([c.fx, 0, cx, -c.fx * c.baseline_m if right else 0.0, 0, c.fy, c.cy, 0, 0, 0, 1, 0])
    roi = ts.types["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    d, r = (np.zeros(5), np.eye(3)) if dr is None else dr
    names = dict(D=d, K=k, R=r.ravel(), P=p) if ros1 else dict(d=d, k=k, r=r.ravel(), p=p)
    return ts.types["sensor_msgs/msg/CameraInfo"](
        header=_header(ts, frame.timestamp, "cam", ros1),
        height=c.height,
        width=c.width,
        distortion_model="plumb_bob",
        binning_x=0,
        binning_y=0,
        roi=roi,
        **names,
    )


def _raw_image(ts, stamp: float, arr: np.ndarray, encoding: str, ros1: bool):
    arr = np.ascontiguousarray(arr)
    return ts.types["sensor_msgs/msg/Image"](
        header=_header(ts, stamp, "cam", ros1),
        height=arr.shape[0],
        width=arr.shape[1],
        encoding=encoding,
        is_bigendian=0,
        step=arr.strides[0],
        data=arr.view(np.uint8).ravel(),
    )


def _png(ts, stamp: float, rgb: np.ndarray, ros1: bool):
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert ok
    return ts.types["sensor_msgs/msg/CompressedImage"](
        header=_header(ts, stamp, "cam", ros1), format="bgr8; png compressed bgr8", data=buf.ravel()
    )


def frame_messages(
    ts, frame: StereoFrame, topics: dict[str, str], ros1: bool, dr: tuple | None = None
) -> list[tuple[str, str, object]]:
    """(topic, msgtype, message) of one frame: ZED style (bgra8 + 32FC1 m) or, for /compressed topics,
    PNG CompressedImage + 16UC1 mm depth (realsense2_camera style)."""
    out: list[tuple[str, str, object]] = []
    stamp = frame.timestamp
    compressed = topics["left"].endswith("/compressed")
    for role, img in (("left", frame.left), ("right", frame.right)):
        if role not in topics:
            continue
        if compressed:
            out.append((topics[role], "sensor_msgs/msg/CompressedImage", _png(ts, stamp, img, ros1)))
        else:
            bgra = cv2.cvtColor(img, cv2.COLOR_RGB2BGRA)
            out.append((topics[role], "sensor_msgs/msg/Image", _raw_image(ts, stamp, bgra, "bgra8", ros1)))
        out.append(
            (
                topics[role + "_info"],
                "sensor_msgs/msg/CameraInfo",
                _info(ts, frame, role == "right", ros1, dr),
            )
        )
    if frame.depth is not None and "depth" in topics:
        if compressed:
            mm = np.where(np.isfinite(frame.depth), np.rint(frame.depth * 1000), 0).astype(np.uint16)
            out.append((topics["depth"], "sensor_msgs/msg/Image", _raw_image(ts, stamp, mm, "16UC1", ros1)))
        else:
            z = frame.depth.astype(np.float32)
            out.append((topics["depth"], "sensor_msgs/msg/Image", _raw_image(ts, stamp, z, "32FC1", ros1)))
    return out


def write_bag(
    path: Path,
    frames: Sequence[StereoFrame],
    topics: dict[str, str] = ZED,
    storage: str = "sqlite3",
    extra: Sequence[tuple[float, str]] = (),
    info_dr: tuple[np.ndarray, np.ndarray] | None = None,
) -> Path:
    """Write ``frames`` as a rosbag2 (storage sqlite3 / mcap) or, for storage 'ros1', a ROS 1 .bag.

    ``extra``: (stamp, role) images written on top, e.g. a left image whose right twin was lost.
    ``info_dr``: (D, R) written into both camera infos (a raw, unrectified pair).
    Messages are logged at their stamp plus a per-topic delay, as a recorder receives them.
    """
    ros1 = storage == "ros1"
    ts = _store(ros1)
    rows: list[tuple[int, str, str, object]] = []
    for f in frames:
        for k, (topic, typ, msg) in enumerate(frame_messages(ts, f, topics, ros1, info_dr)):
            rows.append((round(f.timestamp * 1e9) + 1000 * k, topic, typ, msg))
    for stamp, role in extra:
        src = frames[0]
        fake = StereoFrame(src.left, src.right, src.camera, timestamp=stamp)
        topic, typ, msg = next(m for m in frame_messages(ts, fake, topics, ros1) if m[0] == topics[role])
        rows.append((round(stamp * 1e9) + 500, topic, typ, msg))
    rows.sort(key=lambda r: r[0])
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer = Writer1(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
    conns: dict[str, object] = {}
    with writer:
        for t, topic, typ, msg in rows:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=ts)
            data = ts.serialize_ros1(msg, typ) if ros1 else ts.serialize_cdr(msg, typ)
            writer.write(conns[topic], t, data)
    return path
