"""benchmarks/realtime_cpu.py runs end to end on a tiny cell, so the benchmark cannot rot."""

from __future__ import annotations

import json
from types import ModuleType

import pytest

from bench_helpers import load_benchmark


def _load() -> ModuleType:
    return load_benchmark("realtime_cpu")


@pytest.mark.slow
def test_speed_cell_compares_the_three_depth_paths(capsys: pytest.CaptureFixture[str]) -> None:
    # 8 frames: a scenario spreads one trajectory over its frames, so fewer means larger steps
    argv = ["--resolutions", "320x180", "--objects", "1", "--frames", "6", "--warmup", "2", "--json"]
    assert _load().main(argv) == 0
    rows = {r["variant"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(rows) == {"sgbm", "sgbm-roi", "gt"}
    for r in rows.values():
        assert r["frames"] == 6 and r["fps"] > 0 and r["iou"] > 0.8
        assert {"depth", "track", "3d"} <= set(r["stage_ms"])
        assert 0 < r["main_cpu_ms"] <= r["cpu_ms"]  # the calling thread's share of the process CPU
    assert rows["gt"]["depth_err_mm"] == 0.0
    assert abs(rows["sgbm-roi"]["iou"] - rows["sgbm"]["iou"]) <= 0.02
    assert abs(rows["sgbm-roi"]["depth_err_mm"] - rows["sgbm"]["depth_err_mm"]) <= 0.5
    # the saving is in pixels computed, not in a wall-clock figure (timings belong to the benchmark)
    assert rows["sgbm"]["computed"] == 1.0
    assert rows["sgbm-roi"]["computed"] < 1.0


def test_unknown_variant_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert _load().main(["--variants", "sgbm,fast"]) == 2
    out = capsys.readouterr().out.strip()
    assert "\n" not in out and "fast" in out and "sgbm-roi" in out
    assert _load().main(["--variants", "gt:0"]) == 2  # tracker workers are 1-16
    out = capsys.readouterr().out.strip()
    assert "\n" not in out and "gt:0" in out and "workers" in out


@pytest.mark.slow
def test_overlap_both_runs_each_variant_with_and_without_the_overlapped_loop(
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["--resolutions", "320x180", "--objects", "2", "--frames", "5", "--variants", "sgbm-roi"]
    assert _load().main([*argv, "--overlap", "both", "--json"]) == 0
    rows = {r["variant"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(rows) == {"sgbm-roi", "sgbm-roi/seq"}
    a, b = rows["sgbm-roi"], rows["sgbm-roi/seq"]
    # the same results either way: only the timings differ
    for key in ("frames", "iou", "depth_err_mm", "density", "computed", "full_passes"):
        assert a[key] == b[key], key
    assert {"3d_wait", "interval"} <= set(a["stage_ms"])
    assert b["stage_ms"]["3d_wait"] == b["stage_ms"]["3d"]  # without overlap all of it is waited for
