"""Memory bank rules (unit level) and validity gating with a real (tiny) model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")

import torch
from _oracle import Scene, Shape, box_of

from stereotrack.track.sam2 import MemoryConfig, Sam2Tracker
from stereotrack.track.sam2.memory import MemoryEntry, ObjectMemory, ResolvedMemoryRule


def entry(t: int, prompted: bool = False, score: float = 1.0, iou: float = 0.9) -> MemoryEntry:
    return MemoryEntry(t, torch.full((4, 2), float(t)), torch.full((8,), float(t)), score, iou, prompted)


def gated(**kw: object) -> ObjectMemory:
    cfg = MemoryConfig(**kw)  # type: ignore[arg-type]
    return ObjectMemory(
        ResolvedMemoryRule.from_config(cfg, num_maskmem=7, max_object_pointers=16, max_cond_frame_num=-1)
    )


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="policy"):
        MemoryConfig(policy="fifo")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_prompt_frames"):
        MemoryConfig(max_prompt_frames=0)
    with pytest.raises(ValueError, match="num_recent"):
        ResolvedMemoryRule.from_config(MemoryConfig(num_recent=7), 7, 16, -1)


def test_gated_keeps_first_and_latest_prompts() -> None:
    mem = gated(max_prompt_frames=3)
    for t in (0, 5, 9, 14, 20):
        mem.write(entry(t, prompted=True))
    assert [e.frame_idx for e in mem.prompts] == [0, 14, 20]


def test_gated_reads_recent_valid_frames_by_rank() -> None:
    mem = gated(num_recent=3, max_pointers=5)
    mem.write(entry(0, prompted=True))
    for t in range(1, 11):
        mem.write(entry(t))
    read = mem.read(11)
    # prompt at slot 0, then the 3 newest with slots 3, 2, 1 (oldest first, like SAM2's t-3..t-1)
    assert [(s, int(f[0, 0])) for s, f in read.spatial] == [(0, 0), (3, 8), (2, 9), (1, 10)]
    # prompt pointer at its true offset, then the max_pointers - 1 newest by rank
    assert [(o, int(p[0])) for o, p in read.pointers] == [(11, 0), (1, 10), (2, 9), (3, 8), (4, 7)]
    # features beyond num_recent are dropped: only the prompt and 3 recent feature maps are held
    assert mem.frames_with_features() == [0, 8, 9, 10]
    assert mem.sizes().recent == 4  # pointers of 4 recent frames still needed


def test_gated_validity_thresholds() -> None:
    mem = gated(min_object_score=0.0, min_iou=0.5)
    assert mem.is_valid(0.1, 0.5)
    assert not mem.is_valid(0.0, 0.9)
    assert not mem.is_valid(2.0, 0.49)


def test_sam2_rule_reads_by_absolute_index_and_skips_missing() -> None:
    rule = ResolvedMemoryRule.from_config(MemoryConfig(policy="sam2"), 7, 16, -1)
    mem = ObjectMemory(rule)
    mem.write(entry(0, prompted=True))
    for t in (1, 2, 3, 5, 6):  # frame 4 missing
        mem.write(entry(t))
    read = mem.read(8)  # t-6 .. t-1 = 2..7: 2, 3, 5, 6 present
    assert [(s, int(f[0, 0])) for s, f in read.spatial] == [(0, 0), (6, 2), (5, 3), (3, 5), (2, 6)]
    assert [o for o, _ in read.pointers] == [8, 2, 3, 5, 6, 7]


# -- gating with the model --------------------------------------------------------------------------------


def _occluder_hook(tracker: Sam2Tracker, hidden_now: list[bool]) -> torch.utils.hooks.RemovableHandle:
    """A perfect occlusion detector stand-in: pushes the object-score logit to -20 on frames where the (single)
    object is hidden. Random weights cannot see objects; what is under test is what the engine does with an
    "absent" verdict."""

    def hook(_module: torch.nn.Module, _inputs: object, output: torch.Tensor) -> torch.Tensor:
        return output - 20.0 if hidden_now[0] else output

    return tracker.model.mask_decoder.pred_obj_score_head.register_forward_hook(hook)


def _leaving_scene() -> Scene:
    return Scene(shapes=[Shape(50, 60, 18, 14, 1.5, 0.0, (210, 70, 50))])


@pytest.mark.parametrize("policy", ["gated", "sam2"])
def test_absent_frames_are_not_written_and_object_is_reacquired(tiny_model_dir: Path, policy: str) -> None:
    tracker = Sam2Tracker.from_pretrained(tiny_model_dir, memory=MemoryConfig(policy=policy, min_iou=0.0))  # type: ignore[arg-type]
    hidden_now = [False]
    handle = _occluder_hook(tracker, hidden_now)
    scene = _leaving_scene()
    absent = set(range(10, 18))
    _, gt = scene.frame(0)
    tracker.add_object(1, box=box_of(gt[1]))
    present: list[bool] = []
    bank_at_return: list[int] = []
    for t in range(24):
        hidden_now[0] = t in absent
        rgb, _ = scene.frame(t, hidden=frozenset({1}) if t in absent else frozenset())
        if t == 18:
            bank_at_return = tracker.memory_of(1).frames_with_features()
        out = tracker.step(rgb)
        present.append(bool(out.present[0]))
        if t in absent:
            assert not out.masks[0].any(), "an absent object must get an empty mask"
    handle.remove()
    assert present == [t not in absent for t in range(24)]
    held = tracker.memory_of(1).frames_with_features()
    if policy == "gated":
        assert not absent & set(tracker.memory_of(1).frames()), "absent frames were written"
        # on return it is matched against its last good views, not against empty ones
        assert bank_at_return == [0, 4, 5, 6, 7, 8, 9]
        assert held == [0, 18, 19, 20, 21, 22, 23]
    else:  # SAM2's rule writes every frame: on return the memory is all "absent" frames
        assert bank_at_return == [0, 12, 13, 14, 15, 16, 17]


def test_bank_holds_exactly_the_valid_frames(tiny_model_dir: Path) -> None:
    """With the model's own scores: a frame is in memory iff score > min_object_score and iou >= min_iou."""
    scene = _leaving_scene()
    _, gt = scene.frame(0)
    probe = Sam2Tracker.from_pretrained(tiny_model_dir, memory=MemoryConfig(min_iou=0.0))
    probe.add_object(1, box=box_of(gt[1]))
    ious = [float(probe.step(scene.frame(t)[0]).ious[0]) for t in range(20)]
    # threshold at the median so that roughly half the frames are rejected
    cfg = MemoryConfig(min_iou=float(np.median(ious[1:])), max_pointers=30)  # keeps every written entry
    tracker = Sam2Tracker.from_pretrained(tiny_model_dir, memory=cfg)
    tracker.add_object(1, box=box_of(gt[1]))
    expected: list[int] = [0]
    for t in range(20):
        tracker.step(scene.frame(t)[0])
        d = tracker.last_details
        assert d is not None
        if t > 0 and float(d.score_logits[0]) > cfg.min_object_score and float(d.ious[0]) >= cfg.min_iou:
            expected.append(t)
        assert d.written[0] == (expected[-1] == t)
    assert tracker.memory_of(1).frames() == expected
    assert 3 <= len(expected) <= 17, f"threshold should reject some frames and keep others: {expected}"


