"""The Source protocol (anything that yields rectified StereoFrames) and ``open_source``.

Backends register by scheme in their own module (``register("source", "zed", ..., suffixes=(".svo2",))``);
a bare path with a registered suffix opens with that backend, a folder is a recording.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

from stereotrack import registry
from stereotrack.camera import StereoCamera
from stereotrack.frame import StereoFrame


@dataclass
class CaptureStats:
    """What a source counted while capturing (live sources fill it; recordings report zeros)."""

    captured: int = 0
    """Frames read from the device or file."""
    delivered: int = 0
    """Frames handed to the consumer."""
    dropped: int = 0
    """Frames the source discarded because the consumer was slower than the camera."""


@runtime_checkable
class Source(Protocol):
    """A stream of rectified stereo frames.

    Live sources (cameras) drop stale frames and set ``is_live``; recorded sources deliver every
    frame in order and know their length. Capture counts are read with :func:`capture_stats`.
    """

    camera: StereoCamera
    is_live: bool

    def __iter__(self) -> Iterator[StereoFrame]: ...

    def close(self) -> None: ...


def capture_stats(source: object) -> CaptureStats:
    """A source's capture counts: ``source.stats`` (live sources, object or dict) or ``source.dropped``."""
    stats = getattr(source, "stats", None)
    if isinstance(stats, dict):
        get = stats.get
    elif stats is not None:

        def get(key: str, default: object = 0) -> object:
            return getattr(stats, key, default)

    else:

        def get(key: str, default: object = 0) -> object:
            return getattr(source, key, default)

    def num(key: str) -> int:
        value = get(key, 0)
        return int(value) if isinstance(value, (int, float)) else 0

    return CaptureStats(captured=num("captured"), delivered=num("delivered"), dropped=num("dropped"))


def open_source(spec: str, **options: object) -> Source:
    """Open a source from a CLI-style spec: a recording folder, or ``scheme:argument``.

    Examples: ``runs/rec1`` (recording folder), ``synth:fruit-1`` (synthetic scenario), ``zed:`` /
    ``zed:12345678`` / ``cap.svo2`` (ZED SDK), ``realsense:`` (RealSense), ``take.mcap`` / ``bag_dir/`` /
    ``take.bag`` / ``take.db3`` (ROS bags; librealsense recordings go on to RealSense),
    ``uvc:0`` + ``calib=SN123.conf`` (side-by-side UVC device), ``video.mkv`` + ``calib=stereo.yaml``
    (side-by-side video), ``left.mp4,right.mp4`` + ``calib=...`` (two files).
    """
    known = registry.names("source")
    scheme, sep, arg = spec.partition(":")
    if sep and scheme in known:
        return registry.create("source", scheme, arg, **options)
    path = Path(spec)
    if path.is_dir():
        if (path / "metadata.yaml").is_file():  # a rosbag2 folder
            return registry.create("source", "bag", spec, **options)
        return registry.create("source", "recording", path, **options)
    # "left.mp4,right.mp4" is a pair of files; the suffix of the first one picks the backend.
    entry = registry.by_suffix("source", Path(spec.split(",", 1)[0]).suffix)
    if entry is not None:
        return entry.load()(spec, **options)
    if not sep or len(scheme) <= 1:  # a path (C:\\... included), not a scheme
        raise FileNotFoundError(
            f"source {spec!r} does not exist; give a recording folder (written by `stereotrack synth` or "
            f"`record`), a file ({', '.join(sorted({x for e in registry.entries('source') for x in e.suffixes}))}) or one of "
            f"{[k + ':...' for k in known if k != 'recording']}"
        )
    raise FileNotFoundError(
        f"source {spec!r}: not a recording folder and not a known scheme; use a folder written by "
        f"`stereotrack synth`/`record`, or one of {[k + ':...' for k in known if k != 'recording']}"
    )
