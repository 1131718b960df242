"""Text prompts number objects in detection order: eval seg must still score every target object."""

from __future__ import annotations

from pathlib import Path

import pytest

from stereotrack.cli import main
from stereotrack.eval.seg import evaluate_segmentation

pytest.importorskip("pybullet")


@pytest.mark.slow
def test_text_prompt_fruit3_scores_every_apple(tmp_path: Path) -> None:
    """fruit-3: three apples and a banana bunch from the start, a fourth apple rolls in later and gets
    the next free id (4: the banana bunch's GT id). Overlap matching scores every GT apple."""
    rec, run = tmp_path / "fruit-3", tmp_path / "run"
    assert (
        main(["synth", "fruit-3", "--out", str(rec), "--frames", "12", "--resolution", "320x180", "--quiet"])
        == 0
    )
    code = main(
        [
            "run",
            "--source",
            str(rec),
            "--text",
            "apple.",
            "--detector",
            "oracle",
            "--redetect-every",
            "2",
            "--out",
            str(run),
            "--quiet",
        ]
    )
    assert code == 0
    r = evaluate_segmentation(run, rec, only=["apple"])
    from stereotrack.eval.selection import read_labels

    gt_apples = sorted(i for i, name in read_labels(rec).items() if name == "apple")
    assert [o["id"] for o in r["per_object"]] == gt_apples and len(gt_apples) == 4
    assert all(o["iou"] > 0.5 for o in r["per_object"]), r["per_object"]
    late = max(gt_apples)
    assert r["assignment"][str(4)] == late  # predicted id 4 is the late apple, not GT 4 (the bunch)
    by_id = evaluate_segmentation(run, rec, only=["apple"], match="id")
    assert {o["id"]: o["iou"] for o in by_id["per_object"]}[late] < 0.05  # what scoring by id did
