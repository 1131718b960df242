"""Dominant support plane (the table) by RANSAC on back-projected stereo depth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Plane:
    """Plane n.x + d = 0 in the camera frame, unit normal pointing towards the camera."""

    normal: np.ndarray
    """(3,) unit normal, oriented so the camera centre has positive height."""
    d: float
    """Offset, m."""
    inlier_fraction: float
    """Fraction of the sampled valid points within the inlier distance."""

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (m) of (..., 3) points from the plane, positive on the camera's side."""
        return points @ self.normal + self.d


def point_map(depth: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """(H, W, 3) float32 camera-frame points of a depth map (NaN where depth is unknown)."""
    import cv2  # interleaves the three planes in one SIMD pass: strided numpy writes cost ~20 % more

    h, w = depth.shape
    z = np.asarray(depth, dtype=np.float32)  # (no copy: only read)
    u = (np.arange(w, dtype=np.float32) - np.float32(cx)) / np.float32(fx)
    v = (np.arange(h, dtype=np.float32) - np.float32(cy)) / np.float32(fy)
    if h == 0 or w == 0:
        return np.empty((h, w, 3), np.float32)
    return np.asarray(cv2.merge((u[None, :] * z, v[:, None] * z, np.ascontiguousarray(z))))


def fit_plane(
    points: np.ndarray,
    rng: np.random.Generator,
    inlier_m: float = 0.01,
    hypotheses: int = 128,
    samples: int = 3000,
    min_inlier_fraction: float = 0.2,
    previous: Plane | None = None,
) -> Plane | None:
    """RANSAC plane through (N, 3) points (NaN rows ignored); None if no plane holds enough points.

    All hypotheses are scored at once on a random subsample, then the winner is refit by least
    squares on its inliers. ``previous`` (last frame's plane) joins the hypotheses: the table moves
    little between frames, so far fewer random hypotheses are needed once it has been found. The inlier distance grows with depth squared (stereo depth error does),
    scaled so it equals ``inlier_m`` at 1 m.
    """
    # per column: ``np.isfinite(points).all(axis=1)`` reduces 3-element rows, ~15x slower
    pts = points[np.isfinite(points[:, 0]) & np.isfinite(points[:, 1]) & np.isfinite(points[:, 2])]
    if len(pts) < 50:
        return None
    if len(pts) > samples:
        pts = pts[rng.choice(len(pts), samples, replace=False)]
    tol = np.maximum(inlier_m * pts[:, 2] ** 2, inlier_m * 0.3)
    tri = pts[rng.integers(0, len(pts), size=(hypotheses, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    if not ok.any():
        return None
    n = n[ok] / norm[ok, None]
    d = -(n * tri[ok, 0]).sum(axis=1)
    if previous is not None:
        n = np.vstack([n, previous.normal[None, :]])
        d = np.append(d, previous.d)
    dist = np.abs(pts @ n.T + d[None, :])  # (N, hyp)
    counts = (dist < tol[:, None]).sum(axis=0)
    best = int(np.argmax(counts))
    inl = dist[:, best] < tol
    if inl.mean() < min_inlier_fraction:
        return None
    # Least-squares refit: normal = smallest singular vector of the centred inliers.
    p = pts[inl]
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    normal = vt[-1]
    dd = -float(normal @ c)
    if dd < 0:  # camera centre (origin) has height dd; make it positive
        normal, dd = -normal, -dd
    frac = float((np.abs(pts @ normal + dd) < tol).mean())
    return Plane(normal.astype(np.float32), dd, frac)
