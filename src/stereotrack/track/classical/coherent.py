"""Which pixels of a flow-warped mask move with the object: the ones the flow may vouch for.

The prior fusion (``fuse.py``) lets the warped mask defend pixels the colour models find ambiguous.
Warping moves every pixel by its own flow, so a part of last frame's mask that lies on background (a
leak) or on an occluder sweeping past moves with that, not with the object, and the prior would keep
it: on DAVIS bmx-trees (the camera pans with the biker, trunks sweep across him) the mask slid off
with the background. Only pixels whose flow stays near the object's median motion (robust to a
leak smaller than the object) are vouched for; the rest are left to colour.
"""

from __future__ import annotations

import numpy as np


def coherent_pixels(flow: np.ndarray, inside: np.ndarray, tol_px: float) -> np.ndarray:
    """Bool map: pixels of ``inside`` whose flow (H, W, 2) is within ``tol_px`` of the median flow over
    ``inside`` (all False when ``inside`` is empty)."""
    if not inside.any():
        return np.zeros(inside.shape, bool)
    fx, fy = flow[..., 0], flow[..., 1]
    dev = np.hypot(fx - np.median(fx[inside]), fy - np.median(fy[inside]))
    return inside & (dev <= tol_px)


__all__ = ["coherent_pixels"]
