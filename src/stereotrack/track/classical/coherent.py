"""Which pixels of a flow-warped mask move with the object, and whether the mask moves with the background.

The prior fusion (``fuse.py``) lets the warped mask defend pixels the colour models find ambiguous.
Warping moves every pixel by its own flow, so a part of last frame's mask that lies on background (a
leak) or on an occluder sweeping past moves with that, not with the object, and the prior would keep
it: on DAVIS bmx-trees (the camera pans with the biker, trunks sweep across him) the mask slid off
with the background. Only pixels whose flow stays near the object's median motion (robust to a
leak smaller than the object) are vouched for; the rest are left to colour.

The median is robust only while the object holds most of the mask. When a trunk covers the biker, or
a box prompt's mask 1.4x too big is half grass, the mask's median motion becomes the background's and
the mask slides onto the background agreeing with its own warp (every loss test passes). The witness
that tells them apart is the object's own recent motion (its constant-velocity model) against the
motion of its surroundings: where the two differ (the camera pans with the object, or the object
crosses a still scene), a pixel nearer the surroundings' motion than the object's is not vouched for,
and a mask whose median motion is the surroundings' rather than the model's has slid (the tracker
then coasts it on the model, as it does when an occluder's flow sweeps the region).
"""

from __future__ import annotations

import cv2
import numpy as np


def _median_flow(flow: np.ndarray, where: np.ndarray) -> np.ndarray:
    return np.array([np.median(flow[..., 0][where]), np.median(flow[..., 1][where])], np.float32)


def background_motion(
    flow: np.ndarray, inside: np.ndarray, model: np.ndarray | None, tol_px: float
) -> np.ndarray | None:
    """Median flow (dx, dy) of the region's pixels more than ``tol_px`` + 2 px outside ``inside`` (the
    object's surroundings; the flow's own smoothing smears across the edge), or None when there are
    none or it lies within ``tol_px`` of the object's motion (``model``, a flow vector; None: the
    median flow over ``inside``): only a background that moves apart from the object tells them apart."""
    if not inside.any():
        return None
    r = int(tol_px) + 2
    ring = ~(cv2.dilate(inside.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > 0)
    if np.count_nonzero(ring) < 16:
        return None
    back = _median_flow(flow, ring)
    ref = _median_flow(flow, inside) if model is None else np.asarray(model, np.float32)
    return back if float(np.hypot(*(back - ref))) > tol_px else None


def coherent_pixels(
    flow: np.ndarray,
    inside: np.ndarray,
    tol_px: float,
    background: np.ndarray | None = None,
    model: np.ndarray | None = None,
) -> np.ndarray:
    """Bool map: pixels of ``inside`` whose flow (H, W, 2) is within ``tol_px`` of the object's motion
    (``model``, a flow vector; None: the median flow over ``inside``) and, given the surroundings'
    ``background`` flow, nearer the object's motion than the background's (all False when ``inside``
    is empty)."""
    if not inside.any():
        return np.zeros(inside.shape, bool)
    ref = _median_flow(flow, inside) if model is None else np.asarray(model, np.float32)
    dev = np.hypot(flow[..., 0] - ref[0], flow[..., 1] - ref[1])
    ok = inside & (dev <= tol_px)
    if background is not None:
        ok &= dev < np.hypot(flow[..., 0] - background[0], flow[..., 1] - background[1])
    return ok


def slid_onto_background(
    flow: np.ndarray, inside: np.ndarray, model: np.ndarray, background: np.ndarray
) -> bool:
    """Whether most pixels of ``inside`` move nearer the surroundings' ``background`` flow than the
    object's own motion ``model`` (flow vectors): the mask moves with the background, not the object."""
    n = np.count_nonzero(inside)
    if n == 0:
        return False
    fx, fy = flow[..., 0][inside], flow[..., 1][inside]
    to_back = np.hypot(fx - background[0], fy - background[1])
    to_model = np.hypot(fx - model[0], fy - model[1])
    return bool(np.count_nonzero(to_back < to_model) > 0.5 * n)


__all__ = ["background_motion", "coherent_pixels", "slid_onto_background"]
