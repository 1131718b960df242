"""Depth from a rectified pair with OpenCV's block matching (StereoBM): fast, for weak CPUs.

BM matches one window per pixel along the row (no path aggregation like SGBM), so it is several
times cheaper and leaves more holes on weak texture; the left strip is padded like SGBM's so it is
matched too. This module is the whole backend: it registers itself as ``--depth bm``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import cv2
import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.config import Range, options
from stereotrack.depth.base import DisparityDepth
from stereotrack.depth.sgbm import disparity_range
from stereotrack.registry import register


@dataclass(frozen=True)
class BMConfig:
    """StereoBM settings; the disparity range comes from the camera and the working depth range."""

    z_min_m: Annotated[float, Range(gt=0, le=1000)] = 0.15
    """Nearest depth to measure, m (sets the largest disparity searched)."""
    z_max_m: Annotated[float, Range(gt=0, le=1000)] = 2.0
    """Farthest depth to measure, m (sets the smallest disparity searched)."""
    block_size: Annotated[int, Range(ge=5, le=255, odd=True)] = 11
    """Matching window, odd, 5-255 px: larger is smoother and fills more of weak texture, blurs edges."""
    pre_filter_cap: Annotated[int, Range(ge=1, le=63)] = 31
    """Clamp of the normalised-response prefilter (1-63)."""
    texture_threshold: Annotated[int, Range(ge=0, le=100_000)] = 10
    """Windows with less texture than this (sum of prefiltered |dx|) get no disparity."""
    uniqueness_ratio: Annotated[int, Range(ge=0, le=100)] = 15
    """Percent margin the best match must beat the second best by."""
    speckle_window: Annotated[int, Range(ge=0, le=100_000)] = 100
    """Largest connected disparity blob (px) treated as noise and removed; 0 disables."""
    speckle_range: Annotated[int, Range(ge=0, le=1000)] = 2
    """Disparity variation (px) allowed inside one speckle blob."""
    disp12_max_diff: Annotated[int, Range(ge=-1, le=1000)] = 1
    """Left-right consistency tolerance, px; negative disables the check."""
    pad_left: bool = True
    """Pad both images on the left (mirrored) by the search range so the left strip is matched too."""

    def __post_init__(self) -> None:
        if not 0 < self.z_min_m < self.z_max_m:
            raise ValueError(f"BM: need 0 < z_min_m < z_max_m, got {self.z_min_m}, {self.z_max_m}")
        if self.block_size % 2 == 0 or not 5 <= self.block_size <= 255:
            raise ValueError(f"BM block_size must be odd and 5-255, got {self.block_size}")
        if not 1 <= self.pre_filter_cap <= 63:
            raise ValueError(f"BM pre_filter_cap must be 1-63, got {self.pre_filter_cap}")


class BMDepth(DisparityDepth):
    """StereoBM disparity -> metric depth for one camera; reuse the instance (the matcher is built once)."""

    def __init__(self, camera: StereoCamera, config: BMConfig | None = None, **overrides: object) -> None:
        self.camera = camera
        self.config = cfg = options(BMConfig, dict(overrides), "BM", base=config or BMConfig())
        self.min_disparity, self.num_disparities = disparity_range(camera, cfg.z_min_m, cfg.z_max_m)
        self._matcher = cv2.StereoBM.create(numDisparities=self.num_disparities, blockSize=cfg.block_size)
        self._matcher.setMinDisparity(self.min_disparity)
        self._matcher.setPreFilterCap(cfg.pre_filter_cap)
        self._matcher.setTextureThreshold(cfg.texture_threshold)
        self._matcher.setUniquenessRatio(cfg.uniqueness_ratio)
        self._matcher.setSpeckleWindowSize(cfg.speckle_window)
        self._matcher.setSpeckleRange(cfg.speckle_range)
        self._matcher.setDisp12MaxDiff(cfg.disp12_max_diff)

    def _grey(self, img: np.ndarray, name: str) -> np.ndarray:
        h, w = self.camera.height, self.camera.width
        if img.shape[:2] != (h, w):
            raise ValueError(f"BM: {name} image is {img.shape[1]}x{img.shape[0]}, the camera is {w}x{h}")
        img = np.ascontiguousarray(img, dtype=np.uint8)
        return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """(H, W) float32 disparity in px (x_right = x_left - d), NaN where invalid or out of range."""
        gl, gr = self._grey(left, "left"), self._grey(right, "right")
        pad = self.min_disparity + self.num_disparities if self.config.pad_left else 0
        if pad:  # mirrored, as for SGBM: replicated columns attract false matches
            gl = cv2.copyMakeBorder(gl, 0, 0, pad, 0, cv2.BORDER_REFLECT_101)
            gr = cv2.copyMakeBorder(gr, 0, 0, pad, 0, cv2.BORDER_REFLECT_101)
        raw = self._matcher.compute(gl, gr)[:, pad:]  # int16, 16 x disparity; below minDisparity = invalid
        disp = raw.astype(np.float32) / 16.0
        cam, cfg = self.camera, self.config
        d_lo = cam.focal_baseline / cfg.z_max_m - cam.doffs
        d_hi = cam.focal_baseline / cfg.z_min_m - cam.doffs
        outside = np.arange(disp.shape[1], dtype=np.float32)[None, :] - disp < 0  # left of the right image
        disp[(raw < self.min_disparity * 16) | (disp < d_lo) | (disp > d_hi) | outside] = np.nan
        return disp


register("depth", "bm", BMDepth, help="OpenCV block matching: fast, more holes (weak CPUs)", config=BMConfig)
