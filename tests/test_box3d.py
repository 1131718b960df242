"""Support-plane boxes and grasp frames on analytic point clouds: the faces a camera above a table sees."""

from __future__ import annotations

import numpy as np
import pytest

from stereotrack.box3d import (
    Box3D,
    _spans,
    object_box,
    plane_in_camera,
    support_box,
    trim_occlusion_edges,
    trimmed_crops,
)
from stereotrack.geometry import pca_box
from stereotrack.grasp import Grasp, grasp_from_box


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    z = (target - eye) / np.linalg.norm(target - eye)
    down = np.array([0.0, 0.0, -1.0])
    y = down - (down @ z) * z  # image down ~ world down
    y /= np.linalg.norm(y)
    T = np.eye(4)
    T[:3, :3] = np.stack([np.cross(y, z), y, z], 1)
    T[:3, 3] = eye
    return T


def _visible_box_points(size, yaw, centre_xy, T_world_cam, n=4000, seed=0) -> np.ndarray:
    """Points on the faces of a box standing on z = 0 that face the camera (top and <= 2 sides), camera frame."""
    rng = np.random.default_rng(seed)
    L, W, H = size
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    centre = np.array([*centre_xy, H / 2])
    eye = T_world_cam[:3, 3]
    pts = []
    half = np.array([L, W, H]) / 2
    for axis in range(3):
        for sign in (-1, 1):
            normal = R[:, axis] * sign
            face_c = centre + normal * half[axis]
            if normal @ (eye - face_c) <= 0:
                continue  # back face: not seen
            others = [a for a in range(3) if a != axis]
            uv = rng.uniform(-1, 1, (n, 2)) * half[others]
            pts.append(face_c + uv[:, :1] * R[:, others[0]] + uv[:, 1:] * R[:, others[1]])
    p = np.concatenate(pts)
    return (p - T_world_cam[:3, 3]) @ T_world_cam[:3, :3]


POSE = _look_at(np.array([0.0, -0.4, 0.45]), np.array([0.0, 0.0, 0.0]))


