"""SIGKILL `run` and `record` at random moments, and fill the disk under them: everything on disk
stays readable, every recording replays, the video plays up to the last finished frame (fragmented
MP4: the muxer holds the newest frame until the next one), run.json says how the run ended."""

from __future__ import annotations

import json
import random
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from reliability_checks import check_recording_copy, check_run_folder, cli, decoded_frames

from pipeline_helpers import write_recording

pytestmark = pytest.mark.slow
SEED = 1313
KILLS = 10
BOX = "1:50,40,80,70"  # the moving square of pipeline_helpers.textured_frame, frame 0


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_recording(tmp_path_factory.mktemp("src") / "rec", 120)


def _kill_when_started(proc: subprocess.Popen[bytes], marker: Path, delay: float) -> bool:
    """SIGKILL ``proc`` ``delay`` s after ``marker`` appears; False if it finished first."""
    deadline = time.monotonic() + 300  # a loaded machine may take a minute to start the CLI
    while not marker.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    time.sleep(delay)
    finished = proc.poll() is not None
    if not finished:
        proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    return not finished


def _delays(n: int, hi: float) -> Iterator[float]:
    rng = random.Random(SEED)
    for _ in range(n):
        yield rng.uniform(0.0, hi)


class Kills:
    """Seeded kill moments in [0, hi]. A run that finished before its kill (the machine got faster than
    when the window was measured: others' load comes and goes) shrinks the window and earns another
    try, so ``n`` runs are killed mid-stream (at most 3n tries)."""

    def __init__(self, n: int, hi: float) -> None:
        self.n, self.hi, self.killed, self.tries = n, hi, 0, 0
        self._rng = random.Random(SEED)

    def __iter__(self) -> Iterator[tuple[int, float]]:
        while self.killed < self.n and self.tries < 3 * self.n:
            self.tries += 1
            yield self.tries - 1, self._rng.uniform(0.0, self.hi)

    def ran(self, killed: bool) -> None:
        self.killed += killed
        if not killed:
            self.hi = max(0.05, 0.6 * self.hi)


def _window(args: list[str], marker: Path) -> float:
    """Seconds from ``marker`` appearing to the end of an unkilled run: the kills are drawn inside it
    (scaled to the machine's speed, so every kill lands mid-stream whatever the load)."""
    proc = cli(*args)
    deadline = time.monotonic() + 300  # a loaded machine may take a minute to start the CLI
    while not marker.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    t0 = time.monotonic()
    proc.wait(timeout=120)
    return max(0.05, 0.9 * (time.monotonic() - t0))


def test_sigkill_record_always_leaves_a_replayable_recording(recording: Path, tmp_path: Path) -> None:
    counts = []
    hi = _window(
        ["record", "--source", str(recording), "--out", str(tmp_path / "w")], tmp_path / "w/frames.jsonl"
    )
    kills = Kills(KILLS, hi)
    for k, delay in kills:
        out = tmp_path / f"rec{k}"
        proc = cli("record", "--source", str(recording), "--out", str(out))
        kills.ran(_kill_when_started(proc, out / "frames.jsonl", delay))
        counts.append(check_recording_copy(out, recording))
    assert kills.killed >= KILLS, f"only {kills.killed} of {kills.tries} runs were killed mid-stream"
    assert len(set(counts)) > 3, counts  # the kills landed at different moments


def test_sigkill_run_keeps_every_finished_frame(recording: Path, tmp_path: Path) -> None:
    w = tmp_path / "w"
    hi = _window(
        ["run", "--source", str(recording), "--box", BOX, "--out", str(w), "--quiet"], w / "results.jsonl"
    )
    kills = Kills(KILLS, hi)
    for k, delay in kills:
        run = tmp_path / f"run{k}"
        video = run.parent / f"run{k}.mp4"
        proc = cli(
            "run",
            "--source",
            str(recording),
            "--box",
            BOX,
            "--out",
            str(run),
            "--video",
            str(video),
            "--quiet",
        )
        kills.ran(_kill_when_started(proc, run / "results.jsonl", delay))
        n, shown = check_run_folder(run), decoded_frames(video)
        assert shown >= n - 1  # each frame's video fragment is out when the next is muxed
        assert n >= shown - 1, (n, shown)  # a frame reaches the video once the one before is on disk
        assert proc.stderr is not None
        assert (run / "run.json").exists(), (k, delay, proc.returncode, proc.stderr.read()[-800:])
        info = json.loads((run / "run.json").read_text())
        if proc.returncode == -signal.SIGKILL and not info["complete"]:
            assert "running" in info["stop_reason"]
        elif proc.returncode == -signal.SIGKILL:  # killed while exiting, after the run had finished
            assert n == 120
    assert kills.killed >= KILLS, f"only {kills.killed} of {kills.tries} runs were killed mid-stream"


def test_sigkill_run_mpegts_video_loses_nothing(recording: Path, tmp_path: Path) -> None:
    for k, delay in enumerate(_delays(3, 1.5)):
        run, video = tmp_path / f"run{k}", tmp_path / f"run{k}.ts"
        proc = cli(
            "run",
            "--source",
            str(recording),
            "--box",
            BOX,
            "--out",
            str(run),
            "--video",
            str(video),
            "--quiet",
        )
        _kill_when_started(proc, run / "results.jsonl", delay)
        n, shown = check_run_folder(run), decoded_frames(video)
        assert shown >= n
        # The kill loses at most the frame in flight: every frame the video shows but one is on disk.
        assert n >= shown - 1, f"{shown} frames went out, only {n} are in results.jsonl"


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    mnt = tmp_path / "disk"
    mnt.mkdir()
    try:
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=400k", "tmpfs", str(mnt)], check=True, capture_output=True
        )
    except (OSError, subprocess.CalledProcessError) as err:
        pytest.skip(f"cannot mount a small tmpfs to fill (needs root / CAP_SYS_ADMIN): {err}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_full_disk_record_fails_loudly_and_stays_replayable(recording: Path, small_disk: Path) -> None:
    out = small_disk / "rec"
    proc = cli("record", "--source", str(recording), "--out", str(out))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert b"no space left" in err and b"Traceback" not in err
    n = check_recording_copy(out, recording)
    assert 0 < n < 120
    assert not list(out.rglob("*.tmp")), "a temporary file was left behind"
    meta = json.loads((out / "frames.jsonl").read_text().splitlines()[-1])  # strict, untorn last line
    assert meta["index"] == n - 1


def test_full_disk_run_fails_loudly_without_torn_lines(recording: Path, small_disk: Path) -> None:
    run = small_disk / "run"
    proc = cli(
        "run",
        "--source",
        str(recording),
        "--box",
        BOX,
        "--out",
        str(run),
        "--video",
        str(small_disk / "v.mp4"),
        "--quiet",
    )
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert b"no space left" in err and b"Traceback" not in err
    n = check_run_folder(run)
    assert 0 < n < 120
    assert decoded_frames(small_disk / "v.mp4") >= n - 1
    assert not list(run.rglob("*.tmp"))
    info = json.loads((run / "run.json").read_text())
    assert info["complete"] is False
