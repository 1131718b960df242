"""`stereotrack demo` end to end on one small scene: the scene prompter through Pipeline(prompter=...)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stereotrack.demo import ScenePrompter, run_demo
from stereotrack.prompt import Prompter


@pytest.mark.slow
def test_scene_prompter_is_a_prompter_and_prompts_each_object_once() -> None:
    from stereotrack.sources.synthetic import SynthConfig, SyntheticSource

    prompter = ScenePrompter()
    assert isinstance(prompter, Prompter)
    with SyntheticSource(SynthConfig("fruit-1", frames=2, resolution=(640, 360))) as src:
        f0, f1 = src[0], src[1]
    first = prompter.prompts(f0, None)
    again = prompter.prompts(f1, None)
    masks = f0.gt.masks
    for p in first:  # each box is its object's GT bounding box
        ys, xs = np.nonzero(masks == p.obj_id)
        assert p.box == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1) and p.label
    assert first and not {p.obj_id for p in again} & {p.obj_id for p in first}


@pytest.mark.slow
def test_demo_runs_a_scene_and_writes_its_table(tmp_path: Path, monkeypatch) -> None:
    import stereotrack.demo as demo

    monkeypatch.setattr(demo, "models_missing", lambda: "weights")  # the classical path, never a download
    assert run_demo(["apple"], tmp_path, frames=3, resolution=(256, 144), as_json=True) == 0
    (row,) = json.loads((tmp_path / "summary.json").read_text())
    assert row["scenario"] == "apple" and row["tracker"] == "classical" and row["frames"] == 3
    assert row["iou"] > 0.5  # the apple is found from its scene prompt
    assert len((tmp_path / "apple" / "results.jsonl").read_text().splitlines()) == 3


def test_demo_says_what_the_model_path_lacks(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """With torch and transformers installed but no cached weights, the demo names the weights (and the
    download commands), not 'pip install stereotrack[models]'."""
    import importlib.util

    import stereotrack.demo as demo

    if importlib.util.find_spec("torch") is None or importlib.util.find_spec("transformers") is None:
        pytest.skip("needs the models extra installed")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "empty-hf-home"))
    import huggingface_hub.constants as hc

    monkeypatch.setattr(hc, "HF_HUB_CACHE", str(tmp_path / "empty-hf-home" / "hub"))
    why = demo.models_missing()
    assert why is not None and "weights not in the local cache" in why and "pip install" not in why
    assert f"hf download {demo.SAM2_ID}" in why and f"hf download {demo.GDINO_ID}" in why


@pytest.mark.slow
def test_demo_says_when_it_replaces_earlier_results(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import stereotrack.demo as demo

    monkeypatch.setattr(demo, "models_missing", lambda: "weights")
    (tmp_path / "summary.md").write_text("an earlier demo")
    assert run_demo(["apple"], tmp_path, frames=1, resolution=(160, 90)) == 0
    assert f"replacing the previous demo results in {tmp_path}" in capsys.readouterr().err
