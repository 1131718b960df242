"""Annotated video: each frame drawn by ``sinks.overlay.annotate``, written to a video file that stays
playable when the process dies (PyAV: fragmented MP4, Matroska or MPEG-TS)."""

from __future__ import annotations

import contextlib
import errno
import math
import os
import time
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from stereotrack.frame import FrameResult
from stereotrack.registry import register, require_extra
from stereotrack.safe_io import OutputError, describe_os_error, make_dirs, require_parent
from stereotrack.sinks.overlay import (
    PALETTE,
    RangeSmoother,
    annotate,
    colour_of,
    colourise_depth,
    depth_range,
)

__all__ = ["PALETTE", "VideoSink", "annotate", "colour_of", "colourise_depth", "depth_range"]

_FORMATS = {".mp4": "mp4", ".m4v": "mp4", ".mov": "mp4", ".mkv": "matroska", ".ts": "mpegts"}
_CONTAINER_OPTIONS = {
    # Fragmented MP4: a fragment per frame after an empty moov, so a killed process leaves a playable
    # file (a plain MP4 writes its index, the moov atom, only when closed). The muxer emits a frame's
    # fragment when the next frame arrives: a kill loses at most the last frame.
    "mp4": {"movflags": "frag_keyframe+empty_moov+default_base_moof+frag_every_frame"},
    "matroska": {"live": "1"},
    "mpegts": {},  # every packet goes out as it is muxed: a kill loses nothing
}


@register("sink", "video", help="annotated MP4 (masks, ids, depth)")
class VideoSink:
    """Writes ``annotate`` frames to a video that stays playable when the process dies (PyAV).

    The container follows the suffix: .mp4/.m4v/.mov fragmented MP4 (H.264), .mkv Matroska, .ts
    MPEG-TS; every packet is flushed to the file as it is muxed. The file is opened without
    following a symlink, only in a folder that exists.
    """

    def __init__(
        self, path: str | Path, fps: float = 15.0, with_depth: bool = True, out_root: str | Path | None = None
    ) -> None:
        self.path = Path(path)
        self.out_root = None if out_root is None else Path(out_root)
        fmt = _FORMATS.get(self.path.suffix.lower())
        if fmt is None:
            raise ValueError(
                f"--video {self.path}: unknown video suffix {self.path.suffix!r}; use one of {sorted(_FORMATS)}"
            )
        if not (math.isfinite(fps) and 0 < fps <= 1000):
            raise ValueError(f"video fps must be in (0, 1000], got {fps}")
        if not self._inside_out_root():
            require_parent(self.path, "--video")  # up front: a wrong path fails before the first frame
        self.format = fmt
        self.fps, self.with_depth = fps, with_depth
        self._container: Any = None
        self._stream: Any = None
        self._file: Any = None
        self._good = 0
        self._size: tuple[int, int] | None = None
        self.frames = 0
        self._failed = False
        self._last: float | None = None
        self._rate = float("nan")
        self._z_range: tuple[float, float] | None = None
        self._ranges = RangeSmoother()

    def _inside_out_root(self) -> bool:
        """A video inside the run folder (``--out``) may create its folders there, nowhere else."""
        if self.out_root is None:
            return False
        return self.out_root.resolve() in self.path.parent.resolve().parents or (
            self.out_root.resolve() == self.path.parent.resolve()
        )

    def _open(self, w: int, h: int) -> None:
        av = require_extra("av", "video", "--video")
        if self.out_root is not None and self._inside_out_root():
            make_dirs(self.out_root, str(self.path.parent.relative_to(self.out_root)))
        else:
            require_parent(self.path, "--video")
        flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0)
        try:
            fd = os.open(self.path, flags, 0o644)
        except OSError as err:
            raise OutputError(err.errno, f"--video {self.path}: {describe_os_error(err, self.path)}") from err
        self._file = open(fd, "wb", buffering=0)  # noqa: SIM115 -- closed in close()
        self._container = av.open(
            self._file,
            "w",
            format=self.format,
            options={**_CONTAINER_OPTIONS[self.format], "flush_packets": "1"},
        )
        codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
        opts = {"tune": "zerolatency", "preset": "veryfast", "crf": "23"} if codec == "libx264" else {}
        self._stream = self._container.add_stream(
            codec, rate=Fraction(self.fps).limit_denominator(1001), options=opts
        )
        self._stream.width, self._stream.height, self._stream.pix_fmt = w, h, "yuv420p"
        self._size = (w, h)

    def write(self, result: FrameResult) -> None:
        now = time.perf_counter()
        if self._last is not None:
            inst = 1.0 / max(now - self._last, 1e-9)
            self._rate = inst if not math.isfinite(self._rate) else 0.8 * self._rate + 0.2 * inst
        self._last = now
        if result.depth is not None:  # smoothed display range: no colour flicker between frames
            self._z_range = self._ranges.update(result.depth)
        img = annotate(result, self._rate, self.with_depth, self._z_range)
        h, w = img.shape[:2]
        if self._container is None:
            self._open(w + w % 2, h + h % 2)  # 4:2:0 chroma needs even sides
        assert self._size is not None
        if (w + w % 2, h + h % 2) != self._size:
            raise ValueError(
                f"--video {self.path}: frame {result.index} is {w}x{h}, the video is {self._size}"
            )
        if w % 2 or h % 2:
            img = np.pad(img, ((0, h % 2), (0, w % 2), (0, 0)))
        import av

        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
        frame.pts = self.frames
        try:
            for packet in self._stream.encode(frame):
                self._container.mux(packet)
        except OSError as err:
            self._failed = True
            self._cut_torn_tail()
            raise OutputError(
                err.errno or errno.EIO, f"--video {self.path}: {describe_os_error(err, self.path)}"
            ) from err
        self.frames += 1
        self._good = self._file.tell()  # everything up to here is whole packets

    def _cut_torn_tail(self) -> None:
        """After a failed write (full disk) drop the partial packet, so the file ends on a whole one."""
        with contextlib.suppress(OSError, ValueError):
            self._file.truncate(self._good)

    def close(self) -> None:
        if self._container is None:
            return
        container, self._container = self._container, None
        if self._failed:  # nothing more goes out after a failed write: the file ends on whole packets
            self._file.close()
            with contextlib.suppress(Exception):
                container.close()
            return
        try:
            for packet in self._stream.encode():
                container.mux(packet)
            container.close()
        except OSError as err:
            with contextlib.suppress(Exception):
                container.close()
            self._cut_torn_tail()
            if not self._failed:  # fragments already out stay playable; say the end is missing
                raise OutputError(
                    err.errno or errno.EIO,
                    f"--video {self.path}: finishing the video failed ({describe_os_error(err, self.path)}); "
                    f"the first {self.frames - 1} frames play",
                ) from err
        finally:
            self._file.close()
