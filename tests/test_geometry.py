"""Object 3-D summaries against analytic boxes and planes."""

from __future__ import annotations

import numpy as np
import pytest

from stereotrack.camera import StereoCamera
from stereotrack.frame import FrameResult
from stereotrack.geometry import (
    column_median,
    dominant_normal,
    mask_indices,
    pca_box,
    quantile_sorted,
    robust_centroid,
    robust_inliers,
    voxel_downsample,
)
from stereotrack.refine.synth import planar_patch, rotation_xy
from stereotrack.summaries import objects_3d

CAM = StereoCamera.from_fov(1280, 720, 700.0, 0.063)
R_BOOK = rotation_xy(np.deg2rad(30), np.deg2rad(20))
C_BOOK = np.array([0.02, -0.01, 0.5])


def _box_points(n: int, dims: np.ndarray, rot: np.ndarray, centre: np.ndarray, seed: int = 0) -> np.ndarray:
    local = (np.random.default_rng(seed).random((n, 3)) - 0.5) * dims
    return local @ rot.T + centre


def test_pca_box_of_a_solid_box() -> None:
    dims = np.array([0.3, 0.2, 0.1])
    rot = rotation_xy(0.4, -0.7)
    centre = np.array([0.1, -0.2, 0.8])
    c, r, ext = pca_box(_box_points(40_000, dims, rot, centre))
    np.testing.assert_allclose(ext, dims, atol=2e-3)
    np.testing.assert_allclose(c, centre, atol=1e-3)
    np.testing.assert_allclose(np.abs(r.T @ rot), np.eye(3), atol=0.02)  # same axes up to sign
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_plane_object_from_depth() -> None:
    """A 20 x 15 cm book cover at 0.5 m, tilted: extents, normal and centroid from its depth map."""
    depth, mask = planar_patch(CAM, tuple(C_BOOK), (0.2, 0.15), R_BOOK)
    depth = np.where(mask, depth, 2.0).astype(np.float32)  # background depth must not enter
    (obj,) = objects_3d(depth, mask[None], CAM, max_points=None).objects
    assert obj.n_points == mask.sum() == len(obj.points)
    # extents: the side lengths, within a pixel footprint (~1 mm at 0.5-0.6 m); thickness ~0
    np.testing.assert_allclose(obj.extents_m, [0.2, 0.15, 0.0], atol=2e-3)
    np.testing.assert_allclose(np.abs(obj.box_rotation[:, 0] @ R_BOOK[:, 0]), 1.0, atol=1e-3)
    # normal: the patch's, pointing at the camera
    n_true = R_BOOK[:, 2] if R_BOOK[:, 2] @ C_BOOK < 0 else -R_BOOK[:, 2]
    np.testing.assert_allclose(obj.normal, n_true, atol=1e-3)
    # box centre: the patch centre; centroid: the mean of camera.backproject (independent code path)
    np.testing.assert_allclose(obj.box_center_m, C_BOOK, atol=2e-3)
    np.testing.assert_allclose(obj.centroid_m, CAM.backproject(depth, mask).mean(axis=0), atol=1e-9)
    assert obj.depth_median_m == pytest.approx(float(np.median(depth[mask])))


def test_subsampled_statistics_match_full_resolution() -> None:
    depth, mask = planar_patch(CAM, tuple(C_BOOK), (0.2, 0.15), R_BOOK)
    depth = np.where(mask, depth, 2.0).astype(np.float32)
    (full,) = objects_3d(depth, mask[None], CAM, max_points=None).objects
    (fast,) = objects_3d(depth, mask[None], CAM).objects  # default: ~4k-point subsample
    assert fast.n_points == full.n_points == mask.sum() and len(fast.points) < 4500
    np.testing.assert_allclose(fast.centroid_m, full.centroid_m, atol=5e-4)
    np.testing.assert_allclose(fast.extents_m, full.extents_m, atol=2e-3)
    np.testing.assert_allclose(fast.normal, full.normal, atol=1e-3)


def test_box_of_a_square_is_not_turned_by_pca() -> None:
    """PCA's in-plane axes are arbitrary for a square; the box must still be the 17 x 17 cm square, not
    its 24 cm diagonal."""
    rot = rotation_xy(np.deg2rad(-25), np.deg2rad(-15))
    depth, mask = planar_patch(CAM, (0.21, 0.02, 0.5), (0.17, 0.17), rot)
    (obj,) = objects_3d(depth, mask[None], CAM).objects
    np.testing.assert_allclose(obj.extents_m, [0.17, 0.17, 0.0], atol=2.5e-3)


def test_robust_centroid_ignores_background_leaks() -> None:
    pts = _box_points(20_000, np.array([0.1, 0.1, 0.01]), np.eye(3), np.array([0.0, 0.0, 0.5]))
    leaks = pts[:2000] + np.array([0.0, 0.0, 0.3])  # 9% of edge pixels take the table behind: 30 cm further
    both = np.vstack([pts, leaks])
    assert np.linalg.norm(both.mean(axis=0) - pts.mean(axis=0)) > 0.02  # the plain mean moves 2.7 cm
    np.testing.assert_allclose(robust_centroid(both), pts.mean(axis=0), atol=1e-3)
    np.testing.assert_allclose(robust_centroid(pts), pts.mean(axis=0), atol=1e-12)  # clean data: the mean


