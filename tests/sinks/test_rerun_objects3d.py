"""The rerun sink draws the 3-D tracks: oriented boxes and velocity arrows."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline_helpers import CAM, textured_frame
from stereotrack.frame import FrameResult
from stereotrack.objects3d import Objects3DStage
from stereotrack.sinks.rerun_sink import RerunSink

rr = pytest.importorskip("rerun")


def test_boxes_and_velocity_arrows_are_logged(tmp_path) -> None:
    path = tmp_path / "run.rrd"
    sink = RerunSink(save=path)
    stage = Objects3DStage(CAM)
    for i in range(3):
        f = textured_frame(i)
        masks = (f.gt.masks == 1)[None]
        result = FrameResult(index=i, timestamp=f.timestamp, ids=np.array([1]), masks=masks, frame=f)
        result.objects3d = stage.step(f.timestamp, result.ids, masks, None, f.gt.depth)
        sink.write(result)
    sink.close()
    rr.disconnect()
    chunk_reader = pytest.importorskip("rerun.chunk", reason="reading .rrd files needs rerun-sdk >= 0.40")
    chunks = list(chunk_reader.RrdReader(path).stream())
    entities = {str(c.entity_path) for c in chunks}
    assert {"/world/boxes3d", "/world/velocity"} <= entities
    boxes = [c for c in chunks if str(c.entity_path) == "/world/boxes3d"]
    assert sum(c.num_rows for c in boxes) == 3
    q = result.objects3d.boxes[0].quaternion_xyzw()
    assert np.linalg.norm(q) == pytest.approx(1.0)
