"""GrabCut's warm start (``run_grabcut``/``refine_mask`` with an object's ``ColourModels``): a warm cut
starts from the kept models instead of a fresh k-means fit, and a moving object followed by warm cuts
frame after frame stays on its ground truth, as close as fresh cuts. Scenes are built in the test."""

from __future__ import annotations

import cv2
import numpy as np

from image_helpers import texture
from stereotrack.eval import iou
from stereotrack.track.classical.segment import ColourModels, prior_labels, refine_mask, run_grabcut


def _scene(rng: np.random.Generator, cx: float, cy: float) -> tuple[np.ndarray, np.ndarray]:
    """A two-colour object (red top, yellow bottom) on a two-colour background (green left, blue right)."""
    h, w = 240, 320
    yy, xx = np.mgrid[0:h, 0:w]
    gt = np.hypot(xx - cx, yy - cy) <= 40
    obj = np.where(
        (yy < cy)[..., None], texture(rng, h, w, (200, 50, 40), 14), texture(rng, h, w, (210, 190, 40), 14)
    )
    bg = np.where(
        (xx < w // 2)[..., None], texture(rng, h, w, (50, 130, 60), 14), texture(rng, h, w, (40, 60, 170), 14)
    )
    return np.where(gt[..., None], obj, bg), gt


def _cut(img: np.ndarray, prior: np.ndarray, models: ColourModels | None, max_warm: int) -> np.ndarray:
    return refine_mask(img, prior, core_px=5, band_px=8, iterations=2, models=models, max_warm=max_warm)


def _move(mask: np.ndarray, dx: int) -> np.ndarray:
    shift = np.float32([[1, 0, dx], [0, 1, 0]])
    return cv2.warpAffine(mask.astype(np.uint8), shift, mask.shape[::-1], flags=cv2.INTER_NEAREST) > 0


def test_a_warm_start_skips_the_fresh_fit() -> None:
    """The fresh fit's k-means draws from OpenCV's RNG; a warm start draws nothing: its cut and models do
    not depend on the seed, while the fresh fits' models do."""
    img, gt = _scene(np.random.default_rng(0), 160, 120)
    labels = prior_labels(gt, 5, 8)
    fresh = []
    for seed in (1, 2):
        cv2.setRNGSeed(seed)
        m = ColourModels()
        assert run_grabcut(img, labels, 1, m, max_warm=8) is not None
        assert m.warm_runs == 0 and m.fgd is not None
        fresh.append(m)
    assert not np.allclose(fresh[0].fgd, fresh[1].fgd)  # k-means found other starts: the fit is random

    warm = []
    for seed in (1, 2):
        cv2.setRNGSeed(seed)
        m = ColourModels(fresh[0].bgd.copy(), fresh[0].fgd.copy())  # type: ignore[union-attr]
        warm.append((run_grabcut(img, labels, 1, m, max_warm=8), m))
    assert warm[0][1].warm_runs == warm[1][1].warm_runs == 1
    assert np.array_equal(warm[0][0], warm[1][0])  # type: ignore[arg-type]
    assert np.array_equal(warm[0][1].fgd, warm[1][1].fgd) and np.array_equal(warm[0][1].bgd, warm[1][1].bgd)


def test_warm_runs_end_in_a_fresh_fit_and_a_failed_cut_resets() -> None:
    img, gt = _scene(np.random.default_rng(1), 160, 120)
    labels = prior_labels(gt, 5, 8)
    m = ColourModels()
    runs = []
    for _ in range(5):
        run_grabcut(img, labels, 1, m, max_warm=2)
        runs.append(m.warm_runs)
    assert runs == [0, 1, 2, 0, 1]  # two warm starts, then a fresh fit
    few = np.full(labels.shape, cv2.GC_BGD, np.uint8)
    few[:3, :3] = cv2.GC_FGD  # 9 foreground samples: no cut
    assert run_grabcut(img, few, 1, m, max_warm=2) is None
    assert m.bgd is None and m.fgd is None and m.warm_runs == 0


def test_a_moving_object_followed_by_warm_cuts_stays_on_its_ground_truth() -> None:
    """An object moving 6 px/frame across the background's colour change, each frame's prior the last
    cut moved by 4 px (a flow that lags): warm cuts (max 1000) stay within IoU 0.95 of the ground truth
    and within 0.01 of fresh cuts on every frame."""
    rng = np.random.default_rng(2)
    models = ColourModels()
    warm_mask = fresh_mask = None
    for k in range(10):
        cx = 70 + 6 * k
        img, gt = _scene(rng, cx, 120)
        if warm_mask is None or fresh_mask is None:
            warm_prior = fresh_prior = gt
        else:
            warm_prior, fresh_prior = _move(warm_mask, 4), _move(fresh_mask, 4)
        cv2.setRNGSeed(k)
        warm_mask = _cut(img, warm_prior, models, 1000)
        cv2.setRNGSeed(k)
        fresh_mask = _cut(img, fresh_prior, None, 0)
        assert iou(warm_mask, gt) >= 0.95, k
        assert iou(warm_mask, gt) >= iou(fresh_mask, gt) - 0.01, k
    assert models.warm_runs == 9  # every cut after the first started warm
