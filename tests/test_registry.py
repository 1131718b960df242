"""The one registry: every stage kind, lazy backends, suffix dispatch, errors that list the valid names."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass

import pytest

from stereotrack import registry
from stereotrack.config import ConfigError


def test_every_stage_kind_lists_its_backends() -> None:
    expected = {
        "source": {"synth", "recording", "zed", "realsense", "video", "uvc"},
        "depth": {"sgbm", "camera", "gt"},
        "detector": {"grounding-dino", "owlv2", "oracle"},
        "tracker": {"classical", "sam2"},
        "refiner": {"auto", "plane", "quadric", "thesis"},
        "sink": {"recorder", "video", "rerun", "window", "ply"},
    }
    for kind, names in expected.items():
        assert names <= set(registry.names(kind)), kind


def test_unknown_name_lists_the_valid_ones() -> None:
    with pytest.raises(
        registry.UnknownBackendError, match="unknown tracker backend 'yolo'; choose one of: classical"
    ):
        registry.create("tracker", "yolo")


def test_registering_and_listing_do_not_import_torch() -> None:
    code = (
        "import sys\nfrom stereotrack import registry\n"
        "for k in registry.KINDS: registry.names(k)\n"
        "registry.get('tracker', 'sam2'); registry.get('detector', 'owlv2')\n"
        "from stereotrack.cli import build_parser; build_parser()\n"
        "assert 'torch' not in sys.modules and 'transformers' not in sys.modules, 'heavy import'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_sam2_without_torch_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch now fails as if not installed
    with pytest.raises(registry.MissingExtraError, match=r"pip install 'stereotrack\[models\]'"):
        registry.create("tracker", "sam2", None)


def test_source_suffixes_dispatch_to_their_backend() -> None:
    assert registry.by_suffix("source", ".SVO2").name == "zed"
    assert registry.by_suffix("source", ".db3").name == "bag"  # it hands librealsense files on
    assert registry.by_suffix("source", ".mkv").name == "video"
    assert registry.by_suffix("source", ".txt") is None


def test_same_name_twice_with_another_target_is_refused() -> None:
    registry.register("sink", "test-dup", "a.module:Thing")
    registry.register("sink", "test-dup", "a.module:Thing")  # the same again: a no-op (reload)
    with pytest.raises(ValueError, match="registered twice"):
        registry.register("sink", "test-dup", "other.module:Thing")


@dataclass(frozen=True)
class _Opts:
    size: int = 3
    """A size."""


def test_options_are_checked_against_the_config() -> None:
    from stereotrack.config import options

    assert options(_Opts, {"size": 5}, "x").size == 5
    with pytest.raises(ConfigError, match=r"x: unknown option\(s\) \['sise'\]; valid options: size"):
        options(_Opts, {"sise": 5}, "x")
    with pytest.raises(ConfigError, match=r"x\.size: expected an integer, got 'big'"):
        options(_Opts, {"size": "big"}, "x")
