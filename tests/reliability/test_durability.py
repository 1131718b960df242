"""Durability against a power cut (#13): single files fsynced before their rename and their folder after;
per-frame files and the log that lists them made durable every SYNC_EVERY frames and at close, the
files before the log. fsync calls are observed through /proc/self/fd (Linux), with syncfs(2) turned off
so that every file is fsynced by name."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from pipeline_helpers import CAM, textured_frame
from stereotrack import safe_io
from stereotrack.frame import FrameResult
from stereotrack.sinks.recorder import RunRecorder
from stereotrack.sources.recording import RecordingWriter

pytestmark = pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc/self/fd (Linux)")


@pytest.fixture
def events(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, str]]:
    """("fsync", path) and ("replace", destination) in call order; syncfs off (per-file fsyncs)."""
    log: list[tuple[str, str]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        log.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        real_fsync(fd)

    def replace(src: str | Path, dst: str | Path) -> None:
        real_replace(src, dst)
        log.append(("replace", str(dst)))

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    monkeypatch.setattr(safe_io, "_syncfs", lambda: None)
    return log


def test_a_single_file_is_fsynced_before_its_rename_and_its_folder_after(
    tmp_path: Path, events: list[tuple[str, str]]
) -> None:
    target = tmp_path / "run.json"
    safe_io.atomic_write_json(target, {"a": 1})
    kinds = [(k, Path(p).parent == tmp_path and Path(p).name.startswith(".run.json.")) for k, p in events]
    assert kinds[0] == ("fsync", True)  # the temporary file, with its data
    assert events[1] == ("replace", str(target))
    assert events[2] == ("fsync", str(tmp_path))  # the folder: the rename itself


def _result(i: int) -> FrameResult:
    mask = np.zeros((CAM.height, CAM.width), bool)
    mask[10 + i : 40 + i, 20:60] = True
    return FrameResult(index=i, timestamp=i / 30, ids=np.array([1]), labels=[""], masks=mask[None])


def _synced(events: list[tuple[str, str]]) -> list[str]:
    return [p for k, p in events if k == "fsync"]


def test_run_folder_files_then_lines_are_durable_every_sync_and_at_close(
    tmp_path: Path, events: list[tuple[str, str]]
) -> None:
    run = tmp_path / "run"
    rec = RunRecorder(run, {})
    n = safe_io.SYNC_EVERY + 5
    for i in range(n):
        rec.write(_result(i))
        if i == safe_io.SYNC_EVERY - 2:
            assert str(run / "results.jsonl") not in _synced(events)  # not per frame: cheap
    first = _synced(events).index(str(run / "results.jsonl"))
    masks = {str(run / "masks" / f"{i:06d}.png") for i in range(safe_io.SYNC_EVERY)}
    assert masks <= set(_synced(events)[:first])  # every listed mask durable before its line
    rec.close()
    synced = _synced(events)
    tail = {str(run / "masks" / f"{i:06d}.png") for i in range(safe_io.SYNC_EVERY, n)}
    last = len(synced) - 1 - synced[::-1].index(str(run / "results.jsonl"))
    assert tail <= set(synced[first:last]) and str(run / "masks") in synced
    assert any(Path(p).name.startswith(".run.json.") for p in synced)  # run.json: its temporary file


def test_recording_images_then_frames_jsonl_are_durable_at_close(
    tmp_path: Path, events: list[tuple[str, str]]
) -> None:
    out = tmp_path / "rec"
    with RecordingWriter(out, CAM) as writer:
        for i in range(3):
            writer.write(textured_frame(i))
    synced = _synced(events)
    line = synced.index(str(out / "frames.jsonl"))
    for i in range(3):
        for side in ("left", "right"):
            assert str(out / side / f"{i:06d}.png") in synced[:line], (side, i)
    assert any(Path(p).name.startswith(".camera.yaml.") for p in synced)


def test_sync_uses_one_syncfs_where_linux_has_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    monkeypatch.setattr(safe_io, "_syncfs", lambda: lambda fd: calls.append(fd) or 0)
    log = safe_io.AppendLog(tmp_path / "x.jsonl")
    batch = safe_io.DurableBatch(log, every=2)
    for i in range(4):
        log.append({"i": i})
        batch.added()
    assert len(calls) == 2 and batch.syncs == 2
    log.close()