@pytest.mark.parametrize("yaw", [0.0, 0.4, 1.2, 2.5])
def test_support_box_recovers_size_yaw_and_bottom(yaw: float) -> None:
    size = (0.2, 0.07, 0.15)
    p = _visible_box_points(size, yaw, (0.02, 0.01), POSE)
    box = support_box(p, *plane_in_camera(POSE))
    assert box is not None and box.on_plane
    np.testing.assert_allclose(box.size_m, size, rtol=0.02)
    world = box.transformed(POSE)
    # yaw about world z, modulo the half turn a box is symmetric under
    dyaw = (world.yaw_about(np.array([0.0, 0.0, 1.0])) - yaw) % np.pi
    assert min(dyaw, np.pi - dyaw) < np.deg2rad(1.0)
    np.testing.assert_allclose(world.center_m, [0.02, 0.01, size[2] / 2], atol=0.003)
    assert world.corners()[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # bottom on the table
    np.testing.assert_allclose(world.rotation[:, 2], [0, 0, 1], atol=1e-9)  # upright
    assert np.linalg.det(box.rotation) == pytest.approx(1.0)


def test_half_seen_object_keeps_its_bottom_on_the_plane() -> None:
    # Only the top 2 cm of a 12 cm tall box is visible (the rest hidden behind something): PCA would put
    # the box 11 cm above the table; the support box reaches down to the plane.
    size = (0.1, 0.06, 0.12)
    p = _visible_box_points(size, 0.3, (0.0, 0.0), POSE)
    world_z = p @ POSE[:3, :3].T[:, 2] + POSE[2, 3]
    top = p[world_z > size[2] - 0.02]
    box = object_box(top, plane_in_camera(POSE))
    assert box.on_plane and box.size_m[2] == pytest.approx(size[2], rel=0.02)
    assert box.transformed(POSE).corners()[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    pca = object_box(top)
    assert not pca.on_plane and pca.transformed(POSE).corners()[:, 2].min() > 0.08


def _visible_cylinder_points(radius, length, centre_xy, T_world_cam, n=20000, seed=0) -> np.ndarray:
    """Points of a cylinder lying on z = 0 along world x that face the camera (convex: facing = seen)."""
    rng = np.random.default_rng(seed)
    phi, x = rng.uniform(0, 2 * np.pi, n), rng.uniform(-length / 2, length / 2, n)
    normal = np.stack([np.zeros(n), np.cos(phi), np.sin(phi)], 1)
    p = np.array([centre_xy[0], centre_xy[1], radius]) + normal * radius + np.outer(x, [1.0, 0.0, 0.0])
    p = p[np.einsum("ij,ij->i", normal, T_world_cam[:3, 3] - p) > 0]
    return (p - T_world_cam[:3, 3]) @ T_world_cam[:3, :3]


@pytest.mark.parametrize("eye_z", [0.3, 0.45])
def test_round_object_gets_its_hidden_back(eye_z: float) -> None:
    # A lying bottle seen from the side and above shows 1 + sin(elevation) of its two radii in depth:
    # without the ridge rule its width would be 13-19 % short and its centre 0.5-0.8 cm towards the camera.
    r, length = 0.033, 0.2
    pose = _look_at(np.array([0.0, -0.4, eye_z]), np.array([0.0, 0.0, 0.0]))
    p = _visible_cylinder_points(r, length, (0.0, 0.0), pose)
    seen = support_box(p, *plane_in_camera(pose), hidden_back=False)
    box = support_box(p, *plane_in_camera(pose))
    assert seen is not None and box is not None
    elevation = np.arctan2(eye_z, 0.4)
    assert seen.size_m[1] < r * (1 + np.sin(elevation)) < 0.9 * 2 * r  # the visible depth only
    np.testing.assert_allclose(box.size_m, [length, 2 * r, 2 * r], rtol=0.05)  # top set a little lopsided
    np.testing.assert_allclose(box.transformed(pose).center_m, [0.0, 0.0, r], atol=0.002)


def test_outliers_and_table_points_do_not_inflate_the_box() -> None:
    size = (0.15, 0.08, 0.1)
    p = _visible_box_points(size, 0.7, (0.0, 0.0), POSE)
    rng = np.random.default_rng(1)
    table = rng.uniform(-0.3, 0.3, (800, 3)) * np.array(
        [1, 1, 0]
    )  # table pixels leaking into the mask's edge
    far = rng.normal(0, 0.01, (200, 3)) + np.array([0.0, 0.3, 0.05])  # a far surface seen through a mask hole
    cam = lambda w: (w - POSE[:3, 3]) @ POSE[:3, :3]  # noqa: E731
    box = object_box(np.concatenate([p, cam(table), cam(far)]), plane_in_camera(POSE))
    np.testing.assert_allclose(box.size_m, size, rtol=0.04)


def test_points_floating_above_a_gap_do_not_raise_the_top() -> None:
    # A clear, glossy object's highlights match wrongly: a cluster of 13 % of its points 8 cm above its
    # top, over its footprint (seen on the synthetic PET bottle). Robust inliers alone keep part of it.
    size = (0.2, 0.07, 0.066)
    p = _visible_box_points(size, 0.3, (0.0, 0.0), POSE)
    rng = np.random.default_rng(2)
    n = int(0.15 * len(p))
    world = np.c_[rng.uniform(-0.08, 0.08, (n, 2)), rng.uniform(0.145, 0.16, n)]
    floating = (world - POSE[:3, 3]) @ POSE[:3, :3]
    box = object_box(np.concatenate([p, floating]), plane_in_camera(POSE))
    np.testing.assert_allclose(box.size_m, size, rtol=0.04)
    assert support_box(np.concatenate([p, floating]), *plane_in_camera(POSE), gap_m=1.0).size_m[2] > 0.1


def test_without_plane_it_is_the_pca_box() -> None:
    p = _visible_box_points((0.2, 0.07, 0.15), 0.4, (0.0, 0.0), POSE)
    box = object_box(p, inlier_k=None)
    centre, _, ext = pca_box(p)
    np.testing.assert_allclose(box.size_m, ext)
    np.testing.assert_allclose(box.center_m, centre)
    assert not box.on_plane
    assert support_box(p[:5], *plane_in_camera(POSE)) is None  # too few points above the plane
    with pytest.raises(ValueError, match="non-zero"):
        support_box(p, np.zeros(3), 0.0)


def test_trim_occlusion_edges_trims_only_the_farther_object() -> None:
    masks = np.zeros((2, 40, 60), bool)
    masks[0, 10:30, 5:30] = True  # near object
    masks[1, 10:30, 30:55] = True  # far object, touching it on the right
    out = trim_occlusion_edges(masks, 4, depths=np.array([0.5, 0.7]))
    assert np.array_equal(out[0], masks[0])
    assert not out[1, :, 30:34].any() and out[1, 10:30, 34:55].all()
    both = trim_occlusion_edges(masks, 4)  # no depth order: both sides trimmed
    assert not both[0, :, 26:30].any() and not both[1, :, 30:34].any()


def test_trimmed_crops_are_the_trimmed_masks_on_their_boxes() -> None:
    rng = np.random.default_rng(3)
    masks = np.zeros((3, 50, 70), bool)
    masks[0, 10:30, 5:30] = True
    masks[1, 12:35, 28:55] = rng.random((23, 27)) > 0.2  # ragged, overlapping the first
    masks[2, 40:48, 60:68] = True  # far from both: never trimmed
    depths = np.array([0.5, 0.7, 0.9])
    boxes = []
    for m in masks:
        rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
        boxes.append((int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1))
    full = trim_occlusion_edges(masks, 4, depths, boxes)
    crops = trimmed_crops(masks, 4, depths, boxes)
    assert crops[0] is None and crops[2] is None  # the nearest and the lone one lose nothing
    for crop, (r0, r1, c0, c1), m, t in zip(crops, boxes, masks, full, strict=True):
        expected = t[r0:r1, c0:c1]
        assert not t[~np.pad(np.ones((r1 - r0, c1 - c0), bool), ((r0, 50 - r1), (c0, 70 - c1)))].any()
        if crop is None:
            assert np.array_equal(t, m)
        else:
            assert np.array_equal(crop, expected) and not np.array_equal(expected, m[r0:r1, c0:c1])


def test_grasp_on_the_plane_closes_across_the_narrow_side() -> None:
    p = _visible_box_points((0.2, 0.06, 0.1), 0.9, (0.0, 0.0), POSE)
    box = object_box(p, plane_in_camera(POSE))
    g = grasp_from_box(box, stroke_m=0.085)
    normal, _ = plane_in_camera(POSE)
    np.testing.assert_allclose(g.approach, -normal, atol=1e-9)  # straight down onto the table
    np.testing.assert_allclose(abs(g.closing_axis @ box.rotation[:, 1]), 1.0, atol=1e-9)  # width axis
    assert g.width_m == pytest.approx(0.06, rel=0.03) and not g.exceeds_stroke
    assert grasp_from_box(box, stroke_m=0.05).exceeds_stroke
    np.testing.assert_allclose(g.rotation.T @ g.rotation, np.eye(3), atol=1e-9)
    assert np.linalg.det(g.rotation) == pytest.approx(1.0)
    d = g.to_dict()
    assert set(d) == {"position", "approach", "closing_axis", "width", "exceeds_stroke"}


def test_grasp_without_plane_approaches_along_the_ray() -> None:
    rot = np.eye(3)
    box = Box3D(np.array([0.0, 0.0, 0.5]), np.array([0.05, 0.2, 0.03]), rot, on_plane=False)
    g: Grasp = grasp_from_box(box)
    np.testing.assert_allclose(g.approach, [0, 0, 1], atol=1e-12)
    # x (5 cm) and y (20 cm) are perpendicular to the ray; the fingers close across the narrower, x
    np.testing.assert_allclose(g.closing_axis, [1, 0, 0], atol=1e-12)
    assert g.width_m == pytest.approx(0.05)
    with pytest.raises(ValueError, match="stroke_m"):
        grasp_from_box(box, stroke_m=0)


@pytest.mark.parametrize("n", [1, 2, 11, 100, 1024])
@pytest.mark.parametrize("percentile", [0.0, 1.0, 5.0, 50.0])
def test_spans_are_the_order_statistics(n: int, percentile: float) -> None:
    rng = np.random.default_rng(n)
    a = np.round(rng.normal(size=(4, n)), 1)  # with ties
    lo = round(percentile / 100 * (n - 1))
    ordered = np.sort(a, axis=1)
    assert np.array_equal(_spans(a, percentile), np.stack([ordered[:, lo], ordered[:, n - 1 - lo]]))
