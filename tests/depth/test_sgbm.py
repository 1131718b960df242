import numpy as np
import pytest

from stereotrack import StereoCamera, StereoFrame
from stereotrack.depth import CameraDepth, SGBMDepth, disparity_range, make_depth

# Middlebury 2014 "Motorcycle" at quarter size as scikit-image ships it (calib.txt / 4).
MOTO_F, MOTO_B, MOTO_DOFFS = 994.978, 0.193001, 31.086


def test_disparity_range_covers_working_range() -> None:
    cam = StereoCamera.from_fov(1280, 720, 700.0, 0.063)
    lo, num = disparity_range(cam, 0.15, 2.0)
    assert num % 16 == 0
    assert lo <= 44.1 / 2.0 and lo + num - 1 >= 44.1 / 0.15  # d = fx*B/Z = 44.1/Z


def test_middlebury_motorcycle_accuracy() -> None:
    skdata = pytest.importorskip("skimage.data")
    left, right, gt = skdata.stereo_motorcycle()  # gt: disparity, inf = unknown; x_right = x_left - d
    h, w = gt.shape
    cam = StereoCamera(MOTO_F, MOTO_F, w / 2, h / 2, MOTO_B, w, h, doffs=MOTO_DOFFS)
    fb = cam.focal_baseline
    sgbm = SGBMDepth(cam, z_min_m=fb / (64 + MOTO_DOFFS), z_max_m=fb / (4 + MOTO_DOFFS))
    disp = sgbm.disparity(left, right)
    valid_gt = np.isfinite(gt)
    returned = np.isfinite(disp) & valid_gt
    bad2 = float(np.mean(np.abs(disp[returned] - gt[returned]) > 2.0))
    density = returned.sum() / valid_gt.sum()
    assert bad2 <= 0.07, f"bad-2.0 {bad2:.3f}"
    assert density >= 0.85, f"density {density:.3f}"
    # depth() is disparity pushed through the camera model.
    depth = sgbm.depth(left, right)
    np.testing.assert_allclose(depth[returned], fb / (disp[returned] + MOTO_DOFFS), rtol=1e-5)


def _shifted_pair(d: int, h: int = 120, w: int = 200) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    tex = rng.integers(0, 256, (h, w + d), dtype=np.uint8)
    tex = np.repeat(tex[..., None], 3, axis=2)
    left = np.ascontiguousarray(tex[:, :w])  # x_right = x_left - d
    right = np.ascontiguousarray(tex[:, d:])
    return left, right


def test_fronto_parallel_plane_recovers_disparity_and_depth() -> None:
    cam = StereoCamera.from_fov(200, 120, 100.0, 0.1)  # fx*B = 10 px*m
    left, right = _shifted_pair(20)  # d = 20 -> Z = 0.5 m
    sgbm = SGBMDepth(cam, z_min_m=0.2, z_max_m=2.0)
    disp = sgbm.disparity(left, right)
    ok = np.isfinite(disp)
    assert ok[:, :20].mean() < 0.01  # x < d: outside the right image; matches there are dropped
    assert ok[:, 20:].mean() > 0.95  # the rest of the left strip is matched thanks to the padding
    assert np.median(np.abs(disp[ok] - 20.0)) < 0.1
    np.testing.assert_allclose(np.nanmedian(sgbm.depth(left, right)), 0.5, rtol=5e-3)


def test_out_of_range_is_nan() -> None:
    cam = StereoCamera.from_fov(200, 120, 100.0, 0.1)
    left, right = _shifted_pair(20)  # Z = 0.5 m, outside 1-2 m
    disp = SGBMDepth(cam, z_min_m=1.0, z_max_m=2.0).disparity(left, right)
    assert np.isfinite(disp).mean() < 0.05


def test_wls_post_filter_fills_unmatchable_pixels() -> None:
    cam = StereoCamera.from_fov(200, 120, 100.0, 0.1)
    left, right = _shifted_pair(20)
    patch = (slice(40, 80), slice(80, 140))
    left[patch] = np.random.default_rng(5).integers(0, 256, (40, 60, 1), dtype=np.uint8)  # no true match
    plain = SGBMDepth(cam, 0.2, 2.0).disparity(left, right)
    wls = SGBMDepth(cam, 0.2, 2.0, post_filter="wls").disparity(left, right)
    assert np.isfinite(wls[patch]).mean() > np.isfinite(plain[patch]).mean() + 0.05
    assert np.isfinite(wls).mean() >= np.isfinite(plain).mean()
    assert np.nanmedian(np.abs(wls - 20.0)) < 0.5


