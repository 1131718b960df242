"""ClassicalTracker: protocol behaviour on small numpy scenes, accuracy and re-identification on the
synthetic scenarios (SGBM depth, realism on). Full-length figures: benchmarks/classical_scenes.py."""

from __future__ import annotations

import os

import numpy as np
import pytest

from image_helpers import texture as _texture
from stereotrack import registry
from stereotrack.eval import iou
from stereotrack.track.base import Tracker, TrackOutput
from stereotrack.track.classical import ClassicalTracker, ClassicalTrackerConfig


# ---- small numpy scenes -------------------------------------------------------------------------------
def _disc_scene(
    frames: int = 8,
    size: tuple[int, int] = (320, 240),
    radius: int = 30,
    start: tuple[int, int] = (100, 120),
    velocity: tuple[int, int] = (6, 0),
    seed: int = 0,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """A textured red disc sliding over a textured grey-green table: (images, GT masks)."""
    rng = np.random.default_rng(seed)
    w, h = size
    bg = _texture(rng, h, w, (90, 110, 90), 18)
    fg = _texture(rng, h, w, (200, 50, 40), 18)
    yy, xx = np.mgrid[0:h, 0:w]
    images, masks = [], []
    for k in range(frames):
        cx, cy = start[0] + velocity[0] * k, start[1] + velocity[1] * k
        m = (xx - cx) ** 2 + (yy - cy) ** 2 <= radius**2
        img = bg.copy()
        img[m] = np.roll(fg, (velocity[1] * k, velocity[0] * k), axis=(0, 1))[m]  # texture moves with it
        images.append(img)
        masks.append(m)
    return images, masks


def _box(m: np.ndarray, pad: int = 3) -> np.ndarray:
    ys, xs = np.nonzero(m)
    return np.array([xs.min() - pad, ys.min() - pad, xs.max() + pad, ys.max() + pad], float)


def test_registered_and_satisfies_protocol() -> None:
    assert isinstance(registry.create("tracker", "classical", None), ClassicalTracker)
    assert isinstance(ClassicalTracker(), Tracker)


def test_box_prompt_tracks_moving_disc_without_depth() -> None:
    images, masks = _disc_scene()
    tr = ClassicalTracker()
    tr.add_object(7, box=_box(masks[0]))
    assert tr.object_ids == [7]
    ious = []
    for img, gt in zip(images, masks, strict=True):
        out = tr.step(img)
        assert isinstance(out, TrackOutput)
        assert out.ids.tolist() == [7] and out.masks.shape == (1, *gt.shape) and out.masks.dtype == bool
        assert out.present.tolist() == [True]
        assert 0.0 <= out.scores[0] <= 1.0
        ious.append(iou(out.masks[0], gt))
    assert min(ious) > 0.85, ious


def test_points_prompt_segments_the_object() -> None:
    images, masks = _disc_scene(frames=1)
    tr = ClassicalTracker()
    tr.add_object(1, points=np.array([[100, 120], [110, 112], [20, 20]]), labels=np.array([1, 1, 0]))
    out = tr.step(images[0])
    assert iou(out.masks[0], masks[0]) > 0.85


def test_mask_prompt_is_used_as_given_and_reprompt_corrects() -> None:
    images, masks = _disc_scene(frames=3)
    tr = ClassicalTracker()
    tr.add_object(1, mask=masks[0])
    out = tr.step(images[0])
    assert np.array_equal(out.masks[0], masks[0])
    # A wrong box puts the object on the table; re-prompting the same id re-anchors it.
    tr.add_object(1, box=np.array([240, 10, 300, 60]))
    wrong = tr.step(images[1])
    assert iou(wrong.masks[0], masks[1]) < 0.1
    tr.add_object(1, mask=masks[2])
    fixed = tr.step(images[2])
    assert fixed.ids.tolist() == [1] and iou(fixed.masks[0], masks[2]) == 1.0


def test_high_resolution_input_is_processed_downscaled_and_returned_full_size() -> None:
    images, masks = _disc_scene(frames=4, size=(1280, 960), radius=120, start=(400, 480), velocity=(20, 0))
    tr = ClassicalTracker(config=ClassicalTrackerConfig(work_long_side=320))
    tr.add_object(1, box=_box(masks[0], pad=10))
    for img, gt in zip(images, masks, strict=True):
        out = tr.step(img)
        assert out.masks.shape == (1, 960, 1280)
        assert iou(out.masks[0], gt) > 0.85


def test_two_objects_never_share_pixels() -> None:
    # Two discs of the same colour touching: the tracker must split, not double-count, the pixels.
    a_imgs, a_masks = _disc_scene(frames=5, start=(120, 120), velocity=(3, 0))
    b_imgs, b_masks = _disc_scene(frames=5, start=(182, 120), velocity=(-3, 0), seed=1)
    images = [np.where(bm[..., None], bi, ai) for ai, bi, bm in zip(a_imgs, b_imgs, b_masks, strict=True)]
    tr = ClassicalTracker()
    tr.add_object(1, box=_box(a_masks[0]))
    tr.add_object(2, box=_box(b_masks[0]))
    for img in images:
        out = tr.step(img)
        assert not (out.masks[0] & out.masks[1]).any()
        assert out.masks[0].any() and out.masks[1].any()


def test_lost_object_reports_absent_and_comes_back() -> None:
    images, masks = _disc_scene(frames=10, velocity=(0, 0))
    bg = _disc_scene(frames=1, radius=0)[0][0]
    hidden = {4, 5, 6}
    images = [bg if k in hidden else img for k, img in enumerate(images)]
    tr = ClassicalTracker()
    tr.add_object(3, box=_box(masks[0]))
    for k, img in enumerate(images):
        out = tr.step(img)
        if k in hidden:
            assert out.present.tolist() == [False] and not out.masks[0].any(), k
        else:
            assert out.present.tolist() == [True], k
            assert iou(out.masks[0], masks[k]) > 0.85, k


def test_prompt_errors_name_the_problem() -> None:
    tr = ClassicalTracker()
    tr.add_object(1, box=np.array([400, 10, 500, 60]))
    with pytest.raises(
        ValueError, match=r"box \[400\.0, 10\.0, 500\.0, 60\.0\] lies outside the 320x240 image"
    ):
        tr.step(np.zeros((240, 320, 3), np.uint8))
    with pytest.raises(ValueError, match="mask alone"):
        tr.add_object(2, box=np.array([0, 0, 5, 5]), mask=np.ones((4, 4), bool))
    with pytest.raises(ValueError, match="x0 < x1"):
        tr.add_object(2, box=np.array([10, 10, 5, 20]))
    with pytest.raises(ValueError, match="foreground"):
        tr.add_object(2, points=np.array([[3, 3]]), labels=np.array([0]))
    with pytest.raises(KeyError, match="unknown id"):
        tr.remove_object(99)


def test_box_with_clicks_is_one_prompt() -> None:
    """The shared Prompt rule: a box and points together (SAM2 accepts them too)."""
    images, masks = _disc_scene(frames=1)
    gt = masks[0] == 1
    ys, xs = np.nonzero(gt)
    inside = [float(xs.mean()), float(ys.mean())]
    tr = ClassicalTracker()
    tr.add_object(1, box=_box(masks[0]), points=np.array([inside]), labels=np.array([1]))
    (obj,) = tr.step(images[0])
    inter = np.count_nonzero(obj.mask & gt)
    assert obj.mask[int(inside[1]), int(inside[0])] and inter / np.count_nonzero(obj.mask | gt) > 0.8


def test_remove_and_reset() -> None:
    images, masks = _disc_scene(frames=2)
    tr = ClassicalTracker()
    tr.add_object(1, box=_box(masks[0]))
    tr.add_object(2, box=np.array([10, 10, 60, 60]))
    assert len(tr.step(images[0])) == 2
    tr.remove_object(2)
    assert tr.step(images[1]).ids.tolist() == [1]
    tr.reset()
    assert tr.object_ids == []
    out = tr.step(images[1])
    assert len(out) == 0 and out.masks.shape == (0, 240, 320)


# ---- synthetic scenarios ------------------------------------------------------------------------------
def _render(name: str, frames: int, resolution: tuple[int, int]):
    synthetic = pytest.importorskip("stereotrack.sources.synthetic")
    from stereotrack.depth import SGBMDepth

    os.environ.setdefault(synthetic.RENDERER_ENV, "tiny")
    with synthetic.SyntheticSource.from_spec(name, frames=frames, resolution=resolution) as src:
        sgbm = SGBMDepth(src.camera)
        seq = [(f.left, sgbm.depth(f.left, f.right), f.gt.masks) for f in src]
        return src.camera, seq


def _gt_box(m: np.ndarray, pad: float = 0.05) -> np.ndarray:
    ys, xs = np.nonzero(m)
    dx, dy = pad * (np.ptp(xs) + 1), pad * (np.ptp(ys) + 1)
    return np.array([xs.min() - dx, ys.min() - dy, xs.max() + dx, ys.max() + dy])


def _mean_iou(name: str, frames: int, resolution: tuple[int, int]) -> float:
    camera, seq = _render(name, frames, resolution)
    tr = ClassicalTracker(camera)
    ids = [int(i) for i in np.unique(seq[0][2]) if i]
    for i in ids:
        tr.add_object(i, box=_gt_box(seq[0][2] == i))
    per_obj: dict[int, list[float]] = {i: [] for i in ids}
    for left, depth, gt in seq:
        out = tr.step(left, depth)
        assert not (out.masks.sum(axis=0) > 1).any(), "objects share pixels"
        for r, i in enumerate(out.ids.tolist()):
            g = gt == i
            if g.any() or out.masks[r].any():
                per_obj[i].append(iou(out.masks[r], g))
    return float(np.mean([np.mean(v) for v in per_obj.values()]))


@pytest.mark.slow
def test_apple_gt_boxes_mean_iou() -> None:
    # Fewer frames than the benchmark's 30 means faster camera motion: a harder version of the claim.
    assert _mean_iou("apple", frames=8, resolution=(640, 360)) >= 0.85


@pytest.mark.slow
def test_fruit_1_gt_boxes_mean_iou() -> None:
    assert _mean_iou("fruit-1", frames=8, resolution=(640, 360)) >= 0.75


@pytest.mark.slow
def test_occlusion_apple_is_refound_with_its_id() -> None:
    # 12 frames: the apple moves ~3.6 cm and the camera ~3 cm per frame, hidden for frames 3-8.
    camera, seq = _render("occlusion", frames=12, resolution=(480, 270))
    apple = 1
    tr = ClassicalTracker(camera)
    for i in [int(v) for v in np.unique(seq[0][2]) if v]:
        tr.add_object(i, box=_gt_box(seq[0][2] == i))
    areas = [int((gt == apple).sum()) for _, _, gt in seq]
    hidden = [k for k, a in enumerate(areas) if a == 0]
    assert hidden and hidden[-1] < len(seq) - 2, f"scenario changed: apple areas {areas}"
    refound = []
    for k, (left, depth, gt) in enumerate(seq):
        out = tr.step(left, depth)
        r = out.ids.tolist().index(apple)
        if areas[k] == 0:
            assert not out.present[r] and not out.masks[r].any(), f"frame {k}: hallucinated a hidden apple"
        elif k > hidden[-1] and areas[k] > 0.5 * areas[0]:
            refound.append(bool(out.present[r]) and iou(out.masks[r], gt == apple) > 0.7)
    assert refound and all(refound[-2:]), refound


@pytest.mark.slow
def test_worker_threads_and_late_depth_give_the_same_masks() -> None:
    """Per-object GrabCut on worker threads (each object its own seed) and depth handed over as a
    callable (the pipeline computes it beside the flow) change no pixel: the masks equal those of the
    single-threaded tracker given the depth up front, frame by frame."""
    from stereotrack.track.classical.tracker import ClassicalTracker as Tracker

    camera, seq = _render("fruit-1", frames=5, resolution=(640, 360))
    ids = [int(i) for i in np.unique(seq[0][2]) if i]
    runs = []
    for workers, late in ((1, False), (3, True)):
        tr = Tracker(camera, ClassicalTrackerConfig(workers=workers))
        for i in ids:
            tr.add_object(i, box=_gt_box(seq[0][2] == i))
        calls: list[int] = []

        def later(d: np.ndarray, calls: list[int] = calls) -> np.ndarray:
            calls.append(1)
            return d

        runs.append(
            [tr.step(left, (lambda d=depth: later(d)) if late else depth).masks for left, depth, _ in seq]
        )
        assert len(calls) == (len(seq) if late else 0)
    single, threaded = runs
    assert len(ids) >= 3 and all(m.any(axis=(1, 2)).all() for m in single)  # every object tracked
    for k, (a, b) in enumerate(zip(single, threaded, strict=True)):
        assert np.array_equal(a, b), f"frame {k}: {np.count_nonzero(a != b)} pixels differ"


def test_box_cropped_statistics_equal_the_whole_frame_formulas() -> None:
    """The tracker's per-object statistics gathered on each mask's box (position, centre, surroundings
    histogram from the frame's counts) equal the whole-frame formulas, bit for bit, also at the border."""
    import cv2

    from stereotrack.track.classical.appearance import bin_index, colour_histogram
    from stereotrack.track.classical.segment import dilate
    from stereotrack.track.classical.tracker import _centre, _robust_position, _surround_histogram

    rng = np.random.default_rng(3)
    h, w = 90, 160
    index = bin_index(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), 16)
    points = rng.normal(0.0, 1.0, (h, w, 3)).astype(np.float32)
    points[rng.random((h, w)) < 0.1, 2] = np.nan
    counts: list[np.ndarray] = []
    for cx, cy, r in ((80, 45, 20), (3, 4, 12), (155, 88, 9), (60, 20, 1)):
        m = np.zeros((h, w), np.uint8)
        cv2.circle(m, (cx, cy), r, 1, -1)
        m = m > 0
        p = points[m]
        p = p[np.isfinite(p[:, 2])]
        pos, rad = _robust_position(points, m)
        if len(p) < 20:  # too few depth points for a position
            assert pos is None and rad == 0.0
        else:
            c = np.median(p, axis=0)
            radius = min(float(np.percentile(np.linalg.norm(p - c, axis=1), 80)), 0.5)
            assert pos is not None and np.array_equal(pos, c.astype(np.float32)) and rad == radius
        ys, xs = np.nonzero(m)
        centre = _centre(m)
        assert centre is not None and np.allclose(centre, [xs.mean(), ys.mean()], atol=1e-4)
        reference = colour_histogram(index, ~dilate(m, 3), 16)
        assert np.array_equal(_surround_histogram(index, m, 16, counts), reference)
    assert len(counts) == 1  # the frame's counts are computed once
    assert (
        _centre(np.zeros((h, w), bool)) is None
        and _robust_position(points, np.zeros((h, w), bool))[0] is None
    )


