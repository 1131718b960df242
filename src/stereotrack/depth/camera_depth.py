"""Depth the source already has: the camera's own (ZED, RealSense) or ground truth (synthetic scenes)."""

from __future__ import annotations

import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.frame import StereoFrame
from stereotrack.registry import register


@register("depth", "camera", help="the camera's own depth (ZED, RealSense, recordings with depth/)")
class CameraDepth:
    """Passes through the depth the camera measured (``frame.depth``)."""

    def __init__(self, camera: StereoCamera | None = None) -> None:
        self.camera = camera

    def estimate(self, frame: StereoFrame) -> np.ndarray:
        if frame.depth is None:
            raise ValueError(
                f"frame {frame.index} carries no camera depth (a stereo pair without a depth sensor, or a "
                "synthetic scene); use --depth sgbm to compute it from the pair"
            )
        return frame.depth


@register("depth", "gt", help="ground-truth depth of synthetic/annotated recordings (evaluation only)")
class GroundTruthDepth:
    """Ground-truth depth of synthetic/annotated recordings: an upper bound for evaluation, never a sensor."""

    def __init__(self, camera: StereoCamera | None = None) -> None:
        self.camera = camera

    def estimate(self, frame: StereoFrame) -> np.ndarray:
        if frame.gt is None or frame.gt.depth is None:
            raise ValueError(f"frame {frame.index} has no ground-truth depth (gt/depth/); use --depth sgbm")
        return frame.gt.depth
