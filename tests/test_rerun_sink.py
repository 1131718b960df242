import pytest

from pipeline_helpers import CAM, ReplayTracker, textured_frame
from stereotrack.depth import GroundTruthDepth
from stereotrack.pipeline import Pipeline, PipelineConfig, PromptSpec
from stereotrack.sinks.rerun_sink import RerunSink

rr = pytest.importorskip("rerun")


class ListSource:
    is_live = False

    def __init__(self, frames):
        self.camera, self.frames = CAM, frames

    def __iter__(self):
        return iter(self.frames)

    def close(self) -> None:
        pass


def test_rrd_file_holds_images_segmentation_and_objects(tmp_path) -> None:
    frames = [textured_frame(i) for i in range(3)]
    path = tmp_path / "run.rrd"
    sink = RerunSink(save=path)
    config = PipelineConfig(prompts=(PromptSpec(1, box=(50, 40, 80, 70), label="box"),))
    with Pipeline(
        config,
        source=ListSource(frames),
        tracker=ReplayTracker(frames),
        depth=GroundTruthDepth(),
        sinks=[sink],
    ) as p:
        results = list(p)
    assert len(results) == 3
    rr.disconnect()
    chunk_reader = pytest.importorskip("rerun.chunk", reason="reading .rrd files needs rerun-sdk >= 0.40")
    chunks = list(chunk_reader.RrdReader(path).stream())
    entities = {str(c.entity_path) for c in chunks}
    expected = {"/world/camera", "/world/camera/image", "/world/camera/depth", "/world/camera/segmentation"}
    assert expected | {"/world/objects/1", "/world/centroids"} <= entities
    # the pinhole is logged once (static), the images once per frame on the 'frame' timeline
    camera = [c for c in chunks if str(c.entity_path) == "/world/camera"]
    assert all(c.is_static for c in camera)
    images = [c for c in chunks if str(c.entity_path) == "/world/camera/image"]
    assert sum(c.num_rows for c in images) == 3 and "frame" in images[0].timeline_names
