"""ROS 2 messages from stereotrack results, and ROS images / camera infos back to arrays.

The one conversion module shared by the MCAP sink, the Foxglove sink, the bag source and the ROS 2
node. Messages are ``rosbags`` typestore dataclasses with the real ROS 2 Humble definitions
(sensor_msgs, geometry_msgs, visualization_msgs, tf2_msgs) plus vision_msgs 4.1 (Humble .. Jazzy),
which rosbags does not ship and is registered here from its .msg text. They serialize to CDR, the
wire format of ROS 2, MCAP (``ros2msg`` schemas) and Foxglove, so the node and the sinks share bytes.

Frames: everything is in the left camera's optical frame (x right, y down, z forward, metres);
``tf`` places it under ``world`` (the frame's pose when the source knows it, else identity).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.frame import FrameResult, ObjectState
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


@dataclass(frozen=True)
class Topics:
    """Topic names stereotrack publishes (MCAP sink, Foxglove view, ROS 2 node)."""

    prefix: str = "/stereotrack"
    """Namespace of every topic except ``/tf``."""
    frame_id: str = "stereotrack_left_optical_frame"
    """Frame id of the left camera (optical convention) in every header."""
    world_frame: str = "world"
    """Parent frame of the camera in ``/tf``."""

    def channels(self) -> dict[str, str]:
        """Topic -> ROS 2 message type, in publishing order."""
        p = self.prefix.rstrip("/")
        return {
            f"{p}/left/image_rect_color": IMAGE,
            f"{p}/left/camera_info": CAMERA_INFO,
            f"{p}/instance_mask": IMAGE,
            f"{p}/detections_2d": DET2D,
            f"{p}/detections_3d": DET3D,
            f"{p}/objects/points": CLOUD,
            f"{p}/objects/markers": MARKERS,
            "/tf": TF,
        }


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


def _t(name: str) -> Any:
    return typestore().types[name]


# ---- encoding ----------------------------------------------------------------------------------------
def header(stamp_s: float, frame_id: str) -> Any:
    ns = round(float(stamp_s) * 1e9)
    stamp = _t("builtin_interfaces/msg/Time")(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    return _t("std_msgs/msg/Header")(stamp=stamp, frame_id=frame_id)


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
    return _t(IMAGE)(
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
    roi = _t("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return _t(CAMERA_INFO)(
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


def _pose(position: np.ndarray, quat_xyzw: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)) -> Any:
    pos = _t("geometry_msgs/msg/Point")(x=float(position[0]), y=float(position[1]), z=float(position[2]))
    x, y, z, w = (float(v) for v in quat_xyzw)
    return _t("geometry_msgs/msg/Pose")(
        position=pos, orientation=_t("geometry_msgs/msg/Quaternion")(x=x, y=y, z=z, w=w)
    )


def _hypothesis(label: str, score: float, position: np.ndarray) -> Any:
    hyp = _t("vision_msgs/msg/ObjectHypothesis")(class_id=label, score=float(np.nan_to_num(score, nan=0.0)))
    pwc = _t("geometry_msgs/msg/PoseWithCovariance")(pose=_pose(position), covariance=np.zeros(36))
    return _t("vision_msgs/msg/ObjectHypothesisWithPose")(hypothesis=hyp, pose=pwc)


def detections_2d(result: FrameResult, frame_id: str, objects: list[ObjectState] | None = None) -> Any:
    """vision_msgs/Detection2DArray: one detection per object with a non-empty mask (id = object id)."""
    hdr = header(result.timestamp, frame_id)
    dets = []
    for obj in objects if objects is not None else result.objects():
        x0, y0, x1, y1 = obj.bbox_xyxy
        if not np.isfinite(x0):
            continue
        centre = _t("vision_msgs/msg/Point2D")(x=(x0 + x1) / 2.0, y=(y0 + y1) / 2.0)
        bbox = _t("vision_msgs/msg/BoundingBox2D")(
            center=_t("vision_msgs/msg/Pose2D")(position=centre, theta=0.0), size_x=x1 - x0, size_y=y1 - y0
        )
        centroid = np.nan_to_num(obj.centroid_m)
        dets.append(
            _t("vision_msgs/msg/Detection2D")(
                header=hdr, results=[_hypothesis(obj.label, obj.score, centroid)], bbox=bbox, id=str(obj.id)
            )
        )
    return _t(DET2D)(header=hdr, detections=dets)


def _box_of(result: FrameResult, obj_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(centre, size, quaternion xyzw) of the object's oriented 3-D box (``result.objects3d``), or None."""
    f3 = getattr(result, "objects3d", None)
    if f3 is None:
        return None
    rows = np.flatnonzero(f3.ids == obj_id)
    box = f3.boxes[int(rows[0])] if len(rows) else None
    return None if box is None else (box.center_m, box.size_m, box.quaternion_xyzw())


