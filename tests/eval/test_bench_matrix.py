"""stereotrack bench on a tiny matrix (classical tracker, 320x180, 3 frames per cell)."""

from __future__ import annotations

import contextlib
import csv
import io
import json
from pathlib import Path

import pytest

pytest.importorskip("pybullet")

from stereotrack.cli import main
from stereotrack.eval.bench import (
    BenchConfig,
    bench_csv,
    format_bench_markdown,
    load_bench_frames,
    prompt_boxes,
    run_bench,
)


@pytest.fixture(scope="module")
def tiny() -> dict:
    cfg = BenchConfig(
        refine=("none", "auto"), resolutions=((320, 180), (256, 144)), objects=(1, 2), frames=2, warmup=1
    )
    return run_bench(cfg)


def test_matrix_shape(tiny: dict) -> None:
    cells = tiny["cells"]
    assert len(cells) == 2 * 2 * 2
    assert {(c["resolution"], c["refine"], c["objects"]) for c in cells} == {
        (r, f, o) for r in ("320x180", "256x144") for f in ("none", "auto") for o in (1, 2)
    }
    for c in cells:
        assert c["frames"] == 2  # warm-up frame excluded
        assert c["fps_mean"] > 0 and c["fps_std"] >= 0 and c["fps_min"] <= c["fps_max"]
        assert {"depth", "track", "refine", "3d", "total", "frame"} <= set(c["stage_ms"])
        assert c["fps_mean"] == pytest.approx(1000 / c["stage_ms"]["frame"])
        assert 0 <= c["tracked"] <= c["objects"]  # how well it tracks is not what the bench measures
    none = [c for c in cells if c["refine"] == "none"]
    assert all(c["stage_ms"]["refine"] < 1.0 for c in none)  # no refinement: (almost) no time
    assert tiny["tracker"] == "classical" and tiny["warmup"] == 1 and "n/a" in tiny["weights"]


def test_tables(tiny: dict) -> None:
    md = format_bench_markdown(tiny)
    assert "| resolution | refinement | 1 object (FPS) | 2 objects (FPS) |" in md
    assert "| 320x180 | auto |" in md and "Per-stage mean ms" in md
    rows = list(csv.DictReader(io.StringIO(bench_csv(tiny))))
    assert len(rows) == 8 and float(rows[0]["fps_mean"]) == pytest.approx(
        tiny["cells"][0]["fps_mean"], rel=1e-3
    )


def test_cli_json(tmp_path: Path) -> None:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(
            [
                "bench",
                "--refine",
                "plane",
                "--resolutions",
                "256x144",
                "--objects",
                "1",
                "--frames",
                "2",
                "--warmup",
                "1",
                "--quiet",
                "--json",
                "--csv",
                str(tmp_path / "b.csv"),
                "--plot",
                str(tmp_path / "b.png"),
            ]
        )
    assert rc == 0
    data = json.loads(buf.getvalue())
    cell = data["cells"][0]
    assert set(cell) >= {"refine", "resolution", "objects", "fps_mean", "fps_std", "stage_ms"}
    assert (cell["refine"], cell["resolution"], cell["objects"]) == ("plane", "256x144", 1)
    assert (tmp_path / "b.png").read_bytes()[:4] == b"\x89PNG"


def test_prompts_are_the_largest_gt_objects() -> None:
    frames = load_bench_frames(BenchConfig(resolutions=((256, 144),), frames=1, warmup=0))
    boxes = prompt_boxes(frames[0], 3)
    masks = frames[0].gt.masks
    areas = {i: int((masks == i).sum()) for i, _ in boxes}
    others = [int((masks == i).sum()) for i in set(masks.ravel().tolist()) - {0, *areas}]
    assert len(boxes) == 3 and min(areas.values()) >= max(others, default=0)
    with pytest.raises(ValueError, match="first frame shows"):
        prompt_boxes(frames[0], 9)


def test_config_errors() -> None:
    with pytest.raises(ValueError, match=r"unknown refiner backend .ransac."):
        BenchConfig(refine=("ransac",))
    with pytest.raises(ValueError, match=">= 1"):
        BenchConfig(objects=(0,))
