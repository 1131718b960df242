"""The Tracker protocol: object identities and masks over a stream."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True, eq=False)
class ObjectMask:
    """One object's tracker output in one frame (a row of TrackOutput)."""

    id: int
    mask: np.ndarray
    score: float
    iou: float
    present: bool


@dataclass(eq=False)
class TrackOutput:
    """Tracker output for one frame, struct of arrays over N objects (rows ordered by id)."""

    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """(N,) int64 object ids."""
    masks: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0), dtype=bool))
    """(N, H, W) bool masks at the input frame's full resolution."""
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(N,) object (presence) score, probability in [0, 1]."""
    ious: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(N,) predicted IoU of the mask (tracker's own estimate), NaN if the tracker has none."""
    present: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    """(N,) bool: the object is judged visible in this frame."""

    def __len__(self) -> int:
        return len(self.ids)

    def __iter__(self) -> Iterator[ObjectMask]:
        for i in range(len(self)):
            yield ObjectMask(
                int(self.ids[i]),
                self.masks[i],
                float(self.scores[i]),
                float(self.ious[i]),
                bool(self.present[i]),
            )

    @classmethod
    def empty(cls, height: int, width: int) -> TrackOutput:
        return cls(masks=np.zeros((0, height, width), dtype=bool))


@runtime_checkable
class Tracker(Protocol):
    """Keeps object identities over a stream. Prompts added between frames apply to the next ``step``.

    Prompt coordinates are pixels of the full-resolution input frame: ``box`` is [x0, y0, x1, y1];
    ``points`` (K, 2) as (x, y) with ``labels`` (K,) 1 = foreground, 0 = background; ``mask`` (H, W) bool.
    Prompting an existing id is a correction (re-anchoring) of that object.

    A tracker that wants the frame's metric depth in ``step`` sets a class attribute
    ``uses_depth = True``; the pipeline then runs depth before tracking instead of beside it.
    Prompts are checked with :class:`stereotrack.prompt.Prompt` (one rule for every tracker).
    Backends register with ``stereotrack.registry`` (kind ``tracker``); the factory is called as
    ``factory(camera, config=<its config>, device=...)``.
    """

    def add_object(
        self,
        obj_id: int,
        *,
        box: np.ndarray | None = None,
        points: np.ndarray | None = None,
        labels: np.ndarray | None = None,
        mask: np.ndarray | None = None,
    ) -> None: ...

    def remove_object(self, obj_id: int) -> None: ...

    def reset(self) -> None:
        """Forget all objects and memory; models stay loaded."""
        ...

    def step(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> TrackOutput:
        """Process one (H, W, 3) uint8 RGB frame (metric depth optional, used by depth-aware trackers)."""
        ...

    @property
    def object_ids(self) -> list[int]: ...
