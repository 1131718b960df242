"""Oracle equivalence: policy="sam2" must reproduce transformers' own Sam2VideoModel streaming session."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")

import torch
from _oracle import Oracle, box_of, centre_of, default_scene, iou

from stereotrack.track.sam2 import MemoryConfig, Sam2Tracker
from stereotrack.track.sam2 import memory as memory_mod


@dataclass
class Agreement:
    min_iou: float
    max_score_diff: float
    frames: int


SAM2_FULL = MemoryConfig(policy="sam2", storage_dtype="model")
SAM2_BF16 = MemoryConfig(policy="sam2")


def run_against_oracle(
    model_dir: Path, dtype: torch.dtype, memory: MemoryConfig, frames: int = 30
) -> Agreement:
    """3 objects prompted on frame 0 (box, click, box + click), a 4th added at frame 10 (box), object 2
    corrected with a box at frame 20; both sides see the same pixels and prompts. With
    ``memory.storage_dtype == "model"`` the oracle keeps full-precision memories too."""
    from transformers import Sam2VideoModel

    ours = Sam2Tracker.from_pretrained(model_dir, dtype=dtype, memory=memory)
    reference = Sam2VideoModel.from_pretrained(model_dir, dtype=dtype).eval()
    oracle = Oracle(reference, dtype, full_precision_memories=memory.storage_dtype == "model")
    scene = default_scene()
    rgb, gt = scene.frame(0)
    hw = rgb.shape[:2]
    prompts = {
        1: {"box": box_of(gt[1])},
        2: {"points": centre_of(gt[2]), "labels": np.array([1])},
        3: {"box": box_of(gt[3]), "points": centre_of(gt[3]), "labels": np.array([1])},
    }
    worst_iou, worst_score = 1.0, 0.0
    for t in range(frames):
        rgb, gt = scene.frame(t)
        if t == 10:
            prompts = {4: {"box": box_of(gt[4])}}
        elif t == 20:
            prompts = {2: {"box": box_of(gt[2])}}
        for obj_id, p in prompts.items():
            ours.add_object(obj_id, **p)
            oracle.add(obj_id, hw, **p)
        prompts = {}
        mine = ours.step(rgb)
        ref = oracle.step(rgb)
        details = ours.last_details
        assert details is not None
        assert mine.ids.tolist() == ref.ids
        worst_iou = min(worst_iou, *(iou(mine.masks[i], ref.masks[i]) for i in range(len(mine))))
        worst_score = max(worst_score, float((details.score_logits - ref.score_logits).abs().max()))
    return Agreement(worst_iou, worst_score, frames)


def test_model_depends_on_memory(tiny_model_dir: Path) -> None:
    """Precondition for the oracle tests to mean anything: objects' masks differ, and masks are non-empty."""
    tracker = Sam2Tracker.from_pretrained(
        tiny_model_dir, dtype=torch.float64, memory=MemoryConfig(policy="sam2")
    )
    scene = default_scene()
    _, gt = scene.frame(0)
    tracker.add_object(1, box=box_of(gt[1]))
    tracker.add_object(3, box=box_of(gt[3]))
    for t in range(6):
        out = tracker.step(scene.frame(t)[0])
    assert out.masks.any(axis=(1, 2)).all()
    assert iou(out.masks[0], out.masks[1]) < 0.98


@pytest.mark.slow
def test_float64_matches_transformers_session(tiny_model_dir: Path) -> None:
    """Exact: float64 on both sides, memories kept in float64 on both sides (no bf16 rounding to flip)."""
    agreement = run_against_oracle(tiny_model_dir, torch.float64, SAM2_FULL)
    assert agreement.min_iou >= 0.999, agreement
    assert agreement.max_score_diff <= 1e-6, agreement


@pytest.mark.slow
def test_float64_bf16_memories_match_transformers_session(tiny_model_dir: Path) -> None:
    """Unpatched oracle (bf16 memories on both sides): 1e-15 batching noise sometimes flips one bf16 rounding
    (a 2^-8 relative jump), which random weights then carry forward; still masks agree closely."""
    agreement = run_against_oracle(tiny_model_dir, torch.float64, SAM2_BF16)
    assert agreement.min_iou >= 0.99, agreement
    assert agreement.max_score_diff <= 0.01, agreement


@pytest.mark.slow
def test_float32_matches_transformers_session(tiny_model_dir: Path) -> None:
    # float32 batching noise (~1e-5 in the decoder) is amplified by bf16 memories and random weights
    agreement = run_against_oracle(tiny_model_dir, torch.float32, SAM2_BF16)
    assert agreement.min_iou >= 0.99, agreement
    assert agreement.max_score_diff <= 0.05, agreement


