"""record(): finite and live sources, limits, and sources failing mid-stream keep every written frame."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from stereotrack.camera import StereoCamera
from stereotrack.frame import StereoFrame
from stereotrack.sources.live import CorruptFrame, LiveConfig, LiveSource
from stereotrack.sources.record import record
from stereotrack.sources.recording import RecordingSource

CAM = StereoCamera.from_fov(48, 32, fx=40.0, baseline_m=0.06)


def _frame(i: int, depth: bool = True) -> StereoFrame:
    rng = np.random.default_rng(i)
    z = np.full((32, 48), 0.5 + 0.01 * i, np.float32)
    z[0, 0] = np.nan
    return StereoFrame(
        left=rng.integers(0, 255, (32, 48, 3), dtype=np.uint8),
        right=rng.integers(0, 255, (32, 48, 3), dtype=np.uint8),
        camera=CAM,
        index=i,
        timestamp=0.1 * i,
        depth=z if depth else None,
    )


class FiniteSource:
    """A recorded-style source that raises ``fail`` after ``fail_after`` frames."""

    is_live = False
    camera = CAM

    def __init__(self, n: int, fail_after: int | None = None, fail: BaseException | None = None) -> None:
        self.n, self.fail_after, self.fail = n, fail_after, fail
        self.yielded: list[StereoFrame] = []

    def __len__(self) -> int:
        return self.n

    def __iter__(self) -> Iterator[StereoFrame]:
        for i in range(self.n):
            if self.fail_after is not None and i == self.fail_after:
                raise self.fail  # type: ignore[misc]
            f = _frame(i)
            self.yielded.append(f)
            yield f

    def close(self) -> None:
        pass


def _meta(out: Path) -> dict:
    return json.loads((out / "meta.json").read_text())["scene"]["record"]


def test_round_trip_left_right_depth_timestamps(tmp_path: Path) -> None:
    src = FiniteSource(5)
    assert record(src, tmp_path / "rec", progress=False) == 5
    rec = RecordingSource(tmp_path / "rec")
    assert rec.camera == CAM and len(rec) == 5
    for a, b in zip(src.yielded, rec, strict=True):
        np.testing.assert_array_equal(a.left, b.left)
        np.testing.assert_array_equal(a.right, b.right)
        assert b.timestamp == pytest.approx(a.timestamp)
        assert np.isnan(b.depth[0, 0])
        np.testing.assert_allclose(b.depth[1:], a.depth[1:], atol=0.0005)  # 1 mm units
    assert _meta(tmp_path / "rec")["stop_reason"] == "end of source"


def test_frame_and_seconds_limits(tmp_path: Path) -> None:
    assert record(FiniteSource(10), tmp_path / "a", frames=3, progress=False) == 3
    assert _meta(tmp_path / "a")["stop_reason"] == "3 frames recorded"
    # stream time for recorded sources: timestamps 0.0, 0.1, ... -> 0.25 s keeps 3 frames
    assert record(FiniteSource(10), tmp_path / "b", seconds=0.25, progress=False) == 3
    with pytest.raises(ValueError, match="frames must be"):
        record(FiniteSource(1), tmp_path / "c", frames=0)


@pytest.mark.parametrize("fail", [OSError("USB cable pulled"), KeyboardInterrupt()])
def test_source_failing_mid_stream_keeps_every_frame(tmp_path: Path, fail: BaseException) -> None:
    src = FiniteSource(10, fail_after=4, fail=fail)
    assert record(src, tmp_path / "rec", progress=False) == 4
    rec = RecordingSource(tmp_path / "rec")
    assert rec.indices == [0, 1, 2, 3]
    np.testing.assert_array_equal(rec[3].left, src.yielded[3].left)
    reason = _meta(tmp_path / "rec")["stop_reason"]
    assert ("USB cable pulled" in reason) if isinstance(fail, OSError) else ("Ctrl-C" in reason)


class FlakyGrabber:
    """A live device: a corrupt frame now and then, unplugged for good after ``unplug_after`` grabs."""

    def __init__(self, unplug_after: int) -> None:
        self.camera = CAM
        self.unplug_after = unplug_after
        self.grabs = 0
        self.opens = 0
        self.gate = threading.Semaphore(0)  # the consumer lets frames through one by one

    def open(self) -> None:
        self.opens += 1
        if self.opens > 1:
            raise OSError("device not found")

    def grab(self) -> StereoFrame:
        if self.grabs >= self.unplug_after:
            raise OSError("device disconnected")
        self.gate.acquire(timeout=1.0)
        self.grabs += 1
        if self.grabs % 4 == 0:
            raise CorruptFrame("bad USB packet")
        return _frame(self.grabs, depth=False)

    def close(self) -> None:
        pass


def test_live_source_unplugged_mid_recording_stops_cleanly(tmp_path: Path) -> None:
    grabber = FlakyGrabber(unplug_after=9)
    src = LiveSource(grabber, LiveConfig(reconnect_attempts=2, backoff_s=0.01), name="fake")

    class Paced:  # one frame per grab so nothing is dropped and the count is exact
        is_live, camera, stats = True, src.camera, src.stats

        def __iter__(self) -> Iterator[StereoFrame]:
            for _ in range(20):
                grabber.gate.release()
            yield from src

    written = record(Paced(), tmp_path / "rec", progress=False)
    src.close()
    stats = src.stats
    assert stats.corrupt == 2 and stats.disconnects == 1 and stats.reconnects == 0
    assert "reconnection attempts failed" in stats.stop_reason
    assert written == stats.delivered and stats.captured == stats.delivered + stats.dropped
    rec = RecordingSource(tmp_path / "rec")
    assert len(rec) == written and rec.indices == sorted(rec.indices)
    meta = _meta(tmp_path / "rec")
    assert meta["source_stats"]["corrupt"] == 2 and "reconnection attempts failed" in meta["stop_reason"]


def test_live_source_keeps_only_the_newest_frame() -> None:
    grabber = FlakyGrabber(unplug_after=7)
    src = LiveSource(grabber, LiveConfig(reconnect_attempts=0), name="fake")
    src.start()
    for _ in range(7):
        grabber.gate.release()
    while src.stats.stop_reason is None:
        threading.Event().wait(0.01)
    frames = list(src)  # the stream has already stopped: only the newest frame is left
    assert len(frames) == 1 and frames[0].index == 7
    assert src.stats.captured == 6 and src.stats.dropped == 5 and src.stats.corrupt == 1
