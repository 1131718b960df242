"""Box sizes fused over a track, and the yaw of a non-rectangular footprint (a cup and its handle)."""

from __future__ import annotations

import numpy as np
import pytest

from stereotrack.box3d import Box3D, plane_in_camera, support_box
from stereotrack.box_fusion import BoxFusion, BoxFusionConfig

R_CUP, H_CUP, HANDLE = 0.04, 0.09, 0.03
"""Cup radius, height and how far its handle sticks out (m): GT extents 11 x 8 x 9 cm."""


def _cup_points(yaw: float, handle: bool = True, n: int = 6000, seed: int = 0) -> np.ndarray:
    """(N, 3) world points of a cup standing at the origin on z = 0, its handle along ``yaw``: the wall
    and the rim all round (a complete footprint), and the handle as a 1 cm thick loop of points."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0.005, H_CUP, n)
    z[: n // 4] = H_CUP  # the rim: where a view from above piles its heights
    wall = np.stack([R_CUP * np.cos(a), R_CUP * np.sin(a), z], 1)
    parts = [wall]
    if handle:
        m = n // 4
        x = rng.uniform(R_CUP, R_CUP + HANDLE, m)
        y = rng.uniform(-0.005, 0.005, m)
        hz = rng.uniform(0.02, 0.07, m)
        parts.append(np.stack([x, y, hz], 1))
    p = np.concatenate(parts)
    c, s = np.cos(yaw), np.sin(yaw)
    return p @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]).T


def _to_cam(p_world: np.ndarray, T: np.ndarray) -> np.ndarray:
    return (p_world - T[:3, 3]) @ T[:3, :3]


def _look_at(eye: np.ndarray) -> np.ndarray:
    z = -eye / np.linalg.norm(eye)
    down = np.array([0.0, 0.0, -1.0])
    y = down - (down @ z) * z
    y /= np.linalg.norm(y)
    T = np.eye(4)
    T[:3, :3] = np.stack([np.cross(y, z), y, z], 1)
    T[:3, 3] = eye
    return T


POSE = _look_at(np.array([0.0, -0.4, 0.45]))
GT_CUP = np.array([R_CUP + HANDLE + R_CUP, 2 * R_CUP, H_CUP])


@pytest.mark.parametrize("yaw", [0.0, 0.7, 2.0])
def test_cup_footprint_yaw_follows_the_handle(yaw: float) -> None:
    # The least-area rectangle of a disc and its handle lies ~32 deg off the handle, 10 x 8 cm: no view
    # gave the 11 cm length (-9 % by construction). The principal axis (the handle's) does.
    box = support_box(_to_cam(_cup_points(yaw), POSE), *plane_in_camera(POSE), hidden_back=False)
    assert box is not None
    np.testing.assert_allclose(box.size_m, GT_CUP, rtol=0.05)
    world = box.transformed(POSE)
    dyaw = (world.yaw_about(np.array([0.0, 0.0, 1.0])) - yaw) % np.pi
    assert min(dyaw, np.pi - dyaw) < np.deg2rad(3.0)
    least = support_box(_to_cam(_cup_points(yaw), POSE), *plane_in_camera(POSE), hidden_back=False,
                        principal_tolerance=0.0)  # fmt: skip
    assert least is not None and least.size_m[0] < 0.93 * GT_CUP[0]  # what the least-area rule gives


def test_a_rectangular_box_keeps_its_least_area_yaw() -> None:
    # A 2:1 rectangle's principal axis is its long side: the same box either way.
    rng = np.random.default_rng(1)
    p = np.stack(
        [rng.uniform(-0.07, 0.07, 5000), rng.uniform(-0.03, 0.03, 5000), rng.uniform(0, 0.1, 5000)], 1
    )
    plane = plane_in_camera(POSE)
    a = support_box(_to_cam(p, POSE), *plane)
    b = support_box(_to_cam(p, POSE), *plane, principal_tolerance=0.0)
    assert a is not None and b is not None
    np.testing.assert_allclose(a.size_m, b.size_m, rtol=0.01)
    np.testing.assert_allclose(a.size_m, [0.14, 0.06, 0.09], rtol=0.03)


def _frame_box(yaw: float, handle: bool, seed: int) -> Box3D:
    box = support_box(_to_cam(_cup_points(yaw, handle, seed=seed), POSE), *plane_in_camera(POSE))
    assert box is not None
    return box


def test_fused_size_keeps_the_handle_seen_before() -> None:
    # The handle is in view on every other frame (11 cm), hidden on the others (the frame's box 8 cm, a
    # lower bound): the fused box keeps the 11 cm on the frames that hide it, the bottom on the table.
    fusion = BoxFusion(BoxFusionConfig(window=90, quantile=0.75))
    track = object()
    ref = _frame_box(0.5, True, 0)
    for i in range(21):
        size = GT_CUP.copy() if i % 2 == 0 else np.array([2 * R_CUP, 2 * R_CUP, H_CUP])
        box = Box3D(ref.center_m, size, ref.rotation, True, size.copy())
        out = fusion.update(7, box, track, accepted=True)
        assert out is not None
        if i >= 3:
            np.testing.assert_allclose(out.size_m, GT_CUP, rtol=1e-6)
            bottom = out.transformed(POSE).corners()[:, 2].min()
            assert bottom == pytest.approx(ref.transformed(POSE).corners()[:, 2].min(), abs=1e-9)
            # the hidden part grows away from the camera: the near face stays
            near = np.linalg.norm(out.corners(), axis=1).min()
            assert near == pytest.approx(np.linalg.norm(box.corners(), axis=1).min(), abs=0.004)
    # a real frame without the handle: its box is short, the fused one is not
    frame = _frame_box(0.5, False, 99)
    out = fusion.update(7, frame, track, accepted=True)
    assert out is not None and frame.size_m[0] < 0.9 * GT_CUP[0]
    assert out.size_m[0] == pytest.approx(GT_CUP[0], rel=1e-6)


def test_fused_size_restarts_with_the_track_and_skips_rejected_boxes() -> None:
    fusion = BoxFusion()
    track = object()
    for i in range(10):
        fusion.update(3, _frame_box(0.0, True, i), track, accepted=True)
    # a gated-out measurement (a mask that leaked onto a neighbour) does not enter the history
    big = Box3D(np.array([0.0, 0.0, 0.5]), np.array([0.4, 0.3, 0.2]), np.eye(3), True)
    fusion.update(3, big, track, accepted=False)
    small = _frame_box(0.0, False, 50)
    out = fusion.update(3, small, track, accepted=True)
    assert out is not None and out.size_m[0] == pytest.approx(GT_CUP[0], rel=0.08)
    # a restarted track (another object, or this one moved by hand): the history starts again
    out = fusion.update(3, small, object(), accepted=True)
    assert out is not None
    np.testing.assert_allclose(out.size_m, small.size_m)


def test_yaw_jitter_does_not_widen_a_thin_box() -> None:
    # A 14 x 6 cm box whose per-frame yaw is off by 3 deg rms, a 10 deg slip on one frame in six: the
    # rectangle around the box at that yaw is L sin d + W cos d wide (+2.4 cm at 10 deg). Only the
    # frames near the track's mean yaw give the seen extents, so the fused width stays within 10 %;
    # taking every frame does not.
    L, W, H = 0.14, 0.06, 0.18
    rng = np.random.default_rng(3)
    errors = np.deg2rad(rng.normal(0, 3, 60) + np.where(np.arange(60) % 6 == 0, 10.0, 0.0))

    def fused_width(config: BoxFusionConfig) -> float:
        fusion, track, out = BoxFusion(config), object(), None
        for d in errors:
            size = np.array([L * np.cos(d) + W * abs(np.sin(d)), L * abs(np.sin(d)) + W * np.cos(d), H])
            c, s = np.cos(0.3 + d), np.sin(0.3 + d)
            rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
            out = fusion.update(
                1, Box3D(np.array([0.0, 0.0, 0.6]), size, rot, True, size.copy()), track, True
            )
        assert out is not None
        return float(out.size_m[1])

    assert fused_width(BoxFusionConfig()) <= 1.10 * W  # the claim
    assert fused_width(BoxFusionConfig(yaw_gate_deg=90)) > 1.1 * W
