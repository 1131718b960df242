"""Box -> mask without leaking: GrabCut under several background contexts, the box's own test decides.

A box prompt is (near) the object's tight box: the object reaches each of its four sides. GrabCut
from a rectangle fits its background model to a margin around the box; with a thin margin that
model misses background colours the box encloses (sky behind a runner's shirt, a fence behind a
camel) or has too few samples, and the cut either drops a part of the object or keeps a leak. The
best context differs per scene, so several are tried and each result is scored by how well its own
tight box matches the prompt box (a mask missing a part falls short of a side). Ties (within
``tie``) go to the smaller mask: a leak fills the box's empty corners without moving its sides.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from stereotrack.track.classical.segment import bbox, segment_box


def box_iou(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> float:
    """IoU of two (x0, y0, x1, y1) inclusive-exclusive boxes."""
    ix = max(0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def tightness(mask: np.ndarray, box: tuple[int, int, int, int]) -> float:
    """IoU of the mask's own tight box with the prompt box (0 for an empty mask)."""
    b = bbox(mask)
    return 0.0 if b is None else box_iou(b, box)


def choose(masks: Sequence[np.ndarray], box: tuple[int, int, int, int], tie: float) -> int:
    """Index of the mask whose tight box fits ``box`` best; within ``tie`` of the best, the smallest."""
    scores = np.asarray([tightness(m, box) for m in masks])
    near = np.flatnonzero(scores >= scores.max() - tie)
    areas = np.asarray([np.count_nonzero(masks[int(k)]) for k in near])
    return int(near[np.argmin(areas)])


def segment_box_contexts(
    image: np.ndarray,
    box: tuple[int, int, int, int],
    margin_fracs: Sequence[float],
    iterations: int,
    tie: float = 0.05,
) -> np.ndarray:
    """GrabCut of ``box`` with a context margin of each fraction of the box's long side; the result
    whose tight box matches ``box`` best (see the module docstring). Empty when every cut is empty."""
    side = max(box[2] - box[0], box[3] - box[1])
    masks = [segment_box(image, box, max(4, int(f * side)), iterations) for f in margin_fracs]
    masks = [m for m in masks if m.any()] or masks[:1]
    return masks[choose(masks, box, tie)]


__all__ = ["box_iou", "choose", "segment_box_contexts", "tightness"]
