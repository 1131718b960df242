"""Sanity checks on a loaded calibration: warnings naming the file and the numbers, never a refusal.

A calibration can parse cleanly and still be wrong by a constant factor (a mistyped board square size
scales T; a file made at another resolution scales fx). Those are impossible to detect for sure, so
they are warned about with the numbers that look off:

- a baseline outside 1 mm - 1 m, or above 0.5 m (large for a handheld rig);
- a focal length outside 0.2-5x the image width;
- a stored rectification (R1/R2/P1/P2 in the file) whose rows misalign by more than 1 px at 1 m,
  or whose right projection P2 disagrees with R/T about the baseline.
"""

from __future__ import annotations

import warnings

import cv2
import numpy as np

from stereotrack.sources.calib.model import CalibrationWarning, StereoCalibration

ROW_TOLERANCE_PX = 1.0
"""Largest rectified row misalignment (px, for points 1 m away) that passes without a warning."""
_EXACT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)  # default 5 iterations err ~0.1 px


def _undistort(
    calib: StereoCalibration, pts: np.ndarray, right: bool, R: np.ndarray, P: np.ndarray
) -> np.ndarray:
    K, D = (calib.K2, calib.D2) if right else (calib.K1, calib.D1)
    if calib.model == "fisheye":
        return cv2.fisheye.undistortPoints(
            pts.reshape(-1, 1, 2), K, D[:4], R=R, P=P, criteria=_EXACT
        ).reshape(-1, 2)
    return cv2.undistortPoints(pts.reshape(-1, 1, 2), K, D, R=R, P=P, criteria=_EXACT).reshape(-1, 2)


def row_misalignment_px(
    calib: StereoCalibration,
    R1: np.ndarray,
    R2: np.ndarray,
    P1: np.ndarray,
    P2: np.ndarray,
    depth_m: float = 1.0,
) -> float:
    """Largest |v_left - v_right| (px) after rectifying with (R1, R2, P1, P2) points ``depth_m`` in front.

    Points on a grid over the left image are placed at ``depth_m`` along their rays, seen by the right
    camera through R, T and its lens model, and both views rectified with the given matrices.
    """
    w, h = calib.size
    u, v = np.meshgrid(np.linspace(0.1 * w, 0.9 * w, 9), np.linspace(0.1 * h, 0.9 * h, 7))
    px = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
    rays = _undistort(calib, px, False, np.eye(3), np.eye(3))
    X = np.column_stack([rays * depth_m, np.full(len(rays), depth_m)])
    rvec = cv2.Rodrigues(calib.R)[0]
    if calib.model == "fisheye":
        pr = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), rvec, calib.T, calib.K2, calib.D2[:4])[0]
    else:
        pr = cv2.projectPoints(X, rvec, calib.T, calib.K2, calib.D2)[0]
    pr = pr.reshape(-1, 2)
    inside = (pr[:, 0] >= 0) & (pr[:, 0] < w) & (pr[:, 1] >= 0) & (pr[:, 1] < h)
    if not inside.any():
        return float("inf")
    rl = _undistort(calib, px[inside], False, R1, P1)
    rr = _undistort(calib, pr[inside], True, R2, P2)
    return float(np.max(np.abs(rl[:, 1] - rr[:, 1])))


def plausibility_warnings(
    calib: StereoCalibration, stored: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
) -> list[str]:
    """Messages for everything implausible in ``calib`` (and in the file's own rectification ``stored``)."""
    where = calib.source or "calibration"
    out = []
    b = calib.baseline_m
    if not 0.001 <= b <= 1.0:
        out.append(
            f"{where}: baseline {b * 1000:.3g} mm is outside 1 mm - 1 m: check T's units (add T_units: m or mm) "
            "and the calibration board's square size"
        )
    elif b > 0.5:
        out.append(
            f"{where}: baseline {b:.3f} m is large for a handheld rig (ZED 0.12 m, ZED Mini 0.063 m, "
            "RealSense 0.05 m); a mistyped board square size scales T by the same factor: check it"
        )
    for name, K in (("left", calib.K1), ("right", calib.K2)):
        ratio = K[0, 0] / calib.width
        if not 0.2 <= ratio <= 5.0:
            out.append(
                f"{where}: {name} fx {K[0, 0]:.1f} px is {ratio:.2f}x the image width {calib.width} (expected "
                "0.2-5x): the file was made at another resolution, or the image size is wrong"
            )
    if stored is not None:
        R1, R2, P1, P2 = stored
        err = row_misalignment_px(calib, R1, R2, P1, P2)
        if err > ROW_TOLERANCE_PX:
            out.append(
                f"{where}: the file's own rectification (R1/R2/P1/P2) leaves rows {err:.2f} px apart at 1 m "
                f"(> {ROW_TOLERANCE_PX:g} px); it does not match K/D/R/T: stereotrack rectifies from K/D/R/T"
            )
        b_p2 = -float(P2[0, 3]) / float(P2[0, 0]) if P2[0, 0] else float("nan")
        if not abs(b_p2 - b) <= 0.01 * b:
            out.append(
                f"{where}: the right projection P2 gives a baseline of {b_p2:.4f} m but R/T give {b:.4f} m; "
                "the file mixes two calibrations (or units): stereotrack uses R/T"
            )
    return out


def warn_if_implausible(
    calib: StereoCalibration, stored: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
) -> None:
    """``warnings.warn`` (CalibrationWarning) each message of :func:`plausibility_warnings`."""
    for msg in plausibility_warnings(calib, stored):
        warnings.warn(msg, CalibrationWarning, stacklevel=3)
