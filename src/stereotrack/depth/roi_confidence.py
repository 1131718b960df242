"""Full-frame SGBM's confidence checks (``depth/confidence.py``) on one sgbm-roi crop.

One job: the right-view pass and the checks for a crop the left pass matched over a disparity band.
The right-view pass searches only the part of the band the crop's left matches use (their min..max
plus ``band_margin_px``): the left-right test only reads the right disparity at ``x - d_left(x)``,
where a consistent one lies within ``lr_max_diff_px`` of ``d_left``. An object's valid matches fill
a fraction of the band planned for it (720p fruit-1: 10 of 288 px on a thin object), and the pass's
cost grows with the band's width. A right pixel's best match outside the narrowed band (which the
full band would find) cannot agree with a left match inside it either, unless the narrowed search
now picks an in-band runner-up: the strict uniqueness ratio keeps those rare (depth inside the GT
masks within 0.1 mm of the full band's: ``benchmarks/realtime_cpu.py --accuracy``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np

from stereotrack.depth.confidence import DepthConfidenceConfig, disparity_confidence, right_disparity

__all__ = ["confident_crop", "right_band"]


def right_band(rel: np.ndarray, count: int, margin_px: float) -> tuple[int, int]:
    """(offset, count) of the right-view pass's band inside ``0..count`` (band coordinates): the finite
    values of ``rel`` widened by ``margin_px``, the count a multiple of 16 (SGBM's), never past the
    band's end; the whole band when nothing is finite."""
    v = rel[np.isfinite(rel)]
    if not len(v):
        return 0, count
    a = max(0, math.floor(float(v.min()) - margin_px))
    b = min(count, math.ceil(float(v.max()) + margin_px) + 1)
    n = min(count, max(16, math.ceil((b - a) / 16) * 16))
    return min(a, count - n), n


def confident_crop(
    matcher: Callable[[int], cv2.StereoSGBM],
    gl: np.ndarray,
    gr: np.ndarray,
    rows: tuple[int, int],
    cols: tuple[int, int],
    lo: int,
    n: int,
    rel: np.ndarray,
    search: tuple[int, int],
    context_px: int,
    config: DepthConfidenceConfig,
    band_margin_px: float,
) -> np.ndarray:
    """(h, w) bool: confident pixels of one crop's left disparities ``rel`` (band coordinates, the
    left match minus ``lo``, NaN invalid) over padded grey pair rows ``rows`` and columns ``cols``.

    ``matcher(count)``: the strict right-view matcher over ``count`` disparities; ``search``: the
    full-frame (minDisparity, numDisparities) in band coordinates (the search-limit test). The right
    pass matches the same crop, widened on the right by its band and the context (right pixels up to
    the crop's end then see their whole band in real image, mirrored only at the image's edge as
    full-frame's pass is); texture reads real context, and the connected-support test runs on the
    whole crop, context included.
    """
    (ya, yb), (xa, xb) = rows, cols
    a, m = right_band(rel, n, band_margin_px)
    # right column c pairs with left column c + a + d (d in 0..m-1): the left crop starts a columns on
    xe = min(gl.shape[1], xb + a + m + context_px)
    left = np.ascontiguousarray(gl[ya:yb, xa + a : xe])
    right = np.ascontiguousarray(gr[ya:yb, xa - lo : xe - a - lo])
    # Mirrored, the pass leaves its first m columns (the crop's last) unmatched: where real image covers
    # them past the context they are never read; only at the image's edge the mirrored padding is needed.
    pad = 0 if xe - (xb + a) >= m + context_px else m
    d_right = right_disparity(matcher(m), left, right, 0, pad)[:, : xb - xa] + np.float32(a)
    # (the crop's first n columns have no left match: texture's border there changes nothing)
    return disparity_confidence(rel, d_right, np.ascontiguousarray(gl[ya:yb, xa:xb]), search, config)
