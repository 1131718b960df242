"""Drawing one annotated frame: masks, contours, non-overlapping labels, a colour-mapped depth panel.

Used by the video, window and viewer sinks. Text is rasterised once and its black outline is that
same raster dilated, so outline and fill cannot drift apart (OpenCV 5's Hershey glyphs change width
with stroke thickness: drawing the outline as thicker text ghosts every label).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from stereotrack.frame import FrameResult, ObjectState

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

FONT = cv2.FONT_HERSHEY_SIMPLEX
Box = tuple[int, int, int, int]  # x0, y0, x1, y1 (exclusive)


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


class RangeSmoother:
    """Display range over a stream: smoothed (no colour flicker), but always covering the current
    frame's 2nd-98th percentiles, so a scene that moves faster than the smoothing never saturates."""

    def __init__(self, weight: float = 0.2) -> None:
        self.weight = weight
        self.range: tuple[float, float] | None = None

    def update(self, depth: np.ndarray) -> tuple[float, float]:
        lo, hi = depth_range(depth)
        if self.range is None:
            self.range = (lo, hi)
        else:
            a = self.weight
            s_lo, s_hi = (1 - a) * self.range[0] + a * lo, (1 - a) * self.range[1] + a * hi
            self.range = (min(s_lo, lo), max(s_hi, hi))
        return self.range


def text_size(text: str, scale: float) -> tuple[int, int, int]:
    """(width, height above baseline, baseline) of ``draw_text``'s label, outline included."""
    thick = _thickness(scale)
    (w, h), base = cv2.getTextSize(text, FONT, scale, thick)
    pad = _outline(scale)
    return w + 2 * pad, h + pad, base + pad


def _thickness(scale: float) -> int:
    return max(1, round(scale * 2))


def _outline(scale: float) -> int:
    return max(1, round(scale * 2))


def draw_text(
    img: np.ndarray, text: str, org: tuple[int, int], colour: tuple[int, int, int], scale: float
) -> None:
    """Text with a black outline at ``org`` (bottom-left of the outlined label), in place."""
    w, h, base = text_size(text, scale)
    pad = _outline(scale)
    canvas = np.zeros((h + base + pad, w), np.uint8)
    cv2.putText(canvas, text, (pad, h), FONT, scale, 255, _thickness(scale), cv2.LINE_AA)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * pad + 1, 2 * pad + 1))
    outline = cv2.dilate(canvas, kernel)
    x0, y0 = org[0], org[1] - h
    H, W = img.shape[:2]
    # Clip the label's canvas to the image.
    cx0, cy0 = max(0, -x0), max(0, -y0)
    cx1, cy1 = min(canvas.shape[1], W - x0), min(canvas.shape[0], H - y0)
    if cx1 <= cx0 or cy1 <= cy0:
        return
    region = img[y0 + cy0 : y0 + cy1, x0 + cx0 : x0 + cx1].astype(np.float64)
    a_out = outline[cy0:cy1, cx0:cx1, None].astype(np.float64) / 255.0
    a_in = canvas[cy0:cy1, cx0:cx1, None].astype(np.float64) / 255.0
    region = region * (1 - a_out)  # black outline
    region = region * (1 - a_in) + np.asarray(colour, np.float64) * a_in
    img[y0 + cy0 : y0 + cy1, x0 + cx0 : x0 + cx1] = np.clip(region + 0.5, 0, 255).astype(np.uint8)


