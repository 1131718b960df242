"""The Source protocol: anything that yields rectified StereoFrames."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Protocol, runtime_checkable

from stereotrack.camera import StereoCamera
from stereotrack.frame import StereoFrame


@runtime_checkable
class Source(Protocol):
    """A stream of rectified stereo frames.

    Live sources (cameras) drop stale frames and set ``is_live``; recorded sources deliver every
    frame in order and know their length.
    """

    camera: StereoCamera
    is_live: bool

    def __iter__(self) -> Iterator[StereoFrame]: ...

    def close(self) -> None: ...


SOURCES: dict[str, Callable[..., Source]] = {}
"""Source backends by scheme name (``synth``, ``zed``, ...); a bare path is a recording folder."""


def register_source(name: str) -> Callable[[Callable[..., Source]], Callable[..., Source]]:
    def deco(factory: Callable[..., Source]) -> Callable[..., Source]:
        SOURCES[name] = factory
        return factory

    return deco


# Scheme -> "module:factory"; imported only when used so optional SDKs stay optional.
_LAZY_SOURCES = {
    "synth": "stereotrack.sources.synthetic:SyntheticSource.from_spec",
    "zed": "stereotrack.sources.zed:open_zed",  # zed: (first camera), zed:SERIAL, zed:FILE.svo2
    "realsense": "stereotrack.sources.realsense:open_realsense",  # realsense:, realsense:SERIAL, realsense:FILE.db3
    "uvc": "stereotrack.sources.stereo_video:open_stereo_video",  # uvc:0, uvc:/dev/video0, uvc:0,1 (+ calib=)
    "video": "stereotrack.sources.stereo_video:open_stereo_video",  # video:FILE or video:LEFT,RIGHT (+ calib=)
}
# Recorded files by suffix -> scheme (a bare path with one of these suffixes needs no scheme).
_FILE_SUFFIXES = {
    ".svo": "zed",
    ".svo2": "zed",
    ".bag": "realsense",
    ".db3": "realsense",
    **{s: "video" for s in (".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v")},
}


def open_source(spec: str, **options: object) -> Source:
    """Open a source from a CLI-style spec: a recording folder, or ``scheme:argument``.

    Examples: ``runs/rec1`` (recording folder), ``synth:fruit-1`` (synthetic scenario), ``zed:`` /
    ``zed:12345678`` / ``cap.svo2`` (ZED SDK), ``realsense:`` / ``rec.db3`` / ``rec.bag`` (RealSense),
    ``uvc:0`` + ``calib=SN123.conf`` (side-by-side UVC device), ``video.mkv`` + ``calib=stereo.yaml``
    (side-by-side video), ``left.mp4,right.mp4`` + ``calib=...`` (two files).
    """
    import importlib
    from pathlib import Path

    scheme, sep, arg = spec.partition(":")
    if not (sep and (scheme in SOURCES or scheme in _LAZY_SOURCES)):
        # "left.mp4,right.mp4" is a pair of files; the suffix of the first one picks the backend.
        suffix = Path(spec.split(",", 1)[0]).suffix.lower()
        if suffix in _FILE_SUFFIXES and not Path(spec).is_dir():
            scheme, sep, arg = _FILE_SUFFIXES[suffix], ":", spec
    if sep and (scheme in SOURCES or scheme in _LAZY_SOURCES):
        if scheme not in SOURCES:
            module, _, attr = _LAZY_SOURCES[scheme].partition(":")
            obj: object = importlib.import_module(module)
            for part in attr.split("."):
                obj = getattr(obj, part)
            return obj(arg, **options)  # type: ignore[operator]
        return SOURCES[scheme](arg, **options)
    path = Path(spec)
    if path.is_dir():
        from stereotrack.sources.recording import RecordingSource

        return RecordingSource(path, **options)  # type: ignore[arg-type]
    known = sorted(set(SOURCES) | set(_LAZY_SOURCES))
    raise FileNotFoundError(
        f"source {spec!r}: not a recording folder and not a known scheme; use a folder written by "
        f"`stereotrack synth`/`record`, or one of {[k + ':...' for k in known]}"
    )
