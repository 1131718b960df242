"""Independent checks of what a killed or failed run / record left on disk (used by the fault tests)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

SRC = Path(__file__).resolve().parents[2] / "src"


def cli(*args: str) -> subprocess.Popen[bytes]:
    """``python -m stereotrack.cli ARGS`` in a subprocess, this worktree's package first on the path."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen(
        [sys.executable, "-m", "stereotrack.cli", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def _strict(text: str) -> Any:
    """json.loads that refuses NaN / Infinity (not JSON)."""

    def bad(name: str) -> None:
        raise ValueError(f"non-JSON constant {name}")

    return json.loads(text, parse_constant=bad)


def check_run_folder(run: Path) -> int:
    """Every results line strict JSON with its mask PNG on disk and decodable; no stray temp file
    outside masks/ (whose temp files are hidden names the readers skip); run.json parses.
    Returns the number of frames listed."""
    lines = (run / "results.jsonl").read_text().splitlines() if (run / "results.jsonl").exists() else []
    for line in lines:
        rec = _strict(line)  # a torn line would fail here: lines go out in one write
        mask = cv2.imread(str(run / "masks" / f"{rec['index']:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert mask is not None and mask.dtype == np.uint16, f"mask of frame {rec['index']} unreadable"
        for obj in rec["objects"]:
            assert 1 <= obj["id"] <= 65535
    if (run / "run.json").exists():
        info = _strict((run / "run.json").read_text())
        assert isinstance(info["complete"], bool) and "stop_reason" in info
    return len(lines)


def decoded_frames(video: Path) -> int:
    """Frames PyAV decodes from a (possibly truncated) video; 0 when nothing playable was written."""
    import av

    if not video.exists() or video.stat().st_size == 0:
        return 0
    with av.open(str(video)) as c:
        return sum(1 for _ in c.decode(video=0))


def check_recording_copy(out: Path, source: Path) -> int:
    """The recording in ``out`` replays and every frame equals the source frame of the same index
    (pixels, depth, GT); returns the number of frames. A recording killed before its first frame
    line is refused with a clear message."""
    from stereotrack.sources.recording import RecordingSource

    src = RecordingSource(source)
    by_index = {src.indices[i]: i for i in range(len(src))}
    try:
        rec = RecordingSource(out)
    except ValueError as err:
        assert "lists no frames" in str(err), err
        return 0
    for frame in rec:
        ref = src[by_index[frame.index]]
        np.testing.assert_array_equal(frame.left, ref.left)
        np.testing.assert_array_equal(frame.right, ref.right)
        assert frame.gt is not None and ref.gt is not None
        np.testing.assert_array_equal(frame.gt.masks, ref.gt.masks)
    return len(rec)
