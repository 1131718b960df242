"""Annotated video: masks, ids, labels, depth and 3-D position per object, FPS, colour-mapped depth."""

from __future__ import annotations

import math
import time
from pathlib import Path

import cv2
import numpy as np

from stereotrack.frame import FrameResult

# Distinct, colour-blind-friendly colours (Okabe-Ito + extras), RGB.
PALETTE = np.array(
    [
        (230, 159, 0),
        (86, 180, 233),
        (0, 158, 115),
        (240, 228, 66),
        (0, 114, 178),
        (213, 94, 0),
        (204, 121, 167),
        (255, 255, 255),
        (148, 103, 189),
        (140, 86, 75),
    ],
    dtype=np.uint8,
)


def colour_of(obj_id: int) -> tuple[int, int, int]:
    c = PALETTE[(int(obj_id) - 1) % len(PALETTE)]
    return int(c[0]), int(c[1]), int(c[2])


def depth_range(depth: np.ndarray) -> tuple[float, float]:
    """Robust display range of a depth map (2nd-98th percentile of the valid pixels)."""
    valid = depth[np.isfinite(depth)]
    if valid.size < 10:
        return 0.15, 1.5
    lo, hi = np.percentile(valid[:: max(1, valid.size // 20000)], [2, 98])
    return float(lo), float(max(hi, lo + 0.05))


def colourise_depth(depth: np.ndarray, z_min: float | None = None, z_max: float | None = None) -> np.ndarray:
    """Turbo colour map of metric depth (near = red, far = blue), unknown = black. RGB uint8."""
    if z_min is None or z_max is None:
        z_min, z_max = depth_range(depth)
    scaled = np.clip((z_max - np.nan_to_num(depth, nan=z_max)) / (z_max - z_min), 0, 1)
    img = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    img[~np.isfinite(depth)] = 0
    return img


def _text(
    img: np.ndarray, text: str, org: tuple[int, int], colour: tuple[int, int, int], scale: float
) -> None:
    thick = max(1, round(scale * 2))
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 2, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, thick, cv2.LINE_AA)


def annotate(
    result: FrameResult,
    fps: float | None = None,
    with_depth: bool = True,
    z_range: tuple[float, float] | None = None,
) -> np.ndarray:
    """The left image with masks, contours and per-object text; depth colour map beside it. RGB uint8."""
    if result.frame is None:
        raise ValueError("annotate needs FrameResult.frame (the input image); keep frames for drawing sinks")
    img = result.frame.left.copy()
    _h, w = img.shape[:2]
    scale = max(0.4, w / 1600)
    if result.masks is not None and len(result):
        overlay = img.copy()
        for obj_id, mask in zip(result.ids, result.masks, strict=True):
            overlay[mask] = colour_of(obj_id)
        img = cv2.addWeighted(overlay, 0.45, img, 0.55, 0)
        for obj in result.objects():
            if not obj.mask.any():
                continue
            colour = colour_of(obj.id)
            contours, _ = cv2.findContours(
                obj.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
            )
            cv2.drawContours(img, contours, -1, colour, max(1, round(scale * 2)))
            x0, y0 = int(obj.bbox_xyxy[0]), int(obj.bbox_xyxy[1])
            lines = [f"{obj.id} {obj.label}".strip()]
            if math.isfinite(obj.depth_median_m):
                lines.append(f"z {obj.depth_median_m:.3f} m")
            if np.isfinite(obj.centroid_m).all():
                x, y, z = obj.centroid_m
                lines.append(f"({x:+.3f},{y:+.3f},{z:.3f})")
            step = int(22 * scale / 0.5)
            y_text = max(step, y0 - step * (len(lines) - 1) - 4)
            for i, line in enumerate(lines):
                _text(img, line, (x0, y_text + i * step), colour, scale)
    status = f"frame {result.index}"
    if fps is not None and math.isfinite(fps):
        status += f"  {fps:.1f} FPS"
    _text(img, status, (8, int(28 * scale / 0.5)), (255, 255, 255), scale)
    if with_depth and result.depth is not None:
        lo, hi = z_range if z_range is not None else depth_range(result.depth)
        img = np.concatenate([img, colourise_depth(result.depth, lo, hi)], axis=1)
    return img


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

    def write(self, result: FrameResult) -> None:
        now = time.perf_counter()
        if self._last is not None:
            inst = 1.0 / max(now - self._last, 1e-9)
            self._rate = inst if not math.isfinite(self._rate) else 0.8 * self._rate + 0.2 * inst
        self._last = now
        if result.depth is not None:  # smoothed display range: no colour flicker between frames
            lo, hi = depth_range(result.depth)
            old = self._z_range or (lo, hi)
            self._z_range = (0.8 * old[0] + 0.2 * lo, 0.8 * old[1] + 0.2 * hi)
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
