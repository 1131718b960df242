"""Classical tracker pieces for real video and fast motion: the anchored (frozen-model) graph cut, the
motion-model 3-D gate, the no-depth path. Small numpy scenes with ground truth built in the test."""

from __future__ import annotations

import cv2
import numpy as np

from image_helpers import disc as _disc
from image_helpers import texture as _texture
from stereotrack.camera import StereoCamera
from stereotrack.eval import iou
from stereotrack.track.classical import ClassicalTracker, ClassicalTrackerConfig
from stereotrack.track.classical.appearance import back_project, bin_index, colour_histogram, ratio_table
from stereotrack.track.classical.propagate import anchored_cut, fit_models, sample_pixels
from stereotrack.track.classical.segment import prior_labels


def test_fit_models_returns_grabcut_gmms_that_separate_the_colours() -> None:
    rng = np.random.default_rng(0)
    fg = np.clip(rng.normal((200, 40, 40), 8, (500, 3)), 0, 255).astype(np.uint8)
    bg = np.clip(rng.normal((40, 120, 60), 8, (500, 3)), 0, 255).astype(np.uint8)
    models = fit_models(fg, bg)
    assert models is not None
    bgd, fgd = models
    assert bgd.shape == fgd.shape == (1, 65)
    # GMM layout: 5 weights, 5x3 means, 5x9 covariances; the means lie near each sample cloud.
    fg_means, bg_means = fgd[0, 5:20].reshape(5, 3), bgd[0, 5:20].reshape(5, 3)
    assert np.abs(fg_means - (200, 40, 40)).max() < 30 and np.abs(bg_means - (40, 120, 60)).max() < 30
    assert fit_models(fg[:10], bg) is None  # too few samples: no model rather than a bad one


def test_anchored_cut_recovers_object_from_a_shifted_prior_at_full_and_reduced_scale() -> None:
    rng = np.random.default_rng(1)
    h, w = 240, 320
    gt = _disc(h, w, 160, 120, 60)
    img = np.where(
        gt[..., None], _texture(rng, h, w, (200, 50, 40), 15), _texture(rng, h, w, (60, 110, 70), 15)
    )
    prior = np.roll(gt, (0, 12), axis=(0, 1))  # flow was 12 px off
    labels = prior_labels(prior, core_px=10, band_px=24)
    fg = sample_pixels(img, gt, 1000, rng)
    bg = sample_pixels(img, ~gt, 1000, rng)
    assert iou(prior, gt) < 0.8
    for target in (0, 40):  # full resolution, then cut at 40 / 106 of the size and upsampled
        cut = anchored_cut(img, labels, fg, bg, target_px=target)
        assert cut is not None and cut.shape == gt.shape
        assert iou(cut, gt) > 0.93, target


def test_anchored_cut_does_not_follow_a_leak_into_a_look_alike_the_prior_covers() -> None:
    # The prior (last mask) leaked onto a brown patch; frozen models from the object's samples give it back.
    rng = np.random.default_rng(2)
    h, w = 200, 300
    obj = _disc(h, w, 110, 100, 45)
    brown = np.zeros((h, w), bool)
    brown[70:130, 150:290] = True  # a brown strip beside the object; the last mask leaked onto its start
    patch = brown.copy()
    patch[:, 190:] = False
    img = _texture(rng, h, w, (60, 110, 70), 12)
    img[brown] = _texture(rng, h, w, (150, 90, 50), 12)[brown]
    img[obj] = _texture(rng, h, w, (210, 45, 40), 12)[obj]
    prior = obj | patch
    labels = prior_labels(prior, core_px=5, band_px=10)
    fg, bg = sample_pixels(img, obj, 1000, rng), sample_pixels(img, ~prior, 1000, rng)
    forced = anchored_cut(img, labels, fg, bg, 0)  # without the guard the leak's core is sure FG
    assert forced is not None and np.count_nonzero(forced & patch) > 0.5 * np.count_nonzero(patch)
    index = bin_index(img, 16)
    table = ratio_table(colour_histogram(index, obj, 16), colour_histogram(index, ~prior, 16))
    cut = anchored_cut(img, labels, fg, bg, 0, p_object=back_project(index, table))
    assert cut is not None
    assert np.count_nonzero(cut & patch) < 0.1 * np.count_nonzero(patch)
    assert iou(cut & ~patch, obj) > 0.9


