"""Depth from a rectified pair with OpenCV's semi-global block matching."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Annotated, Literal

import cv2
import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.config import Range, options
from stereotrack.depth.base import DisparityDepth
from stereotrack.depth.confidence import DepthConfidenceConfig, disparity_confidence, right_disparity
from stereotrack.registry import register

_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}


@dataclass(frozen=True)
class SGBMConfig:
    """Matcher settings; the disparity range comes from the camera and the working depth range."""

    z_min_m: Annotated[float, Range(gt=0, le=1000)] = 0.15
    """Nearest depth to measure, m (sets the largest disparity searched: fx*B/z_min)."""
    z_max_m: Annotated[float, Range(gt=0, le=1000)] = 2.0
    """Farthest depth to measure, m (sets the smallest disparity searched)."""
    block_size: Annotated[int, Range(ge=1, le=255, odd=True)] = 3
    """Matching block size, odd, px. 3 keeps object edges sharp; 5-7 is smoother on weak texture."""
    mode: Literal["sgbm", "hh", "3way", "hh4"] = "3way"
    """OpenCV SGBM mode: 3way (fast, 8 directions approximated), sgbm (5 directions), hh, hh4."""
    uniqueness_ratio: Annotated[int, Range(ge=0, le=100)] = 10
    """Percent margin the best cost must beat the second best by; higher rejects more ambiguous pixels."""
    speckle_window: Annotated[int, Range(ge=0, le=100_000)] = 100
    """Largest connected disparity blob (px) treated as noise and removed; 0 disables."""
    speckle_range: Annotated[int, Range(ge=0, le=1000)] = 2
    """Disparity variation (px) allowed inside one speckle blob."""
    disp12_max_diff: Annotated[int, Range(ge=-1, le=1000)] = 1
    """Left-right consistency tolerance, px; negative disables the check."""
    pre_filter_cap: Annotated[int, Range(ge=1, le=63)] = 63
    """Clamp of the x-derivative prefilter."""
    pad_left: bool = True
    """Pad both images on the left (mirrored) by the search range so the left strip, which the matcher
    otherwise leaves empty, is matched too; matches that fall outside the real right image are then
    dropped. Middlebury: density 82 -> 91 %; fruit-1: strip error rate 2 % vs 1 % elsewhere; ~+20% time."""
    post_filter: Literal["none", "wls"] = "none"
    """'none' or 'wls' (cv2.ximgproc weighted-least-squares filter with a right matcher; fills holes)."""
    wls_lambda: Annotated[float, Range(ge=0, le=1e7)] = 8000.0
    """WLS smoothness weight."""
    wls_sigma: Annotated[float, Range(gt=0, le=100)] = 1.5
    """WLS edge sensitivity to the colour image."""
    wls_min_confidence: Annotated[float, Range(ge=0, le=255)] = 0.0
    """WLS pixels whose confidence (0-255) is below this become NaN; 0 keeps every filtered pixel."""
    confidence: bool = True
    """Keep only confident disparities (``depth/confidence.py``: left-right consistency from a second,
    strict-uniqueness pass, texture, not at the search limits): where stereo has no signal (identical
    images, beyond the range, flat walls) depth is NaN rather than bogus. Costs a second SGBM pass.
    Not with ``post_filter='wls'``, which fills holes on purpose (its own ``wls_min_confidence`` applies)."""
    side_by_side: bool = False
    """Match the right-view pass (the confidence checks', or WLS's) on a second thread while the left
    pass runs (it does not read the left result; the same disparities). Off: OpenCV's pthreads pool
    runs one parallel job at a time and a compute that starts while another holds it runs all its
    stripes on its own thread, so the pair uses 3 threads at best (no gain on 2 cores; 720p full
    pass under load: CPU +4-8 %) and on more cores the second pass loses its pool (slower)."""


_SIDE: ThreadPoolExecutor | None = None
_SIDE_LOCK = threading.Lock()


def _side_pool() -> ThreadPoolExecutor:
    """The process's threads for right-view passes beside a left pass (created on first use)."""
    global _SIDE
    with _SIDE_LOCK:
        if _SIDE is None:
            _SIDE = ThreadPoolExecutor(max_workers=2, thread_name_prefix="sgbm-right")
        return _SIDE


