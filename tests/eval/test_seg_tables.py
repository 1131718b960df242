"""eval seg: keyframe selection, several runs side by side, per-case tables (thesis Table 5.1)."""

from __future__ import annotations

import contextlib
import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from stereotrack.cli import main
from stereotrack.eval import boundary_iou, iou
from stereotrack.eval.seg import evaluate_segmentation
from stereotrack.eval.seg_cases import SegCase, cases_csv, evaluate_cases, format_cases_markdown, plot_cases
from stereotrack.eval.selection import keyframes
from stereotrack.sources.recording import write_uint16

H, W = 60, 80


def square(y: int, x: int, size: int = 16) -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[y : y + size, x : x + size] = True
    return m


def write(folder: Path, masks: dict[int, dict[int, np.ndarray]]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for index, objs in masks.items():
        img = np.zeros((H, W), np.uint16)
        for obj, m in objs.items():
            img[m] = obj
        write_uint16(folder / f"{index:06d}.png", img)


def make_case(
    root: Path, name: str, shifts: dict[str, dict[int, int]], flagged: list[int]
) -> tuple[Path, dict]:
    """GT: one object in frames 0..5; runs: the object shifted by shifts[run][frame] px; keyframe flags."""
    gt = root / name / "gt"
    obj = square(20, 20)
    write(gt / "gt/masks", {t: {1: obj} for t in range(6)})
    (gt / "gt/objects.json").write_text(json.dumps({"1": {"label": name}}))
    lines = [
        json.dumps({"index": t, "timestamp": t / 30, **({"keyframe": True} if t in flagged else {})})
        for t in range(6)
    ]
    (gt / "frames.jsonl").write_text("\n".join(lines) + "\n")
    runs = {}
    for run, per_frame in shifts.items():
        folder = root / name / run
        write(folder / "masks", {t: {1: np.roll(obj, per_frame.get(t, 0), axis=1)} for t in range(6)})
        runs[run] = folder
    return gt, runs


def expected(shifts: dict[int, int], frames: list[int]) -> tuple[float, float]:
    obj = square(20, 20)
    ious = [iou(np.roll(obj, shifts.get(t, 0), axis=1), obj) for t in frames]
    bious = [boundary_iou(np.roll(obj, shifts.get(t, 0), axis=1), obj) for t in frames]
    return float(np.mean(ious)), float(np.mean(bious))


SHIFTS = {
    "apple": {"720p": {0: 4, 2: 4, 4: 4}, "1080p": {0: 1, 2: 2}},
    "bottle": {"720p": {1: 6, 3: 6}, "1080p": {3: 3}},
}
FLAGS = {"apple": [0, 2, 4], "bottle": [1, 3]}


@pytest.fixture
def cases(tmp_path: Path) -> list[tuple[str, Path, dict]]:
    return [(name, *make_case(tmp_path, name, SHIFTS[name], FLAGS[name])) for name in SHIFTS]


def test_keyframes_from_frames_jsonl(cases: list) -> None:
    name, gt, runs = cases[0]
    assert keyframes(gt) == [0, 2, 4]
    r = evaluate_segmentation(runs["720p"], gt, frames="keyframes")
    assert r["frames"] == [0, 2, 4]
    assert r["mean"]["iou"] == pytest.approx(expected(SHIFTS[name]["720p"], [0, 2, 4])[0])
    assert r["mean"]["iou"] < evaluate_segmentation(runs["720p"], gt)["mean"]["iou"]  # the flags matter


def test_keyframes_custom_flag_and_errors(tmp_path: Path, cases: list) -> None:
    _, gt, runs = cases[0]
    with pytest.raises(ValueError, match='flagged "annotated"'):
        evaluate_segmentation(runs["720p"], gt, frames="keyframes:annotated")
    with pytest.raises(FileNotFoundError, match=r"frames\.jsonl"):
        keyframes(tmp_path)


def test_two_runs_per_case_table(cases: list) -> None:
    seg_cases = [SegCase(name, gt, {k: runs[k] for k in ("720p", "1080p")}) for name, gt, runs in cases]
    table = evaluate_cases(seg_cases, frames="keyframes")
    assert table["runs"] == ["720p", "1080p"]
    for row, (name, _, _) in zip(table["cases"], cases, strict=True):
        assert row["case"] == name
        for run in ("720p", "1080p"):
            want_iou, want_biou = expected(SHIFTS[name][run], FLAGS[name])
            assert row["runs"][run]["iou"] == pytest.approx(want_iou)
            assert row["runs"][run]["biou"] == pytest.approx(want_biou)
            assert row["runs"][run]["frames"] == len(FLAGS[name])
    # 1080p is shifted less in every case: better in every cell and in the mean row.
    for metric in ("iou", "biou"):
        assert table["mean"]["1080p"][metric] > table["mean"]["720p"][metric]
        assert table["mean"]["720p"][metric] == pytest.approx(
            np.mean([row["runs"]["720p"][metric] for row in table["cases"]])
        )
    md = format_cases_markdown(table).splitlines()
    assert md[0] == "| case | IoU 720p | IoU 1080p | BIoU 720p | BIoU 1080p | frames |"
    assert md[2].startswith("| apple | ") and md[-1].startswith("| **mean** |")
    rows = list(csv.reader(io.StringIO(cases_csv(table))))
    assert rows[0][:3] == ["case", "IoU 720p", "IoU 1080p"]
    assert float(rows[1][1]) == pytest.approx(table["cases"][0]["runs"]["720p"]["iou"], abs=1e-6)
    assert rows[-1][0] == "mean"


def test_cli_cases_with_own_gt_and_files(cases: list, tmp_path: Path) -> None:
    (name_a, gt_a, runs_a), (name_b, gt_b, runs_b) = cases
    md, csv_path, png = tmp_path / "t.md", tmp_path / "t.csv", tmp_path / "t.png"
    argv = [
        "eval",
        "seg",
        "--case",
        name_a,
        str(gt_a),
        str(runs_a["720p"]),
        f"{runs_a['1080p']}@{gt_a}",
        "--case",
        name_b,
        str(gt_b),
        str(runs_b["720p"]),
        str(runs_b["1080p"]),
        "--names",
        "720p,1080p",
        "--frames",
        "keyframes",
        "--md",
        str(md),
        "--csv",
        str(csv_path),
        "--plot",
        str(png),
        "--json",
    ]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(argv) == 0
    data = json.loads(buf.getvalue())
    assert [c["case"] for c in data["cases"]] == ["apple", "bottle"]
    assert data["cases"][0]["runs"]["1080p"]["gt"] == str(gt_a)
    assert "| apple |" in md.read_text() and csv_path.read_text().startswith("case,")
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_cli_single_run_json_keys_unchanged(cases: list) -> None:
    _, gt, runs = cases[0]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["eval", "seg", "--pred", str(runs["720p"]), "--gt", str(gt), "--json"]) == 0
    data = json.loads(buf.getvalue())
    assert {"per_object", "mean", "frames", "skipped", "extra_pred_ids"} <= set(data)
    assert data["per_object"][0]["id"] == 1 and data["frames"] == list(range(6))


