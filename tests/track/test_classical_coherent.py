"""The prior fusion vouches only for warped-mask pixels that move with the object (``coherent.py``):
a leak that moves with the background is not among them. The flow is built in the test; the
expectation is its ground truth."""

from __future__ import annotations

import numpy as np

from stereotrack.track.classical.coherent import coherent_pixels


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
