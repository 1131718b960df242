"""``--depth none``: mono operation end to end (run, eval seg, bench) with null 3-D fields."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline_helpers import gt_box_args
from stereotrack import registry
from stereotrack.camera import StereoCamera
from stereotrack.cli import main
from stereotrack.frame import StereoFrame
from stereotrack.sources import RecordingSource


def test_none_backend_measures_nothing() -> None:
    cam = StereoCamera.from_fov(32, 24, 30.0, 0.1)
    d = registry.create("depth", "none", cam)
    img = np.zeros((24, 32, 3), np.uint8)
    z = d.estimate(StereoFrame(left=img, right=img, camera=cam))
    assert z.shape == (24, 32) and z.dtype == np.float32 and np.isnan(z).all() and not z.flags.writeable
    assert d.measures_depth is False


@pytest.mark.slow
def test_depth_none_through_run_eval_and_bench(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = tmp_path / "apple"
    assert (
        main(["synth", "apple", "--out", str(rec), "--frames", "6", "--resolution", "320x180", "--quiet"])
        == 0
    )
    first = RecordingSource(rec)[0]
    boxes = gt_box_args(first)
    run = tmp_path / "run"
    args = [
        "run",
        "--source",
        str(rec),
        *boxes,
        "--depth",
        "none",
        "--refine",
        "auto",
        "--out",
        str(run),
        "--quiet",
    ]
    assert main(args) == 0
    lines = [json.loads(x) for x in (run / "results.jsonl").read_text().splitlines()]
    assert len(lines) == 6
    for line in lines:
        assert line["timings_ms"]["refine"] < 1.0  # refinement off: nothing to fit
        for obj in line["objects"]:
            assert obj["depth_median_m"] is None and obj["centroid_m"] == [None, None, None]
    capsys.readouterr()
    assert main(["eval", "seg", "--pred", str(run), "--gt", str(rec), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert len(result["per_object"]) == 2 and result["mean"]["iou"] > 0.7
    bench = ["bench", "--source", str(rec), "--depth", "none", "--refine", "none", "--resolutions", "320x180"]
    assert main([*bench, "--objects", "1", "--frames", "2", "--warmup", "0", "--json", "--quiet"]) == 0
    cells = json.loads(capsys.readouterr().out)["cells"]
    assert len(cells) == 1 and cells[0]["objects"] == 1 and cells[0]["fps_mean"] > 0
    assert cells[0]["stage_ms"]["refine"] < 1.0
