"""ROS 2 messages of stereotrack results: detections, point clouds, markers, tf, and the topic map.

The one result-to-message module shared by the MCAP sink, the Foxglove sink and the ROS 2 node (the
codec, images and camera infos are in :mod:`stereotrack.ros_codec`).

Frames: everything is in the left camera's optical frame (x right, y down, z forward, metres);
``tf`` places it under ``world`` (the frame's pose when the source knows it, else identity).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.frame import FrameResult, ObjectState
from stereotrack.ros_codec import (
    CAMERA_INFO,
    CLOUD,
    DET2D,
    DET3D,
    IMAGE,
    MARKERS,
    TF,
    camera_info,
    header,
    image,
    msg_class,
)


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


def _pose(position: np.ndarray, quat_xyzw: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)) -> Any:
    pos = msg_class("geometry_msgs/msg/Point")(
        x=float(position[0]), y=float(position[1]), z=float(position[2])
    )
    x, y, z, w = (float(v) for v in quat_xyzw)
    return msg_class("geometry_msgs/msg/Pose")(
        position=pos, orientation=msg_class("geometry_msgs/msg/Quaternion")(x=x, y=y, z=z, w=w)
    )


def _hypothesis(label: str, score: float, position: np.ndarray) -> Any:
    hyp = msg_class("vision_msgs/msg/ObjectHypothesis")(
        class_id=label, score=float(np.nan_to_num(score, nan=0.0))
    )
    pwc = msg_class("geometry_msgs/msg/PoseWithCovariance")(pose=_pose(position), covariance=np.zeros(36))
    return msg_class("vision_msgs/msg/ObjectHypothesisWithPose")(hypothesis=hyp, pose=pwc)


def detections_2d(result: FrameResult, frame_id: str, objects: list[ObjectState] | None = None) -> Any:
    """vision_msgs/Detection2DArray: one detection per object with a non-empty mask (id = object id)."""
    hdr = header(result.timestamp, frame_id)
    dets = []
    for obj in objects if objects is not None else result.objects():
        x0, y0, x1, y1 = obj.bbox_xyxy
        if not np.isfinite(x0):
            continue
        centre = msg_class("vision_msgs/msg/Point2D")(x=(x0 + x1) / 2.0, y=(y0 + y1) / 2.0)
        bbox = msg_class("vision_msgs/msg/BoundingBox2D")(
            center=msg_class("vision_msgs/msg/Pose2D")(position=centre, theta=0.0),
            size_x=x1 - x0,
            size_y=y1 - y0,
        )
        centroid = np.nan_to_num(obj.centroid_m)
        dets.append(
            msg_class("vision_msgs/msg/Detection2D")(
                header=hdr, results=[_hypothesis(obj.label, obj.score, centroid)], bbox=bbox, id=str(obj.id)
            )
        )
    return msg_class(DET2D)(header=hdr, detections=dets)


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
        size = msg_class("geometry_msgs/msg/Vector3")(x=float(ext[0]), y=float(ext[1]), z=float(ext[2]))
        bbox = msg_class("vision_msgs/msg/BoundingBox3D")(center=_pose(obj.centroid_m), size=size)
        dets.append(
            msg_class("vision_msgs/msg/Detection3D")(
                header=hdr,
                results=[_hypothesis(obj.label, obj.score, obj.centroid_m)],
                bbox=bbox,
                id=str(obj.id),
            )
        )
    return msg_class(DET3D)(header=hdr, detections=dets)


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
    field = msg_class("sensor_msgs/msg/PointField")
    layout = _CLOUD_DTYPE.fields
    assert layout is not None  # a structured dtype
    fields = [
        field(name=n, offset=int(layout[n][1]), datatype=dt, count=1)
        for n, dt in (("x", 7), ("y", 7), ("z", 7), ("rgb", 6), ("id", 6))
    ]
    return msg_class(CLOUD)(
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
    m_t, hdr = msg_class("visualization_msgs/msg/Marker"), header(result.timestamp, frame_id)
    dur = msg_class("builtin_interfaces/msg/Duration")(sec=0, nanosec=0)

    def marker(
        mid: int, kind: int, action: int, pos: np.ndarray, scale: np.ndarray, rgb: tuple, text: str,
        quat: Any = (0.0, 0.0, 0.0, 1.0), points: tuple[np.ndarray, ...] = (),
    ) -> Any:  # fmt: skip
        point_t = msg_class("geometry_msgs/msg/Point")
        return m_t(
            header=hdr,
            ns=ns,
            id=mid,
            type=kind,
            action=action,
            pose=_pose(pos, quat),
            scale=msg_class("geometry_msgs/msg/Vector3")(
                x=float(scale[0]), y=float(scale[1]), z=float(scale[2])
            ),
            color=msg_class("std_msgs/msg/ColorRGBA")(
                r=rgb[0] / 255, g=rgb[1] / 255, b=rgb[2] / 255, a=0.5 if kind == 1 else 1.0
            ),
            lifetime=dur,
            frame_locked=False,
            points=[point_t(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points],
            colors=[],
            texture_resource="",
            texture=msg_class("sensor_msgs/msg/CompressedImage")(
                header=hdr, format="", data=np.zeros(0, np.uint8)
            ),
            uv_coordinates=[],
            text=text,
            mesh_resource="",
            mesh_file=msg_class("visualization_msgs/msg/MeshFile")(filename="", data=np.zeros(0, np.uint8)),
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
    return msg_class(MARKERS)(markers=out)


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
    tr = msg_class("geometry_msgs/msg/Vector3")(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3]))
    rot = msg_class("geometry_msgs/msg/Quaternion")(
        x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
    )
    ts = msg_class("geometry_msgs/msg/TransformStamped")(
        header=header(stamp_s, parent),
        child_frame_id=child,
        transform=msg_class("geometry_msgs/msg/Transform")(translation=tr, rotation=rot),
    )
    return msg_class(TF)(transforms=[ts])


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
