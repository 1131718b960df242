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

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from stereotrack import ros_codec
from stereotrack.config import Range
from stereotrack.frame import StereoFrame
from stereotrack.registry import register, require_extra
from stereotrack.sources.stereo_sync import FrameBuilder, StereoSync

IMAGE_TYPES = (ros_codec.IMAGE, ros_codec.COMPRESSED)
ROLES = ("left", "right", "left_info", "right_info", "depth")

# (layout, left image pattern, right image = left with this substitution, depth patterns in preference order)
LAYOUTS: tuple[tuple[str, str, tuple[str, str], tuple[str, ...]], ...] = (
    # ZED ROS 2 wrapper; since 2025-10 (wrapper 5.x) left/color/rect/image etc. replace left/image_rect_color.
    ("zed", r"(.*/)left/color/rect/image(/compressed)?$", ("left/", "right/"), ("depth/depth_registered",)),
    ("zed", r"(.*/)left/image_rect_color(/compressed)?$", ("left/", "right/"), ("depth/depth_registered",)),
    ("zed", r"(.*/)left/gray/rect/image(/compressed)?$", ("left/", "right/"), ("depth/depth_registered",)),
    ("zed", r"(.*/)left/image_rect_gray(/compressed)?$", ("left/", "right/"), ("depth/depth_registered",)),
    ("zed-raw", r"(.*/)left/color/raw/image(/compressed)?$", ("left/", "right/"), ()),
    ("zed-raw", r"(.*/)left_raw/image_raw_color(/compressed)?$", ("left_raw/", "right_raw/"), ()),
    ("zed-raw", r"(.*/)left_raw/image_raw_gray(/compressed)?$", ("left_raw/", "right_raw/"), ()),
    (
        "realsense",
        r"(.*/)infra1/image_rect_raw(/compressed)?$",
        ("infra1/", "infra2/"),
        ("aligned_depth_to_infra1/image_raw", "depth/image_rect_raw"),
    ),
)


def _layout_of(topic: str) -> tuple[str, tuple[str, str], tuple[str, ...]] | None:
    """(camera namespace, left->right substitution, depth topics) of a known left image topic."""
    for _name, pattern, sub, depths in LAYOUTS:
        m = re.match(pattern, topic)
        if m:
            return m.group(1), sub, depths
    return None


