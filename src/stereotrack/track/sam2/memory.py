"""Bounded per-object memory bank for the streaming SAM2 engine.

Two write/read rules:

- ``"gated"`` (ours, default): up to ``max_prompt_frames`` prompted frames (the first plus the most recent)
  and the ``num_recent`` most recent *valid* tracked frames. A tracked frame is valid when its object-score
  logit is above ``min_object_score`` and its predicted IoU is at least ``min_iou``; invalid frames are
  never written, so after an occlusion the object is re-found against its last good views. Recent frames
  are given temporal slots by recency rank (1 = newest), so without invalid frames the layout is exactly
  SAM2's.
- ``"sam2"``: SAM2's original rule, as transformers' ``Sam2VideoModel`` applies it: every frame written,
  all prompted frames (or the ``max_cond_frame_num`` closest ones), tracked frames t-1..t-(num_maskmem-1)
  looked up by absolute index, pointers from prompted frames plus tracked t-1..t-(max_pointers-1).

Either way nothing accumulates with stream length: the bank holds at most a fixed number of entries.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import torch

Policy = Literal["gated", "sam2"]


@dataclass(frozen=True)
class MemoryConfig:
    """How the tracker's per-object memory is written and read."""

    policy: Policy = "gated"
    """``"gated"``: bounded, validity-gated memory (ours). ``"sam2"``: SAM2's original rule, for comparison
    and for the oracle test; under it ``max_prompt_frames``, ``num_recent``, ``max_pointers`` and the
    validity thresholds are ignored and the model config's values are used."""

    max_prompt_frames: int = 4
    """Prompted frames kept per object (gated): the first plus the most recent ``max_prompt_frames - 1``."""

    num_recent: int = 6
    """Most recent valid tracked frames attended to per object (gated); at most the model's
    ``num_maskmem - 1`` (6 for SAM2). Smaller is cheaper: memory attention cost grows with it."""

    max_pointers: int = 16
    """Object pointers per object (gated): prompted frames' pointers plus those of the
    ``max_pointers - 1`` most recent valid frames (SAM2 uses 16)."""

    min_object_score: float = 0.0
    """A tracked frame is written only if its object-score *logit* is above this (0 = SAM2's presence test)."""

    min_iou: float = 0.5
    """A tracked frame is written only if the decoder's predicted IoU of its mask is at least this."""

    storage_dtype: Literal["bfloat16", "model"] = "bfloat16"
    """Dtype of stored spatial memories: ``"bfloat16"`` as SAM2 (halves the bank), or ``"model"`` (the model
    dtype). bf16 rounding is discontinuous, so float64 comparisons against another implementation are only
    exact with ``"model"`` (1e-15 batching noise occasionally flips a bf16 rounding)."""

    transformers_compat: bool = True
    """Only with ``policy="sam2"``: copy transformers' session quirk of binarising the memory masks of *all*
    objects when any object was prompted on the frame (arguably wrong: per object is correct, and is what
    ``"gated"`` does). Needed for exact equivalence with transformers' session."""

    def __post_init__(self) -> None:
        if self.policy not in ("gated", "sam2"):
            raise ValueError(f"MemoryConfig.policy must be 'gated' or 'sam2', got {self.policy!r}")
        if self.storage_dtype not in ("bfloat16", "model"):
            raise ValueError(
                f"MemoryConfig.storage_dtype must be 'bfloat16' or 'model', got {self.storage_dtype!r}"
            )
        if self.max_prompt_frames < 1:
            raise ValueError(f"MemoryConfig.max_prompt_frames must be >= 1, got {self.max_prompt_frames}")
        if self.num_recent < 0:
            raise ValueError(f"MemoryConfig.num_recent must be >= 0, got {self.num_recent}")
        if self.max_pointers < 1:
            raise ValueError(f"MemoryConfig.max_pointers must be >= 1, got {self.max_pointers}")


@dataclass(frozen=True)
class ResolvedMemoryRule:
    """The numbers a bank actually uses, after applying the policy to the model config."""

    policy: Policy
    max_prompt_frames: int  # -1 = all (sam2 with max_cond_frame_num == -1)
    num_recent: int
    max_pointers: int
    min_object_score: float
    min_iou: float
    batch_binarize_quirk: bool

    @classmethod
    def from_config(
        cls, cfg: MemoryConfig, num_maskmem: int, max_object_pointers: int, max_cond_frame_num: int
    ) -> ResolvedMemoryRule:
        if cfg.policy == "sam2":
            return cls(
                "sam2",
                max_cond_frame_num,
                num_maskmem - 1,
                max_object_pointers,
                0.0,
                0.0,
                cfg.transformers_compat,
            )
        if cfg.num_recent > num_maskmem - 1:
            raise ValueError(
                f"MemoryConfig.num_recent={cfg.num_recent} exceeds what the model has temporal encodings for "
                f"(num_maskmem - 1 = {num_maskmem - 1})"
            )
        return cls(
            "gated",
            cfg.max_prompt_frames,
            cfg.num_recent,
            cfg.max_pointers,
            cfg.min_object_score,
            cfg.min_iou,
            False,
        )


@dataclass(eq=False)
class MemoryEntry:
    """One frame's memory for one object."""

    frame_idx: int
    features: torch.Tensor | None
    """(HW, mem_dim) spatial memory (bfloat16 by default, as SAM2); None once only the pointer is still used."""
    pointer: torch.Tensor
    """(hidden,) object pointer in the model dtype."""
    object_score: float
    """Object-score logit of the frame."""
    iou: float
    """Predicted IoU of the frame's mask."""
    prompted: bool


