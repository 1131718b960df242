"""One config tree: nested stage configs, --set for any field, backend sections, --source-option, --config."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from stereotrack import registry
from stereotrack.cli import main
from stereotrack.config import ConfigError
from stereotrack.pipeline import Pipeline, PipelineConfig
from stereotrack.prompt import Prompt


@dataclass(frozen=True)
class ConstConfig:
    depth_m: float = 1.0
    """Depth every pixel gets, m."""


class ConstDepth:
    def __init__(self, camera: object, config: ConstConfig) -> None:
        self.config = config

    def estimate(self, frame: object) -> np.ndarray:
        cam = frame.camera  # type: ignore[attr-defined]
        return np.full((cam.height, cam.width), self.config.depth_m, np.float32)


registry.register("depth", "test-const", ConstDepth, help="constant depth (test)", config=ConstConfig)


def test_set_reaches_nested_fields_and_backend_sections() -> None:
    cfg = PipelineConfig().override(
        {
            "sgbm.block_size": 5,
            "classical.work_long_side": 480,
            "prompter.redetect_every": 7,
            "test-const.depth_m": 0.7,
        }
    )
    assert (
        cfg.sgbm.block_size == 5 and cfg.classical.work_long_side == 480 and cfg.prompter.redetect_every == 7
    )
    assert cfg.backends == {"test-const": {"depth_m": 0.7}}
    assert cfg.backend_config("depth", "sgbm").block_size == 5
    assert cfg.backend_config("depth", "test-const") == ConstConfig(0.7)
    with pytest.raises(ConfigError, match=r"sgbm\.mode: 'fast' is not one of 'sgbm', 'hh', '3way', 'hh4'"):
        PipelineConfig().override({"sgbm.mode": "fast"})
    with pytest.raises(ConfigError, match=r"backends.test-const: unknown option\(s\) \['depth'\]"):
        PipelineConfig().override({"test-const.depth": 1})
    with pytest.raises(ConfigError, match="'nosuch' is no config section or backend"):
        PipelineConfig().override({"nosuch.x": 1})
    with pytest.raises(ConfigError, match=r"--set sgbm\.nope: no such field"):
        PipelineConfig().override({"sgbm.nope": 1})


def test_the_pipeline_builds_backends_with_their_section() -> None:
    from pipeline_helpers import LiveSource, ReplayTracker, textured_frame

    frames = [textured_frame(0), textured_frame(1)]
    cfg = PipelineConfig(depth="test-const").override({"test-const.depth_m": 0.7})
    with Pipeline(cfg, source=LiveSource(frames, 0.0), tracker=ReplayTracker(frames)) as pipe:
        assert pipe.depth.config.depth_m == 0.7
    cfg = PipelineConfig(depth="sgbm").override({"sgbm.block_size": 7, "sgbm.z_max_m": 1.5})
    with Pipeline(cfg, source=LiveSource(frames, 0.0), tracker=ReplayTracker(frames)) as pipe:
        assert (pipe.depth.config.block_size, pipe.depth.config.z_max_m) == (7, 1.5)


def _run(tmp_path: Path, name: str, *extra: str) -> Path:
    out = tmp_path / name
    assert main(["run", *extra, "--out", str(out), "--quiet"]) == 0
    return out


def _rows(run: Path) -> list[dict]:
    rows = [json.loads(line) for line in (run / "results.jsonl").read_text().splitlines()]
    for row in rows:
        row.pop("timings_ms")  # wall-clock times are the one thing a rerun cannot repeat
    return rows


@pytest.mark.slow
def test_config_of_an_earlier_run_reproduces_it(tmp_path: Path) -> None:
    first = _run(
        tmp_path,
        "a",
        "--source",
        "synth:apple",
        "--source-option",
        "frames=4",
        "--resolution",
        "256x144",
        "--box",
        "1:90,50,140,100",
        "--refine",
        "auto",
        "--set",
        "sgbm.block_size=5",
    )
    config = json.loads((first / "run.json").read_text())["config"]
    assert config["sgbm"]["block_size"] == 5 and config["source_options"] == {
        "frames": 4,
        "resolution": [256, 144],
    }
    again = _run(tmp_path, "b", "--config", str(first / "run.json"))
    rows = _rows(first)
    assert len(rows) == 4 and rows[0]["objects"]
    assert _rows(again) == rows
    for png in sorted((first / "masks").iterdir()):
        assert png.read_bytes() == (again / "masks" / png.name).read_bytes()
    assert json.loads((again / "run.json").read_text())["config"] == config


def test_source_option_reaches_the_source(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = _run(
        tmp_path,
        "c",
        "--source",
        "synth:apple",
        "--source-option",
        "frames=3",
        "--resolution",
        "256x144",
        "--box",
        "1:90,50,140,100",
    )
    assert len(_rows(run)) == 3
    assert main(["run", "--source", "synth:apple", "--source-option", "stream=ir", "--box", "1:1,1,9,9"]) == 2
    assert "unknown option(s) ['stream']" in capsys.readouterr().err
    assert main(["run", "--source", "synth:apple", "--set", "sgbm.mode=fast", "--box", "1:1,1,9,9"]) == 2
    assert "sgbm.mode: 'fast' is not one of" in capsys.readouterr().err


def test_help_shows_the_config_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    from stereotrack.detect import PrompterConfig
    from stereotrack.eval.bench import BenchConfig

    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"(default: {PrompterConfig().redetect_every})" in text
    depth_choices = text.split("--depth {", 1)[1].split("}", 1)[0].split(",")
    assert {"camera", "gt", "sgbm"} <= set(depth_choices)
    assert "--refine {none,auto,plane,quadric,thesis}" in text
    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    cfg = BenchConfig()
    assert f"Timed frames per cell. (default: {cfg.frames})" in text
    assert f"(default: {cfg.warmup})" in text


def test_summary_counts_frames_the_source_dropped() -> None:
    from pipeline_helpers import LiveSource, ReplayTracker, textured_frame
    from stereotrack.depth import GroundTruthDepth
    from stereotrack.sources.live import LiveStats

    frames = [textured_frame(0), textured_frame(1)]
    source = LiveSource(frames, 0.0)
    source.stats = LiveStats(dropped=4)  # what a live camera counts in its capture thread
    cfg = PipelineConfig(prompts=(Prompt(1, box=(50, 40, 80, 70)),))
    with Pipeline(cfg, source=source, tracker=ReplayTracker(frames), depth=GroundTruthDepth()) as pipe:
        pipe.run()
    assert pipe.summary()["dropped"] >= 4


def test_a_source_option_given_as_set_is_refused_with_the_flag_that_takes_it() -> None:
    """``--set bag.tolerance_s=0.1`` used to fail with BagConfig's TypeError (its required ``path``) and,
    had it passed, would have been ignored: sources read ``--source-option``. A bad value is named first."""
    from stereotrack.config import ConfigError
    from stereotrack.pipeline_config import PipelineConfig

    with pytest.raises(ConfigError, match=r"--source-option tolerance_s=VALUE") as err:
        PipelineConfig().override({"bag.tolerance_s": 0.1})
    assert "TypeError" not in str(err.value) and "path" not in str(err.value)
    with pytest.raises(ConfigError, match=r"backends\.bag\.tolerance_s: 20 is out of range; valid: 0\.\.10"):
        PipelineConfig().override({"bag.tolerance_s": 20})