def detections_3d(result: FrameResult, frame_id: str, objects: list[ObjectState] | None = None) -> Any:
    """vision_msgs/Detection3DArray: objects with a finite centroid; box centre = centroid, size = extent.

    The box is axis-aligned in the camera frame (the oriented box of ``result.objects3d`` is in the markers).
    """
    hdr = header(result.timestamp, frame_id)
    dets = []
    for obj in objects if objects is not None else result.objects():
        if not np.isfinite(obj.centroid_m).all():
            continue
        ext = np.nan_to_num(obj.extent_m)
        size = _t("geometry_msgs/msg/Vector3")(x=float(ext[0]), y=float(ext[1]), z=float(ext[2]))
        bbox = _t("vision_msgs/msg/BoundingBox3D")(center=_pose(obj.centroid_m), size=size)
        dets.append(
            _t("vision_msgs/msg/Detection3D")(
                header=hdr,
                results=[_hypothesis(obj.label, obj.score, obj.centroid_m)],
                bbox=bbox,
                id=str(obj.id),
            )
        )
    return _t(DET3D)(header=hdr, detections=dets)


def _colour(obj_id: int) -> tuple[int, int, int]:
    from stereotrack.sinks.overlay import colour_of

    r, g, b = colour_of(obj_id)
    return int(r), int(g), int(b)


_CLOUD_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4"), ("id", "<u4")])


def _object_points(cam: StereoCamera, depth: np.ndarray, mask: np.ndarray, box: np.ndarray) -> np.ndarray:
    """``cam.backproject(depth, mask)`` computed inside the mask's box only (the full-image scans dominated)."""
    if not np.isfinite(box[0]):
        return np.zeros((0, 3))
    x0, y0, x1, y1 = (int(v) for v in box)
    z = depth[y0:y1, x0:x1]
    with np.errstate(invalid="ignore"):
        v, u = np.nonzero(mask[y0:y1, x0:x1] & np.isfinite(z) & (z > 0))
    zz = z[v, u].astype(np.float64)
    return np.stack([(u + x0 - cam.cx) * zz / cam.fx, (v + y0 - cam.cy) * zz / cam.fy, zz], axis=1)


