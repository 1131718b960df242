"""Annotated video: each frame drawn by ``sinks.overlay.annotate``, written to a video file."""

from __future__ import annotations

import math
import time
from pathlib import Path

import cv2

from stereotrack.frame import FrameResult
from stereotrack.sinks.overlay import (
    PALETTE,
    RangeSmoother,
    annotate,
    colour_of,
    colourise_depth,
    depth_range,
)

__all__ = ["PALETTE", "VideoSink", "annotate", "colour_of", "colourise_depth", "depth_range"]


class VideoSink:
    """Writes ``annotate`` frames to an MP4 (OpenCV's bundled FFmpeg, codec mp4v)."""

    def __init__(self, path: str | Path, fps: float = 15.0, with_depth: bool = True) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps, self.with_depth = fps, with_depth
        self._writer: cv2.VideoWriter | None = None
        self._last: float | None = None
        self._rate = float("nan")
        self._z_range: tuple[float, float] | None = None
        self._ranges = RangeSmoother()

    def write(self, result: FrameResult) -> None:
        now = time.perf_counter()
        if self._last is not None:
            inst = 1.0 / max(now - self._last, 1e-9)
            self._rate = inst if not math.isfinite(self._rate) else 0.8 * self._rate + 0.2 * inst
        self._last = now
        if result.depth is not None:  # smoothed display range: no colour flicker between frames
            self._z_range = self._ranges.update(result.depth)
        img = annotate(result, self._rate, self.with_depth, self._z_range)
        if self._writer is None:
            h, w = img.shape[:2]
            self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self._writer.isOpened():
                raise OSError(f"could not open {self.path} for writing (OpenCV without FFmpeg?)")
        self._writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
