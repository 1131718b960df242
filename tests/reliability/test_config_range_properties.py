"""Every numeric config field has a declared range (with its default, in the dataclass) and every way a
value reaches it refuses one outside: ``--set PATH=VALUE``, the generated flags (``--redetect-every``)
and ``run --config run.json``. Property-based (hypothesis): a field and a bad value (NaN, +-inf, past
either bound, even for an odd-only field) are drawn, run through ``stereotrack.cli.main``, and must give
exit 2 with one line naming the field and its valid range; values inside the range are kept as given.

The bad values are computed here from the bounds (one step past each), so the test checks the wiring
of every route; test_ranges_are_the_documented_ones pins a few ranges to their documented values.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
import typing
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from test_bad_input_properties import PROFILE, fresh_recording, run_cli

from stereotrack import registry
from stereotrack.cli_run import RUN_FLAGS, SAM2_FLAGS
from stereotrack.config import ConfigError, Range, field_ranges, from_dict
from stereotrack.pipeline_config import PipelineConfig

BOX = "1:50,40,80,70"
_SECTIONS = {f.name for f in dataclasses.fields(PipelineConfig)}


def _numeric(tp: Any) -> bool:
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if tp in (int, float):
        return True
    if typing.get_origin(tp) in (tuple, list):
        return bool(args) and all(a in (int, float) for a in args if a is not Ellipsis)
    return typing.get_origin(tp) in (typing.Union, type(int | None)) and len(args) == 1 and _numeric(args[0])


def _walk(cls: type, prefix: str) -> list[tuple[str, Any, Range | None]]:
    out = []
    hints = typing.get_type_hints(cls)
    ranges = field_ranges(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            out += _walk(tp, f"{prefix}{f.name}.")
        elif _numeric(tp):
            base = [a for a in (tp, *typing.get_args(tp)) if a in (int, float)]
            out.append((f"{prefix}{f.name}", base[0] if base else float, ranges.get(f.name)))
    return out


def numeric_fields() -> list[tuple[str, Any, Range | None]]:
    """(--set path, int|float, Range) of every numeric field of PipelineConfig and of every backend config."""
    fields = _walk(PipelineConfig, "")
    for kind in registry.KINDS:
        for entry in registry.entries(kind):
            ours = entry.config is not None and entry.config.__module__.startswith("stereotrack.")
            if ours and entry.name not in _SECTIONS:  # not a test's own backend (test-const)
                fields += _walk(entry.config, f"{entry.name}.")
    return fields


FIELDS = [f for f in numeric_fields() if f[2] is not None]
FLAGS = {f.path: f.flag for f in (*RUN_FLAGS, *SAM2_FLAGS)}
FLAGGED = [f for f in FIELDS if f[0] in FLAGS]


def test_every_numeric_config_field_declares_its_range() -> None:
    missing = [path for path, _, rng in numeric_fields() if rng is None]
    assert not missing, f"numeric config fields without a Range: {missing}"
    assert len(FIELDS) > 100 and FLAGGED


def test_help_shows_each_flags_range(capsys: pytest.CaptureFixture[str]) -> None:
    from stereotrack.cli import main

    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: 30) [valid: 0..1000000]" in text  # --redetect-every


def test_defaults_are_inside_their_ranges() -> None:
    PipelineConfig.from_dict(PipelineConfig().to_dict())  # the whole tree through the checks
    for kind in registry.KINDS:
        for entry in registry.entries(kind):
            if entry.config is not None and _constructible(entry.config):  # defaults through the checks
                defaults = entry.config()
                from_dict(entry.config, {k: getattr(defaults, k) for k in field_ranges(entry.config)})


def _constructible(cls: type) -> bool:
    try:
        cls()
    except TypeError:  # a config with a required field (a bag's path)
        return False
    return True


@pytest.mark.parametrize(
    ("path", "value", "valid"),
    [
        ("sgbm.block_size", 0, "odd, 1..255"),
        ("sgbm.block_size", 4, "odd, 1..255"),
        ("classical.flow_scale", "nan", "0.1..1"),
        ("classical.hist_bins", 65, "2..64"),
        ("sam2.num_recent", 7, "0..6"),
        ("sam2.image_size", 500, "a multiple of 32, 64..4096"),
        ("prompter.new_object_iou", 0, "(0, 1]"),
        ("objects3d.trim_occlusion", 0.1, "[0, 0.1)"),
        ("refinement.thesis_ransac_range", [0.5, 1.5], "0..1"),
        ("max_frames", 0, ">= 1"),
        ("bm.block_size", 3, "odd, 5..255"),
        ("foxglove.port", 70000, "0..65535"),
    ],
)
def test_ranges_are_the_documented_ones(path: str, value: Any, valid: str) -> None:
    """Ranges written out from the fields' docstrings / the libraries' limits (independent of Range)."""
    with pytest.raises(ConfigError) as err:
        PipelineConfig().override({path: value})
    line = str(err.value)
    assert path in line and line.endswith(f"valid: {valid}"), line


def _outside(tp: Any, rng: Range) -> st.SearchStrategy[Any]:
    """Values just outside ``rng`` (and NaN / inf), computed from its bounds."""
    bad: list[Any] = [math.nan, math.inf, -math.inf]
    step = 1 if tp is int else 0.5
    if rng.ge is not None:
        bad.append(rng.ge - step)
    if rng.gt is not None:
        bad += [rng.gt, rng.gt - step]
    if rng.le is not None:
        bad += [rng.le + step, rng.le * 10 + 10]
    if rng.lt is not None:
        bad.append(rng.lt)
    lo = rng.ge if rng.ge is not None else rng.gt
    if rng.odd and lo is not None:
        bad.append(int(lo) + int(lo) % 2)  # the first even value from the bound
    if rng.multiple_of and lo is not None:
        bad.append(int(lo) + 1)
    return st.sampled_from([int(v) if tp is int and math.isfinite(v) else v for v in bad])


def _inside(tp: Any, rng: Range) -> st.SearchStrategy[Any]:
    lo = rng.ge if rng.ge is not None else rng.gt if rng.gt is not None else -1e3
    hi = rng.le if rng.le is not None else rng.lt if rng.lt is not None else 1e3
    if tp is int:
        values = st.integers(math.ceil(lo), math.floor(hi))
    else:
        values = st.floats(lo, hi, exclude_min=rng.ge is None, exclude_max=rng.le is None)
    return values.filter(lambda v: v in rng)


def _text(value: Any) -> str:
    """How a user writes the value on the command line (``nan``, ``-inf``, ``0.5``)."""
    return str(value)


@st.composite
def bad_override(draw: st.DrawFn, fields: list[tuple[str, Any, Range | None]]) -> tuple[str, Any, Range, Any]:
    path, tp, rng = draw(st.sampled_from(fields))
    assert rng is not None
    value = draw(_outside(tp, rng))
    if path == "refinement.thesis_ransac_range":
        value = [value, 0.9]
    return path, tp, rng, value


def _assert_one_line(rc: int, err: str, *names: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(("usage:", "  "))]
    assert rc == 2, (rc, err)
    assert len(lines) == 1, err
    assert all(n in lines[0] for n in names), (names, err)
    assert "Traceback" not in err


def _run_args(rec: Path, out: Path) -> list[str]:
    return [
        "run",
        "--source",
        str(rec),
        "--box",
        BOX,
        "--depth",
        "gt",
        "--frames",
        "1",
        "--quiet",
        "--out",
        str(out),
    ]


@PROFILE
@given(bad_override(FIELDS))
def test_set_out_of_range_is_refused_naming_field_and_range(case: tuple[str, Any, Range, Any]) -> None:
    path, _, rng, value = case
    text = json.dumps(value) if isinstance(value, list) else _text(value)
    with fresh_recording() as rec:
        rc, err = run_cli(*_run_args(rec, rec.parent / "out"), "--set", f"{path}={text}")
        assert not (rec.parent / "out").exists()  # refused before anything was written
    _assert_one_line(rc, err, path, f"valid: {rng}")


@PROFILE
@given(bad_override(FLAGGED))
def test_generated_flag_out_of_range_is_refused(case: tuple[str, Any, Range, Any]) -> None:
    path, _, rng, value = case
    with fresh_recording() as rec:
        rc, err = run_cli(
            *_run_args(rec, rec.parent / "out"), f"{FLAGS[path]}={_text(value)}"
        )  # -inf: no flag
    _assert_one_line(rc, err, FLAGS[path], f"valid: {rng}")


def _nested(path: str, value: Any) -> dict[str, Any]:
    """``a.b.c`` -> ``{"a": {"b": {"c": value}}}``; a backend's options live under ``backends.NAME``."""
    head = path.split(".", 1)[0]
    out: Any = value
    for part in reversed(path.split(".")):
        out = {part: out}
    return out if head in _SECTIONS else {"backends": out}


