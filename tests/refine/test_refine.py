"""Refinement accuracy on analytic ground truth, the thesis rule, and the contract of refine_depth."""

from __future__ import annotations

import numpy as np
import pytest

from stereotrack.camera import StereoCamera
from stereotrack.refine import RefineConfig, refine_depth, refiner_names
from stereotrack.refine.synth import add_stereo_noise, ellipsoid, planar_patch, punch_holes, rotation_xy

CAM = StereoCamera.from_fov(1280, 720, 700.0, 0.063)


def _rmse_mm(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a.astype(np.float64) - b) ** 2)) * 1e3)


def _scene(gt: np.ndarray, mask: np.ndarray, outliers: float, seed: int) -> dict[str, np.ndarray]:
    holes = punch_holes(mask, fraction=0.8, blob_fraction=0.4, seed=seed)
    raw = add_stereo_noise(gt, CAM, sigma_px=0.25, outlier_fraction=outliers, seed=seed + 1)
    raw[holes | ~mask] = np.nan
    return {"gt": gt, "mask": mask, "holes": mask & ~np.isfinite(raw), "raw": raw}


@pytest.fixture(scope="module")
def book() -> dict[str, np.ndarray]:
    """A 20 x 15 cm book cover at 0.5 m, tilted 30 deg about x and 20 deg about y: ~50k px."""
    gt, mask = planar_patch(CAM, (0.02, -0.01, 0.5), (0.2, 0.15), rotation_xy(np.deg2rad(30), np.deg2rad(20)))
    return _scene(gt, mask, outliers=0.0, seed=0)


@pytest.fixture(scope="module")
def apple() -> dict[str, np.ndarray]:
    """A slightly oblate 10 cm apple (semi-axes 5, 4.5, 5 cm) centred 0.45 m away."""
    gt, mask = ellipsoid(CAM, (-0.03, 0.02, 0.45), (0.05, 0.045, 0.05))
    return _scene(gt, mask, outliers=0.0, seed=2)


def test_scenes_are_what_the_claims_need(book, apple) -> None:
    for s in (book, apple):
        assert 0.79 <= s["holes"].sum() / s["mask"].sum() <= 0.81
    assert 45_000 <= book["mask"].sum() <= 60_000
    # the stereo noise is real: raw valid pixels of the book are ~1.4 mm off (0.25 px at 0.5 m)
    v = book["mask"] & ~book["holes"]
    assert 1.0 < _rmse_mm(book["raw"][v], book["gt"][v]) < 2.0


def test_plane_fills_the_flat_object_within_1mm(book) -> None:
    res = refine_depth(book["raw"], book["mask"][None], CAM, method="plane")
    h = book["holes"]
    assert np.isfinite(res.depth[h]).all()
    assert _rmse_mm(res.depth[h], book["gt"][h]) <= 1.0
    rep = res.reports[0]
    assert rep.method == "plane" and rep.skipped is None
    assert rep.hole_ratio_before == pytest.approx(h.sum() / book["mask"].sum())
    assert rep.hole_ratio_after == 0.0
    assert rep.n_filled == h.sum() and rep.n_replaced == 0
    # the residual is the measurement noise, not model error
    assert 1.0e-3 < rep.residual_m < 2.0e-3


def test_quadric_fills_the_apple_within_6mm_and_beats_the_plane(apple) -> None:
    h = apple["holes"]
    quad = refine_depth(apple["raw"], apple["mask"][None], CAM, method="quadric")
    plane = refine_depth(apple["raw"], apple["mask"][None], CAM, method="plane")
    e_quad = _rmse_mm(quad.depth[h], apple["gt"][h])
    e_plane = _rmse_mm(plane.depth[h], apple["gt"][h])
    assert e_quad <= 6.0
    assert e_plane > 2 * e_quad  # a plane flattens the apple (the thesis' complaint)


def test_auto_picks_plane_for_book_and_quadric_for_apple(book, apple) -> None:
    assert refine_depth(book["raw"], book["mask"][None], CAM).reports[0].method == "plane"
    assert refine_depth(apple["raw"], apple["mask"][None], CAM).reports[0].method == "quadric"


