"""The CLI-wide error rule (#13): bad input is one line and exit 2, a failure during the run exit 1,
a run that stopped early says so (exit 1, run.json complete=false) unless bad frames are skipped
(--on-bad-frame skip, counted); --debug / STEREOTRACK_DEBUG=1 shows the traceback."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest
from reliability_checks import cli

from pipeline_helpers import write_recording
from stereotrack.cli import main

BOX = "1:50,40,80,70"


def _run(*argv: str) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(list(argv))
    return rc, err.getvalue()


@pytest.fixture
def corrupt_rec(tmp_path: Path) -> Path:
    rec = write_recording(tmp_path / "rec", 5)
    data = (rec / "left/000002.png").read_bytes()
    (rec / "left/000002.png").write_bytes(data[: len(data) // 4])  # truncated mid-stream
    return rec


def test_run_stopped_by_a_corrupt_frame_exits_1_and_run_json_says_why(
    corrupt_rec: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    rc, err = _run(
        "run", "--source", str(corrupt_rec), "--box", BOX, "--depth", "gt", "--out", str(out), "--quiet"
    )
    assert rc == 1 and "stopped early" in err and "000002" in err, err
    info = json.loads((out / "run.json").read_text())
    assert (
        info["complete"] is False
        and info["stop_reason"].startswith("source failed")
        and "000002" in info["stop_reason"]
    )
    assert len((out / "results.jsonl").read_text().splitlines()) == 2


def test_run_skipping_bad_frames_completes_and_counts_them(corrupt_rec: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    rc, err = _run(
        "run", "--source", str(corrupt_rec), "--box", BOX, "--depth", "gt", "--out", str(out), "--quiet",
        "--on-bad-frame", "skip",
    )  # fmt: skip
    assert rc == 0, err
    info = json.loads((out / "run.json").read_text())
    assert info["complete"] is True and info["summary"]["skipped"] == 1
    indices = [json.loads(x)["index"] for x in (out / "results.jsonl").read_text().splitlines()]
    assert indices == [0, 1, 3, 4]


def test_record_stopped_by_a_corrupt_frame_exits_1_skip_exits_0(corrupt_rec: Path, tmp_path: Path) -> None:
    rc, err = _run("record", "--source", str(corrupt_rec), "--out", str(tmp_path / "a"))
    assert rc == 1 and "source failed" in err and "2 frames before it are saved" in err, err
    rc, err = _run(
        "record", "--source", str(corrupt_rec), "--out", str(tmp_path / "b"), "--on-bad-frame", "skip"
    )
    assert rc == 0, err
    assert len((tmp_path / "b/frames.jsonl").read_text().splitlines()) == 4


def test_video_in_a_missing_folder_is_refused_before_the_run(tmp_path: Path) -> None:
    rec = write_recording(tmp_path / "rec", 2)
    video = tmp_path / "nonexistent/dir/x.mp4"
    rc, err = _run(
        "run", "--source", str(rec), "--box", BOX, "--depth", "gt", "--video", str(video), "--quiet"
    )
    assert rc == 2 and "does not exist" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "nonexistent").exists()


@pytest.mark.slow
def test_debug_shows_the_traceback_the_default_one_line(tmp_path: Path) -> None:
    rec = write_recording(tmp_path / "rec", 1)
    (rec / "camera.yaml").write_text("fx: .nan\n")
    plain = cli("record", "--source", str(rec), "--out", str(tmp_path / "o"))
    _, err = plain.communicate(timeout=120)
    assert plain.returncode == 2 and b"Traceback" not in err and len(err.strip().splitlines()) == 1, err
    debug = cli("--debug", "record", "--source", str(rec), "--out", str(tmp_path / "o2"))
    _, err = debug.communicate(timeout=120)
    assert debug.returncode != 0 and b"Traceback" in err and b"camera.yaml" in err


@pytest.mark.parametrize("command", ["run", "record"])
def test_out_folder_whose_parent_is_missing_is_refused(tmp_path: Path, command: str) -> None:
    rec = write_recording(tmp_path / "rec", 2)
    out = tmp_path / "missing/deeper/out"
    extra = ["--box", BOX, "--depth", "gt", "--quiet"] if command == "run" else []
    rc, err = _run(command, "--source", str(rec), "--out", str(out), *extra)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert str(tmp_path / "missing/deeper") in err and "does not exist" in err, err
    assert not (tmp_path / "missing").exists()  # nothing created outside the named folder


@pytest.mark.parametrize("command", ["run", "record"])
def test_out_folder_is_created_when_its_parent_exists(tmp_path: Path, command: str) -> None:
    rec = write_recording(tmp_path / "rec", 2)
    out = tmp_path / "new"
    extra = ["--box", BOX, "--depth", "gt", "--quiet"] if command == "run" else []
    rc, err = _run(command, "--source", str(rec), "--out", str(out), *extra)
    assert rc == 0, err
    assert (out / ("results.jsonl" if command == "run" else "frames.jsonl")).is_file()