def test_cli_two_runs_one_gt(cases: list) -> None:
    _, gt, runs = cases[0]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["eval", "seg", "--pred", str(runs["720p"]), str(runs["1080p"]), "--gt", str(gt)]) == 0
    out = buf.getvalue()
    assert "IoU 720p" in out and "IoU 1080p" in out  # run names default to the folder names


def test_plot_cases(cases: list, tmp_path: Path) -> None:
    table = evaluate_cases([SegCase(n, g, r) for n, g, r in cases])
    assert plot_cases(table, tmp_path / "p.png").stat().st_size > 3000


def test_only_scores_the_targets(tmp_path: Path) -> None:
    # GT: an apple (1) and a banana (2); the run tracked only the apple (as with --text "apple.").
    apple, banana = square(5, 5), square(30, 40)
    write(tmp_path / "rec/gt/masks", {t: {1: apple, 2: banana} for t in range(3)})
    (tmp_path / "rec/gt/objects.json").write_text(
        json.dumps({"1": {"label": "apple"}, "2": {"label": "banana"}})
    )
    write(tmp_path / "run/masks", {t: {1: apple} for t in range(3)})
    everything = evaluate_segmentation(tmp_path / "run", tmp_path / "rec")
    assert everything["mean"]["iou"] == pytest.approx(0.5)  # the untracked banana scores 0
    for only in (["apple"], [1]):
        r = evaluate_segmentation(tmp_path / "run", tmp_path / "rec", only=only)
        assert [o["id"] for o in r["per_object"]] == [1] and r["mean"]["iou"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="no GT object"):
        evaluate_segmentation(tmp_path / "run", tmp_path / "rec", only=["cup"])
