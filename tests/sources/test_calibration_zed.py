"""ZED factory files as Stereolabs ships them: section choice by binning factor, old keys, TY/TZ signs.

Expected values are typed from the fixture files (not read back through the parser under test); the
rectification is checked on points imaged by the rig the file describes, in Stereolabs' convention.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from calib_helpers import FIXTURES, K, halved, rectified_geometry
from stereotrack.sources.calibration import StereoCalibration, load_calibration, read_zed_conf

NEW = FIXTURES / "SN28000001.conf"
OLD = FIXTURES / "SN1010_old.conf"
OLD_SPACES = FIXTURES / "SN1011_old_spaces.conf"

# SN28000001.conf, typed from the file.
D_L = np.array([-0.172437, 0.0268205, 0.000174502, -0.000226524, 0.000397421])
D_R = np.array([-0.171882, 0.0264073, 0.000121338, -0.000181402, 0.000412055])
SECTIONS = {
    "2K": ((2208, 1242), K(1399.97, 1399.52, 1113.46, 632.112), K(1398.86, 1398.41, 1109.13, 638.884)),
    "FHD": ((1920, 1080), K(1399.97, 1399.52, 969.46, 551.112), K(1398.86, 1398.41, 965.13, 557.884)),
    "HD": ((1280, 720), K(699.985, 699.76, 642.73, 357.056), K(699.43, 699.205, 640.565, 360.442)),
    "VGA": ((672, 376), K(349.9925, 349.88, 337.615, 189.528), K(349.715, 349.6025, 336.5325, 191.221)),
}
BASELINE_TY_TZ_MM = np.array([119.882, 0.723, -1.4177])
RVEC = np.array([0.00315614, 0.00622871, -0.00110254])  # RX, CV, RZ
# Stereolabs' convention (zed-open-capture initCalibration): stereoRectify(R, T=(Baseline, TY, TZ)); the same
# rig with the right camera on the right in OpenCV's X_r = R X_l + T is T = -(Baseline, TY, TZ).
R_TRUE = cv2.Rodrigues(RVEC)[0]
T_TRUE = -BASELINE_TY_TZ_MM / 1000.0


@pytest.mark.parametrize(
    ("size", "section", "factor"),
    [
        ((640, 360), "HD", 2),
        ((336, 188), "VGA", 2),
        ((960, 540), "FHD", 2),
        ((1104, 621), "2K", 2),
        ((1280, 720), "HD", 1),
    ],
)
def test_zed_section_from_whole_number_binning(size: tuple[int, int], section: str, factor: int) -> None:
    calib = load_calibration(NEW, image_size=size)
    _native, kl, kr = SECTIONS[section]
    exp_l, exp_r = halved(kl, factor), halved(kr, factor)
    assert calib.size == size
    np.testing.assert_allclose(calib.K1, exp_l, rtol=1e-12)
    np.testing.assert_allclose(calib.K2, exp_r, rtol=1e-12)
    assert calib.baseline_m == pytest.approx(np.linalg.norm(BASELINE_TY_TZ_MM) / 1000.0, rel=1e-12)
    rows, depth_err = rectified_geometry(calib.rectify(), exp_l, D_L, exp_r, D_R, R_TRUE, T_TRUE, size)
    assert rows < 0.01 and depth_err < 1e-3


def test_zed_640x360_is_hd_halved_not_2k_scaled() -> None:
    """The silent 16 % error: fx 350.0 (HD / 2), never 405.8 (2K scaled by 640/2208)."""
    calib = load_calibration(NEW, image_size=(640, 360))
    assert calib.K1[0, 0] == pytest.approx(699.985 / 2)
    assert calib.K1[0, 2] == pytest.approx((642.73 + 0.5) / 2 - 0.5)
    assert calib.K1[1, 2] == pytest.approx((357.056 + 0.5) / 2 - 0.5)
    assert abs(calib.K1[0, 0] - 1399.97 * 640 / 2208) > 50


def test_zed_size_that_fits_no_section_lists_native_sizes() -> None:
    with pytest.raises(
        ValueError, match=r"800x450.*2K 2208x1242.*FHD 1920x1080.*HD 1280x720.*VGA 672x376.*--zed-section"
    ):
        load_calibration(NEW, image_size=(800, 450))


def test_zed_section_override_scales_the_named_section() -> None:
    calib = load_calibration(NEW, image_size=(800, 450), zed_section="HD")
    _native, kl, _kr = SECTIONS["HD"]
    assert calib.size == (800, 450)
    assert calib.K1[0, 0] == pytest.approx(kl[0, 0] * 800 / 1280)
    assert calib.K1[1, 2] == pytest.approx((kl[1, 2] + 0.5) * 450 / 720 - 0.5)
    two_k = load_calibration(NEW, image_size=(640, 360), zed_section="2K")
    assert two_k.K1[0, 0] == pytest.approx(1399.97 * 640 / 2208)
    with pytest.raises(ValueError, match="aspect ratio"):
        load_calibration(NEW, image_size=(640, 480), zed_section="HD")
    with pytest.raises(ValueError, match="unknown"):
        load_calibration(NEW, image_size=(640, 360), zed_section="HD900")


def test_old_zed_files_baseline_key_and_missing_ty_tz_k3() -> None:
    calib = load_calibration(OLD, image_size=(1280, 720))
    exp_l, exp_r = K(700.145, 700.145, 639.53, 353.739), K(699.495, 699.495, 638.37, 355.2955)
    np.testing.assert_allclose(calib.K1, exp_l)
    np.testing.assert_allclose(calib.K2, exp_r)
    d_l, d_r = np.array([-0.171036, 0.0254502, 0, 0, 0]), np.array([-0.170553, 0.0249311, 0, 0, 0])
    np.testing.assert_allclose(calib.D1, d_l)
    np.testing.assert_allclose(calib.T, [-0.119997, 0.0, 0.0])
    assert calib.baseline_m == pytest.approx(0.119997)
    assert calib.size == (1280, 720)
    R = cv2.Rodrigues(np.array([0.00214521, 0.00498617, -0.000711062]))[0]
    rows, depth_err = rectified_geometry(calib.rectify(), exp_l, d_l, exp_r, d_r, R, calib.T, (1280, 720))
    assert rows < 0.01 and depth_err < 1e-3
    vga = load_calibration(OLD, image_size=(336, 188))
    assert vga.K1[0, 0] == pytest.approx(350.0725 / 2)


def test_old_zed_file_with_spaces_and_mixed_case_names() -> None:
    calib = read_zed_conf(OLD_SPACES, image_size=(1280, 720))
    exp_l, exp_r = K(700.012, 700.012, 641.21, 360.87), K(699.731, 699.731, 637.48, 362.02)
    np.testing.assert_allclose(calib.K1, exp_l)
    np.testing.assert_allclose(calib.K2, exp_r)
    assert calib.baseline_m == pytest.approx(0.119982)
    assert calib.size == (1280, 720)
    R = cv2.Rodrigues(np.array([-0.00133, 0.00412, 0.00051]))[0]
    np.testing.assert_allclose(calib.R, R, atol=1e-12)
    d_l, d_r = np.array([-0.169883, 0.0249671, 0, 0, 0]), np.array([-0.170014, 0.0251032, 0, 0, 0])
    rows, _ = rectified_geometry(calib.rectify(), exp_l, d_l, exp_r, d_r, R, calib.T, (1280, 720))
    assert rows < 0.01
    with pytest.raises(ValueError, match=r"no \[LEFT_CAM_FHD\] section; this file has HD 1280x720"):
        read_zed_conf(OLD_SPACES, zed_section="FHD")


def test_zed_ty_tz_signs_follow_stereolabs_rectification() -> None:
    """A rig with TY, TZ and a rotation: rows within 0.1 px, and R1/R2 equal to Stereolabs' own stereoRectify."""
    size, kl, kr = SECTIONS["HD"]
    calib = load_calibration(NEW, image_size=size)
    np.testing.assert_allclose(calib.T, T_TRUE, rtol=1e-12)
    rect = calib.rectify()
    rows, depth_err = rectified_geometry(rect, kl, D_L, kr, D_R, R_TRUE, T_TRUE, size)
    assert rows < 0.1 and depth_err < 1e-3
    # zed-open-capture: cv::stereoRectify(K_l, D_l, K_r, D_r, size, Rodrigues(RX, CV, RZ), (Baseline, TY, TZ), ...)
    R1, R2, *_ = cv2.stereoRectify(
        kl,
        D_L,
        kr,
        D_R,
        size,
        R_TRUE,
        BASELINE_TY_TZ_MM.reshape(3, 1),
        flags=cv2.CALIB_ZERO_DISPARITY,
        alpha=0,
    )
    np.testing.assert_allclose(rect.R1, R1, atol=1e-9)
    np.testing.assert_allclose(rect.R2, R2, atol=1e-9)
    # Control: negating the baseline only (the old reader) misaligns the rows by more than 0.1 px.
    flipped = StereoCalibration(kl, D_L, kr, D_R, R_TRUE, T_TRUE * [1, -1, -1], *size)
    bad_rows, _ = rectified_geometry(flipped.rectify(), kl, D_L, kr, D_R, R_TRUE, T_TRUE, size)
    assert bad_rows > 0.1


@settings(max_examples=60, deadline=None)
@given(section=st.sampled_from(sorted(SECTIONS)), factor=st.integers(1, 8))
def test_any_whole_number_fraction_of_a_section_uses_that_section_or_a_nearer_one(
    section: str, factor: int
) -> None:
    w, h = SECTIONS[section][0]
    assume(w % factor == 0 and h % factor == 0)
    calib = load_calibration(NEW, image_size=(w // factor, h // factor))
    chosen = calib.source.rsplit("[", 1)[1].split()[0].rstrip("]")
    (cw, _ch), ckl, _ = SECTIONS[chosen]
    chosen_factor = cw // (w // factor)
    assert chosen_factor <= factor  # the nearest mode wins (640x360: HD/2 before FHD/3)
    np.testing.assert_allclose(calib.K1, halved(ckl, chosen_factor), rtol=1e-12)