_EXPECTED = (
    "expected left/right sensor_msgs/msg/Image or CompressedImage + sensor_msgs/msg/CameraInfo: ZED ROS 2 "
    "wrapper <ns>/left/image_rect_color, <ns>/right/image_rect_color, <ns>/left/camera_info, "
    "<ns>/right/camera_info (+ <ns>/depth/depth_registered 32FC1), or since wrapper 5.x <ns>/left/color/rect/image "
    "and <ns>/left/color/rect/camera_info; realsense2_camera <ns>/infra1/image_rect_raw, "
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
    tolerance_s: Annotated[float, Range(ge=0, le=10)] = 0.005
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


def info_topic_of(image_topic: str) -> str:
    """The sibling camera_info of an image topic (image_transport's ``/compressed`` stripped first)."""
    base = image_topic.removesuffix("/compressed")
    return base.rsplit("/", 1)[0] + "/camera_info"


def detect_topics(available: dict[str, str], given: dict[str, str], where: str) -> dict[str, str]:
    """Role -> topic from the bag's {topic: msgtype}; raises BagTopicError listing the topics when none fit."""
    listing = "; ".join(f"{t} [{m}]" for t, m in sorted(available.items())) or "(no topics)"
    roles = dict(given)
    if "left" not in roles:
        for _name, pattern, _sub, _depths in LAYOUTS:
            hits = sorted(t for t, m in available.items() if m in IMAGE_TYPES and re.match(pattern, t))
            if hits:  # uncompressed before /compressed
                roles["left"] = min(hits, key=lambda t: (t.endswith("/compressed"), t))
                break
    if "left" not in roles:
        raise BagTopicError(f"{where}: no usable left image topic. Topics in the bag: {listing}. {_EXPECTED}")
    layout = _layout_of(roles["left"])
    if "right" not in roles and layout is not None:
        ns, (a, b), _ = layout
        roles["right"] = ns + roles["left"][len(ns) :].replace(
            a, b, 1
        )  # the camera's segment, not the namespace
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
        info = roles.setdefault(f"{role}_info", info_topic_of(topic))
        if available.get(info) != ros_codec.CAMERA_INFO:
            raise BagTopicError(
                f"{where}: no sensor_msgs/msg/CameraInfo for the {role} image ({info} "
                f"{'is ' + available[info] if info in available else 'is not in the bag'}); pass "
                f"--topics {role}_info=/topic. Topics in the bag: {listing}"
            )
    if "depth" not in roles and layout is not None:
        ns, _, depth_topics = layout
        for name in depth_topics:
            if available.get(ns + name) == ros_codec.IMAGE:
                roles["depth"] = ns + name
                break
    if roles.get("depth") == "":
        roles.pop("depth")
    elif "depth" in roles and available.get(roles["depth"]) != ros_codec.IMAGE:
        raise BagTopicError(
            f"{where}: depth topic {roles['depth']} is not a sensor_msgs/msg/Image in the bag: {listing}"
        )
    return roles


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
        self._reader = highlevel.AnyReader([self.path], default_typestore=ros_codec.typestore())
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
        self._build = FrameBuilder.from_infos(
            left_info, right_info, config.rectify, self.roles, str(self.path)
        )
        self.camera = self._build.camera
        self.rectified_input = self._build.maps is None
        self._sync = StereoSync(config.tolerance_s, has_depth="depth" in self.roles)

    def _connections(self, *roles: str) -> list[Any]:
        topics = {self.roles[r] for r in roles if r in self.roles}
        return [c for c in self._reader.connections if c.topic in topics]

    def _first_infos(self) -> tuple[dict[str, Any], dict[str, Any]]:
        found: dict[str, dict[str, Any]] = {}
        for conn, _t, raw in self._reader.messages(connections=self._connections("left_info", "right_info")):
            role = "left_info" if conn.topic == self.roles["left_info"] else "right_info"
            found.setdefault(role, ros_codec.info_matrices(self._reader.deserialize(raw, conn.msgtype)))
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
            yield by_topic[conn.topic], ros_codec.stamp_of(msg.header), msg

    def __iter__(self) -> Iterator[StereoFrame]:
        sync = StereoSync(self.config.tolerance_s, has_depth="depth" in self.roles)
        self._sync = sync
        index = 0
        for role, ts, msg in self._messages():
            for pair in sync.push(role, ts, msg):
                yield self._build(index, pair)
                index += 1
        for pair in sync.finish():
            yield self._build(index, pair)
            index += 1

    @property
    def dropped(self) -> int:
        """Left, right or depth images without a partner within the tolerance (so far)."""
        return self._sync.dropped_total

    @property
    def dropped_by_role(self) -> dict[str, int]:
        return dict(self._sync.dropped)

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


def _as_bool(name: str, value: Any) -> bool | None:
    if value is None or isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("auto", "none", ""):
        return None
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"bag source option {name}={value!r}: use true, false (or auto)")


def open_bag(arg: str, **options: Any) -> Any:
    """Source factory: ``take.mcap``, ``bag_dir/``, ``take.bag`` (+ topics=, tolerance_s=, rectify=, use_depth=).

    A librealsense recording (topics under ``/device_0/``) goes to the RealSense SDK backend instead,
    with the options that are not the bag source's.
    """
    known = {"topics", "tolerance_s", "rectify", "use_depth"}
    bag_opts = {k: v for k, v in options.items() if k in known}
    other = {k: v for k, v in options.items() if k not in known}
    if "tolerance_s" in bag_opts:
        bag_opts["tolerance_s"] = float(bag_opts["tolerance_s"])
    for name in ("rectify", "use_depth"):
        if name in bag_opts:
            bag_opts[name] = _as_bool(name, bag_opts[name])
    if bag_opts.get("use_depth") is None:
        bag_opts.pop("use_depth", None)
    try:
        source = BagSource(BagConfig(path=arg, **bag_opts))
    except BagTopicError as err:
        if not _is_librealsense(err.available):
            raise
        from stereotrack.sources.realsense import open_realsense

        return open_realsense(arg, **other)
    if other:
        source.close()
        raise ValueError(f"bag source {arg!r}: unknown option(s) {sorted(other)}; valid: {sorted(known)}")
    return source


register(
    "source",
    "bag",
    open_bag,
    help="ROS bag: rosbag2 folder, .mcap, .db3 or ROS 1 .bag (ZED / RealSense topics)",
    extra="ros",
    config=BagConfig,
    suffixes=(".mcap", ".bag", ".db3"),  # librealsense's own .bag/.db3 are handed on to `realsense`
)
