"""Objects3DStage: the plane, boxes, grasps and tracks of each frame, on exact depth and on rendered scenes.

The rendered tests score the issue's claims against the synthetic scenes' GT object poses (SGBM depth,
GT masks): velocity, objects at rest, prediction while hidden, latency compensation, box extents and
bottoms. ``benchmarks/track3d_scenes.py`` prints the same numbers at full size.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline_helpers import CAM, textured_frame
from stereotrack.objects3d import Objects3DConfig, Objects3DStage


def test_stage_on_exact_depth_box_grasp_and_velocity() -> None:
    # Camera looking straight down at a table 0.5 m away; a 30 px square face 0.1 m above it (z = 0.4)
    # slides right by 2 px per frame at 30 fps: 2 px * 0.4 m / 100 px * 30 = 0.24 m/s.
    stage = Objects3DStage(CAM, Objects3DConfig(plane="ransac"))
    for i in range(25):
        f = textured_frame(i)
        masks = (f.gt.masks == 1)[None]
        out = stage.step(f.timestamp, np.array([1]), masks, None, f.gt.depth)
    box, grasp = out.boxes[0], out.grasps[0]
    normal, d = out.plane
    np.testing.assert_allclose(normal, [0, 0, -1], atol=1e-3)  # towards the camera
    assert d == pytest.approx(0.5, abs=1e-3)
    side = 30 * 0.4 / CAM.fx
    assert box.on_plane
    np.testing.assert_allclose(box.size_m, [side, side, 0.1], rtol=0.05)
    assert box.center_m[2] == pytest.approx(0.45, abs=0.002)  # halfway down to the table
    np.testing.assert_allclose(grasp.approach, [0, 0, 1], atol=1e-3)  # down onto the table
    assert grasp.width_m == pytest.approx(side, rel=0.05)
    assert grasp.exceeds_stroke  # 12 cm: wider than the default 85 mm stroke
    v = out.states.velocity_mps[0]
    np.testing.assert_allclose(v, [0.24, 0, 0], atol=0.02)
    now = stage.predict(1, f.timestamp + 0.2)
    np.testing.assert_allclose(now.position_m, out.states.position_m[0] + 0.2 * v, atol=1e-9)
    assert out.states.position_world_m is None  # no poses: camera frame


def test_records_are_strict_json_with_world_fields_only_with_poses() -> None:
    import json

    f = textured_frame(0)
    masks = np.stack([f.gt.masks == 1, np.zeros_like(f.gt.masks, bool)])  # object 2 never seen
    for pose in (None, np.eye(4)):
        out = Objects3DStage(CAM).step(0.0, np.array([1, 2]), masks, None, f.gt.depth, pose)
        seen, unseen = (json.loads(json.dumps(out.record(r), allow_nan=False)) for r in (0, 1))
        assert seen["box3d"]["on_plane"] and seen["grasp"]["width"] > 0 and not seen["predicted"]
        assert unseen["predicted"] and unseen["box3d"] is None and unseen["position_filtered_m"] == [None] * 3
        assert ("position_world_m" in seen) == (pose is not None)
        assert ("yaw_world_rad" in seen["box3d"]) == (pose is not None)
        np.testing.assert_allclose(out.plane_record(), [0, 0, -1, 0.5], atol=1e-3)


def test_stage_without_plane_uses_pca_and_flags_wide_grasps() -> None:
    stage = Objects3DStage(CAM, Objects3DConfig(plane="none", stroke_m=0.15))
    f = textured_frame(0)
    out = stage.step(0.0, np.array([1]), (f.gt.masks == 1)[None], None, f.gt.depth)
    assert out.plane is None and not out.boxes[0].on_plane
    assert not out.grasps[0].exceeds_stroke  # a 12 cm face, 15 cm stroke
    with pytest.raises(ValueError, match="needs camera poses"):
        Objects3DStage(CAM, Objects3DConfig(plane="world")).step(
            0.0, np.array([1]), (f.gt.masks == 1)[None], None, f.gt.depth
        )
    with pytest.raises(ValueError, match="plane must be one of"):
        Objects3DConfig(plane="floor")
    with pytest.raises(ValueError, match=r"masks have shape \(1, 5, 5\)"):
        stage.step(0.0, np.array([1]), np.zeros((1, 5, 5), bool), None, f.gt.depth)


# ---- rendered scenes against GT object poses ----------------------------------------------------------
@pytest.fixture
def _tiny(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("pybullet")
    monkeypatch.setenv("STEREOTRACK_SYNTH_RENDERER", "tiny")


def _rows(name: str, frames: int, resolution: tuple[int, int], seed: int = 0) -> dict[str, dict]:
    from stereotrack.eval.track3d import run_synthetic, summarize

    run = run_synthetic(name, frames=frames, resolution=resolution, seed=seed)
    return {r["label"]: r for r in summarize(run)}


@pytest.mark.slow
@pytest.mark.usefixtures("_tiny")
def test_moving_cup_velocity_objects_at_rest_and_latency_compensation() -> None:
    rows = _rows("moving", 40, (320, 180))
    cup = rows["cup"]
    assert cup["speed_gt_mps"] == pytest.approx(0.10)
    assert cup["velocity_err_mps"] <= 0.02, cup  # the issue: median error <= 2 cm/s
    for label in ("box", "apple"):
        assert rows[label]["speed_at_rest_mps"] <= 0.01, rows[label]  # |v| <= 1 cm/s at rest
    # a 200 ms-old frame: predict(now) beats the raw measurement by far
    assert cup["latency_pred_err_m"] < 0.5 * cup["latency_raw_err_m"], cup
    assert all(r["bottom_m"] <= 0.005 for r in rows.values()), rows  # bottoms on the (RANSAC) table


@pytest.mark.slow
@pytest.mark.usefixtures("_tiny")
@pytest.mark.parametrize("seed", [0, 1, 3])
def test_occlusion_apple_predicted_while_hidden_and_resumed(seed: int) -> None:
    # 640x360. The apple is seen whole for 5-7 frames before it goes behind the box, and its centre's
    # track alone was 5.6 and 10.1 cm off on seeds 1 and 3 by the end of the ~1.5 s of prediction: the
    # scene-flow velocities of its visible part, measured also while it is partly hidden, keep it in.
    rows = _rows("occlusion", 60, (640, 360), seed)
    apple = rows["apple"]
    assert apple["hidden_frames"] >= 20, apple
    assert apple["hidden_err_max_m"] <= 0.03, apple  # the issue: within 3 cm while hidden
    assert apple["resumed"], apple  # the same track took the apple back (no restart)


@pytest.mark.slow
@pytest.mark.usefixtures("_tiny")
def test_boxes_from_the_orbit_viewpoints() -> None:
    rows = _rows("orbit", 8, (640, 360))
    box = rows["box"]
    assert np.all(np.abs(box["size_rel_err"]) <= 0.10), box  # length, width, height within 10 %
    # the box fused over the track: the cup's length includes its handle (the least-area yaw of its
    # footprint gave 10 of 11 cm: -8 % here before), the bottle its thin cap end (-11 % per frame)
    cup = np.abs(rows["cup"]["size_rel_err"])
    assert np.all(cup <= 0.10), rows["cup"]
    assert np.all(np.abs(rows["plastic bottle"]["size_rel_err"]) <= 0.10), rows["plastic bottle"]
    assert all(r["bottom_m"] <= 0.005 for r in rows.values()), rows
