"""Metrics against pycocotools, ports of the reference implementations, and hand-counted cases."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from pycocotools import mask as mask_utils

from stereotrack.eval import (
    DepthErrors,
    boundary_iou,
    depth_errors,
    f_measure,
    f_measure_scores,
    iou,
    j_and_f,
    j_and_f_scores,
    mask_to_boundary,
)


# ---- reference implementations, ported verbatim (modulo np.bool) as oracles ----------------------------
def ref_mask_to_boundary(mask: np.ndarray, dilation_ratio: float = 0.02) -> np.ndarray:
    """bowenc0221/boundary-iou-api, boundary_iou/utils/boundary_utils.py."""
    h, w = mask.shape
    img_diag = np.sqrt(h**2 + w**2)
    dilation = int(round(dilation_ratio * img_diag))  # noqa: RUF046 (verbatim port)
    if dilation < 1:
        dilation = 1
    new_mask = cv2.copyMakeBorder(mask, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    kernel = np.ones((3, 3), dtype=np.uint8)
    new_mask_erode = cv2.erode(new_mask, kernel, iterations=dilation)
    mask_erode = new_mask_erode[1 : h + 1, 1 : w + 1]
    return mask - mask_erode


def ref_boundary_iou(gt: np.ndarray, dt: np.ndarray, dilation_ratio: float = 0.02) -> float:
    gt_b = ref_mask_to_boundary(gt.astype(np.uint8), dilation_ratio)
    dt_b = ref_mask_to_boundary(dt.astype(np.uint8), dilation_ratio)
    return ((gt_b * dt_b) > 0).sum() / ((gt_b + dt_b) > 0).sum()


def ref_seg2bmap(seg: np.ndarray) -> np.ndarray:
    """davisvideochallenge/davis2017-evaluation, davis2017/metrics.py (native size)."""
    seg = seg.astype(bool)
    e = np.zeros_like(seg)
    s = np.zeros_like(seg)
    se = np.zeros_like(seg)
    e[:, :-1] = seg[:, 1:]
    s[:-1, :] = seg[1:, :]
    se[:-1, :-1] = seg[1:, 1:]
    b = seg ^ e | seg ^ s | seg ^ se
    b[-1, :] = seg[-1, :] ^ e[-1, :]
    b[:, -1] = seg[:, -1] ^ s[:, -1]
    b[-1, -1] = 0
    return b


def ref_f_measure(foreground_mask: np.ndarray, gt_mask: np.ndarray, bound_th: float = 0.008) -> float:
    from skimage.morphology import disk

    bound_pix = bound_th if bound_th >= 1 else np.ceil(bound_th * np.linalg.norm(foreground_mask.shape))
    fg_boundary = ref_seg2bmap(foreground_mask)
    gt_boundary = ref_seg2bmap(gt_mask)
    fg_dil = cv2.dilate(fg_boundary.astype(np.uint8), disk(bound_pix).astype(np.uint8))
    gt_dil = cv2.dilate(gt_boundary.astype(np.uint8), disk(bound_pix).astype(np.uint8))
    gt_match = gt_boundary * fg_dil
    fg_match = fg_boundary * gt_dil
    n_fg = np.sum(fg_boundary)
    n_gt = np.sum(gt_boundary)
    if n_fg == 0 and n_gt > 0:
        precision, recall = 1, 0
    elif n_fg > 0 and n_gt == 0:
        precision, recall = 0, 1
    elif n_fg == 0 and n_gt == 0:
        precision, recall = 1, 1
    else:
        precision = np.sum(fg_match) / float(n_fg)
        recall = np.sum(gt_match) / float(n_gt)
    return 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)


def blob(rng: np.random.Generator, shape: tuple[int, int], touch_border: bool = False) -> np.ndarray:
    """A random smooth blob (thresholded blurred noise), optionally cut by the image border."""
    h, w = shape
    noise = rng.random((h // 8 + 1, w // 8 + 1)).astype(np.float32)
    field = cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)
    m = field > rng.uniform(0.55, 0.75)
    if not touch_border:
        m[:5], m[-5:], m[:, :5], m[:, -5:] = False, False, False, False
    return m


# ---- iou ---------------------------------------------------------------------------------------------------
def test_iou_agrees_with_pycocotools_on_random_masks() -> None:
    rng = np.random.default_rng(0)
    for k in range(20):
        shape = (int(rng.integers(20, 200)), int(rng.integers(20, 200)))
        if k % 2:
            a, b = rng.random(shape) < rng.uniform(0.05, 0.9), rng.random(shape) < rng.uniform(0.05, 0.9)
        else:
            a, b = blob(rng, shape, touch_border=True), blob(rng, shape, touch_border=True)
        if not a.any() or not b.any():
            continue
        rle = mask_utils.encode(np.asfortranarray(np.stack([a, b], axis=2).astype(np.uint8)))
        expected = mask_utils.iou([rle[0]], [rle[1]], [0])[0, 0]
        assert iou(a, b) == pytest.approx(expected, abs=1e-12)
        assert iou(b.astype(np.uint16) * 7, a) == pytest.approx(expected, abs=1e-12)  # non-zero = foreground


def test_iou_conventions() -> None:
    z = np.zeros((4, 5), bool)
    m = z.copy()
    m[1:3, 1:4] = True
    assert iou(z, z) == 1.0  # both empty: DAVIS' J convention
    assert iou(m, z) == 0.0
    assert iou(m, m) == 1.0
    half = m.copy()
    half[1] = False
    assert iou(m, half) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="same shape"):
        iou(m, m.T)


# ---- boundary IoU ------------------------------------------------------------------------------------------
def test_boundary_of_rectangles_counted_by_hand() -> None:
    # 200x100 image: diagonal 223.6 px, d = round(0.02 * 223.6) = round(4.47) = 4.
    h, w = 100, 200
    a = np.zeros((h, w), bool)
    a[20:60, 30:110] = True  # 40 x 80
    # band = 40*80 - (40-8)*(80-8) = 3200 - 2304 = 896
    assert np.count_nonzero(mask_to_boundary(a)) == 896
    b = np.zeros((h, w), bool)
    b[20:60, 40:120] = True  # shifted 10 px right
    # A∩B = rows 20..59, cols 40..109 (2800 px); inner(A) ∪ inner(B) covers rows 24..55 x cols 40..109
    # of it (32*70 = 2240), so |A_b ∩ B_b| = 560 and |A_b ∪ B_b| = 896 + 896 - 560 = 1232.
    assert boundary_iou(a, b) == pytest.approx(560 / 1232, abs=1e-12)
    assert boundary_iou(b, a) == pytest.approx(560 / 1232, abs=1e-12)
    # A different band width gives another answer (the test would catch a wrong d):
    # dilation_ratio 0.05 -> d = round(11.18) = 11: bands 3200 - 18*58 = 2156 each; inner(A) = cols 41..98,
    # inner(B) = cols 51..108, so inside A∩B the inner union is 18 rows x cols 41..108 (68): 2800 - 1224 = 1576.
    assert boundary_iou(a, b, dilation_ratio=0.05) == pytest.approx(1576 / (2 * 2156 - 1576), abs=1e-12)


def test_boundary_counts_image_border() -> None:
    h, w = 100, 200  # d = 4
    a = np.zeros((h, w), bool)
    a[20:60, 0:80] = True  # touches the left border
    band = mask_to_boundary(a)
    # The border side is boundary too (1-px zero padding): same 896 as an interior 40x80 rectangle;
    # without the padding it would be 3200 - 32*76 = 768.
    assert np.count_nonzero(band) == 896
    assert band[20:60, 0:4].all() and not band[24:56, 4:76].any()
    full = np.ones((h, w), bool)
    # The whole image: a frame of width 4 along the border, 200*100 - 192*92 = 2336 px.
    assert np.count_nonzero(mask_to_boundary(full)) == 2336
    assert boundary_iou(full, full) == 1.0
    # Full vs full minus its first column: bands are frames of widths 4 on the image borders.
    cut = full.copy()
    cut[:, 0] = False
    inter = np.count_nonzero(mask_to_boundary(full) & mask_to_boundary(cut))
    union = np.count_nonzero(mask_to_boundary(full) | mask_to_boundary(cut))
    assert boundary_iou(full, cut) == pytest.approx(inter / union)
    assert boundary_iou(full, cut) < 1.0


def chebyshev_disc_band(shape: tuple[int, int], cx: float, cy: float, radius: float, d: int) -> np.ndarray:
    """Boundary band of a digital disc from a closed form, no morphology.

    A disc pixel survives erosion by the (2d+1)^2 square iff the square's corner farthest from the
    centre, at (|x-cx|+d, |y-cy|+d), is still in the disc (the disc is convex and the farthest
    point of a box from a point is a corner). Valid while the square stays inside the image.
    """
    y, x = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    inside = (x - cx) ** 2 + (y - cy) ** 2 <= radius**2
    eroded = (np.abs(x - cx) + d) ** 2 + (np.abs(y - cy) + d) ** 2 <= radius**2
    return inside & ~eroded


def test_boundary_iou_disc_shifted_4px_at_720p() -> None:
    h, w, r = 720, 1280, 150
    d = round(0.02 * math.hypot(w, h))  # 29 px
    assert d == 29
    y, x = np.mgrid[0:h, 0:w]
    a = (x - 640) ** 2 + (y - 360) ** 2 <= r**2
    b = (x - 644) ** 2 + (y - 360) ** 2 <= r**2
    ga, gb = chebyshev_disc_band((h, w), 640, 360, r, d), chebyshev_disc_band((h, w), 644, 360, r, d)
    expected = np.count_nonzero(ga & gb) / np.count_nonzero(ga | gb)
    # Both sides count the same lattice points, so only float division separates them: tolerance 1e-12.
    assert boundary_iou(a, b) == pytest.approx(expected, abs=1e-12)
    # Sanity of the independent count: the band is d px wide along the axes and d*sqrt(2) at 45°, so a
    # 4 px shift over a ~29-41 px band loses roughly 10-15% of it.
    assert 0.8 < expected < 0.9
    # The check discriminates: a band of d-1 or d+1, or a Euclidean band of width d, is off by > 0.003 (d±1: 0.0045),
    # far beyond the 1e-12 tolerance above.
    for dd in (d - 1, d + 1):
        other = chebyshev_disc_band((h, w), 640, 360, r, dd), chebyshev_disc_band((h, w), 644, 360, r, dd)
        assert (
            abs(np.count_nonzero(other[0] & other[1]) / np.count_nonzero(other[0] | other[1]) - expected)
            > 0.003
        )
    eucl = [(np.hypot(x - c, y - 360) <= r) & (np.hypot(x - c, y - 360) > r - d) for c in (640, 644)]
    assert abs(np.count_nonzero(eucl[0] & eucl[1]) / np.count_nonzero(eucl[0] | eucl[1]) - expected) > 0.003


def test_boundary_iou_matches_reference_port_on_random_blobs() -> None:
    rng = np.random.default_rng(1)
    for k in range(12):
        shape = (int(rng.integers(60, 240)), int(rng.integers(60, 320)))
        a, b = blob(rng, shape, touch_border=k % 2 == 0), blob(rng, shape, touch_border=k % 3 == 0)
        if not (a.any() or b.any()):
            continue
        for ratio in (0.02, 0.005, 0.1):
            assert boundary_iou(a, b, ratio) == pytest.approx(ref_boundary_iou(a, b, ratio), abs=1e-12)
        # The cropped fast path must give the full-image band.
        assert np.array_equal(mask_to_boundary(a), ref_mask_to_boundary(a.astype(np.uint8)).astype(bool))


def test_boundary_iou_conventions() -> None:
    z = np.zeros((50, 60), bool)
    a = z.copy()
    a[10:30, 10:30] = True
    b = z.copy()
    b[35:45, 40:55] = True
    assert boundary_iou(a, a) == 1.0
    assert boundary_iou(a, b) == 0.0  # disjoint
    assert boundary_iou(z, z) == 1.0  # both empty, by our convention (the reference gives 0/0)
    assert boundary_iou(a, z) == 0.0
    tiny = z.copy()
    tiny[5, 5] = True
    assert np.count_nonzero(mask_to_boundary(tiny)) == 1  # d >= 1: a single pixel is all boundary


# ---- DAVIS F and J&F -------------------------------------------------------------------------------------
def test_f_measure_rectangle_shift_by_hand() -> None:
    # 100x100: radius = ceil(0.008 * 141.4) = 2. A 40x40 square's 1-px boundary is the ring of the box
    # rows 19..59 x cols 19..59 (the pixel above/left of the mask edge, DAVIS' seg2bmap): 160 px.
    gt = np.zeros((100, 100), bool)
    gt[20:60, 20:60] = True
    assert np.count_nonzero(ref_seg2bmap(gt)) == 160
    shifted = np.roll(gt, 2, axis=1)
    assert f_measure(shifted, gt) == 1.0  # a shift within the tolerance is a perfect boundary
    pred = np.roll(gt, 3, axis=1)
    # Shift 3 > 2. Pred ring cols 22..62: top/bottom rows match except col 62 (40 + 40), the left column
    # only rows 20, 21, 57, 58 (within 2 px of the GT top/bottom rows), the right column none: 84/160.
    # Recall is the mirror image: 84/160.
    s = f_measure_scores(pred, gt)
    assert s.precision == pytest.approx(84 / 160) and s.recall == pytest.approx(84 / 160)
    assert s.f == pytest.approx(84 / 160)
    # bound_th >= 1 is a radius in pixels: 3 px makes the 3-px shift perfect.
    assert f_measure(pred, gt, bound_th=3) == 1.0


def test_f_measure_empty_conventions_match_davis() -> None:
    z = np.zeros((40, 40), bool)
    m = z.copy()
    m[10:20, 10:20] = True
    assert f_measure_scores(z, z) == f_measure_scores(m, m)
    assert f_measure(z, z) == 1.0
    s = f_measure_scores(z, m)  # nothing predicted: P = 1, R = 0
    assert (s.precision, s.recall, s.f) == (1.0, 0.0, 0.0)
    s = f_measure_scores(m, z)  # nothing in GT: P = 0, R = 1
    assert (s.precision, s.recall, s.f) == (0.0, 1.0, 0.0)
    full = np.ones((40, 40), bool)
    # DAVIS quirk kept: a full-image mask has no boundary, so its F against an empty mask is 1 (J is 0).
    assert f_measure(full, z) == ref_f_measure(full, z) == 1.0
    jf = j_and_f_scores(full, z)
    assert (jf.j, jf.f, jf.j_and_f) == (0.0, 1.0, 0.5)


def test_f_measure_matches_davis_port_on_random_blobs() -> None:
    pytest.importorskip("skimage")
    rng = np.random.default_rng(2)
    for k in range(12):
        shape = (int(rng.integers(40, 200)), int(rng.integers(40, 360)))
        a, b = blob(rng, shape, touch_border=k % 2 == 0), blob(rng, shape, touch_border=k % 3 == 0)
        for th in (0.008, 0.03, 2):
            assert f_measure(a, b, th) == pytest.approx(ref_f_measure(a, b, th), abs=1e-12)


def test_j_and_f_is_mean_of_j_and_f() -> None:
    gt = np.zeros((100, 100), bool)
    gt[20:60, 20:60] = True
    pred = np.roll(gt, 3, axis=1)
    j = 37 * 40 / (43 * 40)  # overlap 37 columns, union 43 columns
    assert j_and_f(pred, gt) == pytest.approx((j + 84 / 160) / 2)
    s = j_and_f_scores(pred, gt)
    assert s.j == pytest.approx(j) and s.f == pytest.approx(84 / 160)


# ---- depth errors ---------------------------------------------------------------------------------------
def test_depth_errors_by_hand() -> None:
    nan = np.nan
    pred = np.array([[1.0, 2.0, nan], [0.5, 1.2, 3.0]], np.float32)
    gt = np.array([[1.1, 2.0, 1.0], [nan, 1.0, 0.9]], np.float32)
    e = depth_errors(pred, gt)
    # GT valid at 5 pixels, pred valid at 4 of them: errors -0.1, 0, 0.2, 2.1.
    assert e.n == 4 and e.n_gt == 5 and e.valid_fraction == pytest.approx(0.8)
    assert e.mae_m == pytest.approx(2.4 / 4, abs=1e-6)
    assert e.rmse_m == pytest.approx(math.sqrt((0.01 + 0.04 + 4.41) / 4), abs=1e-6)
    assert e.median_abs_m == pytest.approx(0.15, abs=1e-6)
    assert e.bias_m == pytest.approx(2.2 / 4, abs=1e-6)
    # z_range on GT depth (inclusive): 1.1, 1.0, 1.0 considered; pred valid at two: errors -0.1, 0.2.
    e = depth_errors(pred, gt, z_range=(0.95, 1.5))
    assert (e.n, e.n_gt) == (2, 3)
    assert e.mae_m == pytest.approx(0.15, abs=1e-6) and e.bias_m == pytest.approx(0.05, abs=1e-6)
    mask = np.array([[0, 1, 0], [0, 0, 1]], np.uint16)
    e = depth_errors(pred, gt, mask=mask)
    assert (e.n, e.n_gt) == (2, 2) and e.median_abs_m == pytest.approx(1.05, abs=1e-6)


def test_depth_errors_unknowns_and_json() -> None:
    gt = np.array([0.5, np.inf, 0.0, -1.0, 0.7])
    pred = np.array([np.nan, 0.6, 0.6, 0.6, 0.0])
    e = depth_errors(pred, gt)  # inf / 0 / negative are unknown: two GT pixels, no valid prediction
    assert (e.n, e.n_gt, e.valid_fraction) == (0, 2, 0.0)
    assert math.isnan(e.mae_m) and math.isnan(e.rmse_m)
    d = e.to_dict()
    assert d["mae_m"] is None and d["n"] == 0 and set(d) == {f for f in DepthErrors.__dataclass_fields__}
    e = depth_errors(pred, gt, z_range=(2.0, 3.0))
    assert e.n_gt == 0 and math.isnan(e.valid_fraction)
    with pytest.raises(ValueError, match="shape"):
        depth_errors(np.zeros(3), np.zeros(4))
    with pytest.raises(AttributeError):
        e.n = 3  # type: ignore[misc]  # frozen
