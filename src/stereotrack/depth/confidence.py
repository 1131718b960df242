"""Per-pixel confidence of an SGBM disparity map: which depth the tracker may use as a cue.

SGBM returns a "valid" disparity wherever some match beat its neighbours, also where stereo has no
real signal: identical left/right images (a mono stream fed as a pair), a scene beyond the working
range (the best match sits at the search limit), flat walls. Those pixels carry bogus depth that a
tracker would follow. A pixel is confident only when all of these hold:

- **left-right consistency**: a second SGBM pass matches the right image against the left (both
  mirrored, so OpenCV's left matcher serves) and the two disparities agree within ``lr_max_diff_px``;
- **uniqueness**: that right pass runs with a strict ``uniqueness_ratio`` (its best cost beats the
  runner-up by that many percent), so an ambiguous match on either side fails the check above;
- **texture**: the local horizontal-gradient energy (mean of Ix^2 over a window) reaches
  ``min_texture``: flat regions match anywhere;
- **not at the search limits**: the disparity lies more than ``limit_margin_px`` inside the searched
  range; a best match at the limit usually means the true one lies outside it;
- **support**: the confident pixel belongs to a connected confident region of ``min_region_px`` px
  (isolated survivors of the checks are noise, not surfaces).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class DepthConfidenceConfig:
    """Thresholds of :func:`disparity_confidence` (pixels of the matched resolution)."""

    lr_max_diff_px: float = 1.0
    """Largest |d_left(x) - d_right(x - d_left(x))| (px) of a left-right consistent pixel."""
    uniqueness_ratio: int = 25
    """Uniqueness margin (percent) of the right-view pass; stricter than the depth pass's own."""
    min_texture: float = 5.0
    """Smallest mean squared horizontal Sobel gradient (grey levels^2) over ``texture_window``: rejects
    flat patches only (higher values cut real depth on Middlebury: 100 keeps 67 % density, 5 keeps 87 %)."""
    texture_window: int = 7
    """Side (px, odd) of the window the texture energy is averaged over."""
    limit_margin_px: float = 1.5
    """Disparities within this of the smallest or largest searched disparity are not confident."""
    min_region_px: int = 200
    """Confident pixels in a connected confident region smaller than this are dropped."""

    def __post_init__(self) -> None:
        if self.lr_max_diff_px < 0 or self.limit_margin_px < 0 or self.min_texture < 0:
            raise ValueError("depth confidence: lr_max_diff_px, limit_margin_px, min_texture must be >= 0")
        if self.texture_window < 1 or self.texture_window % 2 == 0:
            raise ValueError(f"depth confidence: texture_window must be odd, got {self.texture_window}")
        if not 0 <= self.uniqueness_ratio <= 100 or self.min_region_px < 0:
            raise ValueError("depth confidence: uniqueness_ratio in 0..100, min_region_px >= 0")


def texture_energy(grey: np.ndarray, window: int) -> np.ndarray:
    """(H, W) float32 mean squared horizontal gradient over a ``window`` box (what matching needs)."""
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    return cv2.boxFilter(gx * gx, -1, (window, window))


def left_right_consistent(disp_left: np.ndarray, disp_right: np.ndarray, max_diff_px: float) -> np.ndarray:
    """Pixels whose left disparity d lands on a right pixel (x - d) whose own disparity agrees.

    ``disp_right`` is indexed by right-image pixels (x_left = x_right + d); NaN is invalid on both.
    """
    h, w = disp_left.shape
    if disp_left.dtype == disp_right.dtype == np.float32 and max(h, w) < 32767:
        # OpenCV's nearest remap gathers at the rounded columns (integral already) in one pass and
        # reads NaN outside the image, where NaN or infinite columns land too: a quarter less CPU
        with np.errstate(invalid="ignore"):
            xr = np.round(np.arange(w, dtype=np.float32)[None, :] - disp_left)
            ys = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w))
            back = cv2.remap(np.ascontiguousarray(disp_right), xr, np.ascontiguousarray(ys), cv2.INTER_NEAREST,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))  # fmt: skip
            return np.abs(back - disp_left) <= max_diff_px
    with np.errstate(invalid="ignore"):
        xr = np.round(np.arange(w, dtype=np.float32)[None, :] - disp_left)  # NaN where invalid
        inside = (xr >= 0) & (xr < w)  # (False at NaN and +-inf)
        # clamped in float (fmax/fmin turn NaN into the bound) and gathered flat: a third of the CPU of
        # a clipped 2-D fancy index; the pixels outside read column 0 and fail anyway
        np.fmin(np.fmax(xr, 0, out=xr), w - 1, out=xr)
        idx = xr.astype(np.intp)
        idx += np.arange(0, h * w, w, dtype=np.intp)[:, None]
        back = np.ascontiguousarray(disp_right).ravel().take(idx)
        return inside & (np.abs(back - disp_left) <= max_diff_px)


