"""Loss and recovery without depth (``track/classical/recover.py``): the 2-D motion prediction and the
re-identification that needs appearance *and* motion to agree (a look-alike beside the path of an
object hidden by a tree trunk, as in DAVIS bmx-trees)."""

from __future__ import annotations

import numpy as np
import pytest

from stereotrack.track.classical import ClassicalTracker, ClassicalTrackerConfig
from stereotrack.track.classical.recover import Trusted, share_on, translate

H, W, R = 240, 320, 18
BAR = (150, 200)  # the trunk's columns: wider than the disc, so the disc is hidden for a few frames
DECOY = (215, 165)  # a copy of the object beside its path, right of the trunk


def test_translate_moves_a_mask_rigidly_and_drops_what_leaves() -> None:
    m = np.zeros((20, 30), bool)
    m[5:9, 2:6] = True
    out = translate(m, np.array([3.0, -2.0]))
    expected = np.zeros_like(m)
    expected[3:7, 5:9] = True
    assert np.array_equal(out, expected)
    assert not translate(m, np.array([40.0, 0.0])).any()


def test_trusted_prediction_coasts_by_velocity_times_age() -> None:
    m = np.zeros((40, 60), bool)
    m[10:20, 10:20] = True
    t = Trusted(m, np.array([2.0, 1.0], np.float32), age=5)
    ys, xs = np.nonzero(t.predict())
    assert (xs.min(), xs.max(), ys.min(), ys.max()) == (20, 29, 15, 24)
    half = np.zeros_like(m)
    half[15:25, 25:35] = True  # 5 of its 10 columns on the prediction
    assert share_on(half, t.predict()) == pytest.approx(0.5)
    assert t.agrees(half, 0.5) and not t.agrees(half, 0.6)
    assert share_on(np.zeros_like(m), m) == 0.0


def test_the_search_region_grows_by_three_times_the_spread_per_frame() -> None:
    m = np.zeros((80, 80), bool)
    m[40, 30] = True
    t = Trusted(m, np.array([1.0, 0.0], np.float32), age=3, spread=2.0)
    assert np.array_equal(Trusted(m, t.velocity, age=3).region(), t.predict())  # a steady mover
    reg = t.region()  # predicted at (33, 40), grown by 3 * 2 px * (3 - 1) frames = 12 px
    assert reg[40, 33 + 12] and reg[40 + 12, 33] and not reg[40, 33 + 14] and not reg[40 - 14, 33]
    assert reg[40, 33] and np.count_nonzero(reg) == pytest.approx(np.pi * 12**2, rel=0.15)


def _disc(cx: float, cy: float) -> np.ndarray:
    yy, xx = np.mgrid[:H, :W]
    return (xx - cx) ** 2 + (yy - cy) ** 2 <= R * R


def _trunk_scene(frames: int) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """A textured red disc moving right at 4 px/frame behind a brown trunk, over green texture, and a
    static copy of it (same texture) beside its path: (images, visible object masks, decoy mask)."""
    rng = np.random.default_rng(0)
    bg = rng.integers(0, 40, (H, W, 1)) + np.array([60, 140, 60])
    tex = np.clip(np.array([190, 35, 45]) + rng.integers(-40, 40, (64, 64, 1)), 0, 255)
    decoy = _disc(*DECOY)
    images, visible = [], []
    for k in range(frames):
        img = bg.copy()
        cx, cy = 70.0 + 4.0 * k, 110
        for m, (x, y) in ((_disc(cx, cy), (round(cx), cy)), (decoy, DECOY)):
            ys, xs = np.nonzero(m)
            img[m] = tex[(ys - y + R) % 64, (xs - x + R) % 64]  # the texture moves with its disc
        img[:, BAR[0] : BAR[1]] = (110, 80, 50)
        vis = _disc(cx, cy)
        vis[:, BAR[0] : BAR[1]] = False
        images.append(np.clip(img, 0, 255).astype(np.uint8))
        visible.append(vis)
    return images, visible, decoy


def _track(config: ClassicalTrackerConfig, images: list[np.ndarray], first: np.ndarray) -> list[np.ndarray]:
    tracker = ClassicalTracker(None, config)
    tracker.add_object(1, mask=first)
    out = []
    for img in images:
        o = tracker.step(img)  # no depth: the anchored, colour-and-flow path
        out.append(o.masks[0] if o.present[0] else np.zeros((H, W), bool))
    return out


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    u = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / u if u else 1.0


@pytest.mark.slow
def test_a_look_alike_beside_the_path_is_not_taken_and_the_object_is_found_again() -> None:
    images, visible, decoy = _trunk_scene(45)
    # The frame from which the disc is whole again right of the trunk (centre past the trunk + R).
    whole = next(k for k in range(45) if 70 + 4 * k - R >= BAR[1])
    masks = _track(ClassicalTrackerConfig(), images, visible[0])
    assert max(_iou(m, decoy) for m in masks) < 0.05, "the look-alike was taken for the object"
    assert min(_iou(masks[k], visible[k]) for k in range(whole, 45)) > 0.8
    # The scene is a trap without the motion witness: appearance alone takes the look-alike
    # (re-identification as it was before recover.py).
    blind = ClassicalTrackerConfig(reid_at_prediction=False, reid_predict_frames=0, reid_confirm_frames=0)
    masks = _track(blind, images, visible[0])
    assert max(_iou(m, decoy) for m in masks[whole:]) > 0.5
