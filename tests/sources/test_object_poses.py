"""Synthetic GT object poses: consistent with the rendered pixels, constant speed where promised, in meta.json."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("pybullet")

from stereotrack.sources.synthetic import SynthConfig, SyntheticSource, render_recording
from stereotrack.sources.synthetic.scenes import NOMINAL_FPS, SLIDE_SPEED_MPS

TINY = (160, 90)


@pytest.fixture(autouse=True)
def _tiny_renderer(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("STEREOTRACK_SYNTH_RENDERER", "tiny")


def _inside_gt_box(points_w: np.ndarray, pose: dict, size: np.ndarray, tol: float) -> np.ndarray:
    c, s = np.cos(pose["yaw_rad"]), np.sin(pose["yaw_rad"])
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    local = (points_w - np.array(pose["position_m"])) @ R
    return np.all(np.abs(local) <= size / 2 + tol, axis=1)


@pytest.mark.parametrize("name", ["moving", "orbit", "occlusion"])
def test_gt_poses_agree_with_the_rendered_depth(name: str) -> None:
    with SyntheticSource(SynthConfig(name, frames=6, resolution=TINY, clean=True)) as src:
        poses = src.object_poses()
        sizes = {k + 1: o.extent for k, o in enumerate(src.scene.objects)}
        checked = 0
        for i in (0, 5):
            f = src[i]
            for obj_id, pose in poses[str(i)].items():
                m = f.gt.masks == int(obj_id)
                if m.sum() < 5:
                    continue
                world = f.camera.backproject(f.gt.depth, m) @ f.pose[:3, :3].T + f.pose[:3, 3]
                inside = _inside_gt_box(world, pose, sizes[int(obj_id)], tol=0.004)
                assert inside.mean() > 0.98, (name, i, obj_id, inside.mean())
                checked += 1
        assert checked >= 4


@pytest.mark.slow
def test_moving_cup_slides_at_constant_speed_and_the_rest_stand_still() -> None:
    fps = 15.0
    with SyntheticSource(SynthConfig("moving", frames=8, resolution=TINY, clean=True, fps=fps)) as src:
        poses = src.object_poses()
        labels = src.labels
    cup = next(k for k, v in labels.items() if v == "cup")
    step = SLIDE_SPEED_MPS / NOMINAL_FPS  # metres per frame (the path is per frame)
    for i in range(8):
        for obj_id, pose in poses[str(i)].items():
            v = np.array(pose["velocity_mps"])
            if int(obj_id) == cup:
                np.testing.assert_allclose(v, [step * fps, 0, 0], atol=1e-6)
                p0 = np.array(poses["0"][obj_id]["position_m"])
                np.testing.assert_allclose(pose["position_m"], p0 + np.array([i * step, 0, 0]), atol=2e-6)
            else:
                assert not v.any() and pose["position_m"] == poses["0"][obj_id]["position_m"]


@pytest.mark.slow
def test_orbit_camera_moves_objects_rest_all_in_view() -> None:
    with SyntheticSource(SynthConfig("orbit", frames=5, resolution=TINY, clean=True)) as src:
        frames = list(src)
        poses = src.object_poses()
    centres = np.array([f.pose[:3, 3] for f in frames])
    assert np.linalg.norm(centres[-1] - centres[0]) > 0.03  # the camera travels
    dist = np.linalg.norm(centres[:, :2], axis=1)
    assert np.ptp(dist) < 1e-9  # on a circle around the target
    for f in frames:
        assert all((f.gt.masks == k).sum() > 20 for k in f.gt.labels), f.index
    assert all(not np.any(p["velocity_mps"]) for fr in poses.values() for p in fr.values())


@pytest.mark.slow
def test_hidden_objects_have_no_pose_and_meta_json_carries_the_poses(tmp_path) -> None:
    cfg = SynthConfig("fruit-3", frames=12, resolution=TINY, clean=True)
    out = render_recording(cfg, tmp_path / "rec", progress=False)
    with SyntheticSource(cfg) as src:
        expected = src.object_poses()
        late = len(src.scene.objects)  # the late apple is the last object
    scene = json.loads((out / "meta.json").read_text())["scene"]
    assert scene["object_poses"] == expected
    assert str(late) not in expected["0"] and str(late) in expected["11"]
    # while it rolls in (frames 4-6) its velocity points along -x, towards its place beside the pile
    assert expected["5"][str(late)]["velocity_mps"][0] < 0
    assert expected["11"][str(late)]["velocity_mps"] == [0.0, 0.0, 0.0]
