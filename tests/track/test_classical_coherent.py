"""The prior fusion vouches only for warped-mask pixels that move with the object (``coherent.py``):
a leak that moves with the background is not among them, even when it holds most of the mask, and a
mask that mostly moves with its surroundings rather than the object's own motion has slid. The flow
is built in the test; the expectation is its ground truth."""

from __future__ import annotations

import numpy as np

from stereotrack.track.classical.coherent import background_motion, coherent_pixels, slid_onto_background


def test_coherent_pixels_keeps_the_object_motion_and_drops_a_leak_moving_otherwise() -> None:
    h, w = 60, 80
    inside = np.zeros((h, w), bool)
    inside[10:50, 10:40] = True  # the object: 1200 px moving (1.5, -0.5)
    leak = np.zeros((h, w), bool)
    leak[10:50, 40:60] = True  # 800 px of background moving (9, 0): 40 % of the mask
    flow = np.zeros((h, w, 2), np.float32)
    flow[inside] = (1.5, -0.5)
    flow[leak] = (9.0, 0.0)
    flow[20:24, 20:24] += (0.8, 0.0)  # the object's own small deviations stay within tolerance
    got = coherent_pixels(flow, inside | leak, tol_px=2.0)
    np.testing.assert_array_equal(got, inside)
    assert not coherent_pixels(flow, np.zeros((h, w), bool), 2.0).any()


def _panning_scene(object_share: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A camera panning with a biker: the surroundings flow (-12, 1), the biker (1.5, -0.5). The mask
    holds the biker (left columns) and ``1 - object_share`` of it lies on the panning background."""
    h, w = 80, 120
    flow = np.zeros((h, w, 2), np.float32)
    flow[...] = (-12.0, 1.0)
    mask = np.zeros((h, w), bool)
    mask[20:60, 30:80] = True  # 50 columns
    split = 30 + round(50 * object_share)
    obj = np.zeros((h, w), bool)
    obj[20:60, 30:split] = True
    flow[obj] = (1.5, -0.5)
    return flow, mask, obj


def test_background_motion_is_the_surroundings_only_where_they_move_apart_from_the_object() -> None:
    flow, mask, _obj = _panning_scene(0.6)
    model = np.array([1.5, -0.5], np.float32)
    np.testing.assert_allclose(background_motion(flow, mask, model, 3.0), (-12.0, 1.0))
    still = np.zeros_like(flow)  # a still camera on a still object: nothing tells them apart
    assert background_motion(still, mask, None, 3.0) is None
    assert background_motion(flow, mask, np.array([-11.0, 1.0], np.float32), 3.0) is None
    assert background_motion(flow, np.zeros_like(mask), model, 3.0) is None


def test_a_mask_mostly_on_the_panning_background_has_slid_and_only_the_object_is_vouched_for() -> None:
    model = np.array([1.5, -0.5], np.float32)
    for share, slid in ((0.7, False), (0.3, True)):
        flow, mask, obj = _panning_scene(share)
        back = background_motion(flow, mask, model, 3.0)
        assert back is not None
        assert slid_onto_background(flow, mask, model, back) == slid, share
        # The object's own motion is the reference: its pixels are vouched for even where the
        # background holds most of the mask (the median alone would vouch for the background).
        np.testing.assert_array_equal(coherent_pixels(flow, mask, 3.0, back, model), obj)
    assert not coherent_pixels(flow, mask, 3.0)[obj].any()  # (the median: 70 % background)
