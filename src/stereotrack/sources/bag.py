"""ROS bags as a stereo source: rosbag2 folders (sqlite3 or MCAP storage), bare ``.mcap``/``.db3`` files
and ROS 1 ``.bag`` files, read with the pure-Python ``rosbags`` (no ROS install needed).

Inputs: left and right ``sensor_msgs/Image`` or ``CompressedImage`` with their ``CameraInfo``; a
rectified pair (D = 0, R = I, as the ZED wrapper's ``image_rect_color`` and RealSense's infra
``image_rect_raw``) gives the camera from the projection matrices; a raw pair is rectified with the
bag's own K, D, R, P (as ``image_proc`` would). Optional depth in the left camera: ``32FC1`` metres
(ZED ``depth/depth_registered``) or ``16UC1`` millimetres (RealSense). Left and right are paired by
header stamp within ``tolerance_s``; unpaired images are dropped and counted (``dropped``).

Topics are found for the ZED ROS 2 wrapper and realsense2_camera layouts (any namespace), or given:
``topics="left=/a,right=/b,left_info=/c,right_info=/d,depth=/e"`` (infos default to the image's
sibling ``camera_info``; ``depth=`` empty turns depth off).
"""

from __future__ import annotations

import collections
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.frame import StereoFrame
from stereotrack.registry import register, require_extra
from stereotrack.sinks import ros_msgs

IMAGE_TYPES = (ros_msgs.IMAGE, ros_msgs.COMPRESSED)
ROLES = ("left", "right", "left_info", "right_info", "depth")

# (layout, left image pattern, right image = left with this substitution, depth patterns in preference order)
LAYOUTS: tuple[tuple[str, str, tuple[str, str], tuple[str, ...]], ...] = (
    ("zed", r"(.*/)left/image_rect_color(/compressed)?$", ("left/", "right/"), ("depth/depth_registered",)),
    ("zed", r"(.*/)left/image_rect_gray(/compressed)?$", ("left/", "right/"), ("depth/depth_registered",)),
    ("zed-raw", r"(.*/)left_raw/image_raw_color(/compressed)?$", ("left_raw/", "right_raw/"), ()),
    ("zed-raw", r"(.*/)left_raw/image_raw_gray(/compressed)?$", ("left_raw/", "right_raw/"), ()),
    (
        "realsense",
        r"(.*/)infra1/image_rect_raw(/compressed)?$",
        ("infra1/", "infra2/"),
        ("aligned_depth_to_infra1/image_raw", "depth/image_rect_raw"),
    ),
)

_EXPECTED = (
    "expected left/right sensor_msgs/msg/Image or CompressedImage + sensor_msgs/msg/CameraInfo: ZED ROS 2 "
    "wrapper <ns>/left/image_rect_color, <ns>/right/image_rect_color, <ns>/left/camera_info, "
    "<ns>/right/camera_info (+ <ns>/depth/depth_registered 32FC1); realsense2_camera <ns>/infra1/image_rect_raw, "
    "<ns>/infra2/image_rect_raw, <ns>/infra1/camera_info, <ns>/infra2/camera_info (+ <ns>/depth/image_rect_raw "
    "16UC1); or name them: --topics left=/a,right=/b[,left_info=..,right_info=..,depth=..]"
)


