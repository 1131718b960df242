import argparse
import json

import numpy as np
import pytest

from pipeline_helpers import gt_box_args
from stereotrack.cli import main, parse_prompts
from stereotrack.sources import RecordingSource


def test_parse_prompts_ids_and_grouping() -> None:
    specs = parse_prompts(["10,20,30,40", "2:1,2,3,4"], ["5,6", "7:8,9", "7:10,11,0"])
    by_id = {s.obj_id: s for s in specs}
    # no-id prompts take 1, 3, ... skipping the explicit 2 and 7
    assert sorted(by_id) == [1, 2, 3, 7]
    assert by_id[1].box == (10, 20, 30, 40) and by_id[2].box == (1, 2, 3, 4)
    assert by_id[3].points == ((5, 6),) and by_id[3].labels == (1,)
    assert by_id[7].points == ((8, 9), (10, 11)) and by_id[7].labels == (1, 0)


@pytest.mark.parametrize(
    ("boxes", "points", "message"),
    [
        (["1,2,3"], [], "4 numbers"),
        (["a:1,2,3,4"], [], "integer"),
        ([], ["1"], "x,y"),
        (["1,2,x,4"], [], "numbers"),
    ],
)
def test_parse_prompts_errors(boxes: list[str], points: list[str], message: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=message):
        parse_prompts(boxes, points)


def test_synth_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synth", "--list"]) == 0
    names = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    expected = [
        "apple",
        "bottle",
        "controller-dark",
        "cup-dark",
        "fruit-1",
        "fruit-2",
        "fruit-3",
        "occlusion",
    ]
    assert set(expected) <= set(names)


def test_run_needs_a_prompt(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--source", "synth:apple"]) == 2
    assert "--box" in capsys.readouterr().err


@pytest.mark.slow
def test_synth_run_eval_end_to_end(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = tmp_path / "apple"
    # 10 frames: the approach from 0.9 to 0.3 m then moves 6 cm per frame (4 frames would be 20 cm)
    synth = ["synth", "apple", "--out", str(rec), "--frames", "10", "--resolution", "320x180", "--quiet"]
    assert main(synth) == 0
    first = RecordingSource(rec)[0]
    boxes = gt_box_args(first)
    run = tmp_path / "run"
    args = ["run", "--source", str(rec), *boxes, "--out", str(run), "--video", str(run / "a.mp4"), "--quiet"]
    assert main(args) == 0
    assert (run / "a.mp4").stat().st_size > 0 and len((run / "results.jsonl").read_text().splitlines()) == 10
    capsys.readouterr()
    assert main(["eval", "seg", "--pred", str(run), "--gt", str(rec), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert len(result["per_object"]) == 2 and result["mean"]["iou"] > 0.8
    # a box outside the image is refused with a message that names it (one sticking out is clipped)
    assert main(["run", "--source", str(rec), "--box", "1:330,10,400,50", "--quiet"]) == 2  # bad input
    assert "lies outside the 320x180 image" in capsys.readouterr().err


def test_record_replays_any_source(tmp_path) -> None:
    from pipeline_helpers import write_recording

    src = write_recording(tmp_path / "src", 5)
    out = tmp_path / "copy"
    assert main(["record", "--source", str(src), "--out", str(out), "--frames", "3"]) == 0
    a, b = RecordingSource(src), RecordingSource(out)
    assert len(b) == 3 and b.camera == a.camera
    np.testing.assert_array_equal(a[2].left, b[2].left)
    np.testing.assert_array_equal(a[2].right, b[2].right)
