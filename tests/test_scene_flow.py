"""scene_flow.object_velocity on a textured patch with exact depth: known motion, camera motion, occlusion."""

from __future__ import annotations

import numpy as np
import pytest

from stereotrack.camera import StereoCamera
from stereotrack.scene_flow import object_velocity
from stereotrack.track3d import Tracker3D

CAM = StereoCamera.from_fov(320, 240, 60.0, 0.063)
Z_OBJ, Z_BG = 0.5, 1.0
DT = 1 / 30


def _texture(seed: int, shape: tuple[int, int]) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (shape[0] // 4 + 2, shape[1] // 4 + 2)).astype(np.uint8)
    return cv2.resize(small, (shape[1] + 8, shape[0] + 8), interpolation=cv2.INTER_CUBIC)


def _frame(col: int, occluder_col: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(image, depth, mask) of a 60x60 px textured square whose left edge is at ``col`` on a static textured
    background; an optional static occluder (its own texture, nearer) covers columns >= ``occluder_col``."""
    h, w = CAM.height, CAM.width
    bg, obj, occ = _texture(0, (h, w)), _texture(1, (60, 60)), _texture(2, (h, w))
    img = bg[:h, :w].copy()
    depth = np.full((h, w), Z_BG, dtype=np.float32)
    mask = np.zeros((h, w), dtype=bool)
    r0 = 90
    img[r0 : r0 + 60, col : col + 60] = obj[:60, :60]
    depth[r0 : r0 + 60, col : col + 60] = Z_OBJ
    mask[r0 : r0 + 60, col : col + 60] = True
    if occluder_col is not None:
        img[:, occluder_col:] = occ[:h, : w - occluder_col]
        depth[:, occluder_col:] = 0.4
        mask[:, occluder_col:] = False
    return img, depth, mask


def test_velocity_of_a_translating_patch_matches_its_motion() -> None:
    shift = 4  # px per frame: 4 * Z / fx metres
    a, b = _frame(100), _frame(100 + shift)
    got = object_velocity(a[0], b[0], a[1], b[1], a[2], b[2], CAM, DT)
    assert got is not None
    v, cov = got
    expected = np.array([shift * Z_OBJ / CAM.fx / DT, 0.0, 0.0])
    assert np.linalg.norm(v - expected) < 0.05 * expected[0], (v, expected)
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_camera_motion_is_removed_with_poses() -> None:
    # the camera moves right by the patch's apparent shift: the patch's image moves left, it is at rest
    shift = 4
    dx = shift * Z_OBJ / CAM.fx
    a, b = _frame(100), _frame(100 - shift)
    T0, T1 = np.eye(4), np.eye(4)
    T1[0, 3] = dx
    got = object_velocity(a[0], b[0], a[1], b[1], a[2], b[2], CAM, DT, T0, T1)
    assert got is not None
    assert np.linalg.norm(got[0]) < 0.05 * dx / DT, got[0]
    without = object_velocity(a[0], b[0], a[1], b[1], a[2], b[2], CAM, DT)
    assert without is not None and without[0][0] == pytest.approx(-dx / DT, rel=0.05)


def test_a_partly_hidden_patch_gives_its_full_speed_where_its_centroid_lags() -> None:
    # the patch slides under a static occluder: its visible centroid moves at half speed, its points do not
    shift = 4
    a, b = _frame(150, occluder_col=190), _frame(150 + shift, occluder_col=190)
    expected = shift * Z_OBJ / CAM.fx / DT
    centroid_speed = (np.nonzero(b[2])[1].mean() - np.nonzero(a[2])[1].mean()) * Z_OBJ / CAM.fx / DT
    assert centroid_speed < 0.6 * expected  # what a centroid track would read
    got = object_velocity(a[0], b[0], a[1], b[1], a[2], b[2], CAM, DT)
    assert got is not None
    assert got[0][0] == pytest.approx(expected, rel=0.05), got[0]


def test_tracker_folds_in_velocity_measurements_and_refuses_outliers() -> None:
    tracks = Tracker3D(CAM)
    p = np.array([[0.0, 0.0, 0.5]])
    cov = np.eye(3)[None] * 0.01**2
    tracks.update(0.0, np.array([1]), p)
    s = tracks.update(DT, np.array([1]), p, velocities_mps=np.array([[0.2, 0.0, 0.0]]), velocity_cov=cov)
    # a new track's velocity is unknown (0.5 m/s sigma): a 1 cm/s-sure measurement takes over
    assert s.velocity_mps[0][0] == pytest.approx(0.2, abs=0.02)
    for k in range(2, 10):  # then a steady velocity, measured both ways
        t = k * DT
        moved = p + np.array([[0.2 * (t - DT), 0, 0]])
        tracks.update(t, np.array([1]), moved, velocities_mps=np.array([[0.2, 0, 0]]), velocity_cov=cov)
    before = tracks.predict(1, 9 * DT).velocity_mps.copy()
    s = tracks.update(10 * DT, np.array([1]), None, velocities_mps=np.array([[3.0, 0, 0]]), velocity_cov=cov)
    assert np.allclose(s.velocity_mps[0], before, atol=0.01)  # a 3 m/s flow outlier is gated out


def test_unrelated_images_give_no_measurement() -> None:
    # a new texture each frame (nothing to follow): the flow's end points do not look like its starts
    a, b = _frame(100), _frame(104)
    rng = np.random.default_rng(5)
    noise = rng.integers(0, 256, b[0].shape).astype(np.uint8)
    assert object_velocity(a[0], noise, a[1], b[1], a[2], b[2], CAM, DT) is None
    assert object_velocity(a[0], b[0], a[1], b[1], a[2], b[2], CAM, DT) is not None


def test_given_boxes_give_the_same_measurement() -> None:
    """The caller's mask boxes (objects3d has them) set the same window as the masks themselves."""
    a, b = _frame(100), _frame(106)

    def box(m: np.ndarray) -> tuple[int, int, int, int]:
        rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
        return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1

    plain = object_velocity(a[0], b[0], a[1], b[1], a[2], b[2], CAM, DT)
    boxed = object_velocity(a[0], b[0], a[1], b[1], a[2], b[2], CAM, DT, boxes=(box(a[2]), box(b[2])))
    assert plain is not None and boxed is not None
    assert np.array_equal(plain[0], boxed[0]) and np.array_equal(plain[1], boxed[1])