@pytest.mark.slow
def test_wrong_memory_rule_fails_equivalence(tiny_model_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Dropping the oldest tracked memory (5 recent frames instead of 6) must be caught by the comparison."""
    original = memory_mod.ObjectMemory._read_sam2

    def five_recent(self: memory_mod.ObjectMemory, frame_idx: int) -> memory_mod.MemoryRead:
        read = original(self, frame_idx)
        return memory_mod.MemoryRead([s for s in read.spatial if s[0] != 6], read.pointers)

    monkeypatch.setattr(memory_mod.ObjectMemory, "_read_sam2", five_recent)
    agreement = run_against_oracle(tiny_model_dir, torch.float64, SAM2_FULL, frames=16)
    assert agreement.max_score_diff > 1e-3, agreement
    assert agreement.min_iou < 0.999, agreement


@pytest.mark.slow
def test_without_transformers_quirk_differs(tiny_model_dir: Path) -> None:
    """Per-object binarisation (the correct rule) differs from transformers' whole-batch quirk once an object
    is added mid-stream (frame 10), so the compatibility flag is needed and is exercised."""
    agreement = run_against_oracle(
        tiny_model_dir,
        torch.float64,
        MemoryConfig(policy="sam2", storage_dtype="model", transformers_compat=False),
        frames=14,
    )
    assert agreement.max_score_diff > 1e-6, agreement


def test_mask_prompt_matches_transformers_session(tiny_model_dir: Path) -> None:
    from transformers import Sam2VideoModel

    dtype = torch.float64
    ours = Sam2Tracker.from_pretrained(tiny_model_dir, dtype=dtype, memory=SAM2_FULL)
    reference = Sam2VideoModel.from_pretrained(tiny_model_dir, dtype=dtype).eval()
    oracle = Oracle(reference, dtype, full_precision_memories=True)
    scene = default_scene()
    rgb, gt = scene.frame(0)
    for obj_id, prompt in {1: {"mask": gt[1]}, 2: {"box": box_of(gt[2])}}.items():
        ours.add_object(obj_id, **prompt)
        oracle.add(obj_id, rgb.shape[:2], **prompt)
    for t in range(8):
        rgb, _ = scene.frame(t)
        mine, ref = ours.step(rgb), oracle.step(rgb)
        assert ours.last_details is not None
        assert float((ours.last_details.score_logits - ref.score_logits).abs().max()) <= 1e-6
        for i in range(len(mine)):
            assert iou(mine.masks[i], ref.masks[i]) >= 0.999


@pytest.mark.slow
def test_sam3_tracker_matches_its_transformers_session(tmp_path: Path) -> None:
    """SAM3-tracker checkpoints share the engine; its config limits prompted frames to the 4 closest
    (max_cond_frame_num=4), which ``policy="sam2"`` must reproduce: object 1 is re-prompted 5 times."""
    import transformers

    from stereotrack.track.sam2.testing import randomize_weights, tiny_sam3_tracker_video_config

    if not hasattr(transformers, "Sam3TrackerVideoModel"):
        pytest.skip("transformers has no Sam3TrackerVideoModel")
    model = transformers.Sam3TrackerVideoModel(tiny_sam3_tracker_video_config())
    randomize_weights(model, seed=1)
    model.save_pretrained(tmp_path)
    dtype = torch.float64
    ours = Sam2Tracker.from_pretrained(tmp_path, dtype=dtype, memory=SAM2_FULL)
    assert ours.rule.max_prompt_frames == 4
    reference = transformers.Sam3TrackerVideoModel.from_pretrained(tmp_path, dtype=dtype).eval()
    oracle = Oracle(reference, dtype, full_precision_memories=True)
    scene = default_scene()
    for t in range(16):
        rgb, gt = scene.frame(t)
        prompts: dict[int, dict[str, np.ndarray]] = {}
        if t in (0, 2, 4, 6, 8):
            prompts[1] = {"box": box_of(gt[1])}
        if t == 0:
            prompts[2] = {"points": centre_of(gt[2]), "labels": np.array([1])}
        for obj_id, p in prompts.items():
            ours.add_object(obj_id, **p)
            oracle.add(obj_id, rgb.shape[:2], **p)
        mine, ref = ours.step(rgb), oracle.step(rgb)
        assert ours.last_details is not None
        assert float((ours.last_details.score_logits - ref.score_logits).abs().max()) <= 1e-6, t
        for i in range(len(mine)):
            assert iou(mine.masks[i], ref.masks[i]) >= 0.999, t
