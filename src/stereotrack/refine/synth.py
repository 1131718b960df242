"""Analytic ground truth for refinement tests and benchmarks: exact depth by ray casting, holes, noise.

Not used by the pipeline. Shapes are rendered per pixel centre of the left camera: a planar patch (the
face of a book or box) and an ellipsoid (an apple). Depth is the z of the first ray intersection.
"""

from __future__ import annotations

import numpy as np

from stereotrack.camera import StereoCamera

__all__ = ["add_stereo_noise", "ellipsoid", "planar_patch", "punch_holes", "rays", "rotation_xy"]


def rays(camera: StereoCamera) -> np.ndarray:
    """(H, W, 3) ray directions with z = 1 through each pixel centre."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    return np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], axis=-1)


def rotation_xy(ax_rad: float, ay_rad: float) -> np.ndarray:
    """Rotation about x by ``ax_rad`` then about y by ``ay_rad`` (R = Rx @ Ry)."""
    cx, sx, cy, sy = np.cos(ax_rad), np.sin(ax_rad), np.cos(ay_rad), np.sin(ay_rad)
    rx = np.array([[1.0, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1.0, 0], [-sy, 0, cy]])
    return rx @ ry


def planar_patch(
    camera: StereoCamera, centre: tuple[float, float, float], size: tuple[float, float], rotation: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Depth (H, W) float32 (NaN off the patch) and bool mask of a rectangle ``size`` (m) centred at
    ``centre`` whose in-plane axes are the first two columns of ``rotation`` (the third is its normal)."""
    r = np.asarray(rotation, dtype=np.float64)
    c = np.asarray(centre, dtype=np.float64)
    d = rays(camera)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (c @ r[:, 2]) / (d @ r[:, 2])
    p = d * t[..., None] - c
    m = (np.abs(p @ r[:, 0]) <= size[0] / 2) & (np.abs(p @ r[:, 1]) <= size[1] / 2) & (t > 0)
    return np.where(m, t, np.nan).astype(np.float32), m


def ellipsoid(
    camera: StereoCamera, centre: tuple[float, float, float], semi_axes: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Depth (H, W) float32 (NaN off the object) and bool mask of an axis-aligned ellipsoid."""
    ax = np.asarray(semi_axes, dtype=np.float64)
    d = rays(camera) / ax
    c = np.asarray(centre, dtype=np.float64) / ax
    a = (d * d).sum(axis=-1)
    b = -2.0 * (d @ c)
    disc = b * b - 4.0 * a * (c @ c - 1.0)
    m = disc > 0
    t = (-b - np.sqrt(np.where(m, disc, 0.0))) / (2.0 * a)  # z = t for rays with z = 1
    m &= t > 0
    return np.where(m, t, np.nan).astype(np.float32), m


def punch_holes(
    mask: np.ndarray, fraction: float = 0.8, blob_fraction: float = 0.5, seed: int = 0
) -> np.ndarray:
    """Bool (H, W) holes inside ``mask``: ``blob_fraction`` of the mask in smooth blobs (a thresholded
    low-pass random field, ~20 px features), topped up with uniformly random pixels to ``fraction``."""
    if not 0 <= blob_fraction <= fraction <= 1:
        raise ValueError(
            f"punch_holes: need 0 <= blob_fraction <= fraction <= 1, got {blob_fraction}, {fraction}"
        )
    import cv2  # a dependency of the package; only needed here

    rng = np.random.default_rng(seed)
    field = cv2.GaussianBlur(rng.standard_normal(mask.shape).astype(np.float32), (0, 0), 8)
    hole = (
        mask & (field < np.quantile(field[mask], blob_fraction)) if blob_fraction > 0 else np.zeros_like(mask)
    )
    rest = np.flatnonzero(mask & ~hole)
    need = max(0, round(float(fraction) * int(mask.sum())) - int(hole.sum()))
    hole.ravel()[rng.choice(rest, size=min(need, len(rest)), replace=False)] = True
    return hole


def add_stereo_noise(
    depth: np.ndarray,
    camera: StereoCamera,
    sigma_px: float = 0.25,
    outlier_fraction: float = 0.0,
    outlier_px: tuple[float, float] = (3.0, 10.0),
    seed: int = 1,
) -> np.ndarray:
    """Depth after Gaussian disparity noise of ``sigma_px`` (constant in disparity, so the depth error
    grows as Z^2 / (fx * B)) and, on ``outlier_fraction`` of the pixels, mismatches of +-U(outlier_px) px."""
    rng = np.random.default_rng(seed)
    disp = camera.disparity_from_depth(depth).astype(np.float64)
    disp += rng.normal(0.0, sigma_px, depth.shape)
    if outlier_fraction > 0:
        hit = rng.random(depth.shape) < outlier_fraction
        jump = rng.choice([-1.0, 1.0], depth.shape) * rng.uniform(*outlier_px, depth.shape)
        disp = np.where(hit, disp + jump, disp)
    return camera.depth_from_disparity(disp.astype(np.float32))
