"""The one prompt type: what a user, a detector or the demo asks a tracker to follow.

Coordinates are pixels of the full-resolution left image: ``box`` is [x0, y0, x1, y1] (x1, y1
exclusive), ``points`` are (x, y) clicks with ``labels`` 1 = foreground, 0 = background, ``mask`` an
(H, W) bool array. The pipeline, the Prompter, both trackers and the demo build and check prompts
here, so one rule holds everywhere:

- a prompt has a box, points, or a mask; a mask comes alone; a box and points together are one
  prompt (the box frames the object, the points refine it);
- a box is four finite numbers with x0 < x1, y0 < y1 that overlap the image; ``validate`` clips it
  to the image (a detector's box may stick out of the frame);
- every point lies inside the image, ``0 <= x < width`` and ``0 <= y < height``; at least one point
  is foreground;
- a mask has the image's shape and at least one pixel set.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Literal, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from stereotrack.frame import FrameResult, StereoFrame

PromptKind = Literal["user", "new", "reanchor"]


@dataclass(frozen=True, eq=False)
class Prompt:
    """A spatial prompt for one object (build with :meth:`make` to normalise and check its shape)."""

    obj_id: int
    """Object id the prompt creates, or corrects when the tracker already has it."""
    box: tuple[float, float, float, float] | None = None
    """[x0, y0, x1, y1] box in pixels."""
    points: tuple[tuple[float, float], ...] = ()
    """(x, y) clicks in pixels."""
    labels: tuple[int, ...] = ()
    """One per point: 1 foreground, 0 background (empty = all foreground)."""
    mask: np.ndarray | None = None
    """(H, W) bool mask (not stored in run.json)."""
    label: str = ""
    """Name shown and stored with the object (a detector's phrase)."""
    kind: PromptKind = "user"
    """``user``; from the Prompter: ``new`` (start tracking) or ``reanchor`` (correct a lost object)."""
    score: float = 1.0
    """Detector score of a Prompter's box (1 for user prompts)."""

    def __post_init__(self) -> None:
        who = f"prompt for object {self.obj_id}"
        object.__setattr__(self, "obj_id", int(self.obj_id))
        if not 1 <= self.obj_id <= 65535:  # ids live in uint16 masks, 0 = background: no silent wrap
            raise ValueError(f"{who}: object ids must be 1..65535, got {self.obj_id}")
        if self.box is not None:
            b = np.asarray(self.box, dtype=np.float64).reshape(-1)
            if b.size != 4 or not np.isfinite(b).all():
                raise ValueError(f"{who}: box must be 4 finite numbers [x0, y0, x1, y1], got {self.box!r}")
            if b[2] <= b[0] or b[3] <= b[1]:
                raise ValueError(f"{who}: box {b.tolist()} needs x0 < x1 and y0 < y1")
            object.__setattr__(self, "box", tuple(float(v) for v in b))
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.size:
            pts = pts.reshape(-1, 2) if pts.ndim == 1 and pts.size == 2 else pts
            if pts.ndim != 2 or pts.shape[1] != 2 or not np.isfinite(pts).all():
                raise ValueError(f"{who}: points must be (K, 2) finite (x, y), got shape {pts.shape}")
            object.__setattr__(self, "points", tuple((float(x), float(y)) for x, y in pts))
        else:
            object.__setattr__(self, "points", ())
        labels = tuple(int(v) for v in np.asarray(self.labels).reshape(-1))
        if not labels and self.points:
            labels = (1,) * len(self.points)
        if len(labels) != len(self.points) or not set(labels) <= {0, 1}:
            raise ValueError(
                f"{who}: need one label in {{0, 1}} per point; got {len(self.points)} points, labels {list(labels)}"
            )
        if self.points and 1 not in labels:
            raise ValueError(f"{who}: at least one point must be foreground (label 1)")
        object.__setattr__(self, "labels", labels)
        if self.mask is not None:
            m = np.asarray(self.mask)
            if self.box is not None or self.points:
                raise ValueError(f"{who}: give a mask alone, not with a box or points")
            if m.ndim != 2:
                raise ValueError(f"{who}: mask must be 2-D (H, W), got shape {m.shape}")
            if not m.any():
                raise ValueError(f"{who}: mask is empty")
            object.__setattr__(self, "mask", m.astype(bool, copy=False))
        if self.box is None and not self.points and self.mask is None:
            raise ValueError(f"{who}: give a box, points or a mask")

    @classmethod
    def make(
        cls,
        obj_id: int,
        *,
        box: Sequence[float] | np.ndarray | None = None,
        points: Sequence[Sequence[float]] | np.ndarray | None = None,
        labels: Sequence[int] | np.ndarray | None = None,
        mask: np.ndarray | None = None,
        label: str = "",
    ) -> Prompt:
        """The prompt from the keyword form trackers take (``add_object(obj_id, box=..., ...)``)."""
        if labels is not None and points is None:
            raise ValueError(f"prompt for object {obj_id}: labels= needs points=")
        # shapes are checked (with messages naming the object) in __post_init__
        return cls(
            int(obj_id),
            box=None if box is None else np.asarray(box, np.float64),  # type: ignore[arg-type]  # arrays in, tuples after __post_init__
            points=() if points is None else np.asarray(points, np.float64),  # type: ignore[arg-type]  # arrays in, tuples after __post_init__
            labels=() if labels is None else np.asarray(labels).reshape(-1),  # type: ignore[arg-type]  # arrays in, tuples after __post_init__
            mask=mask,
            label=label,
        )

    def validate(self, width: int, height: int) -> Prompt:
        """This prompt checked against a ``width`` x ``height`` image, its box clipped to the image."""
        who = f"prompt for object {self.obj_id}"
        out = self
        if self.box is not None:
            x0, y0, x1, y1 = self.box
            if x1 <= 0 or y1 <= 0 or x0 >= width or y0 >= height:
                raise ValueError(f"{who}: box {list(self.box)} lies outside the {width}x{height} image")
            clipped = (max(x0, 0.0), max(y0, 0.0), min(x1, float(width)), min(y1, float(height)))
            if clipped != self.box:
                out = replace(out, box=clipped)
        if self.points:
            p = self.points_array
            bad = (p[:, 0] < 0) | (p[:, 0] >= width) | (p[:, 1] < 0) | (p[:, 1] >= height)
            if bad.any():
                raise ValueError(f"{who}: point(s) {p[bad].tolist()} lie outside the {width}x{height} image")
        if self.mask is not None and self.mask.shape != (height, width):
            raise ValueError(
                f"{who}: mask is {self.mask.shape[1]}x{self.mask.shape[0]}, the image is {width}x{height}"
            )
        return out

    # ---- array views for trackers ---------------------------------------------------------------
    @property
    def box_array(self) -> np.ndarray | None:
        """(4,) float64 box, or None."""
        return None if self.box is None else np.asarray(self.box, dtype=np.float64)

    @property
    def points_array(self) -> np.ndarray:
        """(K, 2) float64 points (K may be 0)."""
        return np.asarray(self.points, dtype=np.float64).reshape(-1, 2)

    @property
    def labels_array(self) -> np.ndarray:
        """(K,) int64 point labels."""
        return np.asarray(self.labels, dtype=np.int64)

    def tracker_kwargs(self) -> dict[str, np.ndarray]:
        """The keyword arguments of ``Tracker.add_object`` for this prompt."""
        kw: dict[str, np.ndarray] = {}
        if self.box is not None:
            kw["box"] = np.asarray(self.box, dtype=np.float64)
        if self.points:
            kw["points"] = self.points_array
            kw["labels"] = self.labels_array
        if self.mask is not None:
            kw["mask"] = self.mask
        return kw


@runtime_checkable
class Prompter(Protocol):
    """Decides, frame by frame, which prompts the tracker gets (``Pipeline(prompter=...)``).

    ``prompts`` sees the frame about to be tracked and the previous result; the pipeline validates
    every prompt against the image and passes it to the tracker. ``remove_object`` is called when the
    user removes an object (so it is not brought back), ``reset`` when the pipeline is reset.
    A prompter whose class sets ``reads_2d_only = True`` reads only the previous result's ids, labels,
    masks, scores, present and depth: the overlapped pipeline then hands it that before the previous
    frame's 3-D stage is done (any other prompter waits for it).
    """

    def prompts(self, frame: StereoFrame, previous: FrameResult | None) -> Sequence[Prompt]: ...

    def reset(self) -> None: ...

    def remove_object(self, obj_id: int) -> None: ...
