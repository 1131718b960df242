"""The pipeline with 3-D tracks: FrameResult.objects3d, results.jsonl fields, Pipeline.predict, world frame."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline_helpers import CAM, ReplayTracker, textured_frame
from stereotrack.depth import GroundTruthDepth
from stereotrack.pipeline import Pipeline, PipelineConfig
from stereotrack.prompt import Prompt
from stereotrack.sinks.recorder import RunRecorder


class ListSource:
    is_live = False

    def __init__(self, frames: list) -> None:
        self.camera, self.frames = CAM, frames

    def __iter__(self):
        return iter(self.frames)

    def close(self) -> None:
        pass


def _run(tmp_path: Path, frames: list, config: PipelineConfig) -> tuple[list, list[dict], Pipeline]:
    tmp_path.mkdir(parents=True, exist_ok=True)  # the recorder creates its folder only, not parents
    out = tmp_path / "run"
    pipe = Pipeline(
        config,
        source=ListSource(frames),
        tracker=ReplayTracker(frames),
        depth=GroundTruthDepth(),
        sinks=[RunRecorder(out)],
    )
    with pipe:
        results = list(pipe)
    lines = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    return results, lines, pipe


PROMPT = (Prompt(1, box=(50, 40, 80, 70), label="box"),)


def test_results_carry_tracks_boxes_grasps_and_predict(tmp_path: Path) -> None:
    frames = [textured_frame(i) for i in range(12)]
    results, lines, pipe = _run(tmp_path, frames, PipelineConfig(prompts=PROMPT))
    last = lines[-1]
    (obj,) = last["objects"]
    # the square slides right 2 px per frame at 0.4 m, 30 fps: 0.24 m/s along x
    np.testing.assert_allclose(obj["velocity_mps"], [0.24, 0, 0], atol=0.03)
    assert obj["box3d"]["on_plane"] and obj["box3d"]["size"][2] == pytest.approx(0.1, abs=0.005)
    fused = obj["box3d_fused"]  # the size fused over the track: the same 10 cm tall box, same rotation
    assert fused["on_plane"] and fused["size"][2] == pytest.approx(0.1, abs=0.005)
    assert fused["rotation"] == obj["box3d"]["rotation"]
    assert obj["grasp"]["approach"] == pytest.approx([0, 0, 1], abs=1e-3) and not obj["predicted"]
    assert len(obj["covariance"]) == 3 and "position_world_m" not in obj  # no poses
    np.testing.assert_allclose(last["plane"], [0, 0, -1, 0.5], atol=1e-3)
    assert results[-1].objects3d.ids.tolist() == [1]
    p = pipe.predict(1, results[-1].timestamp + 0.2)  # latency compensation
    np.testing.assert_allclose(
        p.position_m, np.array(obj["position_filtered_m"]) + 0.2 * p.velocity_mps, atol=1e-4
    )
    with pytest.raises(KeyError, match="no 3-D track for object 5"):
        pipe.predict(5, 0.0)


def test_world_fields_with_poses_and_off_switch(tmp_path: Path) -> None:
    from dataclasses import replace

    frames = [replace(textured_frame(i), pose=np.eye(4)) for i in range(3)]
    _, lines, _ = _run(tmp_path / "a", frames, PipelineConfig(prompts=PROMPT))
    obj = lines[-1]["objects"][0]
    assert obj["position_world_m"] == obj["position_filtered_m"]  # identity pose
    assert "yaw_world_rad" in obj["box3d"]
    _, lines, pipe = _run(
        tmp_path / "b", frames, PipelineConfig(prompts=PROMPT).override({"objects3d.enabled": False})
    )
    assert "box3d" not in lines[-1]["objects"][0] and lines[-1]["plane"] is None
    with pytest.raises(RuntimeError, match="3-D tracks are off"):
        pipe.predict(1, 0.0)


class GatedReplayTracker(ReplayTracker):
    """Records the motion gate the pipeline hands it before each step (as ClassicalTracker uses it)."""

    motion_gate = None

    def __init__(self, frames: list) -> None:
        super().__init__(frames)
        self.gates: list = []

    def step(self, rgb: np.ndarray, depth: np.ndarray | None = None):
        gate = self.motion_gate  # a live view of the 3-D tracks: read it now, as ClassicalTracker does
        self.gates.append(None if gate is None else (gate.t, gate.prediction(1), gate.accepts))
        return super().step(rgb, depth)


def test_tracker_gets_the_3d_prediction_of_this_frame_before_it_steps(tmp_path: Path) -> None:
    frames = [textured_frame(i) for i in range(8)]
    tracker = GatedReplayTracker(frames)
    pipe = Pipeline(PipelineConfig(prompts=PROMPT), source=ListSource(frames), tracker=tracker,
                    depth=GroundTruthDepth(), sinks=[])  # fmt: skip
    with pipe:
        results = list(pipe)
    assert tracker.gates[0] is not None and tracker.gates[0][1] is None  # no track yet
    t, pred, _ = tracker.gates[-1]
    assert t == results[-1].timestamp
    prev = results[-2].objects3d.states  # the tracks as they stood after the previous frame ...
    dt = results[-1].timestamp - results[-2].timestamp
    expected = prev.position_m[0] + dt * prev.velocity_mps[0]  # ... carried on to this frame
    np.testing.assert_allclose(pred.position_m, expected, atol=1e-6)