@pytest.mark.parametrize("outliers", [0.0, 0.03])
def test_auto_never_changes_valid_pixels_and_is_not_worse_than_raw(outliers: float) -> None:
    """Per object: measured pixels come back bit-identical; with realistic stereo noise (0.25 px plus 3%
    mismatches) the whole refined mask is no worse than the raw valid pixels; on the flat object also
    with Gaussian noise alone. (A quadric's ~2 mm model error on the apple exceeds 0.25 px Gaussian noise
    at 0.45 m, so that case is reported, not asserted: table 0 of benchmarks/refine_scenes.py.)"""
    book_gt, book_m = planar_patch(
        CAM, (0.02, -0.01, 0.5), (0.2, 0.15), rotation_xy(np.deg2rad(30), np.deg2rad(20))
    )
    apple_gt, apple_m = ellipsoid(CAM, (-0.03, 0.02, 0.45), (0.05, 0.045, 0.05))
    for name, (gt, m) in {"book": (book_gt, book_m), "apple": (apple_gt, apple_m)}.items():
        s = _scene(gt, m, outliers=outliers, seed=5)
        res = refine_depth(s["raw"], s["mask"][None], CAM, method="auto")
        valid = s["mask"] & ~s["holes"]
        np.testing.assert_array_equal(res.depth[valid], s["raw"][valid])
        after = _rmse_mm(res.depth[s["mask"]], gt[s["mask"]])
        before = _rmse_mm(s["raw"][valid], gt[valid])
        if outliers > 0 or name == "book":
            assert after <= before, (name, outliers, after, before)


def test_replace_outliers_repairs_mismatches() -> None:
    gt, m = planar_patch(CAM, (0.02, -0.01, 0.5), (0.2, 0.15), rotation_xy(np.deg2rad(30), np.deg2rad(20)))
    s = _scene(gt, m, outliers=0.03, seed=7)
    valid = s["mask"] & ~s["holes"]
    kept = refine_depth(s["raw"], m[None], CAM)
    fixed = refine_depth(s["raw"], m[None], CAM, replace_outliers=True)
    assert kept.reports[0].n_replaced == 0
    assert fixed.reports[0].n_replaced > 0.02 * valid.sum()
    assert _rmse_mm(fixed.depth[valid], gt[valid]) < 0.5 * _rmse_mm(kept.depth[valid], gt[valid])


def test_plane_is_recovered_exactly() -> None:
    """Hand check: a noise-free tilted plane with 90% random holes is refilled to float32 precision."""
    gt, m = planar_patch(CAM, (-0.1, 0.05, 0.7), (0.3, 0.2), rotation_xy(np.deg2rad(-40), np.deg2rad(25)))
    rng = np.random.default_rng(0)
    raw = gt.copy()
    holes = m & (rng.random(m.shape) < 0.9)
    raw[holes] = np.nan
    for method in ("plane", "quadric", "auto"):
        res = refine_depth(raw, m[None], CAM, method=method)
        err = np.abs(res.depth[holes].astype(np.float64) - gt[holes])
        assert err.max() < 2e-6 * 0.7 * 10, (method, err.max())  # ~1e-5 m: float32 rounding
        assert res.reports[0].residual_m < 1e-5