def test_fast_statistics_equal_numpys_formulas_bit_for_bit() -> None:
    """The tracker's faster forms of numpy's formulas give the same bits: the 3-D distance (squares
    summed in numpy's order, float32 and float64, NaN and inf kept), the frame's bin counts (OpenCV's
    histogram) and a mask's histogram counted on its box."""
    import cv2

    from stereotrack.track.classical.appearance import bin_index, colour_histogram
    from stereotrack.track.classical.segment import bbox
    from stereotrack.track.classical.tracker import _box_histogram, _frame_counts, _norm3

    rng = np.random.default_rng(7)
    for dtype in (np.float32, np.float64):
        d = (rng.normal(0.0, 1.0, (120, 90, 3)) * rng.choice([1e-3, 1.0, 1e3], (120, 90, 1))).astype(dtype)
        d[::7, ::5, 1], d[::11, ::3, 2] = np.nan, np.inf
        expected = np.linalg.norm(d, axis=-1)
        got = _norm3(d.copy())
        assert got.dtype == expected.dtype and np.array_equal(got, expected, equal_nan=True)
    for bins in (2, 16, 41):
        index = bin_index(rng.integers(0, 256, (60, 80, 3), dtype=np.uint8), bins)
        assert np.array_equal(_frame_counts(index, bins), np.bincount(index.ravel(), minlength=bins**3))
        m = np.zeros((60, 80), np.uint8)
        cv2.circle(m, (70, 8), 12, 1, -1)
        mask = m > 0
        reference = colour_histogram(index, mask, bins)
        assert np.array_equal(_box_histogram(index, mask, bins, bbox(mask)), reference)
        assert np.array_equal(_box_histogram(index, mask, bins, None), reference)


