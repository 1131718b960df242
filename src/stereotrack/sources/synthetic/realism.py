"""Camera effects that keep synthetic images from flattering colour and stereo methods.

Order follows the physics: supersampled scene -> area downsample (anti-aliasing: a pixel integrates
light over its area) -> lens blur -> exposure gain and vignetting -> sensor noise -> 8-bit quantisation
-> JPEG compression (as a camera or a video link would). All vectorised; noise comes from a Generator
seeded per (seed, frame, camera), so frames are reproducible in any order.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np


@dataclass(frozen=True)
class Realism:
    """The effective effect settings of one source (all neutral when the config says ``clean``)."""

    supersample: int = 1
    """Render at this multiple of the output size, then INTER_AREA downsample."""
    blur_sigma: float = 0.0
    """Gaussian lens blur, output pixels."""
    noise_sigma: float = 0.0
    """Gaussian sensor noise, grey levels."""
    jpeg_quality: int = 0
    """JPEG quality 1..100, 0 = no compression."""
    exposure_diff: float = 0.0
    """Relative gain difference between the cameras: left x(1 - d/2), right x(1 + d/2)."""
    vignette: float = 0.0
    """Relative darkening at the image corners (same lens on both sides)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def is_clean(self) -> bool:
        return self == Realism()


def _vignette_map(h: int, w: int, strength: float) -> np.ndarray:
    y, x = np.ogrid[0:h, 0:w]
    r2 = ((x - (w - 1) / 2) / (w / 2)) ** 2 + ((y - (h - 1) / 2) / (h / 2)) ** 2
    return (1.0 - strength * r2 / 2.0).astype(np.float32)  # corners (r2 = 2) lose `strength`


def finish_image(
    rendered: np.ndarray, size: tuple[int, int], realism: Realism, rng: np.random.Generator, side: str
) -> np.ndarray:
    """Turn a (supersampled) render into the camera's output image, (h, w, 3) uint8 RGB.

    ``side`` is "left" or "right" (decides the sign of the exposure difference).
    """
    w, h = size
    img = rendered
    if img.shape[:2] != (h, w):
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    if realism.is_clean:
        return np.ascontiguousarray(img, dtype=np.uint8)
    out = img.astype(np.float32)
    if realism.blur_sigma > 0:
        out = np.asarray(cv2.GaussianBlur(out, (0, 0), realism.blur_sigma), np.float32)
    gain = 1.0 + (0.5 if side == "right" else -0.5) * realism.exposure_diff
    if realism.vignette > 0:
        out *= (gain * _vignette_map(h, w, realism.vignette))[..., None]
    elif gain != 1.0:
        out *= gain
    if realism.noise_sigma > 0:
        out += rng.normal(0.0, realism.noise_sigma, out.shape).astype(np.float32)
    out8 = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    if realism.jpeg_quality > 0:
        ok, buf = cv2.imencode(
            ".jpg", cv2.cvtColor(out8, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, realism.jpeg_quality]
        )
        if not ok:
            raise RuntimeError("in-memory JPEG encoding failed")
        decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        if decoded is None:
            raise RuntimeError("in-memory JPEG decoding failed")
        out8 = np.asarray(cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB), np.uint8)
    return out8
