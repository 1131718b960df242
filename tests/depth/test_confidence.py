"""Depth confidence: SGBM depth survives only where stereo has a real signal; the tracker ignores the rest."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereotrack.camera import StereoCamera
from stereotrack.depth import SGBMDepth
from stereotrack.depth.confidence import (
    DepthConfidenceConfig,
    left_right_consistent,
    supported,
    texture_energy,
)
from stereotrack.track.classical import ClassicalTracker

W, H = 320, 240


def _camera() -> StereoCamera:
    # fx = W, baseline 0.1 m: z 0.15..2 m searches disparities 16..213 px
    return StereoCamera.from_fov(W, H, float(W), 0.1)


def _texture(seed: int, h: int, w: int, sigma: float = 1.2) -> np.ndarray:
    rng = np.random.default_rng(seed)
    g = cv2.GaussianBlur(rng.integers(0, 256, (h, w)).astype(np.float32), (0, 0), sigma)
    return cv2.normalize(g, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def _pair(disparity: int, flat: tuple[slice, slice] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A fronto-parallel textured plane at ``disparity`` px: right(x) = left(x + d)."""
    base = _texture(0, H, W + disparity)
    if flat is not None:  # a textureless patch on the plane itself (left-image coordinates)
        base[flat] = 128
    left, right = base[:, :W], base[:, disparity : disparity + W]
    return np.dstack([left] * 3), np.dstack([right] * 3)


def test_left_right_check_against_hand_made_maps() -> None:
    dl = np.full((1, 8), np.nan, np.float32)
    dr = np.full((1, 8), np.nan, np.float32)
    dl[0, 5], dr[0, 3] = 2.0, 2.0  # consistent: left 5 -> right 3, which points back by 2
    dl[0, 6], dr[0, 4] = 2.0, 4.0  # inconsistent by 2 px
    dl[0, 1] = 3.0  # lands left of the right image
    out = left_right_consistent(dl, dr, 1.0)
    assert out.tolist() == [[False, False, False, False, False, True, False, False]]


def test_left_right_check_equals_a_per_pixel_loop() -> None:
    """Random maps (NaN, +-inf, half-pixel disparities that round either way, targets outside the
    image) against the check written out pixel by pixel."""
    rng = np.random.default_rng(3)
    h, w = 23, 41
    dl = (rng.integers(-40, 50 * 16, (h, w)) / 16).astype(np.float32)
    dr = (rng.integers(-40, 50 * 16, (h, w)) / 16).astype(np.float32)
    dl[rng.random((h, w)) < 0.2] = np.nan
    dr[rng.random((h, w)) < 0.2] = np.nan
    dl[0, :3], dl[1, :2] = (np.inf, -np.inf, 2.5), (0.5, 1.5)
    dr[:, ::3] = np.round(dl[:, ::3])  # plenty of consistent pairs
    expected = np.zeros((h, w), bool)
    for y in range(h):
        for x in range(w):
            d = float(dl[y, x])
            if not np.isfinite(d):
                continue
            xr = int(np.round(np.float32(x) - np.float32(d)))
            if 0 <= xr < w and np.isfinite(dr[y, xr]):
                expected[y, x] = abs(float(dr[y, xr]) - d) <= 1.0
    out = left_right_consistent(dl, dr, 1.0)
    assert expected.sum() > 20
    np.testing.assert_array_equal(out, expected)


def test_texture_and_support_helpers() -> None:
    g = np.zeros((20, 20), np.uint8)
    g[:, 10:] = 200  # one vertical edge
    e = texture_energy(g, 3)
    assert e[:, 9:11].min() > 1000 and e[:, :7].max() == 0 and e[:, 14:].max() == 0
    m = np.zeros((20, 20), bool)
    m[0:10, 0:10] = True  # 100 px
    m[15, 15] = True  # isolated
    assert supported(m, 50).sum() == 100 and supported(m, 1).sum() == 101


def test_textured_pair_keeps_most_pixels_and_their_true_disparity() -> None:
    left, right = _pair(60)
    d = SGBMDepth(_camera()).disparity(left, right)
    kept = np.isfinite(d)
    # the left strip (x < 60) has no counterpart in the right image: it cannot be confident
    assert kept[:, 70:].mean() > 0.9
    err = np.abs(d[kept] - 60)
    assert err.max() <= 1.5 and (err <= 0.5).mean() > 0.99  # subpixel SGBM: a few pixels off by 1