def test_dominant_normal_picks_the_largest_face() -> None:
    rng = np.random.default_rng(1)
    top = np.c_[rng.uniform(-0.1, 0.1, 8000), np.full(8000, 0.0), rng.uniform(0.5, 0.7, 8000)]  # y = 0 plane
    side = np.c_[rng.uniform(-0.1, 0.1, 2000), rng.uniform(0.0, 0.05, 2000), np.full(2000, 0.5)]  # z = 0.5
    n = dominant_normal(np.vstack([top, side]) + np.array([0.0, 0.1, 0.0]))  # the face lies below the camera
    # y down: "towards the camera" is -y; side points within the 3 mm inlier band tilt it by < 0.3 deg
    np.testing.assert_allclose(n, [0.0, -1.0, 0.0], atol=5e-3)


def test_voxel_downsample_averages_per_voxel() -> None:
    g = (np.arange(10) + 0.5) * 1e-3  # a 1 cm cube of 1000 points, 1 mm apart
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    cols = np.zeros((len(pts), 3), dtype=np.uint8)
    cols[pts[:, 0] < 0.005] = 200
    out, oc = voxel_downsample(pts, 0.005, cols)
    assert out.shape == (8, 3)
    np.testing.assert_allclose(np.sort(np.unique(out.round(6))), [0.0025, 0.0075])
    np.testing.assert_array_equal(oc[:, 0] == 200, out[:, 0] < 0.005)  # colours averaged per voxel
    assert oc.dtype == np.uint8
    assert len(voxel_downsample(pts, 0.02)) == 1
    with pytest.raises(ValueError, match="voxel_m"):
        voxel_downsample(pts, 0.0)


def test_objects_3d_fills_frame_result_and_handles_empty_masks() -> None:
    depth, mask = planar_patch(CAM, tuple(C_BOOK), (0.2, 0.15), R_BOOK)
    masks = np.stack([mask, np.zeros_like(mask)])
    objs = objects_3d(depth, masks, CAM, voxel_m=0.005)
    res = FrameResult(index=0, timestamp=0.0, ids=np.array([4, 9]), labels=["book", "gone"], masks=masks)
    for name, value in objs.as_fields().items():
        setattr(res, name, value)
    book, gone = list(res.objects())
    assert book.n_points == mask.sum() and gone.n_points == 0
    assert np.isnan(gone.centroid_m).all() and np.isnan(gone.depth_median_m)
    np.testing.assert_allclose(book.extent_m, objs.objects[0].extents_m)
    assert len(objs.objects[0].points) < 0.1 * mask.sum()  # voxel-thinned cloud, full-res statistics
    # the same objects through an instance map
    inst = mask.astype(np.uint16) * 5
    (same,) = objects_3d(depth, inst, CAM).objects
    assert same.id == 5
    np.testing.assert_allclose(same.centroid_m, objs.objects[0].centroid_m)


def test_mask_indices_conventions() -> None:
    inst = np.zeros((4, 5), dtype=np.uint16)
    inst[0, 1], inst[2, 3], inst[3, 0] = 7, 2, 7
    ids, groups = mask_indices(inst, (4, 5))
    assert ids.tolist() == [2, 7]
    assert [g.tolist() for g in groups] == [[13], [1, 15]]
    stack = np.stack([inst == 2, inst == 7])
    ids2, groups2 = mask_indices(stack, (4, 5))
    assert ids2.tolist() == [0, 1] and [g.tolist() for g in groups2] == [[13], [1, 15]]
    with pytest.raises(ValueError, match="expected"):
        mask_indices(inst[:3], (4, 5))
    with pytest.raises(ValueError, match="bool"):
        mask_indices(stack.astype(np.uint8), (4, 5))


@pytest.mark.slow
def test_fruit1_apple_centroids_from_sgbm_within_5mm() -> None:
    """Issue 5's claim: centroid from SGBM depth + GT mask within 5 mm of the centroid from GT depth + GT
    mask, for each apple of ``fruit-1`` at 640x360, median over frames (camera ~0.85 m -> ~0.25 m)."""
    synthetic = pytest.importorskip("stereotrack.sources.synthetic.source")
    depth_mod = pytest.importorskip("stereotrack.depth")
    errors: dict[int, list[float]] = {}
    with synthetic.SyntheticSource.from_spec("fruit-1", frames=6, resolution=(640, 360)) as src:
        sgbm = depth_mod.SGBMDepth(src.camera)
        apples = [k for k, v in src.labels.items() if v == "apple"]
        assert len(apples) == 3
        for f in src:
            masks = f.gt.masks[None] == np.array(apples)[:, None, None]
            ref = objects_3d(f.gt.depth, masks, f.camera).centroids_m
            got = objects_3d(sgbm.depth(f.left, f.right), masks, f.camera).centroids_m
            for k, e in zip(apples, np.linalg.norm(got - ref, axis=1), strict=True):
                errors.setdefault(k, []).append(float(e))
    medians = {k: float(np.median(v)) for k, v in errors.items()}
    assert all(len(v) == 6 and np.isfinite(v).all() for v in errors.values())
    assert max(medians.values()) <= 0.005, medians


