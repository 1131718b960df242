"""The run-folder recorder writes on the pipeline's sink thread, one frame behind, and loses nothing."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import pytest

from pipeline_helpers import CAM, ReplayTracker, textured_frame
from stereotrack.frame import FrameResult
from stereotrack.pipeline import Pipeline, PipelineConfig
from stereotrack.prompt import Prompt
from stereotrack.sinks.recorder import RunRecorder


class Frames:
    is_live = False

    def __init__(self, frames: list[Any]) -> None:
        self.camera, self.frames = CAM, frames

    def __iter__(self) -> Any:
        return iter(self.frames)

    def close(self) -> None:
        pass


class ThreadNoting(RunRecorder):
    def __init__(self, *args: Any, fail_at: int | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.threads: list[str] = []
        self.fail_at = fail_at

    def write(self, result: FrameResult) -> None:
        self.threads.append(threading.current_thread().name)
        if result.index == self.fail_at:
            raise OSError("disk full")
        super().write(result)


def _pipe(tmp_path: Path, recorder: RunRecorder, n: int = 6) -> Pipeline:
    frames = [textured_frame(i) for i in range(n)]
    cfg = PipelineConfig(source="memory", depth="gt", prompts=(Prompt.make(1, box=(60, 40, 110, 90)),))
    return Pipeline(cfg, source=Frames(frames), tracker=ReplayTracker(frames), sinks=[recorder])  # type: ignore[arg-type]


def test_recorder_runs_off_the_tracking_thread_and_keeps_every_frame(tmp_path: Path) -> None:
    rec = ThreadNoting(tmp_path / "run", {})
    with _pipe(tmp_path, rec) as pipe:
        done = pipe.run()
    assert done == 6
    assert set(rec.threads) == {t for t in rec.threads if t.startswith("stereotrack-sinks")}
    lines = (tmp_path / "run" / "results.jsonl").read_text().splitlines()
    assert [json.loads(line)["index"] for line in lines] == list(range(6))  # in order, none lost
    assert "sinks" in json.loads(lines[-1])["timings_ms"]


def test_recorder_failure_stops_the_run_one_frame_later(tmp_path: Path) -> None:
    rec = ThreadNoting(tmp_path / "run", {}, fail_at=2)
    seen = []
    with pytest.raises(OSError, match="disk full"), _pipe(tmp_path, rec) as pipe:
        for result in pipe:
            seen.append(result.index)
    assert seen == [0, 1, 2]  # frame 2's write fails on the sink thread; it surfaces before frame 3 is out


class SlowRecorder(RunRecorder):
    """A recorder slower than the tracker (a busy disk): the case where frames pile up unwritten."""

    def write(self, result: FrameResult) -> None:
        import time

        time.sleep(0.05)
        super().write(result)


class OnDiskCounter:
    """A non-recording sink (as the video is) that notes how many results lines are on disk when
    each frame reaches it: a kill at that moment keeps exactly those."""

    def __init__(self, run: Path) -> None:
        self.run, self.on_disk = run, []  # type: ignore[var-annotated]

    def write(self, result: FrameResult) -> None:
        path = self.run / "results.jsonl"
        self.on_disk.append((result.index, len(path.read_text().splitlines()) if path.exists() else 0))

    def close(self) -> None:
        pass


def test_at_most_the_frame_in_flight_is_unwritten_when_a_frame_is_out(tmp_path: Path) -> None:
    """The standard "a fault loses at most the frame in flight": when frame k is out (shown, in the
    video, yielded), every frame before it is on disk, however slow the recorder."""
    rec = SlowRecorder(tmp_path / "run", {})
    spy = OnDiskCounter(tmp_path / "run")
    frames = [textured_frame(i) for i in range(6)]
    cfg = PipelineConfig(source="memory", depth="gt", prompts=(Prompt.make(1, box=(60, 40, 110, 90)),))
    yielded = []
    with Pipeline(cfg, source=Frames(frames), tracker=ReplayTracker(frames), sinks=[rec, spy]) as pipe:  # type: ignore[arg-type]
        for result in pipe:
            lines = (tmp_path / "run" / "results.jsonl").read_text().splitlines()
            yielded.append((result.index, len(lines)))
    assert spy.on_disk == [(k, k) for k in range(6)], spy.on_disk
    assert all(on_disk >= k for k, on_disk in yielded), yielded
    assert len((tmp_path / "run" / "results.jsonl").read_text().splitlines()) == 6