def point_cloud(
    result: FrameResult, frame_id: str, max_points: int = 20000, objects: list[ObjectState] | None = None
) -> Any:
    """sensor_msgs/PointCloud2 of every object's 3-D points: fields x y z (float32), rgb, id (uint32).

    ``rgb`` is packed 0x00RRGGBB as RViz and Foxglove read it; objects share ``max_points`` (random
    subsample, fixed seed, so a replay writes the same cloud).
    """
    parts = []
    frame = result.frame
    if frame is not None and result.depth is not None and result.masks is not None:
        objs = objects if objects is not None else list(result.objects())
        for obj in objs:
            obj_id = obj.id
            pts = _object_points(frame.camera, result.depth, obj.mask, obj.bbox_xyxy)
            rec = np.zeros(len(pts), _CLOUD_DTYPE)
            rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
            r, g, b = _colour(int(obj_id))
            rec["rgb"], rec["id"] = (r << 16) | (g << 8) | b, int(obj_id)
            parts.append(rec)
    cloud = np.concatenate(parts) if parts else np.zeros(0, _CLOUD_DTYPE)
    if len(cloud) > max_points:
        keep = np.sort(np.random.default_rng(0).choice(len(cloud), max_points, replace=False))
        cloud = cloud[keep]
    field = _t("sensor_msgs/msg/PointField")
    fields = [
        field(name=n, offset=int(_CLOUD_DTYPE.fields[n][1]), datatype=dt, count=1)  # type: ignore[index]
        for n, dt in (("x", 7), ("y", 7), ("z", 7), ("rgb", 6), ("id", 6))
    ]
    return _t(CLOUD)(
        header=header(result.timestamp, frame_id),
        height=1,
        width=len(cloud),
        fields=fields,
        is_bigendian=False,
        point_step=_CLOUD_DTYPE.itemsize,
        row_step=_CLOUD_DTYPE.itemsize * len(cloud),
        data=cloud.view(np.uint8).reshape(-1),
        is_dense=True,
    )


def markers(
    result: FrameResult, frame_id: str, ns: str = "stereotrack", objects: list[ObjectState] | None = None
) -> Any:
    """visualization_msgs/MarkerArray: DELETEALL, then per object a CUBE (centroid, extent; the oriented
    box when the 3-D stage ran), a label and, with a 3-D track, an ARROW of its velocity (0.5 s of motion)."""
    m_t, hdr = _t("visualization_msgs/msg/Marker"), header(result.timestamp, frame_id)
    dur = _t("builtin_interfaces/msg/Duration")(sec=0, nanosec=0)

    def marker(
        mid: int, kind: int, action: int, pos: np.ndarray, scale: np.ndarray, rgb: tuple, text: str,
        quat: Any = (0.0, 0.0, 0.0, 1.0), points: tuple[np.ndarray, ...] = (),
    ) -> Any:  # fmt: skip
        point_t = _t("geometry_msgs/msg/Point")
        return m_t(
            header=hdr,
            ns=ns,
            id=mid,
            type=kind,
            action=action,
            pose=_pose(pos, quat),
            scale=_t("geometry_msgs/msg/Vector3")(x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
            color=_t("std_msgs/msg/ColorRGBA")(
                r=rgb[0] / 255, g=rgb[1] / 255, b=rgb[2] / 255, a=0.5 if kind == 1 else 1.0
            ),
            lifetime=dur,
            frame_locked=False,
            points=[point_t(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points],
            colors=[],
            texture_resource="",
            texture=_t("sensor_msgs/msg/CompressedImage")(header=hdr, format="", data=np.zeros(0, np.uint8)),
            uv_coordinates=[],
            text=text,
            mesh_resource="",
            mesh_file=_t("visualization_msgs/msg/MeshFile")(filename="", data=np.zeros(0, np.uint8)),
            mesh_use_embedded_materials=False,
        )

    out = [marker(0, 1, 3, np.zeros(3), np.ones(3), (0, 0, 0), "")]  # action 3 = DELETEALL
    for obj in objects if objects is not None else result.objects():
        if not np.isfinite(obj.centroid_m).all():
            continue
        rgb = _colour(obj.id)
        ext = np.maximum(np.nan_to_num(obj.extent_m), 1e-3)
        oriented = _box_of(result, obj.id)
        if oriented is None:
            out.append(marker(2 * obj.id, 1, 0, obj.centroid_m, ext, rgb, ""))  # 1 = CUBE
        else:
            centre, size, quat = oriented
            out.append(marker(2 * obj.id, 1, 0, centre, np.maximum(size, 1e-3), rgb, "", quat))
        arrow = _velocity_arrow(result, obj.id)
        if arrow is not None:  # 0 = ARROW from points[0] to points[1]; ids above every cube/label id
            out.append(marker(1_000_000 + obj.id, 0, 0, np.zeros(3), np.array([0.005, 0.01, 0.0]), rgb, "",
                              points=arrow))  # fmt: skip
        above = obj.centroid_m - np.array([0.0, ext[1] / 2 + 0.02, 0.0])  # y is down
        out.append(
            marker(2 * obj.id + 1, 9, 0, above, np.array([0, 0, 0.03]), rgb, f"{obj.id} {obj.label}".strip())
        )
    return _t(MARKERS)(markers=out)


def _velocity_arrow(result: FrameResult, obj_id: int) -> tuple[np.ndarray, np.ndarray] | None:
    f3 = getattr(result, "objects3d", None)
    if f3 is None:
        return None
    rows = np.flatnonzero(f3.ids == obj_id)
    if not len(rows):
        return None
    p, v = f3.states.position_m[int(rows[0])], f3.states.velocity_mps[int(rows[0])]
    if not (np.isfinite(p).all() and np.isfinite(v).all()):
        return None
    return p, p + 0.5 * v


def _quat_from_matrix(rot: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix (Shepperd's method via the largest diagonal term)."""
    m = np.asarray(rot, dtype=np.float64)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i], q[j], q[k] = 0.25 * s, (m[j, i] + m[i, j]) / s, (m[k, i] + m[i, k]) / s
    return np.asarray(q) / np.linalg.norm(q)


def tf(stamp_s: float, parent: str, child: str, pose: np.ndarray | None = None) -> Any:
    """tf2_msgs/TFMessage with T_parent_child (the frame's T_world_cam when known, else identity)."""
    T = np.eye(4) if pose is None else np.asarray(pose, dtype=np.float64)
    q = _quat_from_matrix(T[:3, :3])
    tr = _t("geometry_msgs/msg/Vector3")(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3]))
    rot = _t("geometry_msgs/msg/Quaternion")(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))
    ts = _t("geometry_msgs/msg/TransformStamped")(
        header=header(stamp_s, parent),
        child_frame_id=child,
        transform=_t("geometry_msgs/msg/Transform")(translation=tr, rotation=rot),
    )
    return _t(TF)(transforms=[ts])


