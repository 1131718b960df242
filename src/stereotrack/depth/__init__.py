"""Depth estimators: the camera's own depth, SGBM on the rectified pair, or ground truth."""

from stereotrack.depth.base import DEPTH_ESTIMATORS, DepthEstimator, make_depth, register_depth
from stereotrack.depth.camera_depth import CameraDepth, GroundTruthDepth
from stereotrack.depth.sgbm import SGBMConfig, SGBMDepth, disparity_range

__all__ = [
    "DEPTH_ESTIMATORS",
    "CameraDepth",
    "DepthEstimator",
    "GroundTruthDepth",
    "SGBMConfig",
    "SGBMDepth",
    "disparity_range",
    "make_depth",
    "register_depth",
]
