"""Shared fixtures and checks for every test folder.

- ``tiny_model_dir``: a tiny random-weight SAM2 model saved and loaded like a real checkpoint (nothing
  here requires torch: tests that use it skip themselves without the ``models`` extra).
- torch runs single-threaded (shared machines; also fixes float32 rounding between runs).
- The terminal summary lists tests that took over 3 s without ``@pytest.mark.slow`` (the project's
  rule; a list, not a failure, since timings on a loaded machine vary).
"""

from __future__ import annotations

from pathlib import Path

import pytest

try:
    import torch
except ImportError:  # the classical tracker's tests run without the models extra
    torch = None
else:
    torch.set_num_threads(1)  # shared machines: no OpenMP oversubscription; also fixes float32 rounding


@pytest.fixture(scope="session")
def tiny_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny SAM2.1-style video model (128 px) with memory-sensitive random weights, in transformers format."""
    pytest.importorskip("transformers")
    pytest.importorskip("safetensors")
    from transformers import Sam2VideoModel

    from stereotrack.track.sam2.testing import randomize_weights, tiny_sam2_video_config

    model = Sam2VideoModel(tiny_sam2_video_config())
    randomize_weights(model, seed=0)
    out = tmp_path_factory.mktemp("tiny_sam2")
    model.save_pretrained(out)
    return out


SLOW_S = 3.0
_unmarked_slow: list[tuple[str, float]] = []


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if report.when == "call" and report.duration > SLOW_S and "slow" not in report.keywords:
        _unmarked_slow.append((report.nodeid, report.duration))


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if _unmarked_slow:
        terminalreporter.section(f"tests over {SLOW_S:.0f} s without @pytest.mark.slow")
        for nodeid, seconds in sorted(_unmarked_slow, key=lambda x: -x[1]):
            terminalreporter.write_line(f"{seconds:6.1f} s  {nodeid}")