@pytest.mark.parametrize("near_first", [True, False])
def test_overlaps_go_to_the_previous_owner_then_the_nearer_object(near_first: bool) -> None:
    """Two proposals overlap: where one of them was (its warped mask) it keeps the pixels; elsewhere
    the object with the smaller median depth (the one in front) wins; pixels outside the overlap stay."""
    import cv2

    from stereotrack.track.classical.tracker import _Frame

    h, w = 60, 90
    discs = []
    for cx in (35, 55):
        m = np.zeros((h, w), np.uint8)
        cv2.circle(m, (cx, 30), 15, 1, -1)
        discs.append(m > 0)
    a, b = discs
    z = np.full((h, w), 2.0, np.float32)
    z[a], z[b & ~a] = (0.5, 1.0) if near_first else (1.0, 0.5)  # the overlap reads as a's depth
    z[::7, ::3] = np.nan  # holes in the depth do not count
    points = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=-1)
    frame = _Frame(image=np.zeros((h, w, 3), np.uint8), gray=np.zeros((h, w), np.uint8), index=np.zeros(0))
    frame.points = points
    owned = np.zeros((h, w), bool)
    owned[:, :44] = True  # a held the overlap's left part last frame
    proposals = {1: a.copy(), 2: b.copy()}
    ClassicalTracker._resolve_overlaps(proposals, {1: a & owned, 2: b & ~owned}, frame)
    both = a & b
    assert not (proposals[1] & proposals[2]).any()
    assert np.array_equal(proposals[1] & ~both, a & ~both) and np.array_equal(proposals[2] & ~both, b & ~a)
    assert proposals[1][both & owned].all() and proposals[2][both & ~owned].all()  # previous owner first
    proposals = {1: a.copy(), 2: b.copy()}
    ClassicalTracker._resolve_overlaps(
        proposals, {1: np.zeros_like(a), 2: np.zeros_like(b)}, frame
    )  # no owner
    winner, loser = (1, 2) if near_first else (2, 1)
    assert proposals[winner][both].all() and not proposals[loser][both].any()


