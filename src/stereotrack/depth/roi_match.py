"""SGBM on one sgbm-roi region: the left pass over its band and the confidence checks' right view.

One job: given the grey pair of the rows a frame's regions read (:class:`GreyRows`, converted and
mirror-padded only there) and a :class:`~stereotrack.depth.roi_regions.Region`, the region's
disparities with SGBM's context (see :mod:`stereotrack.depth.sgbm_roi`). :class:`RoiMatcher` is safe
to call from several threads at once: an OpenCV matcher keeps its work buffers in the instance, so
every thread gets its own matchers, and OpenCV's ``compute`` releases the GIL while it runs.
StereoSGBM's 3-way mode splits every image into a fixed 4 stripes whatever ``cv2.setNumThreads`` says
(OpenCV keeps results reproducible), so a region's disparities do not depend on which thread, or how
many, matched it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import cv2
import numpy as np

from stereotrack.depth.roi_confidence import confident_crop
from stereotrack.depth.roi_regions import Region
from stereotrack.depth.sgbm import SGBMDepth
from stereotrack.frame import StereoFrame

__all__ = ["GreyRows", "RoiMatcher", "grey_rows"]


@dataclass(frozen=True)
class GreyRows:
    """Rows ``y0 .. y0 + len(left)`` of the padded grey pair full-frame SGBM matches."""

    left: np.ndarray
    right: np.ndarray
    pad: int
    """Mirrored columns on the left (column ``c`` of the image is column ``c + pad`` here)."""
    y0: int


def grey_rows(full: SGBMDepth, frame: StereoFrame, rows: tuple[int, int], context_px: int) -> GreyRows:
    """The grey pair of only the rows ``rows`` (y0, y1) of boxes and their context: the full frame's
    conversion and padding cost more than a few boxes need."""
    y0, y1 = max(0, rows[0] - context_px), min(full.camera.height, rows[1] + context_px)
    gl, gr, pad = full.grey_pair(frame.left, frame.right, (y0, y1))
    return GreyRows(gl, gr, pad, y0)


class RoiMatcher:
    """Matches regions for one :class:`SGBMDepth`'s settings (``full``); see :meth:`match`."""

    def __init__(
        self,
        full: SGBMDepth,
        context_px: int,
        confidence: bool,
        right_band_margin_px: float,
        right_row_step: int = 1,
        right_row_lr_diff_px: float = 0.75,
    ) -> None:
        self.full = full
        self.context_px = context_px
        self.confidence = confidence and full._conf is not None
        self.right_band_margin_px = right_band_margin_px
        self.right_row_step = right_row_step
        self.right_row_lr_diff_px = right_row_lr_diff_px
        self._local = threading.local()

    def _cache(self, name: str) -> dict[int, cv2.StereoSGBM]:
        cache: dict[int, cv2.StereoSGBM] | None = getattr(self._local, name, None)
        if cache is None:
            cache = {}
            setattr(self._local, name, cache)
        return cache

    def matcher(self, count: int) -> cv2.StereoSGBM:
        """This thread's left matcher over disparities ``0 .. count - 1``."""
        cache = self._cache("left")
        if count not in cache:
            cache[count] = self.full.matcher(0, count)
        return cache[count]

    def strict_matcher(self, count: int) -> cv2.StereoSGBM:
        """This thread's right-view matcher over ``count`` disparities (the checks' strict uniqueness)."""
        assert self.full._conf is not None
        cache = self._cache("strict")
        if count not in cache:
            m = self.full.matcher(0, count)
            m.setUniquenessRatio(self.full._conf[1].uniqueness_ratio)
            cache[count] = m
        return cache[count]

    def match(self, grey: GreyRows, region: Region) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Disparity of one region: (h, w) float32, NaN where invalid or on the band's edge (the true
        match may lie outside the band), and the (h, w) bool maps of matches on the band's low and high
        edge. ``grey`` must hold the region's rows and ``context_px`` around them."""
        full, pad, y_off = self.full, grey.pad, grey.y0
        gl, gr = grey.left, grey.right
        Wp = gl.shape[1]
        ctx, n, lo = self.context_px, region.count, region.low
        ya, yb = max(0, region.y0 - ctx), min(full.camera.height, region.y1 + ctx)
        if ya < y_off or yb > y_off + gl.shape[0]:
            raise ValueError(f"sgbm-roi: grey rows {y_off}..{y_off + gl.shape[0]} miss rows {ya}..{yb}")
        # Left crop: context plus n columns the matcher leaves empty; right crop shifted by `lo` so
        # the band becomes 0..n-1 (padded column c of the right image pairs with left column c + lo).
        xa = max(0, region.x0 + pad - ctx - n, lo)
        xb = min(Wp, region.x1 + pad + ctx)
        left = np.ascontiguousarray(gl[ya - y_off : yb - y_off, xa:xb])
        right = np.ascontiguousarray(gr[ya - y_off : yb - y_off, xa - lo : xb - lo])
        full_crop = self.matcher(n).compute(left, right)
        crop = full_crop[region.y0 - ya : region.y1 - ya]
        # Columns left of the crop (no padding and a band beyond x) have no match: invalid (-16).
        raw = np.full((region.y1 - region.y0, region.x1 - region.x0), -16, np.int16)
        start = max(0, xa - (region.x0 + pad))
        cols = np.s_[region.x0 + pad + start - xa : region.x1 + pad - xa]
        raw[:, start:] = crop[:, cols]
        rel = raw.astype(np.float32)
        rel /= 16.0  # 0..n-1 in band coordinates; -1 marks invalid (the same bits as out of place)
        # band edges from the raw matches: a match the true disparity drags to the edge is what
        # widening looks for, whether or not it passes the confidence checks
        low_edge = (rel >= 0) & (rel < 1.0)
        high_edge = rel > n - 2
        drop = rel < 1.0  # invalid (-1) or on the low edge (no NaN in rel)
        drop |= high_edge
        rel += np.float32(lo)
        disp = rel
        if self.confidence:  # full-frame's checks, on the crop
            assert full._conf is not None
            # as full-frame checks them: after ``finish`` (working range, a match inside the right image),
            # mirrored padding columns outside the image
            d_all = full_crop.astype(np.float32)
            d_all /= 16.0
            d_all += np.float32(lo)
            d_all[full_crop < 0] = np.nan
            rel_all = full.finish(d_all, xa - pad)
            rel_all -= np.float32(lo)
            search = (full.min_disparity - lo, full.num_disparities)
            sure = confident_crop(self.strict_matcher, gl, gr, (ya - y_off, yb - y_off), (xa, xb), lo, n,
                                  rel_all, search, ctx, full._conf[1], self.right_band_margin_px,
                                  self.right_row_step, self.right_row_lr_diff_px)  # fmt: skip
            sure = sure[region.y0 - ya : region.y1 - ya]
            drop[:, start:] |= ~sure[:, cols]
        disp[drop] = np.nan
        return disp, low_edge, high_edge
