"""--allow-pickle-weights reaches the text detector's own config (safetensors only without it)."""

from __future__ import annotations

from stereotrack.cli import build_parser
from stereotrack.cli_run import _run_config


def _config(*extra: str):
    args = build_parser().parse_args(["run", "--source", "synth:apple", "--text", "apple.", *extra])
    return _run_config(args)


def test_flag_sets_the_chosen_detectors_field() -> None:
    assert _config().backend_config("detector", "owlv2").allow_pickle_weights is False
    cfg = _config("--detector", "owlv2", "--allow-pickle-weights")
    assert cfg.backend_config("detector", "owlv2").allow_pickle_weights is True
    assert cfg.backend_config("detector", "grounding-dino").allow_pickle_weights is False
    cfg = _config("--allow-pickle-weights")  # the default detector
    assert cfg.backend_config("detector", "grounding-dino").allow_pickle_weights is True
