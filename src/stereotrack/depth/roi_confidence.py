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

sgbm-roi matches that right view on every other row by default (:func:`right_reduced`,
``SGBMRoiConfig.right_row_step``): not bit-identical to full-frame's check, a trade measured against
#16's guards (``tests/depth/test_roi_confidence.py`` checks it still vetoes occluded and wrong matches).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import cv2
import numpy as np

from stereotrack.depth.confidence import DepthConfidenceConfig, disparity_confidence, right_disparity

__all__ = ["confident_crop", "right_band", "right_reduced"]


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
    row_step: int = 1,
    row_lr_diff_px: float = 0.75,
) -> np.ndarray:
    """(h, w) bool: confident pixels of one crop's left disparities ``rel`` (band coordinates, the
    left match minus ``lo``, NaN invalid) over padded grey pair rows ``rows`` and columns ``cols``.

    ``matcher(count)``: the strict right-view matcher over ``count`` disparities; ``search``: the
    full-frame (minDisparity, numDisparities) in band coordinates (the search-limit test). The right
    pass matches the same crop, widened on the right by its band and the context (right pixels up to
    the crop's end then see their whole band in real image, mirrored only at the image's edge as
    full-frame's pass is); texture reads real context, and the connected-support test runs on the
    whole crop, context included.

    ``row_step`` > 1: the right view is matched on every ``row_step``-th row (:func:`right_reduced`) and
    the left-right test allows ``row_lr_diff_px`` in place of the config's ``lr_max_diff_px``.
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
    if row_step == 1:
        d_right = right_disparity(matcher(m), left, right, 0, pad)
    else:
        d_right = right_reduced(matcher, left, right, m, pad > 0, row_step)
        config = replace(config, lr_max_diff_px=row_lr_diff_px)
    d_right = d_right[:, : xb - xa] + np.float32(a)
    # (the crop's first n columns have no left match: texture's border there changes nothing)
    return disparity_confidence(rel, d_right, np.ascontiguousarray(gl[ya:yb, xa:xb]), search, config)


def right_reduced(
    matcher: Callable[[int], cv2.StereoSGBM],
    left: np.ndarray,
    right: np.ndarray,
    count: int,
    mirror_pad: bool,
    step: int,
) -> np.ndarray:
    """The right-view disparity of a crop pair (disparities 0..count - 1) matched on every ``step``-th
    row (about 1 / step of the CPU), each row given the matched row above it (or its own). Columns and
    disparities stay at full resolution: the left-right test compares columns, and an occlusion beside
    a depth edge runs across rows. Rows are taken, not averaged: averaging pools the image noise, so the
    strict uniqueness passes on dark low-texture surfaces that it fails at full resolution (cup-dark's
    depth error +1.55 mm averaged, +0.74 mm taken at the same tolerance); both views at half
    resolution (1 / 8 of the CPU) let through twice the occluded pixels beside an edge."""
    h = left.shape[0]
    d = right_disparity(matcher(count), np.ascontiguousarray(left[::step]), np.ascontiguousarray(right[::step]),
                        0, count if mirror_pad else 0)  # fmt: skip
    return d.take(np.arange(h) // step, axis=0)
