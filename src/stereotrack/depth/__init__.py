"""Depth estimators: the camera's own depth, SGBM on the rectified pair, or ground truth.

Every backend is a module here that registers itself (``stereotrack.registry``); build one with
``make_depth(name, camera, **config_fields)`` or ``registry.create("depth", name, camera)``.
"""

from stereotrack.depth.base import DepthEstimator, make_depth
from stereotrack.depth.camera_depth import CameraDepth, GroundTruthDepth
from stereotrack.depth.sgbm import SGBMConfig, SGBMDepth, disparity_range

__all__ = [
    "CameraDepth",
    "DepthEstimator",
    "GroundTruthDepth",
    "SGBMConfig",
    "SGBMDepth",
    "disparity_range",
    "make_depth",
]