def test_estimate_and_errors() -> None:
    cam = StereoCamera.from_fov(200, 120, 100.0, 0.1)
    left, right = _shifted_pair(20)
    frame = StereoFrame(left, right, cam)
    est = make_depth("sgbm", cam)
    assert np.nanmedian(est.estimate(frame)) == pytest.approx(0.5, rel=5e-3)
    with pytest.raises(ValueError, match="--depth sgbm"):
        CameraDepth(cam).estimate(frame)
    with pytest.raises(ValueError, match="unknown depth backend"):
        make_depth("lidar", cam)
    with pytest.raises(ValueError, match="left image is 100x60"):
        SGBMDepth(cam).disparity(left[:60, :100], right)
    with pytest.raises(ValueError, match="z_min_m"):
        SGBMDepth(cam, z_min_m=2.0, z_max_m=1.0)


def test_grey_pair_of_some_rows_equals_those_rows_of_the_whole_pair() -> None:
    rng = np.random.default_rng(4)
    cam = StereoCamera.from_fov(200, 120, 100.0, 0.1)
    left, right = (rng.integers(0, 256, (120, 200, 3), dtype=np.uint8) for _ in range(2))
    sgbm = SGBMDepth(cam)
    gl, gr, pad = sgbm.grey_pair(left, right)
    assert pad == sgbm.min_disparity + sgbm.num_disparities
    for rows in ((0, 120), (17, 64), (100, 120)):
        rl, rr, rpad = sgbm.grey_pair(left, right, rows)
        assert rpad == pad
        np.testing.assert_array_equal(rl, gl[rows[0] : rows[1]])
        np.testing.assert_array_equal(rr, gr[rows[0] : rows[1]])
    with pytest.raises(ValueError, match="camera is 200x120"):
        sgbm.grey_pair(left[:, :100], right, (0, 10))


@pytest.mark.parametrize("post_filter", ["none", "wls"])
def test_right_pass_beside_the_left_gives_the_same_disparities(post_filter: str) -> None:
    cv2 = pytest.importorskip("cv2")
    if post_filter == "wls" and not hasattr(cv2, "ximgproc"):
        pytest.skip("WLS needs opencv-contrib")
    rng = np.random.default_rng(5)
    cam = StereoCamera.from_fov(240, 160, 120.0, 0.1)
    tex = cv2.GaussianBlur(rng.integers(0, 256, (160, 300), dtype=np.uint8), (3, 3), 0)
    left = np.dstack([tex[:, 30:270]] * 3)
    right = np.dstack([tex[:, 50:290]] * 3)  # a plane at 20 px: right(x) = left(x + 20)
    out = {}
    for side in (True, False):
        sgbm = SGBMDepth(cam, post_filter=post_filter, side_by_side=side)
        out[side] = [sgbm.disparity(left, right) for _ in range(2)]
    for a, b in zip(out[True], out[False], strict=True):
        np.testing.assert_array_equal(a, b)  # NaN where NaN
    d = out[True][0]
    assert np.mean(np.abs(d[np.isfinite(d)] - 20) <= 1) > 0.9 and np.isfinite(d).mean() > 0.5


@pytest.mark.parametrize("as_numpy", [False, True])
def test_finish_equals_the_three_tests(as_numpy: bool) -> None:
    """finish drops exactly d < d_lo, d > d_hi and x - d < 0 (values on and beside both limits, NaN,
    +-inf; camera fields as Python or numpy floats, whose comparisons differ in precision)."""
    f = np.float64 if as_numpy else float
    cam = StereoCamera(fx=f(700.3), fy=f(700.3), cx=f(64.0), cy=f(48.0), baseline_m=f(0.1203),
                       width=128, height=96, doffs=f(1.37))  # fmt: skip
    sg = SGBMDepth(cam, z_min_m=0.4, z_max_m=3.0)
    d_lo = cam.focal_baseline / sg.config.z_max_m - cam.doffs
    d_hi = cam.focal_baseline / sg.config.z_min_m - cam.doffs
    rng = np.random.default_rng(5)
    near = [np.float32(v) for v in (d_lo, d_hi)]
    near += [np.nextafter(v, np.float32(s * np.inf)) for v in list(near) for s in (-1, 1)]
    vals = np.concatenate([rng.uniform(-5, d_hi + 20, 3000), near, [np.nan, np.inf, -np.inf]])
    for x0 in (0, 17, 150):
        d = rng.choice(vals.astype(np.float32), (30, 128))
        d[:, :12] = np.arange(x0, x0 + 12, dtype=np.float32) + np.float32(rng.choice([-0.0625, 0.0, 0.0625]))
        cols = np.arange(x0, x0 + d.shape[1], dtype=np.float32)[None, :]
        with np.errstate(invalid="ignore"):
            want = np.where((d < d_lo) | (d > d_hi) | (cols - d < 0), np.nan, d)
        got = sg.finish(d.copy(), x0)
        assert got.tobytes() == want.astype(np.float32).tobytes()
