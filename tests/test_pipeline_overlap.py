"""The overlapped frame loop (frame t's 3-D stage beside frame t+1's depth and tracking) gives exactly the
results of the sequential path, really overlaps, and keeps order, errors, stop and max_frames."""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pipeline_helpers import ReplayTracker, textured_frame
from stereotrack.demo import ScenePrompter
from stereotrack.depth import GroundTruthDepth
from stereotrack.frame import FrameResult, StereoFrame
from stereotrack.motion_gate import MotionGate
from stereotrack.objects3d import Objects3DStage
from stereotrack.pipeline import Pipeline, PipelineConfig, PipelineError
from stereotrack.prompt import Prompt
from stereotrack.sinks.recorder import RunRecorder


class ListSource:
    is_live = False

    def __init__(self, frames: list[StereoFrame]) -> None:
        self.camera, self.frames = frames[0].camera, frames

    def __iter__(self) -> Any:
        return iter(self.frames)

    def close(self) -> None:
        pass


def _lines(run: Path) -> list[dict[str, Any]]:
    """results.jsonl without the timings (the only field that may differ between two runs)."""
    out = []
    for line in (run / "results.jsonl").read_text().splitlines():
        rec = json.loads(line)
        rec.pop("timings_ms", None)
        out.append(rec)
    return out


def _same(a: FrameResult, b: FrameResult) -> None:
    assert a.index == b.index and a.ids.tolist() == b.ids.tolist() and a.labels == b.labels
    assert a.masks is not None and b.masks is not None and np.array_equal(a.masks, b.masks)
    np.testing.assert_array_equal(a.depth, b.depth)  # NaN where both are NaN
    for name in ("scores", "present", "depth_median_m", "centroids_m", "extents_m", "normals", "n_points"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"frame {a.index} {name}")
    assert (a.objects3d is None) == (b.objects3d is None)


def _occlusion_frames(n: int) -> list[StereoFrame]:
    from stereotrack.sources.synthetic.source import SyntheticSource

    with SyntheticSource.from_spec("occlusion", frames=n, resolution=(320, 180)) as src:
        return [src[i] for i in range(n)]


def _run(frames: list[StereoFrame], run: Path, depth: str, overlap: bool) -> list[FrameResult]:
    cfg = PipelineConfig(source="memory", tracker="classical", depth=depth, overlap=overlap)
    sinks = [RunRecorder(run)]
    with Pipeline(cfg, source=ListSource(frames), sinks=sinks, prompter=ScenePrompter()) as pipe:  # type: ignore[arg-type]
        return list(pipe)


@pytest.mark.slow
@pytest.mark.parametrize("depth", ["gt", "sgbm-roi"])
def test_overlapped_run_equals_the_sequential_one_on_an_occlusion_scene(tmp_path: Path, depth: str) -> None:
    frames = _occlusion_frames(16)
    seq = _run(frames, tmp_path / "seq", depth, overlap=False)
    par = _run(frames, tmp_path / "par", depth, overlap=True)
    assert [r.index for r in par] == list(range(16))
    for a, b in zip(seq, par, strict=True):
        _same(a, b)
    assert _lines(tmp_path / "seq") == _lines(tmp_path / "par")  # 3-D boxes, tracks, velocities, grasps
    # the scene exercises re-identification: an object is lost behind another and found again
    present = {int(i): [] for i in seq[-1].ids}
    for r in seq:
        for i, p in zip(r.ids, r.present, strict=True):
            present[int(i)].append(bool(p))
    assert any(not all(v) and v[-1] for v in present.values()), present