class BagTopicError(ValueError):
    """The bag lacks a usable stereo topic; the message lists what it has and what was expected."""

    def __init__(self, message: str, available: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.available = dict(available or {})
        """The bag's topics and types."""


@dataclass(frozen=True)
class BagConfig:
    """How to read a ROS bag as a stereo source."""

    path: str
    """rosbag2 folder (metadata.yaml + .db3/.mcap), bare .mcap/.db3 file, or ROS 1 .bag file."""
    topics: str | None = None
    """``left=/a,right=/b,left_info=..,right_info=..,depth=..``; None finds ZED / RealSense topics."""
    tolerance_s: float = 0.005
    """Largest left/right (and depth) header-stamp difference still paired, seconds."""
    rectify: bool | None = None
    """Rectify with K/D/R/P: None = when the camera infos have distortion or a rectification rotation."""
    use_depth: bool = True
    """Read the camera's depth topic when there is one."""


def parse_topics(spec: str | dict[str, str] | None) -> dict[str, str]:
    """``left=/a,right=/b`` -> {"left": "/a", "right": "/b"}; unknown roles are an error naming the valid ones."""
    if spec is None:
        return {}
    items = dict(spec) if isinstance(spec, dict) else {}
    if isinstance(spec, str):
        for part in filter(None, (p.strip() for p in spec.split(","))):
            role, sep, topic = part.partition("=")
            if not sep:
                raise ValueError(f"topics: {part!r} is not ROLE=/topic (roles: {', '.join(ROLES)})")
            items[role.strip()] = topic.strip()
    bad = sorted(set(items) - set(ROLES))
    if bad:
        raise ValueError(f"topics: unknown role(s) {bad}; use {', '.join(ROLES)}")
    return items


def _info_of(image_topic: str) -> str:
    """The sibling camera_info of an image topic (image_transport's ``/compressed`` stripped first)."""
    base = image_topic.removesuffix("/compressed")
    return base.rsplit("/", 1)[0] + "/camera_info"


def detect_topics(available: dict[str, str], given: dict[str, str], where: str) -> dict[str, str]:
    """Role -> topic from the bag's {topic: msgtype}; raises BagTopicError listing the topics when none fit."""
    listing = "; ".join(f"{t} [{m}]" for t, m in sorted(available.items())) or "(no topics)"
    roles = dict(given)
    depth_patterns: tuple[str, ...] = ()
    if "left" not in roles:
        for _name, pattern, _sub, depths in LAYOUTS:
            hits = sorted(t for t, m in available.items() if m in IMAGE_TYPES and re.match(pattern, t))
            if hits:
                roles["left"] = min(
                    hits, key=lambda t: (t.endswith("/compressed"), t)
                )  # raw beats compressed
                depth_patterns = depths
                break
    if "left" not in roles:
        raise BagTopicError(f"{where}: no usable left image topic. Topics in the bag: {listing}. {_EXPECTED}")
    if "right" not in roles:
        for _name, pattern, (a, b), depths in LAYOUTS:
            if re.match(pattern, roles["left"]):
                roles["right"] = roles["left"].replace(a, b)
                depth_patterns = depths
                break
    for role in ("left", "right"):
        topic = roles.get(role)
        if topic is None or available.get(topic) not in IMAGE_TYPES:
            what = f"{topic} is {available[topic]}" if topic in available else f"{topic} is not in the bag"
            if topic is None:
                what = "no topic given for it"
            raise BagTopicError(
                f"{where}: the {role} image is missing ({what}; left = {roles.get('left')}). "
                f"Topics in the bag: {listing}. {_EXPECTED}"
            )
        info = roles.setdefault(f"{role}_info", _info_of(topic))
        if available.get(info) != ros_msgs.CAMERA_INFO:
            raise BagTopicError(
                f"{where}: no sensor_msgs/msg/CameraInfo for the {role} image ({info} "
                f"{'is ' + available[info] if info in available else 'is not in the bag'}); pass "
                f"--topics {role}_info=/topic. Topics in the bag: {listing}"
            )
    if "depth" not in roles:
        ns = roles["left"].removesuffix("/compressed").rsplit("/", 2)[0] + "/"
        for pat in depth_patterns:
            if available.get(ns + pat) == ros_msgs.IMAGE:
                roles["depth"] = ns + pat
                break
    if roles.get("depth") == "":
        roles.pop("depth")
    elif "depth" in roles and available.get(roles["depth"]) != ros_msgs.IMAGE:
        raise BagTopicError(
            f"{where}: depth topic {roles['depth']} is not a sensor_msgs/msg/Image in the bag: {listing}"
        )
    return roles


def _is_rectified(info: dict[str, Any]) -> bool:
    return bool(np.allclose(info["D"], 0) and np.allclose(info["R"], np.eye(3), atol=1e-9))


def camera_from_infos(left: dict[str, Any], right: dict[str, Any], where: str) -> StereoCamera:
    """The rectified camera from the two projection matrices (P[0,3] of the right = -fx * baseline)."""
    Pl, Pr = left["P"], right["P"]
    if left["size"] != right["size"]:
        raise ValueError(
            f"{where}: left camera_info is {left['size']}, right is {right['size']}; they must match"
        )
    if Pl[0, 0] <= 0:
        raise ValueError(f"{where}: left camera_info has no projection matrix P (P[0,0] = {Pl[0, 0]})")
    baseline = -float(Pr[0, 3]) / float(Pr[0, 0])
    if not baseline > 0:
        raise ValueError(
            f"{where}: right camera_info P[0,3] = {Pr[0, 3]} carries no positive baseline (expected -fx * baseline); "
            "is it the right camera of the pair?"
        )
    w, h = left["size"]
    return StereoCamera(
        fx=float(Pl[0, 0]),
        fy=float(Pl[1, 1]),
        cx=float(Pl[0, 2]),
        cy=float(Pl[1, 2]),
        baseline_m=baseline,
        width=w,
        height=h,
        doffs=float(Pr[0, 2] - Pl[0, 2]),
    )


def rectify_maps(left: dict[str, Any], right: dict[str, Any]) -> tuple[np.ndarray, ...]:
    """Remap tables from the infos' own K, D, R, P (what ROS image_proc does), raw pixel -> rectified."""
    maps: list[np.ndarray] = []
    for info in (left, right):
        if info["model"] == "equidistant":
            mx, my = cv2.fisheye.initUndistortRectifyMap(
                info["K"], info["D"][:4], info["R"], info["P"][:, :3], info["size"], cv2.CV_32FC1
            )
        else:
            mx, my = cv2.initUndistortRectifyMap(
                info["K"], info["D"], info["R"], info["P"][:, :3], info["size"], cv2.CV_32FC1
            )
        maps += [mx, my]
    return tuple(maps)


def _is_librealsense(topics: dict[str, str]) -> bool:
    return any(t.startswith("/device_0/") for t in topics)


class BagSource:
    """A recorded stereo stream from a ROS bag (delivers every paired frame in stamp order)."""

    is_live = False

    def __init__(self, config: BagConfig) -> None:
        self.config = config
        self.path = Path(config.path)
        if not self.path.exists():
            raise FileNotFoundError(f"bag not found: {self.path}")
        highlevel = require_extra("rosbags.highlevel", "ros", "the ROS bag source")
        self._reader = highlevel.AnyReader([self.path], default_typestore=ros_msgs.typestore())
        try:
            self._reader.open()
        except Exception as err:
            raise ValueError(f"{self.path}: not a readable ROS bag ({type(err).__name__}: {err})") from err
        self.available = {c.topic: c.msgtype for c in self._reader.connections}
        try:
            self.roles = detect_topics(self.available, parse_topics(config.topics), str(self.path))
            if not config.use_depth:
                self.roles.pop("depth", None)
            left_info, right_info = self._first_infos()
        except BagTopicError as err:
            self._reader.close()
            err.available = self.available
            raise
        rectify = (
            config.rectify
            if config.rectify is not None
            else not (_is_rectified(left_info) and _is_rectified(right_info))
        )
        self.rectified_input = not rectify
        self.camera = camera_from_infos(left_info, right_info, str(self.path))
        self._maps = rectify_maps(left_info, right_info) if rectify else None
        self.dropped = 0
        """Left, right or depth images without a partner within the tolerance."""
        self.dropped_by_role: dict[str, int] = {"left": 0, "right": 0, "depth": 0}

    def _connections(self, *roles: str) -> list[Any]:
        topics = {self.roles[r] for r in roles if r in self.roles}
        return [c for c in self._reader.connections if c.topic in topics]

    def _first_infos(self) -> tuple[dict[str, Any], dict[str, Any]]:
        found: dict[str, dict[str, Any]] = {}
        for conn, _t, raw in self._reader.messages(connections=self._connections("left_info", "right_info")):
            role = "left_info" if conn.topic == self.roles["left_info"] else "right_info"
            found.setdefault(role, ros_msgs.info_matrices(self._reader.deserialize(raw, conn.msgtype)))
            if conn.topic == self.roles["left_info"] == self.roles["right_info"]:
                found.setdefault("right_info", found["left_info"])
            if len(found) == 2:
                break
        missing = [r for r in ("left_info", "right_info") if r not in found]
        if missing:
            raise BagTopicError(f"{self.path}: {', '.join(self.roles[r] for r in missing)} has no messages")
        return found["left_info"], found["right_info"]

    # ---- pairing --------------------------------------------------------------------------------
    def _messages(self) -> Iterator[tuple[str, float, Any]]:
        by_topic = {self.roles[r]: r for r in ("left", "right", "depth") if r in self.roles}
        for conn, _t, raw in self._reader.messages(connections=self._connections(*by_topic.values())):
            msg = self._reader.deserialize(raw, conn.msgtype)
            yield by_topic[conn.topic], ros_msgs.stamp_of(msg.header), msg

    def _pairs(self) -> Iterator[tuple[float, Any, Any, Any | None]]:
        """(stamp, left, right, depth or None) in stamp order; drops counted per role."""
        tol = self.config.tolerance_s
        q: dict[str, collections.deque[tuple[float, Any]]] = {
            r: collections.deque() for r in ("left", "right", "depth")
        }
        ready: collections.deque[tuple[float, Any, Any]] = collections.deque()
        has_depth = "depth" in self.roles
        depth_seen = -np.inf

        def drop(role: str) -> None:
            q[role].popleft()
            self.dropped += 1
            self.dropped_by_role[role] += 1

        def match_lr() -> None:
            L, R = q["left"], q["right"]
            while L and R:
                dt = L[0][0] - R[0][0]
                if abs(dt) <= tol:
                    (ts, lm), (_, rm) = L.popleft(), R.popleft()
                    ready.append((ts, lm, rm))
                else:
                    drop("left" if dt < 0 else "right")  # per-topic stamps rise: the older one has no partner

        def flush(final: bool) -> Iterator[tuple[float, Any, Any, Any | None]]:
            while ready and (final or not has_depth or depth_seen > ready[0][0] + tol):
                ts, lm, rm = ready.popleft()
                D = q["depth"]
                while D and D[0][0] < ts - tol:
                    drop("depth")
                dm = None
                if D and abs(D[0][0] - ts) <= tol:
                    dm = D.popleft()[1]
                yield ts, lm, rm, dm

        for role, ts, msg in self._messages():
            q[role].append((ts, msg))
            if role == "depth":
                depth_seen = max(depth_seen, ts)
            else:
                match_lr()
            yield from flush(final=False)
        yield from flush(final=True)
        for role in ("left", "right", "depth"):
            while q[role]:
                drop(role)

    def _to_frame(self, index: int, ts: float, lm: Any, rm: Any, dm: Any | None) -> StereoFrame:
        left, right = ros_msgs.image_to_rgb(lm), ros_msgs.image_to_rgb(rm)
        size = (self.camera.height, self.camera.width)
        for role, img in (("left", left), ("right", right)):
            if img.shape[:2] != size:
                raise ValueError(
                    f"{self.path}: {self.roles[role]} image is {img.shape[1]}x{img.shape[0]}, its camera_info says "
                    f"{self.camera.width}x{self.camera.height}"
                )
        if self._maps is not None:
            lx, ly, rx, ry = self._maps
            left = cv2.remap(left, lx, ly, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            right = cv2.remap(right, rx, ry, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        depth = None
        if dm is not None:
            depth = ros_msgs.depth_to_metres(dm)
            if depth.shape != size:
                raise ValueError(
                    f"{self.path}: depth {self.roles['depth']} is {depth.shape[1]}x{depth.shape[0]}, the left image "
                    f"{self.camera.width}x{self.camera.height}; record depth registered to the left camera or pass "
                    "--topics depth= to ignore it"
                )
        return StereoFrame(left, right, self.camera, index=index, timestamp=ts, depth=depth)

    def __iter__(self) -> Iterator[StereoFrame]:
        for i, (ts, lm, rm, dm) in enumerate(self._pairs()):
            yield self._to_frame(i, ts, lm, rm, dm)

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> BagSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_bag(path: str | Path) -> bool:
    """A ROS bag path: .mcap / .bag / .db3 file, or a rosbag2 folder (metadata.yaml)."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    return p.suffix.lower() in (".mcap", ".bag", ".db3")


def open_bag(arg: str, **options: Any) -> Any:
    """Source factory: ``take.mcap``, ``bag_dir/``, ``take.bag`` (+ topics=, tolerance_s=, rectify=, use_depth=).

    A librealsense recording (topics under ``/device_0/``) goes to the RealSense SDK backend instead.
    """
    known = {"topics", "tolerance_s", "rectify", "use_depth"}
    bag_opts = {k: v for k, v in options.items() if k in known}
    unknown = sorted(set(options) - known)
    if unknown:
        raise ValueError(f"bag source {arg!r}: unknown option(s) {unknown}; valid: {sorted(known)}")
    if isinstance(bag_opts.get("tolerance_s"), str):
        bag_opts["tolerance_s"] = float(bag_opts["tolerance_s"])
    try:
        return BagSource(BagConfig(path=arg, **bag_opts))
    except BagTopicError as err:
        if not _is_librealsense(err.available):
            raise
    from stereotrack.sources.realsense import open_realsense

    return open_realsense(arg)


register(
    "source",
    "bag",
    open_bag,
    help="ROS bag: rosbag2 folder, .mcap, .db3 or ROS 1 .bag (ZED / RealSense topics)",
    extra="ros",
    config=BagConfig,
)