def disparity_range(camera: StereoCamera, z_min_m: float, z_max_m: float) -> tuple[int, int]:
    """(minDisparity, numDisparities) covering z_min..z_max, numDisparities a multiple of 16."""
    if not 0 < z_min_m < z_max_m:
        raise ValueError(f"SGBM: need 0 < z_min_m < z_max_m, got z_min_m={z_min_m}, z_max_m={z_max_m}")
    d_max = camera.focal_baseline / z_min_m - camera.doffs
    d_min = camera.focal_baseline / z_max_m - camera.doffs
    min_disp = max(0, math.floor(d_min))
    num = max(16, math.ceil((d_max - min_disp + 1) / 16) * 16)
    return min_disp, num


@register("depth", "sgbm", help="OpenCV semi-global matching on the rectified pair", config=SGBMConfig)
class SGBMDepth(DisparityDepth):
    """SGBM disparity -> metric depth for one camera; reuse the instance (matchers are built once).

    ``disparity`` is in pixels of the left image (x_right = x_left - d), NaN where SGBM found no
    reliable match or the depth falls outside z_min..z_max.
    """

    def __init__(
        self,
        camera: StereoCamera,
        z_min_m: float | None = None,
        z_max_m: float | None = None,
        config: SGBMConfig | None = None,
        **overrides: object,
    ) -> None:
        # z_min_m / z_max_m / overrides replace fields of ``config`` only when given (defaults: SGBMConfig)
        given = {k: v for k, v in (("z_min_m", z_min_m), ("z_max_m", z_max_m)) if v is not None}
        cfg = options(SGBMConfig, {**given, **overrides}, "SGBM", base=config or SGBMConfig())
        if cfg.mode not in _MODES:
            raise ValueError(f"SGBM mode {cfg.mode!r} unknown; choose one of {sorted(_MODES)}")
        if cfg.block_size % 2 == 0 or cfg.block_size < 1:
            raise ValueError(f"SGBM block_size must be odd and positive, got {cfg.block_size}")
        if cfg.post_filter not in ("none", "wls"):
            raise ValueError(f"SGBM post_filter must be 'none' or 'wls', got {cfg.post_filter!r}")
        if cfg.post_filter == "wls" and not hasattr(cv2, "ximgproc"):
            raise ImportError(
                "post_filter='wls' needs OpenCV's contrib modules: pip install opencv-contrib-python-headless"
            )
        self.camera = camera
        self.config = cfg
        self.min_disparity, self.num_disparities = disparity_range(camera, cfg.z_min_m, cfg.z_max_m)
        if cfg.post_filter == "wls":
            # The WLS filter reads SGBM's invalid code ((minDisparity - 1) * 16) as a real disparity
            # unless minDisparity is 0, so search from 0 (the range check below still applies).
            span = self.min_disparity + self.num_disparities
            self.min_disparity, self.num_disparities = 0, math.ceil(span / 16) * 16
        # Matching on grey: colour adds cost with no gain on our scenes (see benchmarks).
        self._matcher = self.matcher(self.min_disparity, self.num_disparities)
        self._wls = None
        if cfg.post_filter == "wls":
            self._right_matcher = cv2.ximgproc.createRightMatcher(self._matcher)
            self._wls = cv2.ximgproc.createDisparityWLSFilter(self._matcher)
            self._wls.setLambda(cfg.wls_lambda)
            self._wls.setSigmaColor(cfg.wls_sigma)
        self._conf: tuple[cv2.StereoSGBM, DepthConfidenceConfig] | None = None
        if cfg.confidence and cfg.post_filter == "none":
            conf_cfg = DepthConfidenceConfig()
            strict = self.matcher(self.min_disparity, self.num_disparities)
            strict.setUniquenessRatio(conf_cfg.uniqueness_ratio)
            self._conf = (strict, conf_cfg)

    def _grey(self, img: np.ndarray, name: str, rows: tuple[int, int] | None = None) -> np.ndarray:
        h, w = self.camera.height, self.camera.width
        if img.shape[:2] != (h, w):
            raise ValueError(
                f"SGBM: {name} image is {img.shape[1]}x{img.shape[0]}, the camera is {w}x{h}; "
                "use camera.resized() for other resolutions"
            )
        if rows is not None:
            img = img[rows[0] : rows[1]]
        if img.ndim == 2:
            return np.ascontiguousarray(img, dtype=np.uint8)
        return cv2.cvtColor(np.ascontiguousarray(img, dtype=np.uint8), cv2.COLOR_RGB2GRAY)

    def grey_pair(
        self, left: np.ndarray, right: np.ndarray, rows: tuple[int, int] | None = None
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """Grey left/right as the matcher sees them (mirror-padded on the left) and the pad width;
        ``rows`` (y0, y1): only those rows (the conversion and the padding are per pixel and per row,
        so they equal the full pair's rows y0..y1)."""
        gl, gr = self._grey(left, "left", rows), self._grey(right, "right", rows)
        pad = self.min_disparity + self.num_disparities if self.config.pad_left else 0
        if pad:
            # Mirrored padding: replicated or black columns attract false matches (13-21 % bad vs 2 %).
            gl = cv2.copyMakeBorder(gl, 0, 0, pad, 0, cv2.BORDER_REFLECT_101)
            gr = cv2.copyMakeBorder(gr, 0, 0, pad, 0, cv2.BORDER_REFLECT_101)
        return gl, gr, pad

    def matcher(self, min_disparity: int, num_disparities: int) -> cv2.StereoSGBM:
        """An SGBM matcher with this instance's settings and another disparity search range."""
        cfg = self.config
        area = cfg.block_size**2  # grey matching: one channel
        return cv2.StereoSGBM.create(
            minDisparity=min_disparity,
            numDisparities=num_disparities,
            blockSize=cfg.block_size,
            P1=8 * area,
            P2=32 * area,
            disp12MaxDiff=cfg.disp12_max_diff,
            preFilterCap=cfg.pre_filter_cap,
            uniquenessRatio=cfg.uniqueness_ratio,
            speckleWindowSize=cfg.speckle_window,
            speckleRange=cfg.speckle_range,
            mode=_MODES[cfg.mode],
        )

    def finish(self, disp: np.ndarray, x0: int = 0) -> np.ndarray:
        """NaN out (in place) disparities outside the working range or matching left of the right
        image; ``disp`` holds columns ``x0..`` of the left image."""
        d_lo = self.camera.focal_baseline / self.config.z_max_m - self.camera.doffs
        d_hi = self.camera.focal_baseline / self.config.z_min_m - self.camera.doffs
        # "above d_hi or left of the right image (x - d < 0)" as one test against min(x, d_hi) per
        # column: the same pixels (d_hi keeps its own type, so the comparison's precision is unchanged)
        hi = np.minimum(np.arange(x0, x0 + disp.shape[1], dtype=np.float32), d_hi)[None, :]
        with np.errstate(invalid="ignore"):
            bad = disp < d_lo
            bad |= disp > hi
        disp[bad] = np.nan
        return disp

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """(H, W) float32 disparity in px, NaN where invalid or outside the working range."""
        gl, gr, pad = self.grey_pair(left, right)
        right_pass: Future[np.ndarray] | None = None
        g_left, g_right = np.ascontiguousarray(gl[:, pad:]), np.ascontiguousarray(gr[:, pad:])
        if self._conf is not None:
            args = (self._conf[0], g_left, g_right, self.min_disparity, pad)
            right_pass = self._beside(right_disparity, *args)
        elif self._wls is not None:
            right_pass = self._beside(self._right_matcher.compute, gr, gl)
        raw = self._matcher.compute(gl, gr)  # int16, 16 x disparity; minDisparity-1 marks invalid
        invalid = raw < self.min_disparity * 16
        if self._wls is not None:
            assert right_pass is not None
            filtered = self._wls.filter(raw, gl, disparity_map_right=right_pass.result())
            invalid = filtered < self.min_disparity * 16
            if self.config.wls_min_confidence > 0:
                invalid |= self._wls.getConfidenceMap() < self.config.wls_min_confidence
            raw = filtered
        raw, invalid = raw[:, pad:], invalid[:, pad:]
        disp = raw.astype(np.float32) / 16.0
        disp[invalid] = np.nan
        disp = self.finish(disp)
        if self._conf is not None:
            assert right_pass is not None
            search = (self.min_disparity, self.num_disparities)
            ok = disparity_confidence(disp, right_pass.result(), g_left, search, self._conf[1])
            disp[~ok] = np.nan
        return disp

    def _beside(self, fn: Callable[..., np.ndarray], *args: object) -> Future[np.ndarray]:
        """``fn(*args)`` on the side thread (``side_by_side``), else here and now, as a future."""
        if self.config.side_by_side:
            return _side_pool().submit(fn, *args)
        done: Future[np.ndarray] = Future()
        done.set_result(fn(*args))
        return done