@pytest.mark.parametrize("size", [(640, 360), (320, 180), (427, 240)])
def test_working_depth_is_the_nearest_resize_with_unknowns_as_nan(size: tuple[int, int]) -> None:
    """The depth the tracker works on is OpenCV's nearest resize of the frame's (a view at exactly half
    size) with non-positive and non-finite values NaN; its points are that depth back-projected."""
    import cv2

    from stereotrack.track.classical.tracker import _Frame

    w, h = size
    rng = np.random.default_rng(17)
    depth = rng.uniform(0.2, 3.0, (360, 640)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.3] = np.nan
    depth[rng.random(depth.shape) < 0.05] = np.inf
    depth[rng.random(depth.shape) < 0.05] = -1.0
    depth[rng.random(depth.shape) < 0.05] = 0.0
    tracker = ClassicalTracker()
    frame = _Frame(image=np.zeros((h, w, 3), np.uint8), gray=np.zeros((h, w), np.uint8), index=np.zeros(0))
    tracker._prepare_depth(frame, depth, 640, 360, w, h)
    z = depth if (w, h) == (640, 360) else cv2.resize(depth, (w, h), interpolation=cv2.INTER_NEAREST)
    expected = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    assert frame.points is not None and frame.points.shape == (h, w, 3)
    assert np.array_equal(frame.points[..., 2], expected, equal_nan=True)


