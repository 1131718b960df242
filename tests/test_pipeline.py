import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline_helpers import CAM, LiveSource, ReplayTracker, textured_frame, write_recording
from stereotrack.depth import GroundTruthDepth, SGBMDepth
from stereotrack.pipeline import STAGES, Pipeline, PipelineConfig
from stereotrack.prompt import Prompt
from stereotrack.sinks.base import CallbackSink
from stereotrack.sinks.recorder import RunRecorder, read_results, rle_to_mask
from stereotrack.sources import RecordingSource


def test_recording_every_frame_in_order_with_outputs(tmp_path: Path) -> None:
    rec = write_recording(tmp_path / "rec", 8)
    source = RecordingSource(rec)
    frames = list(source)
    tracker = ReplayTracker(frames)
    config = PipelineConfig(prompts=(Prompt(1, box=(50, 40, 80, 70), label="box"),))
    out = tmp_path / "run"
    sinks = [RunRecorder(out, {"test": True})]
    with Pipeline(
        config, source=source, tracker=tracker, depth=SGBMDepth(CAM, 0.2, 2.0), sinks=sinks
    ) as pipe:
        results = list(pipe)
    assert [r.index for r in results] == list(range(8)) == tracker.steps
    lines = read_results(out)
    assert [line["index"] for line in lines] == list(range(8))
    for f, r, line in zip(frames, results, lines, strict=True):
        assert set(STAGES) <= set(r.timings_ms)
        (obj,) = line["objects"]
        assert obj["id"] == 1 and obj["label"] == "box" and obj["present"]
        gt = f.gt.masks == 1
        np.testing.assert_array_equal(rle_to_mask(obj["mask_rle"]), gt)
        png = cv2.imread(str(out / "masks" / f"{f.index:06d}.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(png, f.gt.masks)
        # 3-D: the square is at 0.4 m; its centre back-projects from the GT mask's pixel centre.
        assert obj["depth_median_m"] == pytest.approx(0.4, abs=0.01)
        v, u = np.nonzero(gt)
        expected = [(u.mean() - CAM.cx) * 0.4 / CAM.fx, (v.mean() - CAM.cy) * 0.4 / CAM.fy, 0.4]
        np.testing.assert_allclose(obj["centroid_m"], expected, atol=0.004)
        np.testing.assert_allclose(obj["bbox_xyxy"], [u.min(), v.min(), u.max() + 1, v.max() + 1])
        np.testing.assert_allclose(obj["normal"], [0, 0, -1], atol=0.05)  # fronto-parallel, facing the camera
    run = json.loads((out / "run.json").read_text())
    assert run["complete"] and run["summary"]["frames"] == 8 and "track" in run["summary"]["stage_ms"]


@pytest.mark.parametrize(
    ("overlap", "expected"),
    [
        (False, [[], [], [1], [1], [], [7]]),  # before the next frame
        # the next frame was tracked while the caller held this result: from the one after it
        (True, [[], [], [], [1], [1], [7]]),
    ],
)
def test_runtime_commands(tmp_path: Path, overlap: bool, expected: list[list[int]]) -> None:
    frames = [textured_frame(i) for i in range(6)]
    tracker = ReplayTracker(frames)
    seen: list[list[int]] = []
    pipe = Pipeline(
        PipelineConfig(overlap=overlap),
        source=RecordingSource(write_recording(tmp_path / "r", 6)),
        tracker=tracker,
        depth=GroundTruthDepth(),
        sinks=[CallbackSink(lambda r: seen.append(r.ids.tolist()))],
    )
    for r in pipe:
        if r.index == 1:
            pipe.add_prompt(box=(50, 40, 80, 70), label="late")
        if r.index == 3:
            pipe.reset()
        if r.index == 4:
            pipe.add_prompt(7, points=[[60, 50]])
    assert seen == expected
    assert tracker.prompts[1][1]["labels"].tolist() == [1]


def test_bad_prompts_are_named() -> None:
    frames = [textured_frame(0)]
    kw = {"source": LiveSource(frames, 0.0), "tracker": ReplayTracker(frames), "depth": GroundTruthDepth()}
    with pytest.raises(ValueError, match=r"prompt for object 3: box .* outside the 160x120 image"):
        Pipeline(PipelineConfig(prompts=(Prompt(3, box=(200, 10, 500, 50)),)), **kw)
    pipe = Pipeline(PipelineConfig(), **kw)
    with pytest.raises(ValueError, match="outside the 160x120 image"):
        pipe.add_prompt(points=[[-1, 5]])
    with pytest.raises(ValueError, match="unknown refiner backend 'magic'; choose one of: auto"):
        pipe.set_refinement("magic")
    pipe.close()


def test_live_source_drops_stale_frames_and_counts_them() -> None:
    frames = [textured_frame(i) for i in range(30)]
    tracker = ReplayTracker(frames, delay_s=0.03)  # slower than the 5 ms camera
    with Pipeline(
        PipelineConfig(), source=LiveSource(frames, 0.005), tracker=tracker, depth=GroundTruthDepth()
    ) as p:
        results = list(p)
    assert p.dropped > 0 and len(results) + p.dropped == 30
    idx = [r.index for r in results]
    assert idx == sorted(idx) and idx[-1] == 29  # the newest frame is never the one dropped


def test_camera_disconnect_ends_cleanly_with_frames_saved(tmp_path: Path) -> None:
    frames = [textured_frame(i) for i in range(10)]
    out = tmp_path / "run"
    pipe = Pipeline(
        PipelineConfig(),
        source=LiveSource(frames, 0.0, fail_after=6),
        tracker=ReplayTracker(frames, delay_s=0.0),
        depth=GroundTruthDepth(),
        sinks=[RunRecorder(out)],
    )
    statuses: list[str] = []
    pipe.on_status = statuses.append
    n = len(list(pipe))
    assert "camera unplugged" in pipe.stop_reason and statuses
    assert len(read_results(out)) == n and n >= 1
    info = json.loads((out / "run.json").read_text())  # stopped early: not complete, and why (#13)
    assert info["complete"] is False and "camera unplugged" in info["stop_reason"]


@pytest.mark.slow
def test_sigkill_leaves_a_readable_run(tmp_path: Path) -> None:
    rec = write_recording(tmp_path / "rec", 400)
    out = tmp_path / "run"
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from pipeline_helpers import ReplayTracker
        from stereotrack.depth import GroundTruthDepth
        from stereotrack.pipeline import Pipeline, PipelineConfig
        from stereotrack.prompt import Prompt
        from stereotrack.sinks.recorder import RunRecorder
        from stereotrack.sources import RecordingSource
        src = RecordingSource({str(rec)!r})
        cfg = PipelineConfig(prompts=(Prompt(1, box=(50, 40, 80, 70)),))
        Pipeline(cfg, source=src, tracker=ReplayTracker(list(src)), depth=GroundTruthDepth(),
                 sinks=[RunRecorder({str(out)!r}, save_depth=True)]).run()
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.time() + 60
    while time.time() < deadline:
        path = out / "results.jsonl"
        if path.exists() and path.read_text().count("\n") >= 5:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    raw = (out / "results.jsonl").read_text()
    assert proc.returncode == -signal.SIGKILL and raw.count("\n") < 400  # it really died mid-run
    lines = read_results(out)  # every complete line parses
    assert len(lines) >= 5
    for line in lines:
        png = cv2.imread(str(out / "masks" / f"{line['index']:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert png is not None
        np.testing.assert_array_equal(png == 1, rle_to_mask(line["objects"][0]["mask_rle"]))


def test_refinement_and_ply_outputs(tmp_path: Path) -> None:
    pytest.importorskip("trimesh")
    import trimesh

    rec = write_recording(tmp_path / "rec", 3)
    source = RecordingSource(rec)
    frames = list(source)
    out = tmp_path / "run"
    config = PipelineConfig(refine="auto", prompts=(Prompt(1, box=(50, 40, 80, 70)),))
    pipe = Pipeline(
        config,
        source=source,
        tracker=ReplayTracker(frames),
        depth=SGBMDepth(CAM, 0.2, 2.0),
        sinks=[RunRecorder(out, save_depth=True, save_ply=True)],
    )
    results = list(pipe)
    assert all(r.timings_ms["refine"] > 0 for r in results)
    cloud = trimesh.load(out / "objects" / "000002_1.ply")
    assert np.median(np.asarray(cloud.vertices)[:, 2]) == pytest.approx(0.4, abs=0.01)
    depth_png = cv2.imread(str(out / "depth" / "000002.png"), cv2.IMREAD_UNCHANGED)
    assert depth_png[55, 65] == pytest.approx(400, abs=10)  # mm, inside the square