def test_frame_summaries_match_full_resolution_objects() -> None:
    """The pipeline's batched fast path against the per-object full-resolution statistics."""
    from stereotrack.summaries import frame_summaries

    book_depth, book = planar_patch(CAM, tuple(C_BOOK), (0.2, 0.15), R_BOOK)
    tile_depth, tile = planar_patch(CAM, (-0.15, 0.05, 0.6), (0.06, 0.04), np.eye(3))  # a small one too
    depth = np.where(book, book_depth, np.where(tile, tile_depth, np.nan)).astype(np.float32)
    rng = np.random.default_rng(0)
    depth[rng.random(depth.shape) < 0.3] = np.nan  # holes: counts must follow the valid pixels
    masks = np.stack([book, tile & ~book, np.zeros_like(book)])  # the third object is empty
    full = objects_3d(depth, masks, CAM, max_points=None)
    fast = frame_summaries(depth, masks, CAM)
    np.testing.assert_array_equal(fast.n_points, full.n_points)
    assert fast.n_points[2] == 0 and np.isnan(fast.centroids_m[2]).all() and np.isnan(fast.normals[2]).all()
    np.testing.assert_allclose(fast.centroids_m[:2], full.centroids_m[:2], atol=5e-4)
    np.testing.assert_allclose(fast.depth_median_m[:2], full.depth_median_m[:2], atol=5e-4)
    np.testing.assert_allclose(fast.normals[:2], full.normals[:2], atol=5e-3)
    # PCA-aligned box (no min-area search): exact for a rectangle, within a pixel footprint
    np.testing.assert_allclose(fast.extents_m[:2], full.extents_m[:2], atol=3e-3)
    inst = np.zeros(depth.shape, np.uint16)
    inst[book], inst[tile & ~book] = 1, 2
    from_map = frame_summaries(depth, inst, CAM)  # instance map input: same numbers
    np.testing.assert_allclose(from_map.centroids_m, fast.centroids_m[:2])


@pytest.mark.parametrize("n", [1, 2, 5, 64, 4095, 4096])
def test_column_median_equals_numpy_median(n: int) -> None:
    rng = np.random.default_rng(n)
    for dtype in (np.float64, np.float32):
        p = rng.normal(size=(n, 3)).astype(dtype)
        p[::3] = np.round(p[::3])  # ties, as depth quantisation gives
        assert np.array_equal(column_median(p), np.median(p, axis=0))
    p[n // 2, 1] = np.nan  # non-finite input: numpy's NaN rule
    assert np.array_equal(column_median(p), np.median(p, axis=0), equal_nan=True)


@pytest.mark.parametrize("n", [1, 2, 3, 10, 91, 1000])
@pytest.mark.parametrize("q", [0.0, 0.25, 0.5, 0.75, 0.9, 0.999, 1.0])
def test_quantile_sorted_equals_numpy_quantile(n: int, q: float) -> None:
    rng = np.random.default_rng(n)
    a = rng.normal(size=(n, 3))
    a[::4] = np.round(a[::4], 1)  # ties
    assert np.array_equal(quantile_sorted(np.sort(a, axis=0), q), np.quantile(a, q, axis=0))
    col = a[:, 0]
    pct = 100 * q  # np.percentile divides by 100 as box3d does
    assert float(quantile_sorted(np.sort(col), pct / 100)) == np.percentile(col, pct)


def test_robust_inliers_is_the_per_axis_mad_test() -> None:
    rng = np.random.default_rng(5)
    p = rng.normal(size=(2001, 3)) * [0.01, 0.02, 0.005]
    p[::50] += 0.2  # outliers
    p[:40, 2] = 0.3  # a flat patch: the floor of the scale
    for k in (2.0, 4.0):
        med = np.median(p, axis=0)
        scale = np.maximum(1.4826 * np.median(np.abs(p - med), axis=0), 0.002)
        expected = np.all(np.abs(p - med) <= k * scale, axis=1)
        assert np.array_equal(robust_inliers(p, k), expected)
        assert np.array_equal(
            robust_inliers(p[:-1], k),
            np.all(  # even count: the mean of the middle two
                np.abs(p[:-1] - np.median(p[:-1], axis=0))
                <= k
                * np.maximum(1.4826 * np.median(np.abs(p[:-1] - np.median(p[:-1], axis=0)), axis=0), 0.002),
                axis=1,
            ),
        )


@pytest.mark.parametrize("n", [1, 2, 3, 2047, 2048])
def test_batched_median_equals_numpy_median(n: int) -> None:
    from stereotrack.summaries import _median

    rng = np.random.default_rng(n)
    p = np.round(rng.normal(size=(3, n, 3)), 2)  # ties
    assert np.array_equal(_median(p, axis=1), np.median(p, axis=1))
    assert np.array_equal(_median(p[..., 2], axis=1), np.median(p[..., 2], axis=1))