@PROFILE
@given(bad_override(FIELDS), st.sampled_from(["run.json", "config.json", "config.yaml"]))
def test_config_file_out_of_range_is_refused(case: tuple[str, Any, Range, Any], name: str) -> None:
    """A run.json (``{"config": ...}``) or a PipelineConfig file with a value outside its range (JSON
    NaN/Infinity as Python's json writes them, YAML .nan/.inf)."""
    path, _, rng, value = case
    with fresh_recording() as rec:
        config = {"source": str(rec), **_nested(path, value)}
        data = {"config": config} if name == "run.json" else config
        file = rec.parent / name
        if name.endswith(".yaml"):
            import yaml

            file.write_text(yaml.safe_dump(data))
        else:
            file.write_text(json.dumps(data))  # allow_nan: NaN / Infinity, as a hand-edited file may hold
        args = ["run", "--config", str(file), "--box", BOX, "--depth", "gt", "--frames", "1", "--quiet"]
        rc, err = run_cli(*args, "--out", str(rec.parent / "out"))
    _assert_one_line(rc, err, path, f"valid: {rng}")


@PROFILE
@given(st.data())
def test_values_inside_the_range_are_kept_as_given(data: st.DataObject) -> None:
    path, tp, rng = data.draw(st.sampled_from(FIELDS))
    assert rng is not None
    value = data.draw(_inside(tp, rng))
    if path == "refinement.thesis_ransac_range":
        value = (min(value, 0.9), 0.9)
    try:
        config = PipelineConfig().override({path: value})
    except ValueError as err:  # only a relation between fields may refuse it (z_min_m < z_max_m)
        assert "valid:" not in str(err), err
        return
    head, _, rest = path.partition(".")
    if head in _SECTIONS:
        node: Any = config
        parts = path.split(".")
    else:  # a backend's options: built into its registered config as the pipeline does
        entry = next(e for k in registry.KINDS for e in registry.entries(k) if e.name == head and e.config)
        node, parts = from_dict(entry.config, config.backends[head], head), rest.split(".")
    for part in parts:
        node = getattr(node, part)
    assert node == value and type(node) is type(value)  # stored as given: no clamping, no rounding
    again = PipelineConfig.from_dict(json.loads(json.dumps(config.to_dict())))  # the run.json round trip
    assert again == config


def test_set_nan_spelled_every_way_names_the_range() -> None:
    with tempfile.TemporaryDirectory() as tmp, fresh_recording() as rec:
        for text in ("nan", "NaN", ".nan", "inf", "-inf", ".inf", "-.inf"):
            rc, err = run_cli(*_run_args(rec, Path(tmp) / "o"), "--set", f"sgbm.z_max_m={text}")
            _assert_one_line(rc, err, "sgbm.z_max_m", "valid: (0, 1000]")