def right_disparity(
    matcher: cv2.StereoSGBM, grey_left: np.ndarray, grey_right: np.ndarray, min_disparity: int, pad: int
) -> np.ndarray:
    """Right-view disparity (px, NaN invalid) from a left matcher: match mirror(right) to mirror(left).

    Mirroring turns "right pixel x matches left pixel x + d" into the left matcher's "x' matches x' - d";
    ``pad`` mirrored columns on the left of the mirrored pair let the leftmost strip be matched too.
    """
    fl, fr = cv2.flip(grey_right, 1), cv2.flip(grey_left, 1)
    if pad:
        fl = cv2.copyMakeBorder(fl, 0, 0, pad, 0, cv2.BORDER_REFLECT_101)
        fr = cv2.copyMakeBorder(fr, 0, 0, pad, 0, cv2.BORDER_REFLECT_101)
    raw = matcher.compute(fl, fr)[:, pad:]
    disp = raw.astype(np.float32) / 16.0
    disp[raw < min_disparity * 16] = np.nan
    return np.ascontiguousarray(cv2.flip(disp, 1))


def supported(mask: np.ndarray, min_region_px: int) -> np.ndarray:
    """``mask`` without its connected regions (8-connected) smaller than ``min_region_px``."""
    if min_region_px <= 1 or not mask.any():
        return mask
    h, w = mask.shape
    grey = np.ascontiguousarray(mask).view(np.uint8) if mask.dtype == bool else mask.astype(np.uint8)
    # 16-bit labels (a fifth less CPU) whenever they fit: a checkerboard of single pixels is the most
    # 8-connected regions an h x w map holds
    ltype = cv2.CV_16U if ((h + 1) // 2) * ((w + 1) // 2) < 65535 else cv2.CV_32S
    _, lab, stats, _ = cv2.connectedComponentsWithStats(grey, connectivity=8, ltype=ltype)
    small = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] < min_region_px) + 1
    if len(small) > 64:  # many specks: one gather over the labels
        keep = stats[:, cv2.CC_STAT_AREA] >= min_region_px
        keep[0] = False
        return keep.take(np.asarray(lab, np.intp))
    # few small regions (the usual case): clear each inside its bounding box, not a pass per pixel
    out = np.array(mask, bool)
    for i in small.tolist():
        x, y, bw, bh = (int(v) for v in stats[i, :4])
        box = out[y : y + bh, x : x + bw]
        box[lab[y : y + bh, x : x + bw] == i] = False
    return out


def disparity_confidence(
    disp_left: np.ndarray,
    disp_right: np.ndarray,
    grey_left: np.ndarray,
    search: tuple[int, int],
    config: DepthConfidenceConfig,
) -> np.ndarray:
    """(H, W) bool: confident pixels of ``disp_left`` (see the module docstring for the checks).

    ``search`` is the matcher's (minDisparity, numDisparities).
    """
    lo = search[0] + config.limit_margin_px
    hi = search[0] + search[1] - 1 - config.limit_margin_px
    ok = left_right_consistent(disp_left, disp_right, config.lr_max_diff_px)
    with np.errstate(invalid="ignore"):
        ok &= (disp_left > lo) & (disp_left < hi)
    if config.min_texture > 0:
        ok &= texture_energy(grey_left, config.texture_window) >= config.min_texture
    return supported(ok, config.min_region_px)


__all__ = [
    "DepthConfidenceConfig",
    "disparity_confidence",
    "left_right_consistent",
    "right_disparity",
    "supported",
    "texture_energy",
]