@pytest.mark.slow
def test_the_motion_gate_waits_for_the_frame_befores_3d_step(monkeypatch: pytest.MonkeyPatch) -> None:
    """Re-identification reads the 3-D tracks (the motion gate): each 3-D step is held back until the
    next frame's tracker reads the gate (or 0.2 s); the read must then see that step finished, and the
    results are process()'s frame by frame."""
    frames = _occlusion_frames(20)
    times = [f.timestamp for f in frames]
    cfg = PipelineConfig(source="memory", tracker="classical", depth="gt")
    with Pipeline(cfg, source=ListSource(frames), prompter=ScenePrompter()) as ref:  # type: ignore[arg-type]
        expected = [ref.process(f) for f in frames]  # process(): the synchronous API
    reading = {t: threading.Event() for t in times}  # the tracker read the gate at this frame's time
    stepped: set[float] = set()
    reads: list[tuple[int, bool]] = []  # (frame, the frame before's 3-D step was done when read)
    prediction, step = MotionGate.prediction, Objects3DStage.step

    def spy(gate: MotionGate, obj_id: int) -> Any:
        reading[gate.t].set()
        p = prediction(gate, obj_id)
        k = times.index(gate.t)
        reads.append((k, times[k - 1] in stepped))
        return p

    def slow_step(self: Objects3DStage, t: float, *args: Any) -> Any:
        k = times.index(t)
        if k + 1 < len(times):
            reading[times[k + 1]].wait(0.2)  # until the next frame's tracker reads the gate
        out = step(self, t, *args)
        stepped.add(t)
        return out

    monkeypatch.setattr(MotionGate, "prediction", spy)
    monkeypatch.setattr(Objects3DStage, "step", slow_step)
    with Pipeline(cfg, source=ListSource(frames), prompter=ScenePrompter()) as pipe:  # type: ignore[arg-type]
        got = list(pipe)
    assert len(reads) >= 5 and all(done for _, done in reads), reads  # lost objects were searched for
    for a, b in zip(expected, got, strict=True):
        _same(a, b)
        assert a.objects3d is not None and b.objects3d is not None
        rec = [
            json.dumps(x.objects3d.record(i), sort_keys=True, default=str)
            for x in (a, b)
            for i in range(len(x))
        ]
        assert rec[: len(a)] == rec[len(a) :]


