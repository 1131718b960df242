"""benchmarks/gpu_check.py runs on the CPU (tiny model, a few frames), so the GPU script cannot rot."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import pytest

from bench_helpers import load_benchmark

pytest.importorskip("torch")
pytest.importorskip("transformers")


def _load() -> ModuleType:
    return load_benchmark("gpu_check")


@pytest.mark.slow
def test_gpu_check_quick_on_cpu(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "gpu_check.json"
    assert _load().main(["--device", "cpu", "--quick", "--threads", "1", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    checks = {c["check"].split(" (")[0]: c for c in result["checks"]}
    assert all(c["ok"] for c in checks.values()), checks
    oracle = next(c for name, c in checks.items() if name.startswith("oracle fp32 on cpu"))
    assert oracle["min_iou"] >= 0.99 and oracle["max_score_logit_diff"] <= 0.05
    assert any(name.startswith("bf16 on cpu") for name in checks)
    assert any(name.startswith("compile refused off CUDA") for name in checks)
    variants = {r["variant"] for r in result["latency"]}
    assert {"transformers session, fp32", "ours, fp32", "ours, bf16 autocast"} <= variants
    assert all(r["ms"] > 0 for r in result["latency"])
    assert "all checks passed" in capsys.readouterr().out


def test_gpu_check_without_cuda_is_one_clear_line(capsys: pytest.CaptureFixture[str]) -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    assert _load().main(["--device", "cuda"]) == 2
    out = capsys.readouterr().out
    assert "no CUDA device" in out and "--device cpu --quick" in out
