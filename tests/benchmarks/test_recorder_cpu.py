"""benchmarks/recorder_cpu.py runs on two frames, so the benchmark cannot rot, and its before / now
recorders write the same run folder (lines and depth PNGs byte for byte, mask PNGs decoded)."""

from __future__ import annotations

import pytest

from bench_helpers import load_benchmark


@pytest.mark.slow  # ~3 s: 720p frames
def test_recorder_benchmark_runs_and_both_encoders_agree(capsys: pytest.CaptureFixture[str]) -> None:
    assert load_benchmark("recorder_cpu").main(["--frames", "2", "--block", "1", "--depth"]) == 0
    out = capsys.readouterr().out
    assert "results.jsonl byte-identical: True, mask PNGs decode identical: True" in out
    assert "depth PNGs byte-identical: True" in out
    for row in (
        "full frame (before)",
        "boxes, banded PNG (now)",
        "mask PNG encode (banded)",
        "encode_depth (now)",
    ):
        assert row in out
