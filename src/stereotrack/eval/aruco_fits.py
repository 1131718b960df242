"""The statistics of the ArUco depth protocol: depth sampling, depth bins, error curves, pose-error model.

Pure numpy (scipy for the curve fits, imported when fitting); :mod:`stereotrack.eval.aruco` runs them
over a recording. Equations as in the thesis: bins and RMSE (eq. 2.5), the ``a*Z^2 + b*Z + c`` and
``a*exp(b*Z)`` fits with R^2 (eq. 2.6).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from stereotrack.camera import StereoCamera

__all__ = [
    "CORNER_ERROR_PX",
    "backproject",
    "bin_errors",
    "fit_error_curves",
    "pose_error_model",
    "sample_depth",
]

CORNER_ERROR_PX = 0.42
"""Effective corner noise of the pose-error model Z^2 * px / (fx * size): DESIGN.md §6's ~12 mm at 1 m
for a 50 mm marker at fx = 700 px."""


# ---- depth sampling --------------------------------------------------------------------------------------
def sample_depth(depth: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Bilinear depth at sub-pixel (u, v) (pixel centres at integers), over the valid neighbours only.

    A NaN/0 neighbour is left out and the others' weights renormalised, so a hole next to a corner does
    not poison it; NaN where no neighbour is valid or the pixel is outside the image.
    """
    h, w = depth.shape
    uv = np.asarray(pixels, np.float64).reshape(-1, 2)
    out = np.full(len(uv), np.nan)
    for k, (u, v) in enumerate(uv):
        if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
            continue
        u0, v0 = min(math.floor(u), w - 2), min(math.floor(v), h - 2)
        fu, fv = u - u0, v - v0
        patch = depth[v0 : v0 + 2, u0 : u0 + 2].astype(np.float64)
        weights = np.array([[(1 - fu) * (1 - fv), fu * (1 - fv)], [(1 - fu) * fv, fu * fv]])
        valid = np.isfinite(patch) & (patch > 0)
        total = weights[valid].sum()
        if total > 1e-9:
            out[k] = float((weights[valid] * patch[valid]).sum() / total)
    return out


def backproject(camera: StereoCamera, pixels: np.ndarray, z: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame points of pixels (N, 2) at depths z (N,)."""
    u, v = pixels[:, 0], pixels[:, 1]
    return np.stack([(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z], axis=1)


# ---- binning and fits ------------------------------------------------------------------------------------
def bin_errors(
    z: Sequence[float] | np.ndarray,
    errors: Sequence[float] | np.ndarray,
    bin_m: float,
    z_min: float = 0.0,
    z_max: float | None = None,
) -> list[dict[str, Any]]:
    """Group errors by depth into bins [k*bin_m, (k+1)*bin_m); RMSE, mean, max and count per bin.

    NaN errors (no valid depth) are left out; empty bins are not listed; ``z_m`` is the bin centre.
    """
    z_arr, e_arr = np.asarray(z, np.float64), np.asarray(errors, np.float64)
    keep = np.isfinite(z_arr) & np.isfinite(e_arr) & (z_arr >= z_min)
    if z_max is not None:
        keep &= z_arr <= z_max
    z_arr, e_arr = z_arr[keep], e_arr[keep]
    # A tiny epsilon keeps values like 0.3 (= 15 * 0.02 in decimal) in their own bin despite binary rounding.
    k = np.floor(z_arr / bin_m + 1e-9).astype(np.int64)
    bins = []
    for b in np.unique(k):
        e = e_arr[k == b]
        bins.append(
            {
                "z_m": float((b + 0.5) * bin_m),
                "z_lo_m": float(b * bin_m),
                "z_hi_m": float((b + 1) * bin_m),
                "rmse_m": float(np.sqrt(np.mean(e**2))),
                "n": len(e),
                "mean_m": float(np.mean(e)),
                "max_m": float(np.max(e)),
            }
        )
    return bins


def _r2(y: np.ndarray, fit: np.ndarray) -> float | None:
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    if ss_tot <= 0:
        return None
    return 1.0 - float(np.sum((y - fit) ** 2)) / ss_tot


def fit_error_curves(z: Sequence[float] | np.ndarray, rmse: Sequence[float] | np.ndarray) -> dict[str, Any]:
    """Fit ``a*Z^2 + b*Z + c`` and ``a*exp(b*Z)`` to (z, rmse) with scipy's curve_fit; R^2 of each.

    Returns ``{"poly": {"a", "b", "c", "r2"} | None, "exp": {"a", "b", "r2"} | None}``: poly needs >= 3
    points, exp >= 2 with positive RMSE (it is started from the log-linear least-squares line).
    """
    import warnings

    from scipy.optimize import OptimizeWarning
    from scipy.optimize import curve_fit as _scipy_curve_fit

    def curve_fit(*args: Any, **kwargs: Any) -> Any:
        # With as many points as parameters the fit is exact and scipy warns that the covariance is
        # undefined; only the coefficients are used here.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            return _scipy_curve_fit(*args, **kwargs)

    x, y = np.asarray(z, np.float64), np.asarray(rmse, np.float64)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    out: dict[str, Any] = {"poly": None, "exp": None}
    if len(x) >= 3:

        def poly(zz: np.ndarray, a: float, b: float, c: float) -> np.ndarray:
            return a * zz**2 + b * zz + c

        p0 = np.polyfit(x, y, 2)
        (a, b, c), _ = curve_fit(poly, x, y, p0=p0)
        out["poly"] = {"a": float(a), "b": float(b), "c": float(c), "r2": _r2(y, poly(x, a, b, c))}
    if len(x) >= 2 and np.all(y > 0):

        def expo(zz: np.ndarray, a: float, b: float) -> np.ndarray:
            return a * np.exp(b * zz)

        slope, intercept = np.polyfit(x, np.log(y), 1)
        try:
            (a, b), _ = curve_fit(expo, x, y, p0=(math.exp(intercept), slope), maxfev=10000)
        except RuntimeError:  # no convergence: the log-linear start is the honest fallback
            a, b = math.exp(intercept), slope
        out["exp"] = {"a": float(a), "b": float(b), "r2": _r2(y, expo(x, a, b))}
    return out


def pose_error_model(z: float | np.ndarray, size_m: float, fx: float, points: int = 4) -> float | np.ndarray:
    """Modelled pose error at depth z of a target of ``size_m`` whose pose rests on ``points`` corners:
    Z^2 * CORNER_ERROR_PX / (fx * size) * sqrt(4 / points) (independent corner noise averages out).

    On the synthetic scenes (1280x720) it tracks the pose error measured with GT depth: 60 / 150 mm
    markers within ~25%; the 7x5 ChArUco board (24 corners) within ~1.5x beyond 0.5 m (nearer, the GT
    depth's 1 mm quantisation dominates)."""
    return np.asarray(z) ** 2 * CORNER_ERROR_PX / (fx * size_m) * math.sqrt(4 / points)
