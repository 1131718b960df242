"""evaluate_segmentation on small mask folders written in tmp_path."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stereotrack.eval import boundary_iou, iou, j_and_f
from stereotrack.eval.seg import evaluate_segmentation, format_seg_table
from stereotrack.eval.selection import select_frames
from stereotrack.sources.recording import write_uint16

H, W = 60, 80


def square(y: int, x: int, size: int = 14) -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[y : y + size, x : x + size] = True
    return m


def write_masks(folder: Path, frames: dict[int, dict[int, np.ndarray]]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for index, objects in frames.items():
        img = np.zeros((H, W), np.uint16)
        for obj, m in objects.items():
            img[m] = obj
        write_uint16(folder / f"{index:06d}.png", img)


@pytest.fixture
def folders(tmp_path: Path) -> tuple[Path, Path, dict]:
    """GT recording with frames 0..4 and a run folder with frames 0..3.

    GT: apple (1) in every frame; banana (2) in every frame; cup (4) enters at frame 3.
    Pred: apple exact; banana exact in 0, 1, lost in 2, shifted 3 px in 3; cup "found" in frame 1 before
    it is there (a false positive) and exact in frame 3; id 9 is a spurious track in frame 1.
    """
    gt_root, run = tmp_path / "rec", tmp_path / "run"
    apple, banana, cup = square(5, 5), square(30, 40), square(40, 5, 10)
    banana_shift = np.roll(banana, 3, axis=1)
    gt = {t: {1: apple, 2: banana, **({4: cup} if t >= 3 else {})} for t in range(5)}
    write_masks(gt_root / "gt/masks", gt)
    (gt_root / "gt/objects.json").write_text(
        json.dumps({"1": {"label": "apple"}, "2": {"label": "banana"}, "4": {"label": "cup"}})
    )
    pred = {0: {1: apple, 2: banana}, 1: {1: apple, 2: banana, 4: cup, 9: square(40, 60, 5)}, 2: {1: apple}}
    pred[3] = {1: apple, 2: banana_shift, 4: cup}
    write_masks(run / "masks", pred)
    shifted = {"iou": iou(banana_shift, banana), "biou": boundary_iou(banana_shift, banana)}
    shifted["j_and_f"] = j_and_f(banana_shift, banana)
    return run, gt_root, shifted


def test_objects_matched_by_id_with_labels(folders: tuple[Path, Path, dict]) -> None:
    run, gt_root, shifted = folders
    r = evaluate_segmentation(run, gt_root)
    assert r["frames"] == [0, 1, 2, 3]  # frame 4 has no prediction: skipped and reported
    assert r["skipped"] == {"missing_in_pred": [4], "missing_in_gt": []}
    assert r["extra_pred_ids"] == [9]
    by_id = {o["id"]: o for o in r["per_object"]}
    assert sorted(by_id) == [1, 2, 4]
    assert [by_id[i]["label"] for i in (1, 2, 4)] == ["apple", "banana", "cup"]
    assert by_id[1]["iou"] == by_id[1]["biou"] == by_id[1]["j_and_f"] == 1.0 and by_id[1]["frames"] == 4
    # banana: frames 0, 1 perfect, frame 2 lost (0 on every metric), frame 3 shifted.
    for k in ("iou", "biou", "j_and_f"):
        assert by_id[2][k] == pytest.approx((1 + 1 + 0 + shifted[k]) / 4)
    assert 0 < shifted["iou"] < 1 and shifted["biou"] < shifted["iou"]
    # cup: frame 1 (predicted before it appears: 0) and frame 3 (exact: 1); frames 0 and 2 have it on
    # neither side and do not count.
    assert by_id[4]["frames"] == 2 and by_id[4]["iou"] == 0.5 and by_id[4]["j_and_f"] == 0.5
    for k in ("iou", "biou", "j_and_f"):
        assert r["mean"][k] == pytest.approx(np.mean([by_id[i][k] for i in (1, 2, 4)]))
    json.dumps(r, allow_nan=False)  # JSON-able, no NaN
    table = format_seg_table(r)
    assert "| 2 | banana | 4 |" in table and "**mean**" in table and "[9]" in table


def test_frame_selection(folders: tuple[Path, Path, dict]) -> None:
    run, gt_root, shifted = folders
    r = evaluate_segmentation(run, gt_root, frames="every:2")
    assert r["frames"] == [0, 2]
    banana = next(o for o in r["per_object"] if o["id"] == 2)
    assert banana["iou"] == pytest.approx(0.5) and banana["frames"] == 2
    assert [o["id"] for o in r["per_object"]] == [1, 2]  # the cup is in no evaluated GT frame
    assert evaluate_segmentation(run, gt_root, frames="list:1,3")["frames"] == [1, 3]
    r = evaluate_segmentation(run, gt_root, frames="1,3")
    assert r["frames"] == [1, 3]
    assert next(o for o in r["per_object"] if o["id"] == 2)["iou"] == pytest.approx((1 + shifted["iou"]) / 2)
    assert evaluate_segmentation(run, gt_root, frames=[3])["frames"] == [3]
    with pytest.raises(ValueError, match=r"frames \[4\] are not in .*run/masks"):
        evaluate_segmentation(run, gt_root, frames="3,4")
    with pytest.raises(ValueError, match="every:N"):
        evaluate_segmentation(run, gt_root, frames="every:0")
    with pytest.raises(ValueError, match="comma-separated"):
        evaluate_segmentation(run, gt_root, frames="first")


def test_select_frames_every_n_counts_common_frames() -> None:
    frames, skipped = select_frames([0, 1, 2, 3, 5, 6, 7], range(0, 8), "every:3")
    assert frames == [0, 3, 7] and skipped["missing_in_pred"] == [4]


def test_folder_resolution_prefers_masks_for_pred_and_gt_masks_for_gt(tmp_path: Path) -> None:
    # One folder with both: evaluating it against itself compares masks/ (pred) with gt/masks/ (GT).
    root = tmp_path / "both"
    write_masks(root / "gt/masks", {0: {1: square(5, 5)}})
    write_masks(root / "masks", {0: {1: square(5, 9)}})
    r = evaluate_segmentation(root, root)
    assert r["per_object"][0]["iou"] == pytest.approx(iou(square(5, 9), square(5, 5)))
    assert r["per_object"][0]["label"] is None  # no objects.json
    # A recording as prediction (only gt/masks): scores 1 against itself.
    gt_only = tmp_path / "rec"
    write_masks(gt_only / "gt/masks", {0: {1: square(5, 5)}, 1: {1: square(6, 6)}})
    assert evaluate_segmentation(gt_only, gt_only)["mean"]["iou"] == 1.0


def test_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="prediction folder not found"):
        evaluate_segmentation(tmp_path / "nope", tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match=r"neither masks/ nor gt/masks/.*stereotrack run --out"):
        evaluate_segmentation(empty, empty)
    a, b = tmp_path / "a", tmp_path / "b"
    write_masks(a / "masks", {0: {1: square(5, 5)}})
    write_masks(b / "gt/masks", {5: {1: square(5, 5)}})
    with pytest.raises(ValueError, match="no frame is in both"):
        evaluate_segmentation(a, b)
    small = tmp_path / "small" / "masks"
    small.mkdir(parents=True)
    write_uint16(small / "000005.png", np.zeros((30, 40), np.uint16))
    with pytest.raises(ValueError, match=r"000005.png is 40x30 .* 80x60"):
        evaluate_segmentation(small.parent, b)


def test_no_objects_gives_null_means(tmp_path: Path) -> None:
    write_masks(tmp_path / "gt/masks", {0: {}})
    write_masks(tmp_path / "masks", {0: {3: square(1, 1)}})
    r = evaluate_segmentation(tmp_path, tmp_path)
    assert r["per_object"] == [] and r["mean"]["iou"] is None and r["extra_pred_ids"] == [3]
    assert "- |" in format_seg_table(r)


def _relabelled(src: Path, dst: Path, mapping: dict[int, int]) -> None:
    from stereotrack.sources.recording import read_uint16

    dst.mkdir(parents=True)
    for png in sorted(src.glob("*.png")):
        img = read_uint16(png)
        out = np.zeros_like(img)
        for old, new in mapping.items():
            out[img == old] = new
        write_uint16(dst / png.name, out)


def test_permuted_ids_score_like_gt_ids(folders: tuple[Path, Path, dict], tmp_path: Path) -> None:
    """A run whose ids are a permutation of GT's scores exactly as the run with GT ids (overlap match)."""
    run, gt_root, _ = folders
    permuted = tmp_path / "permuted"
    _relabelled(run / "masks", permuted / "masks", {1: 7, 2: 1, 4: 2, 9: 4})
    ref = evaluate_segmentation(run, gt_root, match="id")
    got = evaluate_segmentation(permuted, gt_root)
    assert got["assignment"] == {"1": 2, "2": 4, "7": 1}
    assert got["per_object"] == ref["per_object"]
    assert got["mean"] == ref["mean"]
    assert got["extra_pred_ids"] == [4]  # the spurious track, under its own (predicted) id
    by_id = evaluate_segmentation(permuted, gt_root, match="id")
    assert by_id["mean"]["iou"] < ref["mean"]["iou"] - 0.3  # scoring by number would be wrong


def test_overlap_match_leaves_misses_and_false_positives(tmp_path: Path) -> None:
    """One prediction, two GT objects: the prediction goes to the one it overlaps; the other is a miss."""
    a, b = square(5, 5), square(30, 40)
    write_masks(tmp_path / "rec/gt/masks", {t: {1: a, 2: b} for t in range(3)})
    far = square(45, 2, 6)  # overlaps neither GT object
    write_masks(tmp_path / "run/masks", {t: {5: np.roll(b, 1, axis=0), 6: far} for t in range(3)})
    r = evaluate_segmentation(tmp_path / "run", tmp_path / "rec")
    assert r["assignment"] == {"5": 2}
    scores = {o["id"]: o["iou"] for o in r["per_object"]}
    assert scores[1] == 0.0
    assert scores[2] == pytest.approx(iou(np.roll(b, 1, axis=0), b))
    assert r["extra_pred_ids"] == [6]


def test_unknown_match_mode_is_refused(folders: tuple[Path, Path, dict]) -> None:
    run, gt_root, _ = folders
    with pytest.raises(ValueError, match="match='name'"):
        evaluate_segmentation(run, gt_root, match="name")