def result_messages(
    result: FrameResult, topics: Topics | None = None, max_points: int = 20000, only: set[str] | None = None
) -> list[tuple[str, Any]]:
    """Every channel's message for one frame, as (topic, message), in ``Topics.channels()`` order.

    ``only``: build just these topics (a live view skips channels nobody subscribes to). The image and
    camera info need ``result.frame``; without it those two are skipped.
    """
    topics = topics or Topics()
    fid, ts, frame = topics.frame_id, result.timestamp, result.frame
    objects: list[ObjectState] = []
    if only is None or only & set(list(topics.channels())[3:7]):
        objects = list(result.objects())  # row views computed once (boxes scan every mask)
    pose = frame.pose if frame is not None else None
    build: dict[str, Any] = {}
    ch = list(topics.channels())
    if frame is not None:
        build[ch[0]] = lambda: image(frame.left, ts, fid)
        build[ch[1]] = lambda: camera_info(frame.camera, ts, fid)
    if result.masks is not None or frame is not None:
        build[ch[2]] = lambda: image(result.instance_map(), ts, fid, "mono16")
    build[ch[3]] = lambda: detections_2d(result, fid, objects)
    build[ch[4]] = lambda: detections_3d(result, fid, objects)
    build[ch[5]] = lambda: point_cloud(result, fid, max_points, objects)
    build[ch[6]] = lambda: markers(result, fid, objects=objects)
    build[ch[7]] = lambda: tf(ts, topics.world_frame, fid, pose)
    return [(topic, make()) for topic, make in build.items() if only is None or topic in only]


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
