"""The GrabCut path's size-chosen working resolution (``refine_mask(target_px=...)``): a large object
is cut at the reduced scale and still matches its ground truth; small objects are cut as before; the
sure labels hold at full resolution. Scenes are built in the test; expectations are their ground truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import stereotrack.track.classical.segment as segment
from image_helpers import texture
from stereotrack.eval import iou
from stereotrack.track.classical.segment import refine_mask


def _blob(h: int, w: int, cx: float, cy: float, r: float) -> np.ndarray:
    """A non-convex object: a disc with three lobes (its boundary has curvature to get wrong)."""
    yy, xx = np.mgrid[0:h, 0:w]
    ang = np.arctan2(yy - cy, xx - cx)
    return np.hypot(xx - cx, yy - cy) <= r * (1 + 0.25 * np.cos(3 * ang))


def _scene(rng: np.random.Generator, r: float) -> tuple[np.ndarray, np.ndarray]:
    h, w = 360, 640
    gt = _blob(h, w, 320, 180, r)
    img = np.where(
        gt[..., None], texture(rng, h, w, (200, 60, 50), 18), texture(rng, h, w, (60, 120, 80), 18)
    )
    return img, gt


def _prior(gt: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """The ground truth moved by a flow error of (dx, dy) px: what the warp hands GrabCut."""
    mat = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(gt.astype(np.uint8), mat, gt.shape[::-1], flags=cv2.INTER_NEAREST) > 0


def _cut(img: np.ndarray, prior: np.ndarray, target_px: int, **kw: np.ndarray) -> np.ndarray:
    side = float(np.sqrt(np.count_nonzero(prior)))
    cv2.setRNGSeed(0)
    return refine_mask(
        img,
        prior,
        core_px=int(0.12 * side),
        band_px=int(0.12 * side),
        iterations=2,
        target_px=target_px,
        **kw,
    )


def _grabcut_sizes(monkeypatch: pytest.MonkeyPatch) -> list[tuple[int, int]]:
    """Records the (h, w) of every image GrabCut is run on."""
    seen: list[tuple[int, int]] = []
    run = segment.run_grabcut

    def spy(image: np.ndarray, labels: np.ndarray, iterations: int, *rest: object) -> np.ndarray | None:
        seen.append(image.shape[:2])
        return run(image, labels, iterations, *rest)  # type: ignore[arg-type]

    monkeypatch.setattr(segment, "run_grabcut", spy)
    return seen


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_large_object_cut_at_reduced_resolution_matches_its_ground_truth(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    img, gt = _scene(np.random.default_rng(seed), 110)  # sqrt(area) ~ 200 working px
    prior = _prior(gt, 7, -5)
    assert iou(prior, gt) < 0.92  # the prior alone is clearly off
    seen = _grabcut_sizes(monkeypatch)
    full = _cut(img, prior, 0)
    reduced = _cut(img, prior, 48)
    # Cut at ~1/4 of the size (a 17th of the pixels): upsampled alone the boundary would be up to half a
    # reduced pixel off (IoU 0.984 here); snapped to the image's edges it is back on them.
    assert iou(full, gt) > 0.99
    assert iou(reduced, gt) > iou(full, gt) - 0.005
    (fh, fw), (rh, rw) = seen
    scale = 48 / np.sqrt(np.count_nonzero(prior))
    assert abs(rw - fw * scale) <= 1 and abs(rh - fh * scale) <= 1


def test_an_object_below_the_target_is_cut_at_working_resolution(monkeypatch: pytest.MonkeyPatch) -> None:
    img, gt = _scene(np.random.default_rng(3), 30)  # sqrt(area) ~ 55 px < 64
    prior = _prior(gt, 3, 2)
    seen = _grabcut_sizes(monkeypatch)
    full = _cut(img, prior, 0)
    same = _cut(img, prior, 64)
    assert seen[0] == seen[1]
    np.testing.assert_array_equal(same, full)
    assert iou(same, gt) > 0.95


def test_the_reduced_cut_keeps_the_core_and_never_takes_sure_background() -> None:
    rng = np.random.default_rng(4)
    img, gt = _scene(rng, 110)
    prior = _prior(gt, 4, 0)
    # Another object's pixels (sure background) overlapping the band and part of the object itself.
    other = np.zeros_like(gt)
    other[150:220, 420:520] = True
    core = np.zeros_like(gt)
    core[160:200, 300:340] = True
    out = _cut(img, prior, 48, sure_bg=other, sure_fg=core)
    assert not (out & other).any()
    assert out[core].all()
    assert iou(out, gt & ~other) > 0.95


@pytest.mark.slow
def test_the_tracker_cuts_large_objects_at_reduced_size_keeps_them_and_repeats_on_threads(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Through ``ClassicalTracker`` (GrabCut path, SGBM depth): with ``grabcut_target_px`` the tracked
    apples' cuts run on reduced crops, the masks stay within 0.01 mean IoU of the full-resolution
    tracker's against the ground truth, and worker threads give the same masks as one thread."""
    from test_classical import _gt_box, _render

    from stereotrack.track.classical import ClassicalTracker, ClassicalTrackerConfig

    camera, seq = _render("apple", frames=8, resolution=(640, 360))
    ids = [int(i) for i in np.unique(seq[0][2]) if i]
    fg_sides: list[float] = []
    run = segment.run_grabcut

    def spy(image: np.ndarray, labels: np.ndarray, iterations: int, *rest: object) -> np.ndarray | None:
        if iterations == ClassicalTrackerConfig().track_iterations:
            fg_sides.append(float(np.sqrt(np.count_nonzero((labels == 1) | (labels == 3)))))
        return run(image, labels, iterations, *rest)  # type: ignore[arg-type]

    monkeypatch.setattr(segment, "run_grabcut", spy)
    scores, masks = {}, {}
    for target, workers in ((0, 1), (32, 1), (32, 3)):
        tr = ClassicalTracker(camera, ClassicalTrackerConfig(grabcut_target_px=target, workers=workers))
        for i in ids:
            tr.add_object(i, box=_gt_box(seq[0][2] == i))
        outs = [tr.step(*seq[0][:2])]  # the prompts' own cuts run at full size
        fg_sides.clear()
        outs += [tr.step(left, depth) for left, depth, _ in seq[1:]]
        masks[target, workers] = [o.masks for o in outs]
        scores[target, workers] = np.mean(
            [
                iou(m, gt == i)
                for o, (_, _, gt) in zip(outs, seq, strict=True)
                for m, i in zip(o.masks, o.ids, strict=True)
            ]
        )
        if target:  # every tracked cut's object at most the target (+ the label map's nearest resize)
            assert fg_sides and max(fg_sides) <= 1.1 * target
        else:
            assert max(fg_sides) > 1.5 * 32  # the apples are large enough for the test to mean something
    assert scores[32, 1] > scores[0, 1] - 0.01 and scores[32, 1] >= 0.85
    for a, b in zip(masks[32, 1], masks[32, 3], strict=True):
        np.testing.assert_array_equal(a, b)
