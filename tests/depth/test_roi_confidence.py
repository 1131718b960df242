"""sgbm-roi's confidence pass: the right view searches only the band the crop's left matches use."""

from __future__ import annotations

import cv2
import numpy as np

from stereotrack.depth.confidence import DepthConfidenceConfig
from stereotrack.depth.roi_confidence import confident_crop, right_band


def test_right_band_covers_the_valid_disparities_plus_margin() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        count = int(rng.choice([16, 32, 64, 128, 288]))
        lo_v, hi_v = sorted(rng.uniform(0, count - 1, 2))
        rel = np.full((20, 30), np.nan, np.float32)
        rel[rng.random(rel.shape) < 0.3] = np.nan
        rel[3:9, 4:20] = rng.uniform(lo_v, hi_v, (6, 16)).astype(np.float32)
        v = rel[np.isfinite(rel)]
        margin = float(rng.uniform(0, 6))
        a, n = right_band(rel, count, margin)
        assert n % 16 == 0 and 16 <= n <= count and a >= 0 and a + n <= count
        # every valid disparity +- margin is searched, as far as the band reaches
        assert a <= max(0.0, float(v.min()) - margin)
        assert a + n - 1 >= min(count - 1.0, float(v.max()) + margin)
    assert right_band(np.full((4, 4), np.nan, np.float32), 64, 4.0) == (0, 64)


def _matcher(count: int) -> cv2.StereoSGBM:
    return cv2.StereoSGBM.create(
        0, count, 3, P1=72, P2=288, uniquenessRatio=25, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY
    )


def test_narrow_right_band_keeps_the_whole_bands_confident_pixels() -> None:
    """A random-dot pair: a fronto-parallel plane at 30 px with a square at 44 px in front. The left
    matches lie in a band of 64 px from ``lo``; the right view over their range +- 4 px marks the
    same pixels confident as over the whole band (and the true-disparity pixels are confident)."""
    rng = np.random.default_rng(1)
    H, W, lo, n = 120, 400, 10, 64
    tex = cv2.GaussianBlur(rng.integers(0, 256, (H, W + 100)).astype(np.uint8), (3, 3), 0)
    d_true = np.full((H, W), 30, np.int64)
    d_true[40:80, 200:260] = 44
    x = np.arange(W)[None, :]
    left = np.ascontiguousarray(np.broadcast_to(tex[:, 50 : 50 + W], (H, W)))
    # right(xr) = left(xr + d): the square (nearer) where xr + 44 falls on it, else the plane
    on_square = np.zeros((H, W), bool)
    on_square[40:80] = (x + 44 >= 200) & (x + 44 < 260)
    right = np.ascontiguousarray(np.where(on_square, np.roll(tex, -44, axis=1)[:, 50 : 50 + W],
                                          np.roll(tex, -30, axis=1)[:, 50 : 50 + W]))  # fmt: skip
    xa, xb = 40, 330
    raw = _matcher(n).compute(
        np.ascontiguousarray(left[:, xa:xb]), np.ascontiguousarray(right[:, xa - lo : xb - lo])
    )
    rel = raw.astype(np.float32) / 16.0
    rel[raw < 0] = np.nan
    # only the matches that are right stay valid (as a crop of one surface: its band starts above 0)
    with np.errstate(invalid="ignore"):
        rel[np.abs(rel + lo - d_true[:, xa:xb]) > 1] = np.nan
    cfg = DepthConfidenceConfig()
    args = (left, right, (0, H), (xa, xb), lo, n, rel, (-lo, 128), 24, cfg)
    narrow = confident_crop(_matcher, *args, 4.0)
    whole = confident_crop(_matcher, *args, 1000.0)
    a, m = right_band(rel, n, 4.0)
    assert a > 0 and m < n  # the pass really is narrower and offset
    assert np.mean(narrow != whole) <= 0.005
    good = np.isfinite(rel) & (np.abs(rel + lo - d_true[:, xa:xb]) <= 1)
    assert np.mean(narrow[good]) >= 0.9
