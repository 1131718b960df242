"""benchmarks/depth_stage.py runs end to end on a tiny scene, so the benchmark cannot rot."""

from __future__ import annotations

import json

import pytest

from bench_helpers import load_benchmark


def test_both_variants_give_the_same_depth(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--resolution", "320x180", "--frames", "4", "--objects", "1", "--json"]
    assert load_benchmark("depth_stage").main(argv) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {(r["frames"], r["variant"]) for r in rows} == {
        (kind, v) for kind in ("boxes", "full (first)") for v in ("seq", "par")
    }
    assert all(r["same"] and r["cpu_ms"] > 0 for r in rows)
    assert sum(r["n"] for r in rows if r["variant"] == "seq") == 4


def test_bad_counts_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert load_benchmark("depth_stage").main(["--frames", "0"]) == 2
    out = capsys.readouterr().out.strip()
    assert "\n" not in out and "--frames" in out


def test_ab_compares_the_defaults_with_changed_fields(capsys: pytest.CaptureFixture[str]) -> None:
    """``--ab``: the defaults against the given SGBMRoiConfig fields; each row has its depth error;
    a field that does not exist is one line, exit 2."""
    bench = load_benchmark("depth_stage")
    argv = [
        "--resolution",
        "320x180",
        "--frames",
        "3",
        "--objects",
        "1",
        "--json",
        "--ab",
        "right_row_step=1",
    ]
    assert bench.main(argv) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["variant"] for r in rows} == {"default", "right_row_step=1"}
    assert all(r["depth_err_mm"] >= 0 for r in rows)
    first = [r for r in rows if r["frames"] == "full (first)"]
    assert len({r["depth_err_mm"] for r in first}) == 1  # (the first frame: the same full-frame pass)
    assert bench.main(["--ab", "no_such_field=1", "--frames", "1"]) == 2
    out = capsys.readouterr().out.strip()
    assert "\n" not in out and "no_such_field" in out