def test_no_depth_tracking_uses_the_anchored_path_and_follows_a_moving_disc() -> None:
    rng = np.random.default_rng(3)
    h, w = 240, 320
    bg = _texture(rng, h, w, (90, 110, 90), 18)
    fg = _texture(rng, h, w, (200, 50, 40), 18)
    tr = ClassicalTracker()
    calls = []
    orig = tr._anchored
    tr._anchored = lambda *a, **k: calls.append(1) or orig(*a, **k)  # type: ignore[method-assign]
    for k in range(8):
        gt = _disc(h, w, 90 + 12 * k, 120, 35)
        img = bg.copy()
        img[gt] = np.roll(fg, 12 * k, axis=1)[gt]
        if k == 0:
            tr.add_object(1, mask=gt)
        out = tr.step(img)
        assert out.present.tolist() == [True] and iou(out.masks[0], gt) > 0.85, k
    assert len(calls) == 7  # every frame after the prompt


def _approach_scene(frames: int) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray], StereoCamera]:
    """A red ball flying at the camera over a textured table plane: depth halves frame to frame (the
    apple scene at 3 frames: it doubles in size per frame). Returns images, depths, GT masks, camera."""
    rng = np.random.default_rng(4)
    h, w = 240, 320
    cam = StereoCamera.from_fov(w, h, 300.0, 0.1)
    table = _texture(rng, h, w, (90, 110, 90), 18)
    ball = _texture(rng, h, w, (200, 50, 40), 18)
    yy = np.arange(h, dtype=np.float32)[:, None]
    plane = np.broadcast_to(0.3 * cam.fy / np.maximum(yy - cam.cy, 1.0), (h, w)).astype(np.float32)
    plane = np.where(yy > cam.cy + 1, plane, np.nan).astype(np.float32)
    images, depths, masks = [], [], []
    for k in range(frames):
        z = 0.9 / 2**k
        r = 0.04 * cam.fx / z  # a 4 cm ball
        m = _disc(h, w, 160, 150, r)
        img = table.copy()
        img[m] = ball[m]
        d = plane.copy()
        d[m] = z
        images.append(img)
        depths.append(d)
        masks.append(m)
    return images, depths, masks, cam


def test_fast_approach_is_motion_not_loss() -> None:
    images, depths, masks, cam = _approach_scene(3)
    tr = ClassicalTracker(cam)
    tr.add_object(1, mask=masks[0])
    for k, (img, d, gt) in enumerate(zip(images, depths, masks, strict=True)):
        out = tr.step(img, d)
        assert out.present.tolist() == [True], k
        assert iou(out.masks[0], gt) > 0.8, (k, iou(out.masks[0], gt))


def test_motion_gate_grows_with_the_model_speed() -> None:
    tr = ClassicalTracker(config=ClassicalTrackerConfig(max_jump_m=0.2))
    images, depths, masks, _cam = _approach_scene(1)
    tr.add_object(1, mask=masks[0])
    tr.step(images[0], depths[0])
    t = tr._tracks[1]
    assert tr._jump_gate_m(t) == 0.2  # no motion seen yet: the floor
    t.velocity = np.array([0.0, 0.0, -0.4], np.float32)
    t.jitter_m = 0.05
    assert np.isclose(tr._jump_gate_m(t), 0.2 + 0.5 * 0.4 + 3 * 0.05)


def test_box_cropped_morphology_equals_whole_frame_morphology() -> None:
    # erode/dilate work on the mask's box only (speed); they must equal OpenCV on the whole frame,
    # image borders included.
    from stereotrack.track.classical.segment import dilate, disk, erode

    rng = np.random.default_rng(5)
    for _ in range(100):
        h, w = rng.integers(20, 120, 2)
        m = np.zeros((h, w), bool)
        x0, y0 = rng.integers(0, w), rng.integers(0, h)
        m[y0 : y0 + rng.integers(1, 40), x0 : x0 + rng.integers(1, 40)] = True
        m &= rng.random((h, w)) > 0.2
        r = int(rng.integers(1, 12))
        np.testing.assert_array_equal(erode(m, r), cv2.erode(m.astype(np.uint8), disk(r)) > 0)
        np.testing.assert_array_equal(dilate(m, r), cv2.dilate(m.astype(np.uint8), disk(r)) > 0)


