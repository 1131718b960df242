"""No depth at all (``--depth none``): mono video, or a rig whose stereo is not trusted.

Every pixel is unknown (NaN), so the 3-D fields of every object are null, refinement has nothing to
fit, and the classical tracker runs on colour and flow alone (it ignores a depth map with no valid
pixel). Costs nothing per frame: one NaN map per frame size, shared read-only.
"""

from __future__ import annotations

import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.frame import StereoFrame
from stereotrack.registry import register


@register("depth", "none", help="no depth (mono video): 3-D fields null, tracker on colour and flow")
class NoDepth:
    """A depth backend that measures nothing: an all-NaN map (read-only) for every frame."""

    measures_depth = False
    """Tells the pipeline there is nothing to refine or to feed the tracker."""

    def __init__(self, camera: StereoCamera | None = None) -> None:
        self.camera = camera
        self._nan: np.ndarray | None = None

    def estimate(self, frame: StereoFrame) -> np.ndarray:
        h, w = frame.left.shape[:2]
        if self._nan is None or self._nan.shape != (h, w):
            self._nan = np.full((h, w), np.nan, np.float32)
            self._nan.setflags(write=False)
        return self._nan
