"""Procedural RGB textures (uint8, H x W x 3), deterministic for a numpy Generator.

Stereo matching needs texture, so every surface gets some: wood grain, speckles on fruit, a faint
grain on the black and white tables (real ones have little, which is the point of those scenarios).
Textures are tileable where they cover large surfaces (tables), since uvs repeat there.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

Rgb = tuple[float, float, float]


def value_noise(rng: np.random.Generator, size: tuple[int, int], cells: int, octaves: int = 3) -> np.ndarray:
    """Tileable fractal value noise in [-1, 1], shape (h, w): random grids upsampled with wrap-around."""
    h, w = size
    out = np.zeros((h, w), dtype=np.float32)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        n = cells * 2**o
        grid = rng.uniform(-1, 1, (n, n)).astype(np.float32)
        # Pad by wrapping so the cubic upsample tiles seamlessly, then crop the padding away.
        padded = np.pad(grid, 2, mode="wrap")
        scale_y, scale_x = h / n, w / n
        big = cv2.resize(
            padded, (round((n + 4) * scale_x), round((n + 4) * scale_y)), interpolation=cv2.INTER_CUBIC
        )
        oy, ox = round(2 * scale_y), round(2 * scale_x)
        out += amp * big[oy : oy + h, ox : ox + w]
        total += amp
        amp *= 0.5
    return np.clip(out / total, -1, 1)


def _mix(a: Rgb, b: Rgb, t: np.ndarray) -> np.ndarray:
    a_, b_ = np.asarray(a, np.float32), np.asarray(b, np.float32)
    return a_ + (b_ - a_) * np.clip(t, 0, 1)[..., None]


def _to_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _speckles(rng: np.random.Generator, shape: tuple[int, int], density: float, radius: float) -> np.ndarray:
    """Soft random dots in [0, 1] (lenticels on apples, spots on bananas)."""
    h, w = shape
    n = int(density * h * w)
    canvas = np.zeros((h, w), dtype=np.float32)
    ys, xs = rng.integers(0, h, n), rng.integers(0, w, n)
    canvas[ys, xs] = 1.0
    k = max(3, int(radius * 4) | 1)
    # OpenCV filters do not wrap: pad by wrapping so the dots tile seamlessly.
    pad = k
    canvas = np.asarray(cv2.GaussianBlur(np.pad(canvas, pad, mode="wrap"), (k, k), radius), np.float32)[
        pad:-pad, pad:-pad
    ]
    return np.clip(canvas / max(canvas.max(), 1e-6), 0, 1)


def wood(rng: np.random.Generator, size: int = 1024) -> np.ndarray:
    """Light oak planks: warped grain lines, plank seams, fine fibres.

    Grain runs along v (image rows after mapping), i.e. across the epipolar lines: grain parallel to
    the baseline would give stereo nothing to match, which is a different test case.
    """
    h = w = size
    y = np.mgrid[0:h, 0:w][1].astype(np.float32)  # column index: grain and seams vary along columns
    warp = value_noise(rng, (h, w), 4) * 18 + value_noise(rng, (h, w), 16, 2) * 3
    planks = 4
    grain = np.sin((y + warp) * (2 * np.pi * 40 / h)) * 0.5 + 0.5
    grain = grain**3
    fibre = value_noise(rng, (h, w), 128, 2)
    t = 0.35 * grain + 0.15 * fibre + 0.25 * value_noise(rng, (h, w), 3)
    img = _mix((196, 150, 100), (140, 95, 55), t + 0.3)
    seam = (np.abs(((y / h) * planks) % 1.0 - 0.5) > 0.497).astype(np.float32)
    img *= 1 - 0.35 * seam[..., None]
    img += rng.normal(0, 3, img.shape).astype(np.float32)
    return _to_u8(img)


def white_table(rng: np.random.Generator, size: int = 1024) -> np.ndarray:
    """Melamine white: nearly uniform, faint mottling and micro speckle (little for stereo to match)."""
    h = w = size
    mottle = value_noise(rng, (h, w), 6)
    micro = value_noise(rng, (h, w), 256, 1)
    img = np.full((h, w, 3), (232, 232, 228), np.float32)
    img += (4.0 * mottle + 5.0 * micro)[..., None]
    return _to_u8(img)


def black_table(rng: np.random.Generator, size: int = 1024) -> np.ndarray:
    """Matte black laminate with a subtle grain."""
    h = w = size
    grain = value_noise(rng, (h, w), 200, 2)
    mottle = value_noise(rng, (h, w), 5)
    img = np.full((h, w, 3), (30, 30, 33), np.float32)
    img += (6.0 * grain + 4.0 * mottle)[..., None]
    return _to_u8(img)


def apple(rng: np.random.Generator, variety: str = "red", size: int = 256) -> np.ndarray:
    """Apple skin in (u around, v bottom->top): streaks along v, blush, lenticel speckles."""
    h = w = size
    streak = value_noise(rng, (h, w // 8), 6, 2)
    streak = cv2.resize(streak, (w, h), interpolation=cv2.INTER_CUBIC)  # stretched: varies mostly with u
    blush = value_noise(rng, (h, w), 2)
    if variety == "red":
        base = _mix((205, 35, 30), (120, 10, 20), 0.5 + 0.35 * streak + 0.3 * blush)
        dot = (235, 200, 120)
    elif variety == "green":
        base = _mix((150, 200, 60), (95, 150, 35), 0.5 + 0.35 * streak + 0.3 * blush)
        dot = (225, 235, 170)
    else:
        raise ValueError(f"apple variety must be 'red' or 'green', got {variety!r}")
    spots = _speckles(rng, (h, w), 0.004, 1.0)
    img = base + (np.asarray(dot, np.float32) - base) * (0.8 * spots)[..., None]
    # Darker near the stem cavity and the calyx (v ~ 1 and v ~ 0).
    v = np.linspace(0, 1, h, dtype=np.float32)[::-1, None]
    img *= (1 - 0.35 * np.exp(-(((v - 1) / 0.06) ** 2)) - 0.25 * np.exp(-((v / 0.05) ** 2)))[..., None]
    img += rng.normal(0, 2.5, img.shape).astype(np.float32)
    return _to_u8(img)


def banana(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Ripe banana peel in (u around, v along): yellow, longitudinal lines, brown sugar spots, dark tips."""
    h = w = size
    lines = value_noise(rng, (h // 8, w), 2, 1)
    lines = cv2.resize(lines, (w, h), interpolation=cv2.INTER_CUBIC)
    img = _mix((235, 200, 60), (200, 160, 30), 0.4 + 0.4 * lines + 0.2 * value_noise(rng, (h, w), 8))
    spots = _speckles(rng, (h, w), 0.002, 1.6)
    img = img + (np.asarray((110, 70, 25), np.float32) - img) * (0.85 * spots)[..., None]
    v = np.linspace(0, 1, h, dtype=np.float32)[::-1, None]
    tips = np.clip(np.exp(-((v / 0.05) ** 2)) + np.exp(-(((v - 1) / 0.06) ** 2)), 0, 1)
    img = img + (np.asarray((70, 55, 25), np.float32) - img) * tips[..., None]
    img += rng.normal(0, 2.5, img.shape).astype(np.float32)
    return _to_u8(img)


def plastic_clear(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Clear PET: a pale, slightly blue sheen with moulding ripples (blended over the background later)."""
    h = w = size
    ripple = np.sin(np.linspace(0, 24 * np.pi, h, dtype=np.float32))[:, None] * 0.5 + 0.5
    # Darker than it looks in reality on purpose: the front layer carries reflections of a darker room.
    img = _mix((120, 140, 160), (200, 215, 230), 0.6 * ripple + 0.3 * value_noise(rng, (h, w), 8))
    return _to_u8(img)


def bottle_label(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """A printed wrap-around label: coloured bands, a logo blob and rows of 'text' dashes."""
    h = w = size
    img = np.empty((h, w, 3), np.float32)
    img[:] = (30, 110, 190)
    img[int(0.35 * h) : int(0.65 * h)] = (245, 245, 240)
    rows = np.arange(int(0.4 * h), int(0.6 * h), 6)
    for r in rows:  # a handful of rows, vectorised within each row
        dash = rng.random(w // 4) < 0.7
        img[r : r + 3, : (w // 4) * 4][:, np.repeat(dash, 4)] = (40, 40, 50)
    yy, xx = np.mgrid[0:h, 0:w]
    logo = ((xx - 0.25 * w) ** 2 + ((yy - 0.2 * h) * 1.5) ** 2) < (0.09 * w) ** 2
    img[logo] = (220, 40, 40)
    img += rng.normal(0, 3, img.shape).astype(np.float32)
    return _to_u8(img)


def matte_dark(
    rng: np.random.Generator, base: Rgb = (32, 32, 34), grain: float = 7.0, size: int = 256
) -> np.ndarray:
    """Black plastic / ceramic: dark base with a fine grain so the object is not a flat hole."""
    h = w = size
    img = np.full((h, w, 3), base, np.float32)
    img += (grain * value_noise(rng, (h, w), 64, 2) + 0.5 * grain * value_noise(rng, (h, w), 4))[..., None]
    return _to_u8(img)


def cardboard(rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """A printed cereal-style box: cardboard base, colour panels, text rows; plenty of texture."""
    h = w = size
    img = _mix((190, 150, 100), (160, 120, 80), 0.5 + 0.5 * value_noise(rng, (h, w), 16))
    n_panels = 6
    for _ in range(n_panels):
        y0, x0 = rng.integers(0, h - h // 4), rng.integers(0, w - w // 4)
        ph, pw = rng.integers(h // 10, h // 3), rng.integers(w // 10, w // 3)
        img[y0 : y0 + ph, x0 : x0 + pw] = rng.uniform(30, 240, 3)
    for r in range(8, h, 14):
        dash = rng.random(w // 6) < 0.5
        img[r : r + 4, : (w // 6) * 6][:, np.repeat(dash, 6)] *= 0.4
    img += rng.normal(0, 3, img.shape).astype(np.float32)
    return _to_u8(img)


def solid(rng: np.random.Generator, rgb: Rgb, noise: float = 4.0, size: int = 64) -> np.ndarray:
    """A nearly flat colour (stems, caps, buttons)."""
    img = np.full((size, size, 3), rgb, np.float32) + noise * value_noise(rng, (size, size), 8)[..., None]
    return _to_u8(img)


TEXTURES: dict[str, Callable[..., np.ndarray]] = {
    "wood": wood,
    "white_table": white_table,
    "black_table": black_table,
    "apple": apple,
    "banana": banana,
    "plastic_clear": plastic_clear,
    "bottle_label": bottle_label,
    "matte_dark": matte_dark,
    "cardboard": cardboard,
    "solid": solid,
}
"""Texture generators by name; scene specs refer to them as (name, kwargs)."""


def save_png(img: np.ndarray, path: Path) -> Path:
    """Write an RGB texture for ``p.loadTexture``."""
    if not cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write texture {path}")
    return path