def test_a_run_repeats_exactly_in_the_same_process() -> None:
    # GrabCut's k-means uses OpenCV's thread RNG; the tracker seeds it per frame, so two trackers on
    # the same frames agree bit for bit whatever ran before (a run's config reproduces the run).
    rng = np.random.default_rng(6)
    h, w = 120, 160
    bg = _texture(rng, h, w, (90, 110, 90), 25)
    fg = _texture(rng, h, w, (170, 80, 60), 25)
    frames = []
    for k in range(4):
        m = _disc(h, w, 60 + 5 * k, 60, 22)
        frames.append(np.where(m[..., None], fg, bg))
    outs = []
    for _ in range(2):
        tr = ClassicalTracker(config=ClassicalTrackerConfig(propagation="grabcut"))
        tr.add_object(1, box=np.array([36.0, 36.0, 84.0, 84.0]))
        outs.append([tr.step(f).masks[0] for f in frames])
        cv2.kmeans(rng.random((50, 3)).astype(np.float32), 3, None, (3, 10, 1.0), 1, cv2.KMEANS_PP_CENTERS)
    for a, b in zip(*outs, strict=True):
        np.testing.assert_array_equal(a, b)


def _reid_scene(k: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frame k: a red disc (hidden on frames 3-7) and, from frame 3, an orange look-alike beside it."""
    h, w = 240, 320
    img = _texture(rng, h, w, (60, 120, 70), 14)
    red = _disc(h, w, 100 + 4 * k, 120, 30) if not 3 <= k <= 7 else np.zeros((h, w), bool)
    orange = _disc(h, w, 190, 150, 30) if k >= 3 else np.zeros((h, w), bool)
    img[orange] = _texture(rng, h, w, (200, 70, 40), 14)[orange]
    img[red] = _texture(rng, h, w, (200, 40, 40), 14)[red]
    return img, red, orange


def test_without_depth_a_look_alike_is_not_taken_for_the_lost_object() -> None:
    from stereotrack.track.classical.appearance import similarity

    cam = StereoCamera.from_fov(320, 240, 320.0, 0.1)
    rng = np.random.default_rng(0)
    frames = [_reid_scene(k, rng) for k in range(12)]
    # The look-alike: colour similarity between the old acceptance (0.6) and the no-depth one (0.85).
    idx = [bin_index(f[0], 16) for f in frames]
    sim = similarity(colour_histogram(idx[0], frames[0][1], 16), colour_histogram(idx[5], frames[5][2], 16))
    assert 0.6 < sim < 0.85
    # The look-alike sits off the object's path: the 2-D motion prediction (recover.py) refuses it even
    # at the old similarity; with the prediction off (predict frames 0) only the similarity does.
    for min_sim, predict, takes_look_alike in ((0.6, 0, True), (0.85, 0, False), (0.6, 25, False)):
        cfg = ClassicalTrackerConfig(reid_min_similarity_no_depth=min_sim, reid_predict_frames=predict)
        tr = ClassicalTracker(cam, cfg)
        tr.add_object(1, mask=frames[0][1])
        on_orange, back = [], []
        for k, (img, red, orange) in enumerate(frames):
            m = tr.step(img).masks[0]
            if 3 <= k <= 7:  # taken: a mask that lies on the look-alike (whole or a part of it)
                on_orange.append(m.any() and np.count_nonzero(m & orange) > 0.5 * np.count_nonzero(m))
            if k >= 9:
                back.append(iou(m, red))
        assert any(on_orange) == takes_look_alike, (min_sim, predict)
        if not takes_look_alike:  # and the object itself is found again when it comes back
            assert min(back) > 0.8, back


def test_sample_seed_drives_the_anchored_colour_draws_and_a_seed_repeats() -> None:
    # The anchored path draws colour samples from the tracker's own RNG: the same sample_seed gives the
    # same masks, another seed other draws (and still a tracked object): how robustness is measured.
    rng = np.random.default_rng(7)
    h, w = 160, 200
    bg = _texture(rng, h, w, (90, 110, 90), 25)
    fg = _texture(rng, h, w, (190, 60, 50), 25)
    gts = [_disc(h, w, 70 + 6 * k, 80, 28) for k in range(4)]
    frames = [np.where(m[..., None], fg, bg) for m in gts]
    runs, anchors = [], []
    for seed in (0, 0, 5):
        tr = ClassicalTracker(config=ClassicalTrackerConfig(sample_seed=seed))
        tr.add_object(1, mask=gts[0])
        runs.append([tr.step(f).masks[0] for f in frames])
        colour = tr._tracks[1].memory.colour
        assert colour is not None
        anchors.append(colour.anchor)
    for a, b in zip(runs[0], runs[1], strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(anchors[0], anchors[1])
    assert not np.array_equal(anchors[0], anchors[2])
    assert all(iou(m, g) > 0.85 for m, g in zip(runs[2], gts, strict=True))
