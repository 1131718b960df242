"""Loss and recovery without depth: where the motion model puts a lost object, and whether a re-found
object keeps agreeing with it.

Without depth no 3-D gate tells a lost object from look-alike background: a colour search over the
neighbourhood (``ClassicalTracker._reidentify``) accepted a red wall patch for a biker on a red bike
right after he passed behind a tree (DAVIS bmx-trees), and the memory then learned the wall. Motion
is the other witness:

* ``Trusted`` keeps the last confident mask and the image velocity at that time; ``predict`` coasts
  the mask by that constant velocity to where the object should be now. A lost object is first
  re-segmented there (the frozen colour models of the anchored propagation) and accepted when size
  and colour agree: appearance *and* motion.
* Colour-search candidates must have ``reid_confirm_overlap`` of their pixels on ``region``: the
  prediction grown by the model's own uncertainty (how far the object's motion departed from it).
* Probation: a re-found object writes nothing to its memory (colours, area, velocity, trusted mask)
  for ``reid_confirm_frames`` frames and is dropped again as soon as less than ``reid_confirm_overlap``
  of its mask lies on the prediction: a look-alike that stays with the background leaves the
  prediction, the object does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stereotrack.track.classical.segment import dilate


def translate(mask: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """``mask`` moved rigidly by ``shift`` (dx, dy) px; what leaves the image is dropped."""
    h, w = mask.shape
    mat = np.array([[1, 0, shift[0]], [0, 1, shift[1]]], np.float32)
    return cv2.warpAffine(mask.astype(np.uint8), mat, (w, h), flags=cv2.INTER_NEAREST) > 0


def share_on(mask: np.ndarray, region: np.ndarray) -> float:
    """Fraction of ``mask``'s pixels inside ``region`` (0 for an empty mask)."""
    n = np.count_nonzero(mask)
    return np.count_nonzero(mask & region) / n if n else 0.0


@dataclass
class Trusted:
    """An object's last confident mask (working px) and its image velocity (px/frame) then."""

    mask: np.ndarray
    velocity: np.ndarray
    age: int = 0
    """Frames since that mask (the tracker counts them up)."""
    spread: float = 0.0
    """EMA of how far (px) the object's per-frame image motion departed from the model: its error."""

    def predict(self) -> np.ndarray:
        """Where the constant-velocity model puts the object now."""
        return translate(self.mask, self.velocity * self.age)

    def region(self) -> np.ndarray:
        """The prediction grown by the model's uncertainty: 3x its spread per frame since the mask (as
        the 3-D jump gate allows 3x the 3-D jitter); a steady mover's region is its prediction."""
        r = int(3.0 * self.spread * max(self.age - 1, 0))
        return dilate(self.predict(), r) if r > 0 else self.predict()

    def agrees(self, mask: np.ndarray, min_share: float) -> bool:
        """Whether at least ``min_share`` of ``mask`` lies on the prediction."""
        return share_on(mask, self.predict()) >= min_share
