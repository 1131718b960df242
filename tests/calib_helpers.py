"""Shared checks for the calibration tests: fixtures folder and independent rectification geometry."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from stereotrack.sources.calibration import Rectifier

EXACT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
FIXTURES = Path(__file__).parent / "sources" / "fixtures" / "calib"


def K(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def halved(k: np.ndarray, factor: int = 2) -> np.ndarray:
    """Intrinsics of a stream binned/scaled down by ``factor`` (pixel centres at integers)."""
    out = k / factor
    out[2, 2] = 1.0
    out[0, 2] = (k[0, 2] + 0.5) / factor - 0.5
    out[1, 2] = (k[1, 2] + 0.5) / factor - 0.5
    return out


def rectified_geometry(
    rect: Rectifier,
    K1: np.ndarray,
    D1: np.ndarray,
    K2: np.ndarray,
    D2: np.ndarray,
    R: np.ndarray,
    T: np.ndarray,
    size: tuple[int, int],
    fisheye: bool = False,
    seed: int = 0,
) -> tuple[float, float]:
    """(max row misalignment px, max relative depth error) of ``rect`` on points seen by the TRUE rig.

    The true rig (K/D/R/T given by the test, X_right = R X_left + T) images random points 0.5-3 m away;
    both views are rectified with ``rect``'s R1/P1, R2/P2; rows must agree and the disparity must give the
    true depth through ``rect.camera``.
    """
    rng = np.random.default_rng(seed)
    w, h = size
    px = np.column_stack([rng.uniform(0.2 * w, 0.8 * w, 400), rng.uniform(0.2 * h, 0.8 * h, 400)]).reshape(
        -1, 1, 2
    )
    if fisheye:
        rays = cv2.fisheye.undistortPoints(px, K1, D1[:4], criteria=EXACT).reshape(-1, 2)
    else:
        rays = cv2.undistortPoints(px, K1, D1, criteria=EXACT).reshape(-1, 2)
    z = rng.uniform(0.5, 3.0, len(rays))
    X = np.column_stack([rays * z[:, None], z])
    rvec = cv2.Rodrigues(np.array(R, dtype=np.float64))[0]
    T = np.array(T, dtype=np.float64).reshape(3, 1)
    if fisheye:
        pr = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), rvec, T, K2, D2[:4])[0].reshape(-1, 2)
    else:
        pr = cv2.projectPoints(X, rvec, T, K2, D2)[0].reshape(-1, 2)
    keep = (pr[:, 0] > 0) & (pr[:, 0] < w - 1) & (pr[:, 1] > 0) & (pr[:, 1] < h - 1)
    assert keep.sum() > 100
    if fisheye:
        ul = cv2.fisheye.undistortPoints(px[keep], K1, D1[:4], R=rect.R1, P=rect.P1, criteria=EXACT).reshape(
            -1, 2
        )
        ur = cv2.fisheye.undistortPoints(
            pr[keep].reshape(-1, 1, 2), K2, D2[:4], R=rect.R2, P=rect.P2, criteria=EXACT
        ).reshape(-1, 2)
    else:
        ul = cv2.undistortPoints(px[keep], K1, D1, R=rect.R1, P=rect.P1, criteria=EXACT).reshape(-1, 2)
        ur = cv2.undistortPoints(
            pr[keep].reshape(-1, 1, 2), K2, D2, R=rect.R2, P=rect.P2, criteria=EXACT
        ).reshape(-1, 2)
    rows = float(np.max(np.abs(ul[:, 1] - ur[:, 1])))
    z_rect = (rect.R1 @ X[keep].T)[2]
    depth = rect.camera.depth_from_disparity(ul[:, 0] - ur[:, 0])
    return rows, float(np.max(np.abs(depth - z_rect) / z_rect))
