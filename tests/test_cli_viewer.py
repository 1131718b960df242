"""run's viewer choices, the frame cap for smoke tests, eval seg's matching flag: through the real CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stereotrack.cli import main

pytest.importorskip("pybullet")


def test_viewer_without_display_writes_rrd_next_to_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("rerun")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("stereotrack.sinks.rerun_sink.sys.platform", "linux")
    out = tmp_path / "run"
    code = main(
        [
            "run",
            "--source",
            "synth:apple",
            "--frames",
            "2",
            "--resolution",
            "320x180",
            "--box",
            "1:140,75,165,100",
            "--viewer",
            "rerun",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    err = capsys.readouterr().err
    warning = [line for line in err.splitlines() if "warning" in line]
    assert len(warning) == 1 and "no display" in warning[0] and str(out / "viewer.rrd") in warning[0]
    chunk_reader = pytest.importorskip("rerun.chunk")
    chunks = list(chunk_reader.RrdReader(out / "viewer.rrd").stream())
    images = [c for c in chunks if str(c.entity_path) == "/world/camera/image"]
    assert sum(c.num_rows for c in images) == 2


def test_unknown_viewer_is_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["run", "--source", "synth:apple", "--box", "1:1,1,5,5", "--viewer", "rerun2"])
    assert e.value.code == 2
    assert "--viewer 'rerun2': choose one of none, window, rerun" in capsys.readouterr().err


def test_max_frames_env_caps_synth_and_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("STEREOTRACK_MAX_FRAMES", "2")
    rec = tmp_path / "rec"
    assert main(["synth", "apple", "--out", str(rec), "--resolution", "160x90", "--quiet"]) == 0
    assert len(list((rec / "left").glob("*.png"))) == 2  # not the default 20
    run = tmp_path / "run"
    assert main(["run", "--source", str(rec), "--box", "1:70,37,83,50", "--out", str(run), "--quiet"]) == 0
    lines = (run / "results.jsonl").read_text().splitlines()
    assert len(lines) == 2
    monkeypatch.setenv("STEREOTRACK_MAX_FRAMES", "zero")
    with pytest.raises(SystemExit):
        main(["synth", "apple", "--out", str(tmp_path / "x")])


def test_eval_seg_match_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from stereotrack.sources.recording import write_uint16

    a = np.zeros((20, 20), np.uint16)
    a[2:8, 2:8] = 1
    for sub, obj in (("rec/gt/masks", 1), ("run/masks", 3)):
        (tmp_path / sub).mkdir(parents=True)
        write_uint16(tmp_path / sub / "000000.png", (a > 0).astype(np.uint16) * obj)
    base = ["eval", "seg", "--pred", str(tmp_path / "run"), "--gt", str(tmp_path / "rec"), "--json"]
    assert main(base) == 0
    import json

    assert json.loads(capsys.readouterr().out)["mean"]["iou"] == 1.0
    assert main([*base, "--match", "id"]) == 0
    assert json.loads(capsys.readouterr().out)["mean"]["iou"] == 0.0


def test_table_and_log_outputs_need_an_existing_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--md/--csv/--plot/--rrd never create folders outside what the user named, nor follow a symlink."""
    from stereotrack.sources.recording import write_uint16

    a = np.zeros((20, 20), np.uint16)
    a[2:8, 2:8] = 1
    for sub in ("rec/gt/masks", "run/masks"):
        (tmp_path / sub).mkdir(parents=True)
        write_uint16(tmp_path / sub / "000000.png", a)
    base = ["eval", "seg", "--pred", str(tmp_path / "run"), "--gt", str(tmp_path / "rec")]
    missing = tmp_path / "no" / "such" / "t.md"
    assert main([*base, "--md", str(missing)]) == 2
    assert f"folder {missing.parent} does not exist" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()
    target = tmp_path / "elsewhere.md"
    target.write_text("keep me")
    (tmp_path / "link.md").symlink_to(target)
    assert main([*base, "--md", str(tmp_path / "link.md")]) != 0
    assert "symlink" in capsys.readouterr().err and target.read_text() == "keep me"
    assert main([*base, "--md", str(tmp_path / "t.md")]) == 0 and (tmp_path / "t.md").is_file()
    code = main(
        [
            "run",
            "--source",
            "synth:apple",
            "--frames",
            "1",
            "--resolution",
            "160x90",
            "--box",
            "1:70,37,83,50",
            "--viewer",
            f"rerun:{tmp_path / 'none' / 'x.rrd'}",
            "--quiet",
        ]
    )
    assert code == 2 and "does not exist" in capsys.readouterr().err
