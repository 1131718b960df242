"""Binning, curve fits and depth sampling of the ArUco protocol against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stereotrack.eval.aruco_fits import bin_errors, fit_error_curves, pose_error_model, sample_depth


def test_bins_hand_computed() -> None:
    z = [0.301, 0.305, 0.319, 0.321, 0.339, 0.5, 0.9]
    e = [0.001, 0.002, 0.003, 0.004, 0.006, 0.01, 0.5]
    bins = bin_errors(z, e, bin_m=0.02, z_max=0.855)
    # [0.30, 0.32): 1, 2, 3 mm -> RMSE sqrt(14/3) mm; [0.32, 0.34): 4, 6 mm -> sqrt(26); 0.5 alone; 0.9 dropped.
    assert [b["n"] for b in bins] == [3, 2, 1]
    assert bins[0]["z_m"] == pytest.approx(0.31)
    assert bins[0]["z_lo_m"] == pytest.approx(0.30) and bins[0]["z_hi_m"] == pytest.approx(0.32)
    assert bins[0]["rmse_m"] == pytest.approx(math.sqrt(14 / 3) * 1e-3)
    assert bins[1]["rmse_m"] == pytest.approx(math.sqrt(26) * 1e-3)
    assert bins[1]["mean_m"] == pytest.approx(0.005) and bins[1]["max_m"] == pytest.approx(0.006)
    assert bins[2]["z_m"] == pytest.approx(0.51)


def test_bins_edge_and_nan() -> None:
    # 0.3 = 15 * 0.02 exactly in decimal: it must open bin 15, not close bin 14 by binary rounding.
    bins = bin_errors([0.3, 0.32, 0.33], [0.001, math.nan, 0.002], bin_m=0.02)
    assert [(round(b["z_lo_m"], 2), b["n"]) for b in bins] == [(0.3, 1), (0.32, 1)]
    assert bins[1]["rmse_m"] == pytest.approx(0.002)  # the NaN (no valid depth) is left out


def test_poly_fit_recovers_coefficients() -> None:
    z = np.linspace(0.3, 0.85, 12)
    rmse = 0.02 * z**2 + 0.003 * z + 0.001
    fit = fit_error_curves(z, rmse)["poly"]
    assert (fit["a"], fit["b"], fit["c"]) == pytest.approx((0.02, 0.003, 0.001), rel=1e-6, abs=1e-9)
    assert fit["r2"] == pytest.approx(1.0)


def test_exp_fit_recovers_coefficients() -> None:
    z = np.linspace(0.3, 0.85, 12)
    rmse = 0.0008 * np.exp(3.1 * z)
    fit = fit_error_curves(z, rmse)["exp"]
    assert fit["a"] == pytest.approx(0.0008, rel=1e-5)
    assert fit["b"] == pytest.approx(3.1, rel=1e-5)
    assert fit["r2"] == pytest.approx(1.0)


def test_r2_hand_computed() -> None:
    # y = 1, 2, 2, 4 at z = 0..3: least-squares quadratic leaves residuals +-0.15 / -+0.45 ...
    z = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([1.0, 2.0, 2.0, 4.0])
    p = np.polyfit(z, y, 2)
    res = y - np.polyval(p, z)
    expected = 1 - np.sum(res**2) / np.sum((y - y.mean()) ** 2)
    fit = fit_error_curves(z, y)["poly"]
    assert fit["r2"] == pytest.approx(expected)
    assert 0.5 < fit["r2"] < 1.0  # not a perfect fit: the R^2 really measures something


def test_fits_need_enough_points() -> None:
    assert fit_error_curves([0.3, 0.4], [0.001, 0.002])["poly"] is None
    assert fit_error_curves([0.3], [0.001])["exp"] is None
    assert fit_error_curves([0.3, 0.4, 0.5], [0.001, 0.0, 0.002])["exp"] is None  # log of 0


def test_sample_depth_bilinear_and_holes() -> None:
    depth = np.array([[1.0, 2.0, 3.0], [3.0, 4.0, np.nan], [5.0, 6.0, 7.0]], np.float32)
    out = sample_depth(depth, np.array([[0.5, 0.5], [0.25, 0.0], [1.5, 0.5], [2.0, 2.0], [3.5, 0.0]]))
    assert out[0] == pytest.approx(2.5)  # mean of the 4 neighbours
    assert out[1] == pytest.approx(1.25)
    # (1.5, 0.5): the NaN neighbour is dropped and the other weights renormalised: (2 + 3 + 4) / 3.
    assert out[2] == pytest.approx(3.0)
    assert out[3] == pytest.approx(7.0)  # last pixel exactly
    assert math.isnan(out[4])  # outside the image


def test_pose_model_matches_design_figure() -> None:
    # DESIGN.md §6: a 50 mm marker gives ~12 mm at 1 m at fx = 700 px.
    assert pose_error_model(1.0, 0.05, 700.0) == pytest.approx(0.012, rel=0.01)
