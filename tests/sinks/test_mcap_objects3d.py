"""The MCAP markers carry the 3-D stage's oriented boxes and velocity arrows (read back by mcap_ros2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline_helpers import ReplayTracker, textured_frame
from stereotrack.depth import GroundTruthDepth
from stereotrack.pipeline import Pipeline, PipelineConfig
from stereotrack.prompt import Prompt

mcap_ros2_reader = pytest.importorskip("mcap_ros2.reader")


class ListSource:
    is_live = False

    def __init__(self, frames: list) -> None:
        self.camera, self.frames = frames[0].camera, frames

    def __iter__(self):
        return iter(self.frames)

    def close(self) -> None:
        pass


def test_markers_hold_the_oriented_box_and_the_velocity_arrow(tmp_path: Path) -> None:
    from stereotrack.sinks.mcap_sink import McapSink

    frames = [textured_frame(i) for i in range(8)]
    cfg = PipelineConfig(prompts=(Prompt(1, box=(50, 40, 80, 70), label="box"),))
    out = tmp_path / "out.mcap"
    with Pipeline(
        cfg, source=ListSource(frames), tracker=ReplayTracker(frames), depth=GroundTruthDepth(),
        sinks=[McapSink(out)],
    ) as p:  # fmt: skip
        results = list(p)
    last = [
        m.ros_msg
        for m in mcap_ros2_reader.read_ros2_messages(str(out))
        if m.channel.topic.endswith("markers")
    ][-1]
    f3 = results[-1].objects3d
    cube = next(m for m in last.markers if m.type == 1 and m.action == 0)
    box = f3.boxes[0]
    c = cube.pose.position
    np.testing.assert_allclose([c.x, c.y, c.z], box.center_m, atol=1e-6)
    np.testing.assert_allclose([cube.scale.x, cube.scale.y, cube.scale.z], box.size_m, atol=1e-6)
    q = cube.pose.orientation
    np.testing.assert_allclose([q.x, q.y, q.z, q.w], box.quaternion_xyzw(), atol=1e-6)
    arrow = next(m for m in last.markers if m.type == 0)
    a, b = ([pt.x, pt.y, pt.z] for pt in arrow.points)
    np.testing.assert_allclose(a, f3.states.position_m[0], atol=1e-6)
    np.testing.assert_allclose(np.subtract(b, a), 0.5 * f3.states.velocity_mps[0], atol=1e-6)
    assert np.subtract(b, a)[0] > 0.1  # the square slides right at 0.24 m/s