def _overlaps(a: Box, b: Box) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def place_labels(
    anchors: list[Box], sizes: list[tuple[int, int]], width: int, height: int, margin: int = 2
) -> list[Box]:
    """One box per label, near its object's bbox (``anchors``), not overlapping any other label.

    Greedy, in the given order: the first free spot among above the bbox, below it, inside its top;
    else the free spot of a grid over the image nearest to the bbox (a leader line then joins them);
    the least-overlapping candidate only when the image has no free spot left. Clamped inside the image.
    """
    placed: list[Box] = []
    for (x0, y0, x1, y1), (w, h) in zip(anchors, sizes, strict=True):

        def box_at(x: float, y: float, w: int = w, h: int = h) -> Box:
            bx = int(min(max(0, x), max(0, width - w)))
            by = int(min(max(0, y), max(0, height - h)))
            return (bx, by, bx + w, by + h)

        near = [box_at(x, y) for y in (y0 - h - margin, y1 + margin, y0 + margin) for x in (x0, x1 - w)]
        step_x, step_y = max(1, w // 2), max(1, (h + margin) // 2)
        grid = [
            box_at(x, y)
            for y in range(0, max(1, height - h + 1), step_y)
            for x in range(0, max(1, width - w + 1), step_x)
        ]
        grid.sort(key=lambda b: (b[0] - x0) ** 2 + (b[1] - (y0 - h)) ** 2)
        best, best_hits = near[0], len(placed) + 1
        for cand in near + grid:
            hits = sum(_overlaps(cand, p) for p in placed)
            if hits < best_hits:
                best, best_hits = cand, hits
            if hits == 0:
                break
        placed.append(best)
    return placed


def _label_lines(obj: ObjectState) -> list[str]:
    lines = [f"{obj.id} {obj.label}".strip()]
    depth_m = obj.depth_median_m
    if math.isfinite(depth_m):
        lines.append(f"z {depth_m:.3f} m")
    centroid = obj.centroid_m
    if np.isfinite(centroid).all():
        x, y, z = centroid
        lines.append(f"({x:+.3f},{y:+.3f},{z:.3f})")
    return lines


def scale_bar(panel: np.ndarray, z_min: float, z_max: float, scale: float) -> None:
    """A vertical colour bar with its near/far depths at the right edge of the depth panel, in place."""
    h, w = panel.shape[:2]
    bar_w, top, bottom = max(8, round(14 * scale / 0.5)), round(0.08 * h), round(0.92 * h)
    x1 = w - round(8 * scale / 0.5)
    x0 = x1 - bar_w
    ramp = np.linspace(z_min, z_max, max(2, bottom - top), dtype=np.float32)[:, None].repeat(bar_w, 1)
    panel[top:bottom, x0:x1] = colourise_depth(ramp, z_min, z_max)
    cv2.rectangle(panel, (x0 - 1, top - 1), (x1, bottom), (255, 255, 255), 1)
    for z, y in ((z_min, top), (z_max, bottom)):
        text = f"{z:.2f} m"
        tw, th, _ = text_size(text, scale)
        draw_text(panel, text, (x0 - tw - 4, min(h - 2, max(th + 2, y + th // 2))), (255, 255, 255), scale)


def annotate(
    result: FrameResult,
    fps: float | None = None,
    with_depth: bool = True,
    z_range: tuple[float, float] | None = None,
) -> np.ndarray:
    """The left image with masks, contours and per-object labels; depth colour map beside it. RGB uint8."""
    if result.frame is None:
        raise ValueError("annotate needs FrameResult.frame (the input image); keep frames for drawing sinks")
    img = result.frame.left.copy()
    h, w = img.shape[:2]
    scale = max(0.4, w / 1600)
    if result.masks is not None and len(result):
        overlay = img.copy()
        for obj_id, mask in zip(result.ids, result.masks, strict=True):
            overlay[mask] = colour_of(obj_id)
        img = cv2.addWeighted(overlay, 0.45, img, 0.55, 0)
        shown = [obj for obj in result.objects() if obj.mask.any()]
        texts, anchors, sizes = [], [], []
        for obj in shown:
            colour = colour_of(obj.id)
            contours, _ = cv2.findContours(
                obj.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
            )
            cv2.drawContours(img, contours, -1, colour, max(1, round(scale * 2)))
            lines = _label_lines(obj)
            dims = [text_size(line, scale) for line in lines]
            line_h = max(d[1] + d[2] for d in dims)
            texts.append((lines, line_h, colour))
            x0, y0, x1, y1 = (int(v) for v in obj.bbox_xyxy)
            anchors.append((x0, y0, x1, y1))
            sizes.append((max(d[0] for d in dims), line_h * len(lines)))
        boxes = place_labels(anchors, sizes, w, h)
        for (lines, line_h, colour), box, anchor in zip(texts, boxes, anchors, strict=True):
            if not _overlaps(box, (anchor[0] - 4, anchor[1] - 4, anchor[2] + 4, anchor[3] + 4)):
                # Displaced label: a leader line from the label to the nearest bbox corner.
                lx = min(max(anchor[0], box[0]), anchor[2])
                ly = anchor[1] if box[3] <= anchor[1] else anchor[3]
                cv2.line(
                    img,
                    ((box[0] + box[2]) // 2, box[3] if box[3] <= anchor[1] else box[1]),
                    (lx, ly),
                    colour,
                    1,
                    cv2.LINE_AA,
                )
            for i, line in enumerate(lines):
                draw_text(
                    img, line, (box[0], box[1] + (i + 1) * line_h - text_size(line, scale)[2]), colour, scale
                )
    status = f"frame {result.index}"
    if fps is not None and math.isfinite(fps):
        status += f"  {fps:.1f} FPS"
    draw_text(img, status, (8, 8 + text_size(status, scale)[1]), (255, 255, 255), scale)
    if with_depth and result.depth is not None:
        lo, hi = z_range if z_range is not None else depth_range(result.depth)
        panel = colourise_depth(result.depth, lo, hi)
        scale_bar(panel, lo, hi, scale)
        img = np.concatenate([img, panel], axis=1)
    return img
