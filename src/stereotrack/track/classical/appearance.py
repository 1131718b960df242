"""Colour appearance: quantised RGB histograms, histogram back-projection, similarity.

Back-projection is a numpy lookup on a per-frame bin-index image: OpenCV 5.1's ``calcBackProject``
returns wrong values for 3-channel histograms (DESIGN.md §5b), and the lookup is as fast.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter


def bin_index(rgb: np.ndarray, bins: int) -> np.ndarray:
    """(H, W) int32 joint bin index r*bins^2 + g*bins + b of an (H, W, 3) uint8 image."""
    import cv2  # the per-channel lookup as OpenCV's LUT: ~4x faster than numpy's fancy indexing

    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    q: np.ndarray
    if bins & (bins - 1) == 0:  # a power of two: (v * bins) >> 8 is a shift, numpy's is 2x faster than LUT
        q = rgb >> np.uint8(9 - bins.bit_length())
    else:
        lut = ((np.arange(256, dtype=np.int32) * bins) >> 8).astype(np.uint8)  # bins <= 256
        q = np.asarray(cv2.LUT(rgb, lut), dtype=np.uint8)
    out = q[..., 0].astype(np.int32)
    out *= bins
    out += q[..., 1]
    out *= bins
    out += q[..., 2]
    return out


def colour_histogram(index: np.ndarray, mask: np.ndarray, bins: int, smooth: int = 3) -> np.ndarray:
    """Normalised (bins^3,) colour histogram of the pixels in ``mask``, box-smoothed in colour space.

    Smoothing over neighbouring bins keeps the histogram stable under sensor noise and small
    illumination changes, where a raw 16^3 histogram of a few thousand pixels is sparse.
    """
    return histogram_of_counts(np.bincount(index[mask], minlength=bins**3), bins, smooth)


def histogram_of_counts(counts: np.ndarray, bins: int, smooth: int = 3) -> np.ndarray:
    """``colour_histogram`` from raw (bins^3,) bin counts (e.g. a frame's minus an object's)."""
    h = np.asarray(counts).astype(np.float64)
    if smooth > 1:
        h = uniform_filter(h.reshape(bins, bins, bins), size=smooth, mode="constant").ravel()
        np.maximum(h, 0.0, out=h)  # the running-sum filter leaves -1e-17 where it should be 0
    s = h.sum()
    return h / s if s > 0 else h


def similarity(p: np.ndarray, q: np.ndarray) -> float:
    """Bhattacharyya coefficient of two normalised histograms: 1 identical, 0 disjoint."""
    return float(np.sqrt(p * q).sum())


def ratio_table(fg: np.ndarray, bg: np.ndarray, prior: float = 0.5) -> np.ndarray:
    """Per-bin P(object | colour) from object and background histograms (float32, bins^3)."""
    num = prior * fg
    den = num + (1.0 - prior) * bg
    return np.where(den > 0, num / np.maximum(den, 1e-12), 0.0).astype(np.float32)


def back_project(index: np.ndarray, table: np.ndarray) -> np.ndarray:
    """(H, W) float32 map of ``table`` looked up at every pixel's colour bin."""
    return table[index]