def test_too_few_points_is_skipped_and_depth_unchanged() -> None:
    gt, m = planar_patch(CAM, (0.0, 0.0, 0.5), (0.1, 0.1), np.eye(3))
    raw = np.full(gt.shape, np.nan, dtype=np.float32)
    keep = np.flatnonzero(m)[:: max(1, m.sum() // 20)][:20]  # 20 valid pixels < min_points = 50
    raw.ravel()[keep] = gt.ravel()[keep]
    raw[~m] = 0.8  # background depth must not leak into the object either
    for method in refiner_names():
        res = refine_depth(raw, m[None], CAM, method=method)
        np.testing.assert_array_equal(res.depth, raw)
        rep = res.reports[0]
        assert rep.method == "none" and "20 valid depth pixels" in rep.skipped
        assert rep.n_filled == 0 and rep.hole_ratio_after == rep.hole_ratio_before


def test_empty_and_degenerate_masks_are_reported() -> None:
    raw = np.full((CAM.height, CAM.width), 0.5, dtype=np.float32)
    masks = np.zeros((2, CAM.height, CAM.width), dtype=bool)
    masks[1, 300, 100:900] = True  # one image row: no plane is determined
    raw[300, 100:900:2] = np.nan
    res = refine_depth(raw, masks, CAM, method="plane")
    assert res.reports[0].skipped == "empty mask"
    assert "degenerate" in res.reports[1].skipped
    np.testing.assert_array_equal(res.depth, raw)


def test_only_holes_inside_masks_change(book) -> None:
    raw = book["raw"].copy()
    rng = np.random.default_rng(3)
    raw[~book["mask"]] = rng.uniform(0.3, 2.0, (~book["mask"]).sum())
    raw[~book["mask"] & (rng.random(raw.shape) < 0.5)] = np.nan  # background holes stay holes
    before = raw.copy()
    for method in ("plane", "quadric", "auto"):
        res = refine_depth(raw, book["mask"][None], CAM, method=method)
        changed = ~((res.depth == raw) | (np.isnan(res.depth) & np.isnan(raw)))
        assert not (changed & ~book["holes"]).any(), method
        assert changed[book["holes"]].all()
    np.testing.assert_array_equal(raw, before)  # the input is never written


def test_instance_map_equals_stack(book, apple) -> None:
    # two objects side by side in one frame: the book and the apple, shifted apart
    depth = np.where(book["mask"], book["raw"], np.nan).astype(np.float32)
    apple_m = np.roll(apple["mask"], -300, axis=1) & ~book["mask"]
    depth[apple_m] = np.roll(apple["raw"], -300, axis=1)[apple_m]
    stack = np.stack([np.zeros_like(apple_m), book["mask"], apple_m])  # row 0 empty: ids follow rows
    inst = np.zeros(depth.shape, dtype=np.uint16)
    inst[book["mask"]], inst[apple_m] = 1, 2
    for method in refiner_names():
        a = refine_depth(depth, stack, CAM, method=method)
        b = refine_depth(depth, inst, CAM, method=method)
        np.testing.assert_array_equal(a.depth, b.depth)
        assert [r.id for r in b.reports] == [1, 2]
        for ra, rb in zip(a.reports[1:], b.reports, strict=True):
            assert (ra.method, ra.n_filled, ra.residual_m) == (rb.method, rb.n_filled, rb.residual_m)


# ---- the thesis rule ----------------------------------------------------------------------------------
def test_thesis_rule_branches_by_hole_ratio() -> None:
    gt, m = planar_patch(CAM, (0.0, 0.0, 0.6), (0.2, 0.2), rotation_xy(np.deg2rad(20), 0.0))
    rng = np.random.default_rng(1)
    u = rng.random(m.shape)
    expected = {0.5: "thesis-wls", 0.8: "thesis-ransac", 0.95: None}
    for ratio, method in expected.items():
        raw = np.where(m & (u < ratio), np.nan, gt).astype(np.float32)
        rep = refine_depth(raw, m[None], CAM, method="thesis").reports[0]
        if method is None:
            assert rep.method == "none" and "defines no fit" in rep.skipped
        else:
            assert rep.method == method and rep.skipped is None
            # it writes its plane over the whole mask, as the thesis' module did
            assert rep.n_replaced == (m & ~(u < ratio)).sum()


def test_thesis_ransac_uses_the_2mm_threshold() -> None:
    """A plane with 30% of its valid pixels pushed 1.5 mm or 5 mm off: RANSAC with T = 2 mm treats the
    1.5 mm ones as inliers (plane pulled towards them) and the 5 mm ones as outliers (plane unbiased)."""
    gt, m = planar_patch(CAM, (0.0, 0.0, 0.5), (0.2, 0.2), np.eye(3))
    rng = np.random.default_rng(4)
    holes = m & (rng.random(m.shape) < 0.8)
    bump = m & ~holes & (rng.random(m.shape) < 0.3)
    for off, biased in ((0.0015, True), (0.005, False)):
        raw = np.where(holes, np.nan, gt + np.where(bump, off, 0)).astype(np.float32)
        res = refine_depth(raw, m[None], CAM, method="thesis")
        bias = float(np.mean(res.depth[holes] - gt[holes]))
        assert res.reports[0].method == "thesis-ransac"
        if biased:
            assert bias == pytest.approx(0.3 * off, abs=2e-4)
        else:
            assert abs(bias) < 1e-4


def test_thesis_is_reproduced_and_ours_beat_it(book, apple) -> None:
    """Errors beside each other (printed with -s): the thesis' depth-space plane over the whole mask is
    worse than ours on both objects; on the apple by far."""
    rows = []
    for name, s, ours in (("book", book, "plane"), ("apple", apple, "quadric")):
        m, h = s["mask"], s["holes"]
        th = refine_depth(s["raw"], m[None], CAM, method="thesis")
        us = refine_depth(s["raw"], m[None], CAM, method="auto")
        assert th.reports[0].method == "thesis-ransac"  # r = 0.8
        e_th, e_us = _rmse_mm(th.depth[m], s["gt"][m]), _rmse_mm(us.depth[m], s["gt"][m])
        rows.append((name, e_th, _rmse_mm(th.depth[h], s["gt"][h]), e_us, _rmse_mm(us.depth[h], s["gt"][h])))
        assert us.reports[0].method == ours
        assert e_us < e_th
    print("\nobject  thesis mask/holes RMSE mm   auto mask/holes RMSE mm")
    for r in rows:
        print(f"{r[0]:6s}  {r[1]:8.2f} {r[2]:8.2f}          {r[3]:8.2f} {r[4]:8.2f}")
    assert rows[1][1] > 5.0  # the co-planar assumption flattens the apple


# ---- inputs -------------------------------------------------------------------------------------------
def test_bad_inputs_name_the_problem(book) -> None:
    with pytest.raises(ValueError, match="camera expects"):
        refine_depth(book["raw"][:100], book["mask"][None, :100], CAM)
    with pytest.raises(ValueError, match="masks"):
        refine_depth(book["raw"], book["mask"][None, :100], CAM)
    with pytest.raises(ValueError, match="integer dtype"):
        refine_depth(book["raw"], book["mask"].astype(np.float32), CAM)
    with pytest.raises(ValueError, match=r"unknown refiner backend .spline.; choose one of: auto"):
        refine_depth(book["raw"], book["mask"], CAM, method="spline")
    with pytest.raises(TypeError, match="unknown option"):
        refine_depth(book["raw"], book["mask"], CAM, replace_outlier=True)
    with pytest.raises(ValueError, match="min_points"):
        RefineConfig(min_points=2)


def test_options_and_config_are_equivalent(book) -> None:
    a = refine_depth(book["raw"], book["mask"], CAM, min_points=10**6)
    b = refine_depth(book["raw"], book["mask"], CAM, config=RefineConfig(min_points=10**6))
    assert a.reports[0].skipped == b.reports[0].skipped and a.reports[0].skipped is not None
    assert a.report(0).id == 0
    with pytest.raises(KeyError, match="ids"):
        a.report(7)


@pytest.mark.parametrize("share", [0.5, 0.25])
def test_auto_skips_objects_no_surface_describes(share: float) -> None:
    """A mask spanning a 10 cm depth step (a cup's rim and its inside) on ``share`` of its width, with
    stereo noise: no plane or quadric fits, so auto leaves the holes alone (reported) instead of inventing
    depth. (Limits, measured: a step on <= 10% of the mask is filled from the majority plane, and a
    noise-free step on 30-35% gets a quadric compromise with a 9 mm residual, under the thresholds.)"""
    gt, m = planar_patch(CAM, (0.0, 0.0, 0.5), (0.2, 0.2), np.eye(3))
    cols = np.flatnonzero(m.any(axis=0))
    step = m & (np.arange(CAM.width)[None, :] >= cols[-1] - share * len(cols))
    gt = add_stereo_noise(np.where(step, gt + 0.1, gt).astype(np.float32), CAM)
    raw = np.where(m & (np.random.default_rng(0).random(m.shape) < 0.5), np.nan, gt).astype(np.float32)
    auto = refine_depth(raw, m[None], CAM)
    rep = auto.reports[0]
    assert rep.method == "none" and rep.skipped.startswith("fit residual"), rep
    np.testing.assert_array_equal(auto.depth, raw)
    off = refine_depth(raw, m[None], CAM, max_residual_m=None)
    assert off.reports[0].n_filled > 0
    assert refine_depth(raw, m[None], CAM, method="plane").reports[0].n_filled > 0
