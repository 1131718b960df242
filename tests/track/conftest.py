"""Fixtures for the SAM2 tracker tests: a tiny random-weight model saved and loaded like a real checkpoint.

Shared with other tracker tests in this folder, so nothing here requires torch: the SAM2 test modules skip
themselves when the ``models`` extra is missing.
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