def test_enough_depth_is_the_fraction_of_finite_pixels() -> None:
    """The no-depth decision counts finite pixels (NaN and inf are unknown) against the fraction of
    the frame, at and around the threshold, however the valid pixels are spread over the rows."""
    from stereotrack.track.classical.tracker import _enough_depth

    rng = np.random.default_rng(19)
    for k in range(60):
        h, w = (int(v) for v in rng.integers(1, 50, 2))
        depth = np.full((h, w), np.nan, np.float32)
        count = int(rng.integers(0, h * w + 1)) if k % 3 else min(h * w, 10)
        flat = depth.reshape(-1)
        flat[rng.choice(h * w, count, replace=False)] = 1.0
        flat[np.flatnonzero(np.isnan(flat))[: int(rng.integers(0, 3))]] = np.inf
        for fraction in (0.0, count / (h * w), max(count - 1, 0) / (h * w), 0.5, 1.0):
            expected = np.count_nonzero(np.isfinite(depth)) > fraction * depth.size
            assert _enough_depth(depth, fraction) == expected


def test_bbox_is_the_extent_of_the_mask() -> None:
    """bbox = (min x, min y, max x + 1, max y + 1) of the mask's pixels, None when empty; also for
    masks touching the border, single pixels and a strided view."""
    from stereotrack.track.classical.segment import bbox

    rng = np.random.default_rng(13)
    for k in range(200):
        h, w = (int(v) for v in rng.integers(1, 40, 2))
        m = rng.random((h, w)) < [0.0, 0.002, 0.05, 0.5][k % 4]
        view = m[::2, 1:] if k % 5 == 0 else m
        ys, xs = np.nonzero(view)
        expected = None if len(xs) == 0 else (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        assert bbox(view) == expected


def test_point_map_back_projects_each_pixel() -> None:
    """x = (u - cx) / fx * z, y = (v - cy) / fy * z, z, in float32 as the pinhole model computes it,
    NaN where the depth is unknown; an empty map stays empty."""
    from stereotrack.track.classical.plane import point_map

    rng = np.random.default_rng(11)
    z = rng.uniform(0.3, 3.0, (37, 53)).astype(np.float32)
    z[rng.random(z.shape) < 0.2] = np.nan
    fx, fy, cx, cy = 61.5, 63.25, 26.0, 18.5
    got = point_map(z, fx, fy, cx, cy)
    vv, uu = np.mgrid[:37, :53].astype(np.float32)
    x = (uu - np.float32(cx)) / np.float32(fx) * z
    y = (vv - np.float32(cy)) / np.float32(fy) * z
    assert got.shape == (37, 53, 3) and got.dtype == np.float32
    assert np.array_equal(got, np.stack([x, y, z], axis=-1), equal_nan=True)
    assert np.isnan(got[np.isnan(z)]).all()
    assert point_map(np.zeros((0, 4), np.float32), fx, fy, cx, cy).shape == (0, 4, 3)


def test_bin_index_is_the_joint_colour_bin() -> None:
    from stereotrack.track.classical.appearance import bin_index

    img = np.random.default_rng(5).integers(0, 256, (37, 53, 3), dtype=np.uint8)
    img[0, 0], img[0, 1] = (0, 0, 0), (255, 255, 255)
    for bins in (2, 12, 16, 64):  # powers of two shift, other counts take the lookup table
        q = (img.astype(np.int64) * bins) // 256
        expected = (q[..., 0] * bins + q[..., 1]) * bins + q[..., 2]
        got = bin_index(img, bins)
        assert got.dtype == np.int32 and np.array_equal(got, expected)
        assert got[0, 0] == 0 and got[0, 1] == bins**3 - 1


@pytest.mark.parametrize("factor", [2, 4])
def test_upsampled_masks_equal_the_full_frame_upsampling(factor: int) -> None:
    """At a power-of-two working scale the output is upsampled on each mask's box: it must equal the
    whole-frame linear upsampling of the working mask (the reference), a disc at the border included."""
    import cv2

    images, masks = _disc_scene(frames=4, start=(40, 120), velocity=(-8, 0))  # slides off the left edge
    big = [cv2.resize(im, (320 * factor, 240 * factor), interpolation=cv2.INTER_NEAREST) for im in images]
    tr = ClassicalTracker(config=ClassicalTrackerConfig(work_long_side=320))
    tr.add_object(1, box=_box(masks[0]) * factor)
    for img in big:
        out = tr.step(img)
        work = tr._tracks[1].mask
        assert work.shape == (240, 320) and work.any()
        ref = cv2.resize(
            work.astype(np.uint8) * 255, (320 * factor, 240 * factor), interpolation=cv2.INTER_LINEAR
        )
        assert np.array_equal(out.masks[0], ref > 127)