@dataclass(frozen=True)
class MemoryRead:
    """What one object attends to on one frame (spatial memories and pointers, with temporal positions)."""

    spatial: list[tuple[int, torch.Tensor]]
    """(temporal slot, (HW, mem_dim) features); slot 0 = prompted frame, k = k frames back (or k-th newest)."""
    pointers: list[tuple[int, torch.Tensor]]
    """(temporal offset, (hidden,) pointer)."""


@dataclass(frozen=True)
class BankSizes:
    prompts: int
    recent: int
    with_features: int


@dataclass(eq=False)
class ObjectMemory:
    """The bounded memory bank of one object."""

    rule: ResolvedMemoryRule
    prompts: list[MemoryEntry] = field(default_factory=list)
    recent: deque[MemoryEntry] = field(init=False)

    def __post_init__(self) -> None:
        # Pointers reach further back than spatial memories; keep entries for both, features only where needed.
        self.recent = deque(maxlen=max(self.rule.num_recent, self.rule.max_pointers - 1, 1))

    def is_valid(self, object_score: float, iou: float) -> bool:
        """Whether a tracked frame with these scores may be written (always true under ``sam2``)."""
        if self.rule.policy == "sam2":
            return True
        return object_score > self.rule.min_object_score and iou >= self.rule.min_iou

    @property
    def has_prompt(self) -> bool:
        return bool(self.prompts)

    def write(self, entry: MemoryEntry) -> None:
        if entry.prompted:
            self.prompts.append(entry)
            if self.rule.policy == "gated" and len(self.prompts) > self.rule.max_prompt_frames:
                # keep the first (the original identity) and the most recent corrections
                del self.prompts[1]
            return
        self.recent.append(entry)
        # drop spatial features no read can reach any more: memory stays bounded by num_recent feature maps
        if len(self.recent) > self.rule.num_recent:
            self.recent[-1 - self.rule.num_recent].features = None

    def read(self, frame_idx: int) -> MemoryRead:
        if self.rule.policy == "sam2":
            return self._read_sam2(frame_idx)
        return self._read_gated(frame_idx)

    def _read_gated(self, frame_idx: int) -> MemoryRead:
        spatial: list[tuple[int, torch.Tensor]] = []
        pointers: list[tuple[int, torch.Tensor]] = []
        for e in self.prompts:
            assert e.features is not None
            spatial.append((0, e.features))
            pointers.append((frame_idx - e.frame_idx, e.pointer))
        recent = list(self.recent)
        n = len(recent)
        # oldest first, like SAM2's t-6 .. t-1 order; slot = recency rank
        for i, e in enumerate(recent[max(0, n - self.rule.num_recent) :]):
            rank = min(n, self.rule.num_recent) - i
            assert e.features is not None
            spatial.append((rank, e.features))
        for i, e in enumerate(reversed(recent[max(0, n - (self.rule.max_pointers - 1)) :])):
            pointers.append((i + 1, e.pointer))
        # SAM2 lists pointers newest-first after the prompted ones
        return MemoryRead(spatial, pointers)

    def _select_prompts(self, frame_idx: int) -> tuple[list[MemoryEntry], dict[int, MemoryEntry]]:
        """SAM2's ``_select_closest_cond_frames``: selected prompted frames, and the unselected ones by frame."""
        limit = self.rule.max_prompt_frames
        if limit == -1 or len(self.prompts) <= limit:
            return list(self.prompts), {}
        by_frame = {e.frame_idx: e for e in self.prompts}
        selected: dict[int, MemoryEntry] = {}
        before = max((t for t in by_frame if t < frame_idx), default=None)
        if before is not None:
            selected[before] = by_frame[before]
        after = min((t for t in by_frame if t >= frame_idx), default=None)
        if after is not None:
            selected[after] = by_frame[after]
        rest = sorted((t for t in by_frame if t not in selected), key=lambda t: abs(t - frame_idx))
        for t in rest[: limit - len(selected)]:
            selected[t] = by_frame[t]
        return list(selected.values()), {t: e for t, e in by_frame.items() if t not in selected}

    def _read_sam2(self, frame_idx: int) -> MemoryRead:
        selected, unselected = self._select_prompts(frame_idx)
        spatial: list[tuple[int, torch.Tensor]] = []
        for e in selected:
            assert e.features is not None
            spatial.append((0, e.features))
        tracked = {e.frame_idx: e for e in self.recent}
        for offset in range(self.rule.num_recent, 0, -1):
            recent = tracked.get(frame_idx - offset, unselected.get(frame_idx - offset))
            if recent is not None and recent.features is not None:
                spatial.append((offset, recent.features))
        pointers = [(frame_idx - e.frame_idx, e.pointer) for e in self.prompts if e.frame_idx <= frame_idx]
        for offset in range(1, self.rule.max_pointers):
            if frame_idx - offset < 0:
                break
            recent = tracked.get(frame_idx - offset)
            if recent is not None:
                pointers.append((offset, recent.pointer))
        return MemoryRead(spatial, pointers)

    def sizes(self) -> BankSizes:
        entries = [*self.prompts, *self.recent]
        return BankSizes(len(self.prompts), len(self.recent), sum(e.features is not None for e in entries))

    def frames(self) -> list[int]:
        """Frame indices held (prompted and tracked), for inspection."""
        return [e.frame_idx for e in self.prompts] + [e.frame_idx for e in self.recent]

    def frames_with_features(self) -> list[int]:
        """Frame indices whose spatial memory is still held."""
        return [e.frame_idx for e in [*self.prompts, *self.recent] if e.features is not None]
