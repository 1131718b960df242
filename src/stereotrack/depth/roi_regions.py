"""Where ``sgbm-roi`` matches: predicted object boxes, their disparity bands, merging and widening.

Pure functions over :class:`Region` (no matcher, no images), so the planning of a frame can be read
and tested apart from the matching in :mod:`stereotrack.depth.sgbm_roi`. Disparity bands are
``low .. low + count - 1`` with ``count`` a multiple of 16 (what OpenCV's SGBM accepts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ObjectTrack", "Region", "merge_regions", "plan_regions", "predict", "region_of", "widen"]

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
    high: int | None = None
    """Largest disparity the band must hold (the rest of ``count`` is rounding up to 16); None: all."""

    @property
    def area(self) -> int:
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    @property
    def top(self) -> int:
        """Largest disparity the band must hold (``high``, else the band's last)."""
        return self.low + self.count - 1 if self.high is None else self.high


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
    return Region(x0, y0, x1, y1, lo, count, ids, max(hi, lo))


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


def _band(members: list[Region]) -> tuple[int, int, int]:
    """(low, count, top) of the tightest band holding every member's needed band."""
    lo, top = min(r.low for r in members), max(r.top for r in members)
    return lo, max(16, math.ceil((top - lo + 1) / 16) * 16), top


def _cost(r: Region, context: int, pixel_cost: float) -> float:
    """SGBM's CPU for a region, in pixel-disparities: the crop with its context on every side (the
    ``count`` columns the matcher leaves empty on the left cost next to nothing) times the band plus
    the per-pixel work that does not depend on it."""
    return (r.x1 - r.x0 + 2 * context) * (r.y1 - r.y0 + 2 * context) * (r.count + pixel_cost)


def _tiles(members: list[Region], context: int, pixel_cost: float) -> tuple[list[Region], float]:
    """The cheapest cut of overlapping boxes into row strips (each the x-span and band of every box it
    crosses; runs of strips between box edges merged where the context saved outweighs the wider band),
    and its cost."""
    ys = sorted({r.y0 for r in members} | {r.y1 for r in members})
    strips = len(ys) - 1

    def run(i: int, j: int) -> Region | None:
        y0, y1 = ys[i], ys[j]
        inside = [r for r in members if r.y0 < y1 and r.y1 > y0]
        if not inside:
            return None
        lo, count, top = _band(inside)
        x0, x1 = min(r.x0 for r in inside), max(r.x1 for r in inside)
        y0, y1 = max(y0, min(r.y0 for r in inside)), min(y1, max(r.y1 for r in inside))
        return Region(x0, y0, x1, y1, lo, count, tuple(i for r in inside for i in r.obj_ids), top)

    best: list[tuple[float, list[Region]]] = [(0.0, [])]
    for j in range(1, strips + 1):
        options = []
        for i in range(j):
            r = run(i, j)
            cost = best[i][0] + (0.0 if r is None else _cost(r, context, pixel_cost))
            options.append((cost, best[i][1] + ([] if r is None else [r])))
        best.append(min(options, key=lambda o: o[0]))
    return best[strips][1], best[strips][0]


def _transposed(r: Region) -> Region:
    return Region(r.y0, r.x0, r.y1, r.x1, r.low, r.count, r.obj_ids, r.high)


def plan_regions(
    regions: list[Region], gap: int, context: int, pixel_cost: float, min_saving: float = 0.0
) -> list[Region]:
    """:func:`merge_regions`' rectangles, each cut into row (or column) strips where that costs at least
    ``min_saving`` (a fraction) less under SGBM's cost model (:func:`_cost`).

    A rectangle of several boxes is cut between its boxes' edges into strips, each over the tightest
    band holding the bands of the boxes it crosses, runs of strips merged where the context saved
    outweighs the wider band (the cheapest cut by dynamic programming). A pixel therefore always
    searches the whole band of every object whose box holds it (never another object's band alone), and
    a strip's seam has ``context`` px of real image on both sides. A rectangle not cut stays exactly
    :func:`merge_regions`' (the same depth as before)."""
    out: list[Region] = []
    for merged in merge_regions(regions, gap):
        members = [r for r in regions if set(r.obj_ids) <= set(merged.obj_ids)]
        if len(members) > 1:
            by_rows = _tiles(members, context, pixel_cost)
            by_cols = _tiles([_transposed(r) for r in members], context, pixel_cost)
            cut = by_rows[0] if by_rows[1] <= by_cols[1] else [_transposed(r) for r in by_cols[0]]
            if len(cut) > 1 and min(by_rows[1], by_cols[1]) <= (1 - min_saving) * _cost(
                merged, context, pixel_cost
            ):
                out += cut
                continue
        out.append(merged)
    return out