@pytest.mark.slow
def test_bank_sizes_stay_constant(tiny_model_dir: Path) -> None:
    """Cheap boundedness check: after warm-up, nothing in the banks grows with stream length."""
    tracker = Sam2Tracker.from_pretrained(tiny_model_dir, memory=MemoryConfig(min_iou=0.0))
    scene = Scene(
        shapes=[
            Shape(40, 40, 14, 12, 0.2, 0.1, (200, 60, 60)),
            Shape(110, 50, 14, 16, -0.2, 0.1, (60, 200, 80)),
            Shape(80, 90, 18, 10, 0.1, -0.1, (70, 90, 220)),
        ]
    )
    _, gt = scene.frame(0)
    for i in (1, 2, 3):
        tracker.add_object(i, box=box_of(gt[i]))
    sizes = []
    for t in range(200):
        tracker.step(scene.frame(t % 50)[0])
        if t == 100:
            tracker.add_object(2, box=box_of(gt[2]))  # a correction mid-stream
        sizes.append([tracker.memory_of(i).sizes() for i in (1, 2, 3)])
    assert sizes[40] == sizes[99]
    assert sizes[150] == sizes[199]
    for s in sizes[199]:
        assert s.with_features <= 4 + 6 and s.recent <= 15


def test_per_object_binarisation_in_gated_policy(tiny_model_dir: Path) -> None:
    """Ours: prompting a new object does not change the other objects' memories (transformers' quirk would)."""
    scene = Scene(
        shapes=[Shape(40, 40, 14, 12, 0.5, 0.1, (200, 60, 60)), Shape(110, 80, 14, 16, 0, 0, (60, 200, 80))]
    )
    _, gt = scene.frame(0)
    runs = []
    for add_second in (False, True):
        tracker = Sam2Tracker.from_pretrained(
            tiny_model_dir, dtype=torch.float64, memory=MemoryConfig(min_iou=0.0)
        )
        tracker.add_object(1, box=box_of(gt[1]))
        for t in range(8):
            if t == 4 and add_second:
                tracker.add_object(2, box=box_of(gt[2]))
            tracker.step(scene.frame(t)[0])
        runs.append(tracker.memory_of(1).recent[-1].features.double())
    assert torch.allclose(runs[0], runs[1], atol=1e-2), "object 1's memory changed when object 2 was added"
    np.testing.assert_array_equal(runs[0].shape, runs[1].shape)