class SignallingTracker(ReplayTracker):
    """Sets ``tracked`` once it has stepped frame ``index``."""

    def __init__(self, frames: list[StereoFrame], index: int) -> None:
        super().__init__(frames)
        self.index, self.tracked = index, threading.Event()

    def step(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> Any:
        out = super().step(rgb, depth)
        if self.steps[-1] == self.index:
            self.tracked.set()
        return out


def test_the_next_frame_is_tracked_while_the_3d_stage_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """Frame 2's 3-D stage waits until frame 3 is tracked: only possible when the two run side by side
    (and when frame 3's tracking, with no object lost, does not wait for frame 2's tracks)."""
    frames = [textured_frame(i) for i in range(6)]
    tracker = SignallingTracker(frames, 3)
    waited: list[bool] = []
    step = Objects3DStage.step

    def gated(stage: Objects3DStage, t: float, *args: Any) -> Any:
        if abs(t - 2 / 30) < 1e-9:
            waited.append(tracker.tracked.wait(10.0))
        return step(stage, t, *args)

    monkeypatch.setattr(Objects3DStage, "step", gated)
    cfg = PipelineConfig(prompts=(Prompt(1, box=(50, 40, 80, 70)),))
    with Pipeline(cfg, source=ListSource(frames), tracker=tracker, depth=GroundTruthDepth()) as pipe:  # type: ignore[arg-type]
        results = list(pipe)
    assert waited == [True]
    assert [r.index for r in results] == list(range(6))
    t = results[3].timings_ms
    assert {"3d", "3d_wait", "interval", "total"} <= set(t) and t["3d_wait"] >= 0


def _recorded(run: Path) -> list[int]:
    return [json.loads(x)["index"] for x in (run / "results.jsonl").read_text().splitlines()]


@pytest.mark.parametrize("where", ["3d", "track"])
def test_a_failing_stage_names_its_frame_after_every_earlier_frame(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, where: str
) -> None:
    frames = [textured_frame(i) for i in range(6)]
    tracker = ReplayTracker(frames)
    if where == "3d":
        step = Objects3DStage.step

        def failing(self: Objects3DStage, t: float, *args: Any) -> Any:
            if abs(t - 3 / 30.0) < 1e-9:
                raise ValueError("bad box")
            return step(self, t, *args)

        monkeypatch.setattr(Objects3DStage, "step", failing)
    else:
        inner = tracker.step

        def track(rgb: np.ndarray, depth: Any = None) -> Any:
            out = inner(rgb, depth)
            if tracker.steps[-1] == 3:
                raise ValueError("bad box")
            return out

        tracker.step = track  # type: ignore[method-assign]
    cfg = PipelineConfig(prompts=(Prompt(1, box=(50, 40, 80, 70)),))
    got: list[int] = []
    pipe = Pipeline(
        cfg,
        source=ListSource(frames),
        tracker=tracker,
        depth=GroundTruthDepth(),
        sinks=[RunRecorder(tmp_path)],
    )  # type: ignore[arg-type]
    with pytest.raises(PipelineError, match=r"^frame 3: ValueError: bad box$"):
        for r in pipe:
            got.append(r.index)
    assert got == [0, 1, 2] and _recorded(tmp_path) == [0, 1, 2]
    assert pipe._back_pool._shutdown  # closed: no thread left behind


def test_stop_and_max_frames_lose_no_frame(tmp_path: Path) -> None:
    frames = [textured_frame(i) for i in range(8)]
    cfg = PipelineConfig(prompts=(Prompt(1, box=(50, 40, 80, 70)),))
    kw: dict[str, Any] = {"source": ListSource(frames), "depth": GroundTruthDepth()}
    pipe = Pipeline(cfg, tracker=ReplayTracker(frames), sinks=[RunRecorder(tmp_path / "a")], **kw)
    got = []
    for r in pipe:
        got.append(r.index)
        if r.index == 2:
            pipe.stop()
    # frame 3 was tracked while the caller held frame 2: it is finished, recorded and yielded
    assert got == [0, 1, 2, 3] and _recorded(tmp_path / "a") == got and pipe.stop_reason == "stopped"
    kw["source"] = ListSource(frames)
    capped = PipelineConfig(prompts=cfg.prompts, max_frames=3)
    with Pipeline(capped, tracker=ReplayTracker(frames), sinks=[RunRecorder(tmp_path / "b")], **kw) as p:
        assert [r.index for r in p] == [0, 1, 2]
    assert _recorded(tmp_path / "b") == [0, 1, 2] and p.stop_reason == "max_frames reached"


def test_ctrl_c_while_tracking_still_records_the_frame_before(tmp_path: Path) -> None:
    frames = [textured_frame(i) for i in range(6)]

    class Interrupted(ReplayTracker):
        def step(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> Any:
            out = super().step(rgb, depth)
            if self.steps[-1] == 3:
                raise KeyboardInterrupt
            return out

    cfg = PipelineConfig(prompts=(Prompt(1, box=(50, 40, 80, 70)),))
    kw: dict[str, Any] = {"source": ListSource(frames), "depth": GroundTruthDepth()}
    pipe = Pipeline(cfg, tracker=Interrupted(frames), sinks=[RunRecorder(tmp_path)], **kw)
    got = []
    with pytest.raises(KeyboardInterrupt):
        for r in pipe:
            got.append(r.index)
    # frame 2's 3-D stage ran beside frame 3's tracking: recorded, though never handed to the caller
    assert got == [0, 1] and _recorded(tmp_path) == [0, 1, 2]
    assert pipe.stop_reason == "interrupted (Ctrl-C)"


@pytest.mark.slow
def test_text_prompts_give_the_same_run_with_and_without_overlap(tmp_path: Path) -> None:
    """The text prompter re-detects against the previous result (its 2-D fields, handed over before the
    3-D stage is done): the same objects, masks and 3-D fields either way."""
    from stereotrack.detect import make_detector
    from stereotrack.detect.prompter import TextPrompter
    from stereotrack.sources.synthetic.source import SyntheticSource

    with SyntheticSource.from_spec("fruit-2", frames=12, resolution=(320, 180)) as src:
        frames = [src[i] for i in range(12)]
        text = ". ".join(sorted(set(src.labels.values()))) + "."
    runs = []
    for overlap in (False, True):
        cfg = PipelineConfig(source="memory", tracker="classical", depth="gt", overlap=overlap)
        prompter = TextPrompter(make_detector("oracle"), text)
        with Pipeline(cfg, source=ListSource(frames), prompter=prompter) as pipe:  # type: ignore[arg-type]
            runs.append(list(pipe))
    assert len(runs[0][-1]) >= 2  # the detector brought the objects in
    for a, b in zip(*runs, strict=True):
        _same(a, b)


def test_a_prompter_that_reads_3d_fields_gets_the_finished_previous_result() -> None:
    frames = [textured_frame(i) for i in range(5)]
    seen: list[bool] = []

    class Reads3D:  # no reads_2d_only: the pipeline waits for the frame before's 3-D stage
        def prompts(self, frame: StereoFrame, previous: FrameResult | None) -> list[Prompt]:
            if previous is None:
                return [Prompt(1, box=(50, 40, 80, 70))]
            seen.append(previous.centroids_m is not None and previous.objects3d is not None)
            return []

        def reset(self) -> None:
            pass

        def remove_object(self, obj_id: int) -> None:
            pass

    kw: dict[str, Any] = {"source": ListSource(frames), "depth": GroundTruthDepth()}
    with Pipeline(PipelineConfig(), tracker=ReplayTracker(frames), prompter=Reads3D(), **kw) as pipe:
        assert [r.index for r in pipe] == list(range(5))
    assert seen == [True] * 4


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread nice is Linux's")
@pytest.mark.parametrize("nice", [0, 5])
def test_the_3d_worker_runs_below_the_critical_path(monkeypatch: pytest.MonkeyPatch, nice: int) -> None:
    frames = [textured_frame(i) for i in range(3)]
    seen: list[tuple[str, int]] = []
    step = Objects3DStage.step

    def spy(stage: Objects3DStage, *args: Any) -> Any:
        prio = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
        seen.append((threading.current_thread().name, prio))
        return step(stage, *args)

    monkeypatch.setattr(Objects3DStage, "step", spy)
    cfg = PipelineConfig(prompts=(Prompt(1, box=(50, 40, 80, 70)),), overlap_nice=nice)
    kw: dict[str, Any] = {"source": ListSource(frames), "depth": GroundTruthDepth()}
    with Pipeline(cfg, tracker=ReplayTracker(frames), **kw) as pipe:
        list(pipe)
    main = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    assert [name.startswith("stereotrack-3d") for name, _ in seen] == [True] * 3
    assert {p for _, p in seen} == {min(main + nice, 19)}


class _SlowListSource(ListSource):
    """A recording that reads slower than the pipeline tracks (a file on a slow disk, a rendered scene)."""

    def __iter__(self) -> Any:
        for f in self.frames:
            time.sleep(0.03)
            yield f


def test_a_command_on_a_slow_recording_applies_from_frame_t_plus_2_every_run() -> None:
    """With overlap a command given while holding result t applies from frame t+2. On a recording that
    reads slower than the pipeline it used to apply from t+1 or t+2 by timing (the README's example
    lost its banana in one CI run: the box was given for the other frame); a non-live source is now
    waited for, so a run repeats exactly. (A live camera still does not hold a result for its next frame.)"""
    frames = [textured_frame(i) for i in range(8)]
    first: list[int] = []
    for _ in range(3):
        tracker = ReplayTracker(frames)
        cfg = PipelineConfig(source="memory", depth="gt")
        with Pipeline(cfg, source=_SlowListSource(frames), tracker=tracker) as pipe:  # type: ignore[arg-type]
            seen = []
            for result in pipe:
                seen.append((result.index, list(result.ids)))
                if result.index == 2:
                    pipe.add_prompt(box=(10, 10, 40, 40))
        first.append(next(i for i, ids in seen if ids))
    assert first == [4, 4, 4], first
