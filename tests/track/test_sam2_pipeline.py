"""The SAM2 engine inside the real pipeline and CLI (tiny random model: wiring, not accuracy)."""

import json
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")

from pipeline_helpers import write_recording
from stereotrack.cli import main
from stereotrack.sinks.recorder import read_results, rle_to_mask


def test_cli_run_with_sam2_tracker(tiny_model_dir: Path, tmp_path: Path) -> None:
    rec = write_recording(tmp_path / "rec", 4)
    out = tmp_path / "run"
    args = ["run", "--source", str(rec), "--tracker", "sam2", "--model", str(tiny_model_dir)]
    args += ["--box", "1:50,40,80,70", "--point", "2:120,90", "--out", str(out), "--quiet"]
    assert main(args) == 0
    lines = read_results(out)
    assert [line["index"] for line in lines] == [0, 1, 2, 3]
    for line in lines:
        assert [o["id"] for o in line["objects"]] == [1, 2]
        assert rle_to_mask(line["objects"][0]["mask_rle"]).shape == (120, 160)  # full resolution
        assert line["timings_ms"]["track"] > 0
    assert json.loads((out / "run.json").read_text())["config"]["tracker"] == "sam2"


def test_missing_local_model_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = write_recording(tmp_path / "rec", 1)
    missing = tmp_path / "no-such-model"
    assert (
        main(
            [
                "run",
                "--source",
                str(rec),
                "--tracker",
                "sam2",
                "--model",
                str(missing),
                "--box",
                "1:50,40,80,70",
            ]
        )
        == 2  # bad input (a --model folder that does not exist)
    )
    assert str(missing) in capsys.readouterr().err


@pytest.fixture
def built_trackers(monkeypatch: pytest.MonkeyPatch) -> list:
    """Every Sam2Tracker constructed during the test, to check what the CLI / bench configured."""
    from stereotrack.track.sam2 import Sam2Tracker

    built: list[Sam2Tracker] = []
    init = Sam2Tracker.__init__

    def spy(self: Sam2Tracker, *args: object, **kwargs: object) -> None:
        init(self, *args, **kwargs)  # type: ignore[arg-type]
        built.append(self)

    monkeypatch.setattr(Sam2Tracker, "__init__", spy)
    return built


def test_cli_sam2_speed_options_reach_the_tracker(
    tiny_model_dir: Path, tmp_path: Path, built_trackers: list
) -> None:
    import torch

    rec = write_recording(tmp_path / "rec", 2)
    out = tmp_path / "run"
    args = ["run", "--source", str(rec), "--tracker", "sam2", "--model", str(tiny_model_dir), "--quiet"]
    args += ["--box", "1:50,40,80,70", "--out", str(out), "--image-size", "64", "--precision", "bf16"]
    args += ["--num-recent", "2"]
    assert main(args) == 0
    (tr,) = built_trackers
    assert tr.image_size == 64 and tr.autocast_dtype == torch.bfloat16 and tr.rule.num_recent == 2
    saved = json.loads((out / "run.json").read_text())["config"]["sam2"]
    assert saved == {
        "model": str(tiny_model_dir),
        "image_size": 64,
        "precision": "bf16",
        "compile": False,
        "num_recent": 2,
        "min_iou": 0.5,
    }


def test_cli_bad_sam2_option_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = write_recording(tmp_path / "rec", 1)
    args = ["run", "--source", str(rec), "--tracker", "sam2", "--box", "1:50,40,80,70", "--image-size", "100"]
    with pytest.raises(SystemExit) as exit_:  # the generated flag's range check: argparse's usage + one line
        main(args)
    assert exit_.value.code == 2  # bad input
    assert "multiple of 32" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_runs_sam2_with_its_settings(tiny_model_dir: Path, built_trackers: list) -> None:
    pytest.importorskip("pybullet")
    import torch

    from stereotrack.eval.bench import BenchConfig, run_bench
    from stereotrack.track.sam2_settings import Sam2Settings

    settings = Sam2Settings(model=str(tiny_model_dir), image_size=64, precision="bf16", num_recent=2)
    cfg = BenchConfig(
        tracker="sam2",
        sam2=settings,
        refine=("none",),
        resolutions=((256, 144),),
        objects=(1,),
        frames=2,
        warmup=1,
    )
    result = run_bench(cfg)
    (cell,) = result["cells"]
    assert cell["frames"] == 2 and cell["fps_mean"] > 0 and cell["stage_ms"]["track"] > 0
    assert built_trackers and all(
        t.image_size == 64 and t.autocast_dtype == torch.bfloat16 and t.rule.num_recent == 2
        for t in built_trackers
    )
    assert "64 px input, bf16, 2 recent memories" in result["note"]
    assert result["config"]["sam2"] == {
        "model": str(tiny_model_dir),
        "image_size": 64,
        "precision": "bf16",
        "compile": False,
        "num_recent": 2,
        "min_iou": 0.5,
    }
