"""Where ``sgbm-roi`` matches: predicted object boxes, their disparity bands, merging and widening.

Pure functions over :class:`Region` (no matcher, no images), so the planning of a frame can be read
and tested apart from the matching in :mod:`stereotrack.depth.sgbm_roi`. Disparity bands are
``low .. low + count - 1`` with ``count`` a multiple of 16 (what OpenCV's SGBM accepts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ObjectTrack", "Region", "merge_regions", "predict", "region_of", "widen"]

Box = tuple[float, float, float, float]


@dataclass
class ObjectTrack:
    """What the last frames said about one object."""

    box: Box
    """Last mask's box (x0, y0, x1, y1), exclusive end, full-resolution px."""
    previous_box: Box | None
    """The box one frame earlier (velocity and scale), None for a new object."""
    band: tuple[float, float] | None
    """(low, high) disparities the object's box held, None when unknown."""
    d_change: float = 0.0
    """Last frame-to-frame change of the object's median disparity, px."""
    median_d: float = float("nan")
    """Median disparity inside the last mask."""
    valid: float = 0.0
    """Fraction of the last mask with valid disparity (a drop means the band missed the object)."""


@dataclass(frozen=True)
class Region:
    """One box to match: pixels ``[y0:y1, x0:x1]``, disparities ``low .. low + count - 1``."""

    x0: int
    y0: int
    x1: int
    y1: int
    low: int
    """Smallest disparity searched (px)."""
    count: int
    """Disparities searched, a multiple of 16."""
    obj_ids: tuple[int, ...] = ()
    """Objects inside (the clipping check reads their predicted masks)."""

    @property
    def area(self) -> int:
        return (self.x1 - self.x0) * (self.y1 - self.y0)


def predict(
    obj: ObjectTrack,
    full_band: tuple[float, float],
    margin_frac: float,
    margin_px: float,
    band_margin_px: float,
) -> tuple[Box, tuple[float, float]]:
    """Predicted box (constant velocity and scale, plus margins) and disparity band of one object;
    ``full_band`` (the matcher's whole range) when the object's band is unknown."""
    x0, y0, x1, y1 = obj.box
    cx, cy, w, h = (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0
    vx = vy = 0.0
    scale = 1.0
    if obj.previous_box is not None:
        px0, py0, px1, py1 = obj.previous_box
        vx, vy = cx - (px0 + px1) / 2, cy - (py0 + py1) / 2
        scale = float(np.clip(math.sqrt(max(w * h, 1.0) / max((px1 - px0) * (py1 - py0), 1.0)), 0.5, 2.5))
    pw, ph = w * max(scale, 1.0), h * max(scale, 1.0)
    mx = margin_frac * pw + margin_px + 0.5 * abs(vx)
    my = margin_frac * ph + margin_px + 0.5 * abs(vy)
    # The predicted box always includes the last one: a wrong velocity must not lose the object.
    box = (
        min(x0, cx + vx - pw / 2) - mx,
        min(y0, cy + vy - ph / 2) - my,
        max(x1, cx + vx + pw / 2) + mx,
        max(y1, cy + vy + ph / 2) + my,
    )
    lo, hi = obj.band if obj.band is not None else full_band
    dc = obj.d_change
    lo = min(lo, lo + dc) - band_margin_px - 0.5 * abs(dc)
    hi = max(hi, hi + dc) + band_margin_px + 0.5 * abs(dc)
    return box, (lo, hi)


def region_of(
    box: tuple[float, ...],
    band: tuple[float, float],
    ids: tuple[int, ...],
    size: tuple[int, int],
    d_min: int,
    d_max: int,
) -> Region:
    """The :class:`Region` of a float box and band, clipped to the image ``size`` (W, H) and to the
    matcher's disparities ``d_min .. d_max``."""
    W, H = size
    x0, y0 = max(0, math.floor(box[0])), max(0, math.floor(box[1]))
    x1, y1 = min(W, math.ceil(box[2])), min(H, math.ceil(box[3]))
    lo = max(d_min, math.floor(band[0]))
    hi = min(d_max, math.ceil(band[1]))
    count = max(16, math.ceil((hi - lo + 1) / 16) * 16)
    lo = max(0, min(lo, d_max + 1 - count))
    return Region(x0, y0, x1, y1, lo, count, ids)


def merge_regions(regions: list[Region], gap: int) -> list[Region]:
    """Union boxes that overlap (or nearly: shared context) into one with the union band."""
    out = list(regions)
    merged = True
    while merged:
        merged = False
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                a, b = out[i], out[j]
                if a.x0 - gap < b.x1 and b.x0 - gap < a.x1 and a.y0 - gap < b.y1 and b.y0 - gap < a.y1:
                    lo = min(a.low, b.low)
                    hi = max(a.low + a.count, b.low + b.count)
                    out[i] = Region(
                        min(a.x0, b.x0),
                        min(a.y0, b.y0),
                        max(a.x1, b.x1),
                        max(a.y1, b.y1),
                        lo,
                        math.ceil((hi - lo) / 16) * 16,
                        a.obj_ids + b.obj_ids,
                    )
                    del out[j]
                    merged = True
                    break
            if merged:
                break
    return out


def widen(region: Region, side: int, full: bool, d_min: int, d_max: int) -> Region:
    """``region`` with its band widened: ``side`` -1 / +1 / 2 doubles the low / high / both sides;
    ``full`` gives the matcher's whole range ``d_min .. d_max``."""
    lo, n = region.low, region.count
    if full:
        lo, n = d_min, d_max - d_min + 1
    else:
        if side in (-1, 2):
            lo = max(d_min, lo - n)
        if side in (1, 2):
            n = 2 * n
        n = n + (region.low - lo)
    n = min(n, d_max + 1 - lo)
    n = max(16, math.ceil(n / 16) * 16)
    lo = max(0, min(lo, d_max + 1 - n))
    return Region(region.x0, region.y0, region.x1, region.y1, lo, n, region.obj_ids)
