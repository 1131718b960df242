"""sgbm-roi's confidence pass: the right view searches only the band the crop's left matches use."""

from __future__ import annotations

import cv2
import numpy as np

from stereotrack.depth.confidence import DepthConfidenceConfig
from stereotrack.depth.roi_confidence import confident_crop, right_band, right_reduced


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


def _occluding_pair(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A random-texture plane at 30 px with a square at 44 px in front (rows 40..80, left columns
    200..260): left, right, the true left disparity and the left pixels the square hides in the right
    view (left columns 186..200 of its rows: their right pixel x - 30 shows the square)."""
    rng = np.random.default_rng(seed)
    H, W = 120, 400
    far = cv2.GaussianBlur(rng.integers(0, 256, (H, W + 100)).astype(np.float32), (0, 0), 1.5)
    near = cv2.GaussianBlur(rng.integers(0, 256, (H, W + 100)).astype(np.float32), (0, 0), 1.5)
    far, near = (cv2.normalize(t, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8) for t in (far, near))
    x = np.arange(W)[None, :]
    rows = np.zeros((H, 1), bool)
    rows[40:80] = True
    sq_left = rows & (x >= 200) & (x < 260)
    left = np.where(sq_left, near[:, :W], far[:, :W])
    xr_on_sq = rows & (x + 44 >= 200) & (x + 44 < 260)  # right pixel xr shows left pixel xr + d
    right = np.where(xr_on_sq, np.roll(near, -44, axis=1)[:, :W], np.roll(far, -30, axis=1)[:, :W])
    d_true = np.where(sq_left, 44.0, 30.0).astype(np.float32)
    occluded = rows & (x >= 186) & (x < 200)
    # (the truth, from the geometry: an occluded pixel's right partner x - 30 lies on the square)
    assert xr_on_sq[occluded.nonzero()[0], occluded.nonzero()[1] - 30].all()
    return np.ascontiguousarray(left), np.ascontiguousarray(right), d_true, occluded


def test_reduced_right_view_vetoes_occluded_and_wrong_matches() -> None:
    """The right view on every other row (``row_step=2``) must still veto what the left-right test is for.
    Left disparities handed to the check: the truth, except (a) the pixels the square hides in the right
    view, given the plane's or the square's disparity (whichever a left matcher picks, the right view
    there says otherwise), and (b) a patch on the plane off by 2..6 px. Every one of (b) and nearly all
    of (a) must be vetoed (as the full-resolution check vetoes them), the true pixels kept as it keeps
    them."""
    left, right, d_true, occluded = _occluding_pair(2)
    H, W = left.shape
    rng = np.random.default_rng(5)
    lo, n, xa, xb = 10, 64, 40, 330
    rel = d_true - lo
    wrong = np.zeros((H, W), bool)
    wrong[90:110, 100:160] = True
    rel[wrong] += rng.choice([-6, -4, -3, -2, 2, 3, 4, 6], int(wrong.sum())).astype(np.float32)
    occ_d = np.where(rng.random((H, W)) < 0.5, 30.0, 44.0).astype(np.float32)
    rel[occluded] = occ_d[occluded] - lo
    cfg = DepthConfidenceConfig()
    args = (left, right, (0, H), (xa, xb), lo, n, rel[:, xa:xb], (-lo, 128), 24, cfg, 4.0)
    full = confident_crop(_matcher, *args)
    rows2 = confident_crop(_matcher, *args, 2)
    good = ~(occluded | wrong)[:, xa:xb]
    good[:, : n + 24] = False  # (the crop's first n columns have no left match; context)
    good[:, -4:] = False
    occ, bad_patch = occluded[:, xa:xb], wrong[:, xa:xb]
    assert not full[bad_patch].any() and not rows2[bad_patch].any()
    # SGBM's right view drags the square's edge (right column 156) by a few px, so a check lets a few
    # occluded pixels next to the edge through; the row-reduced view may not let through many more
    # (a check that let them pass would keep all 560; both views at half resolution kept 10.4 %)
    assert np.mean(full[occ]) <= 0.06
    assert np.mean(rows2[occ]) <= 0.09
    assert np.mean(rows2[occ]) <= np.mean(full[occ]) + 0.04
    # (a pixel next to the square's edges may go either way; the rest is kept)
    edge = np.zeros((H, W), bool)
    edge[36:84, 182:264] = True
    keep = good & ~edge[:, xa:xb]
    assert np.mean(full[keep]) >= 0.95
    assert np.mean(rows2[keep]) >= 0.95
    assert np.mean(rows2[keep] == full[keep]) >= 0.95


def test_reduced_right_view_is_the_full_view_matched_small() -> None:
    """``right_reduced`` against the truth of the occluding pair: the right view's disparity is 44 on
    the square's right pixels and 30 elsewhere (band 0..63 from 0, so the raw values), up to a pixel,
    on >= 90 % of the pixels away from the edges, on every row of the crop (an odd count too)."""
    left, right, _, _ = _occluding_pair(3)
    H, W = left.shape
    x = np.arange(W)[None, :]
    rows = np.zeros((H, 1), bool)
    rows[40:80] = True
    truth = np.where(rows & (x + 44 >= 200) & (x + 44 < 260), 44.0, 30.0)
    d = right_reduced(_matcher, left, right, 64, False, 2)
    assert d.shape == (H, W)
    odd = right_reduced(_matcher, left[:-1], right[:-1], 64, False, 2)
    assert odd.shape == (H - 1, W)
    inner = np.zeros((H, W), bool)
    inner[8:-8, 8 : W - 80] = True  # (the mirrored pass leaves the last columns unmatched)
    inner[36:84, 150:222] = False
    for got, h in ((d, H), (odd, H - 1)):
        ok = np.abs(got - truth[:h]) <= 1.0
        assert np.mean(ok[inner[:h]]) >= 0.9
