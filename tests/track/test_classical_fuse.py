"""Prior fusion (``fuse.py``) and the memory gate of the no-depth (anchored) path: an object part whose
colour the background shares is kept while the flow-warped mask vouches for it, and the memory follows
an object that grows. Scenes are built in the test; expectations are their ground truth."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.stats import multivariate_normal

from image_helpers import disc as _disc
from image_helpers import texture as _texture
from stereotrack.eval import iou
from stereotrack.track.classical import ClassicalTracker, ClassicalTrackerConfig
from stereotrack.track.classical.fuse import fuse_prior, gmm_log_likelihood, signed_distance
from stereotrack.track.classical.propagate import anchored_cut, fit_models, sample_pixels
from stereotrack.track.classical.segment import prior_labels


def test_gmm_log_likelihood_matches_the_mixture_density() -> None:
    rng = np.random.default_rng(0)
    fg = np.clip(rng.normal((200, 40, 40), 12, (600, 3)), 0, 255).astype(np.uint8)
    bg = np.concatenate(
        [np.clip(rng.normal(c, 10, (300, 3)), 0, 255) for c in ((40, 120, 60), (90, 90, 200))]
    ).astype(np.uint8)
    models = fit_models(fg, bg)
    assert models is not None
    x = rng.integers(0, 256, (500, 3)).astype(np.uint8)
    for model in models:
        m = model.ravel()
        dens = sum(
            m[k]
            * multivariate_normal(
                m[5 + 3 * k : 8 + 3 * k], m[20 + 9 * k : 29 + 9 * k].reshape(3, 3) + 0.01 * np.eye(3)
            ).pdf(x)
            for k in range(5)
            if m[k] > 0
        )
        # (the 0.01 ridge is fuse.py's documented regulariser of a flat-colour component)
        ok = dens > 1e-250  # far tails underflow in the reference, not in the log-sum-exp
        np.testing.assert_allclose(gmm_log_likelihood(model, x)[ok], np.log(dens[ok]), atol=1e-2)


def test_signed_distance_is_positive_inside_and_negative_outside() -> None:
    m = np.zeros((41, 41), bool)
    m[10:31, 10:31] = True
    sd = signed_distance(m)
    assert sd[20, 20] > 9 and sd[20, 5] < -4
    assert np.all(sd[m] > 0) and np.all(sd[~m] < 0)


def _half_lookalike_scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A disc whose right half has the background's colour (a black goat's flank against shadow)."""
    h, w = 200, 260
    gt = _disc(h, w, 130, 100, 60)
    bg = _texture(rng, h, w, (60, 110, 70), 14)
    obj = np.where((np.mgrid[0:h, 0:w][1] < 130)[..., None], _texture(rng, h, w, (200, 50, 40), 14), bg)
    return np.where(gt[..., None], obj, bg), gt


