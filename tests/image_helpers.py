"""Synthetic test images shared by the classical tracker's tests."""

from __future__ import annotations

import cv2
import numpy as np


def texture(rng: np.random.Generator, h: int, w: int, base: tuple[int, int, int], amp: float) -> np.ndarray:
    """A smooth random colour texture around ``base`` with standard deviation ``amp``."""
    noise = cv2.GaussianBlur(rng.normal(0, 1, (h, w, 3)).astype(np.float32), (0, 0), 2.0)
    return np.clip(np.asarray(base, np.float32) + amp * noise / (noise.std() + 1e-6), 0, 255).astype(np.uint8)


def disc(h: int, w: int, cx: float, cy: float, r: float) -> np.ndarray:
    """Boolean (h, w) disc of radius ``r`` centred on (cx, cy)."""
    yy, xx = np.mgrid[0:h, 0:w]
    return (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