def test_identical_images_give_next_to_no_confident_depth() -> None:
    img = np.dstack([_texture(3, H, W, sigma=2.0)] * 3)  # blobs: plain SGBM finds 'matches'
    raw = SGBMDepth(_camera(), confidence=False).disparity(img, img)
    d = SGBMDepth(_camera()).disparity(img, img)
    assert np.isfinite(raw).mean() > 0.01  # plain SGBM returns "valid" bogus depth here ...
    assert np.isfinite(d).mean() < 0.002  # ... the confident map (next to) none


def test_flat_patch_and_search_limit_are_not_confident() -> None:
    flat = (slice(80, 160), slice(140, 220))
    left, right = _pair(60, flat)
    d = SGBMDepth(_camera()).disparity(left, right)
    assert np.isfinite(d[90:150, 150:210]).mean() < 0.05
    cam = _camera()
    lo = SGBMDepth(cam, confidence=False).min_disparity
    left, right = _pair(lo)  # the plane sits exactly at the smallest searched disparity
    assert np.isfinite(SGBMDepth(cam, confidence=False).disparity(left, right)).mean() > 0.5
    assert np.isfinite(SGBMDepth(cam).disparity(left, right)).mean() < 0.01


def test_config_is_checked() -> None:
    with pytest.raises(ValueError, match="texture_window"):
        DepthConfidenceConfig(texture_window=4)


@pytest.mark.slow
def test_tracker_on_mono_fed_as_stereo_matches_no_depth() -> None:
    # A textured disc moving over a textured background, the same image as left and right.
    cam = _camera()
    bg, fg = _texture(5, H, W, sigma=3.0), _texture(6, H, W, sigma=3.0)
    yy, xx = np.mgrid[0:H, 0:W]
    sgbm = SGBMDepth(cam)
    runs = []
    for use_depth in (False, True):
        tr = ClassicalTracker(cam)
        masks = []
        for k in range(6):
            disc = (xx - 110 - 6 * k) ** 2 + (yy - 120) ** 2 <= 45**2
            img = np.dstack([np.where(disc, fg // 2 + 100, bg // 2)] * 3).astype(np.uint8)
            if k == 0:
                tr.add_object(1, mask=disc)
            z = sgbm.depth(img, img) if use_depth else None
            masks.append(tr.step(img, z).masks[0])
        runs.append(np.stack(masks))
    assert np.array_equal(runs[0], runs[1])


@pytest.mark.parametrize("density", [0.02, 0.3, 0.55, 0.75])
def test_supported_equals_a_component_area_reference(density: float) -> None:
    """Against scipy's 8-connected labelling and each region's area: few and many small regions, a
    map whose labels need 32 bits' test for their count (checkerboard bound) and non-bool input."""
    from scipy import ndimage

    rng = np.random.default_rng(int(density * 100))
    for shape in ((40, 60), (300, 450), (520, 520)):
        m = rng.random(shape) < density
        lab, _ = ndimage.label(m, structure=np.ones((3, 3), bool))
        area = np.bincount(lab.ravel())
        for n in (2, 5, 30):
            want = (area >= n)[lab] & m
            got = supported(m, n)
            assert got.dtype == bool and np.array_equal(got, want)
            assert np.array_equal(supported(m.astype(np.uint8) * 3, n), want)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_left_right_consistent_equals_a_pixel_loop(dtype: type) -> None:
    """Against a per-pixel reading of the definition: half-pixel ties (numpy's rounding), columns off
    both edges, NaN and infinite disparities on either side; float64 takes the numpy gather."""
    rng = np.random.default_rng(11)
    h, w = 23, 57
    dl = (rng.integers(-40, 80 * 8, (h, w)) / 8).astype(dtype)
    dr = (rng.integers(-40, 80 * 8, (h, w)) / 8).astype(dtype)
    dl[rng.random((h, w)) < 0.1] = np.nan
    dr[rng.random((h, w)) < 0.1] = np.nan
    dl[0, :4] = (np.inf, -np.inf, -1e9, 1e9)
    dl[1, :] = np.arange(w) + 0.5  # ties at x - d = -0.5: round to -0.0, inside
    dr[2, :] = dl[2, :] + rng.choice([-1.0, -0.5, 1.0, 1.5], w)
    want = np.zeros((h, w), bool)
    for y in range(h):
        for x in range(w):
            d = float(dl[y, x])
            if not np.isfinite(d):
                continue
            xr = float(np.round(np.float32(x) - np.float32(d))) if dtype == np.float32 else round(x - d)
            if 0 <= xr < w:
                want[y, x] = bool(abs(float(dr[y, int(xr)]) - d) <= 1.0)
    assert np.array_equal(left_right_consistent(dl, dr, 1.0), want)