def _cut_and_fuse(
    img: np.ndarray,
    prior: np.ndarray,
    fg_mask: np.ndarray,
    bg_mask: np.ndarray,
    band: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The anchored cut and its fusion with ``prior`` from colour models sampled on the two masks:
    (labels, cut, fused)."""
    labels = prior_labels(prior, core_px=7, band_px=band)
    fg = sample_pixels(img, fg_mask, 1500, rng)
    bg = sample_pixels(img, bg_mask, 1500, rng)
    models = fit_models(fg, bg)
    assert models is not None
    cut = anchored_cut(img, labels, fg, bg, target_px=0, models=models)
    assert cut is not None
    fused = fuse_prior(
        img, labels, prior, cut, models, tau_px=0.33 * band, colour_weight=0.5, radius_px=4, eps=1e-3
    )
    return labels, cut, fused


def test_fusion_keeps_a_part_the_background_colour_shares_where_the_cut_trims_it() -> None:
    rng = np.random.default_rng(3)
    img, gt = _half_lookalike_scene(rng)
    prior = gt  # the flow warped the mask exactly
    band = 20
    ring = cv2.dilate(gt.astype(np.uint8), np.ones((41, 41), np.uint8)) > 0
    _, cut, fused = _cut_and_fuse(img, prior, gt, ring & ~gt, band, rng)
    right = gt & (np.mgrid[0:200, 0:260][1] >= 136)
    n_right = np.count_nonzero(right)
    assert np.count_nonzero(cut & right) < 0.85 * n_right  # colour and edges alone trim the half
    assert np.count_nonzero(fused & right) > 0.9 * n_right
    assert iou(fused, gt) > iou(cut, gt) + 0.05
    assert np.count_nonzero(fused & right) > 0.9 * np.count_nonzero(right)
    assert iou(fused, gt) > 0.9
    assert not np.any(fused & ~(cut | prior))  # nothing that neither cue holds


def test_with_prior_fusion_the_memory_follows_an_object_that_grows() -> None:
    # A disc grows 12 % in area per frame: the remembered area must follow it (the area-ratio gate
    # freezes the memory once the mask outgrows it by a third, and never lets it catch up: 0.26x).
    rng = np.random.default_rng(5)
    h, w = 240, 320
    back = _texture(rng, h, w, (60, 110, 70), 14)
    obj = _texture(rng, h, w, (200, 50, 40), 14)
    tr = ClassicalTracker(config=ClassicalTrackerConfig(prior_fusion=True, target_px=110, workers=1))
    r = 20.0
    for k in range(14):
        gt = _disc(h, w, 160, 120, r)
        img = np.where(gt[..., None], obj, back)
        if k == 0:
            tr.add_object(1, mask=gt)
        out = tr.step(np.ascontiguousarray(img))
        r *= np.sqrt(1.12)
    area = float(np.count_nonzero(gt))
    assert iou(out.masks[0], gt) > 0.9
    assert tr._tracks[1].memory.area > 0.6 * area


def test_fusion_keeps_a_fast_objects_leading_edge_beyond_a_lagging_warp() -> None:
    # The flow lagged a fast disc by 9 px: its leading edge lies outside the warped mask, inside the
    # band, and the background model (sampled around the lagging warp) holds some of its colour. The
    # object colour still wins there: the fusion must keep the edge (the cut, band-limited, does).
    rng = np.random.default_rng(11)
    h, w = 200, 260
    gt = _disc(h, w, 139, 100, 35)
    img = np.where(
        gt[..., None], _texture(rng, h, w, (200, 50, 40), 18), _texture(rng, h, w, (90, 110, 90), 18)
    )
    prior = _disc(h, w, 130, 100, 35)
    band = 14
    ring = (cv2.dilate(prior.astype(np.uint8), np.ones((37, 37), np.uint8)) > 0) & ~prior
    labels, _, fused = _cut_and_fuse(img, prior, gt, ring, band, rng)
    front = gt & ~prior  # the leading crescent, all within the band
    assert np.all(labels[front] != 0)
    assert np.count_nonzero(fused & front) > 0.9 * np.count_nonzero(front)
    assert iou(fused, gt) > 0.95


def test_a_camera_panning_with_an_object_keeps_it_through_a_trunk_passing_in_front() -> None:
    # The camera pans with a white disc (the scene flows 10 px/frame left, the disc moves 1 px right):
    # a brown trunk of the scene sweeps across it. The disc's visible part shrinks as the trunk covers
    # it; its memory must not learn that sliver (recovery would start from it), so once the trunk has
    # passed the whole disc is held again.
    rng = np.random.default_rng(2)
    h, w, world_w = 240, 320, 800
    world = _texture(rng, h, world_w, (70, 120, 60), 22)
    world[:, 180:206] = _texture(rng, h, 26, (110, 80, 50), 12)
    trunk_cols = np.zeros(world_w, bool)
    trunk_cols[180:206] = True
    obj = _texture(rng, h, w, (200, 200, 200), 20)
    tr = ClassicalTracker()  # no depth: the anchored path, prior fusion on by default
    ious = []
    for k in range(24):
        img = world[:, 10 * k : 10 * k + w].copy()
        gt = _disc(h, w, 130 + k, 120, 30)
        img[gt] = np.roll(obj, k, axis=1)[gt]
        trunk = trunk_cols[10 * k : 10 * k + w]
        img[:, trunk] = world[:, 10 * k : 10 * k + w][:, trunk]  # the trunk is in front
        visible = gt & ~trunk[None, :]
        if k == 0:
            tr.add_object(1, mask=visible)
        ious.append(iou(tr.step(np.ascontiguousarray(img)).masks[0], visible))
    passed = 10  # the trunk (x 180-205 in the scene) has left the disc (x <= 130 + k + 30) by frame 9
    assert min(ious[:5]) > 0.9 and min(ious[passed:]) > 0.9, np.round(ious, 2)
