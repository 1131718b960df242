"""The Prompter: owns a text prompt over a stream and decides which tracker prompts to issue.

It runs a Detector at start-up (every frame until something is found), then every ``redetect_every``
frames and as soon as one of its objects has been absent for ``lost_after`` frames. Detections are
compared with the tracker's previous output: what overlaps a tracked object is ignored, what matches a
lost object of the same phrase re-anchors it, anything else becomes a new object. Tracker memory is
never reset. The prompter never calls the tracker; the pipeline passes its prompts on (detect/ does not
import track/), so it works with any Tracker.

Loop::

    prompter = TextPrompter(make_detector("oracle"), "apple.")
    previous = None
    for frame in source:
        for p in prompter.prompts(frame, previous):
            tracker.add_object(p.obj_id, **p.tracker_kwargs())  # an existing id = re-anchoring
        out = tracker.step(frame.left)
        previous = FrameResult(frame.index, frame.timestamp, ids=out.ids, labels=[...], masks=out.masks,
                               present=out.present)
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np

from stereotrack.config import Range
from stereotrack.detect.base import Detections, Detector, box_iou, mask_box, parse_text_prompt
from stereotrack.frame import FrameResult, StereoFrame
from stereotrack.prompt import Prompt

DetectReason = Literal["startup", "periodic", "lost"]


@dataclass(frozen=True)
class PrompterConfig:
    """How the Prompter turns detections into tracker prompts."""

    redetect_every: Annotated[int, Range(ge=0, le=1_000_000)] = 30
    """After start-up, run the detector every this many frames (prompts() calls); 0 turns periodic
    re-detection off (start-up and lost-object triggers still run)."""
    lost_after: Annotated[int, Range(ge=0, le=1_000_000)] = 5
    """Run the detector at once when one of our objects has been absent (not present / empty mask) for this
    many consecutive frames; once per loss. 0 turns the trigger off."""
    new_object_iou: Annotated[float, Range(gt=0, le=1)] = 0.3
    """A detection whose box has IoU below this with every tracked object's mask box is not yet tracked."""
    new_object_score: Annotated[float, Range(ge=0, le=1)] = 0.35
    """Minimum detector score for a detection to become a new object (re-anchoring takes any detection
    the detector returned, since it only corrects an object we already have)."""
    max_objects: Annotated[int, Range(ge=1, le=65535)] | None = 10
    """At most this many objects per phrase (lost ones count: they still live in the tracker); None = no cap."""
    reanchor_max_dist: Annotated[float, Range(ge=0, le=2)] = 0.25
    """A detection re-anchors a lost object of its phrase only if its box centre is within this fraction
    of the image diagonal of the object's last seen box centre; farther away it counts as a new object."""
    first_id: Annotated[int, Range(ge=1, le=65535)] = 1
    """First object id to hand out; ids seen in ``previous`` (e.g. user prompts) are skipped as well."""

    def __post_init__(self) -> None:
        if self.redetect_every < 0 or self.lost_after < 0:
            raise ValueError(
                f"PrompterConfig: redetect_every ({self.redetect_every}) and lost_after ({self.lost_after}) "
                "must be >= 0 (0 disables)"
            )
        if not 0.0 < self.new_object_iou <= 1.0:
            raise ValueError(f"PrompterConfig: new_object_iou must be in (0, 1], got {self.new_object_iou}")
        if self.max_objects is not None and self.max_objects < 1:
            raise ValueError(f"PrompterConfig: max_objects must be >= 1 or None, got {self.max_objects}")


@dataclass
class _Track:
    """What the prompter remembers about an object it created."""

    obj_id: int
    phrase: str
    last_box: np.ndarray
    absent: int = 0
    lost_triggered: bool = False


@dataclass(frozen=True, eq=False)
class DetectionRound:
    """What one detector run saw and decided (for drawing and logs)."""

    frame_index: int
    reason: DetectReason
    detections: Detections
    prompts: tuple[Prompt, ...]
    duration_ms: float
    skipped: dict[str, int] = field(default_factory=dict)
    """Why detections led to no prompt: "tracked", "low_score", "cap", "empty_box" -> count."""


class TextPrompter:
    """Turns a text prompt into tracker prompts over a stream (see the module docstring).

    Implements the :class:`stereotrack.prompt.Prompter` protocol; ``Pipeline(prompter=...)`` takes it.
    """

    reads_2d_only = True  # previous: ids, masks, present (the pipeline need not wait for its 3-D stage)

    def __init__(
        self, detector: Detector, text: str | Sequence[str], config: PrompterConfig | None = None
    ) -> None:
        self.detector = detector
        self.phrases: list[str] = parse_text_prompt(text)
        self.config = config or PrompterConfig()
        self._next_id = self.config.first_id
        self.reset()

    # --- public state ---------------------------------------------------------------------------

    @property
    def started(self) -> bool:
        """True once start-up found the text (a detection scoring at least ``new_object_score``)."""
        return self._started

    @property
    def objects(self) -> dict[int, str]:
        """Objects this prompter created: id -> phrase."""
        return {i: t.phrase for i, t in self._tracks.items()}

    @property
    def lost_ids(self) -> list[int]:
        """Our objects absent from the tracker's last output."""
        return [i for i, t in self._tracks.items() if t.absent > 0]

    @property
    def last_round(self) -> DetectionRound | None:
        """The latest detector run (None before the first)."""
        return self._last_round

    @property
    def last_detections(self) -> Detections | None:
        """What the detector returned last time it ran (for drawing); None before the first run."""
        return self._last_round.detections if self._last_round else None

    def reset(self) -> None:
        """Forget all objects and go back to start-up. Ids keep counting up, so none is ever reused."""
        self._tracks: dict[int, _Track] = {}
        self._started = False
        self._calls = 0
        self._last_detect_call: int | None = None
        self._last_round: DetectionRound | None = None

    def remove_object(self, obj_id: int) -> None:
        """Stop managing an object (e.g. the user removed it). A later detection there may add it anew."""
        self._tracks.pop(obj_id, None)

    # --- per frame --------------------------------------------------------------------------------

    def prompts(self, frame: StereoFrame, previous: FrameResult | None) -> list[Prompt]:
        """Prompts to apply before tracking ``frame``; ``previous`` is the tracker's result for the frame before."""
        self._calls += 1
        present = self._observe(previous)
        reason = self._detect_reason()
        if reason is None:
            return []
        t0 = time.perf_counter()
        dets = self.detector.detect(frame.left, self.phrases, frame=frame)
        ms = (time.perf_counter() - t0) * 1e3
        self._last_detect_call = self._calls
        out, skipped = self._assign(dets, present, frame.camera.width, frame.camera.height)
        # Start-up ends once the text is found: new objects, or detections that were already tracked
        # (e.g. by user prompts) or capped; low-score-only rounds keep start-up going.
        if any(p.kind == "new" for p in out) or bool((dets.scores >= self.config.new_object_score).any()):
            self._started = True
        self._last_round = DetectionRound(frame.index, reason, dets, tuple(out), ms, skipped)
        return out

    def _observe(self, previous: FrameResult | None) -> list[np.ndarray]:
        """Update absence counters from the tracker's last output; return the boxes of present objects."""
        if previous is None:
            return []
        present: dict[int, np.ndarray] = {}
        masks = previous.masks
        for row, obj_id in enumerate(previous.ids.tolist()):
            self._next_id = max(self._next_id, int(obj_id) + 1)
            box = mask_box(masks[row]) if masks is not None else None
            flag = bool(previous.present[row]) if previous.present is not None else True
            if box is not None and flag:
                present[int(obj_id)] = box
        for obj_id, track in self._tracks.items():
            if obj_id in present:
                track.absent = 0
                track.lost_triggered = False
                track.last_box = present[obj_id]
            else:
                track.absent += 1
        return list(present.values())

    def _detect_reason(self) -> DetectReason | None:
        cfg = self.config
        if not self._started:
            return "startup"
        if cfg.lost_after:
            newly_lost = [
                t for t in self._tracks.values() if t.absent >= cfg.lost_after and not t.lost_triggered
            ]
            if newly_lost:
                for t in newly_lost:
                    t.lost_triggered = True
                return "lost"
        assert self._last_detect_call is not None
        if cfg.redetect_every and self._calls - self._last_detect_call >= cfg.redetect_every:
            return "periodic"
        return None

    def _assign(
        self, dets: Detections, present_boxes: list[np.ndarray], width: int, height: int
    ) -> tuple[list[Prompt], dict[str, int]]:
        cfg = self.config
        occupied = list(present_boxes)
        reach = cfg.reanchor_max_dist * float(np.hypot(width, height))
        out: list[Prompt] = []
        skipped = {"tracked": 0, "low_score": 0, "cap": 0, "empty_box": 0}
        reanchored: set[int] = set()
        for i in np.argsort(-dets.scores, kind="stable"):
            box, score, phrase = dets.boxes[i], float(dets.scores[i]), dets.phrases[i]
            if not (np.isfinite(box).all() and box[2] > box[0] and box[3] > box[1]):
                skipped["empty_box"] += 1  # a degenerate box is no prompt (Prompt would refuse it)
                continue
            # Boxes prompted earlier in this round count as tracked, so duplicate boxes add one object.
            if occupied and box_iou(box, np.asarray(occupied)).max() >= cfg.new_object_iou:
                skipped["tracked"] += 1
                continue
            lost = self._nearest_lost(phrase, box, reach, reanchored)
            if lost is not None:
                reanchored.add(lost.obj_id)
                lost.last_box = box.copy()
                out.append(Prompt(lost.obj_id, box=tuple(box), label=phrase, kind="reanchor", score=score))
                occupied.append(box)
                continue
            if score < cfg.new_object_score:
                skipped["low_score"] += 1
                continue
            n_phrase = sum(t.phrase == phrase for t in self._tracks.values())
            if cfg.max_objects is not None and n_phrase >= cfg.max_objects:
                skipped["cap"] += 1
                continue
            obj_id = self._next_id
            self._next_id += 1
            self._tracks[obj_id] = _Track(obj_id, phrase, box.copy())
            out.append(Prompt(obj_id, box=tuple(box), label=phrase, kind="new", score=score))
            occupied.append(box)
        return out, {k: v for k, v in skipped.items() if v}

    def _nearest_lost(self, phrase: str, box: np.ndarray, reach: float, taken: set[int]) -> _Track | None:
        centre = (box[:2] + box[2:]) / 2
        best, best_d = None, reach
        for t in self._tracks.values():
            if t.absent == 0 or t.phrase != phrase or t.obj_id in taken:
                continue
            d = float(np.linalg.norm((t.last_box[:2] + t.last_box[2:]) / 2 - centre))
            if d <= best_d:
                best, best_d = t, d
        return best


Prompter = TextPrompter
"""Older name of :class:`TextPrompter` (the protocol is :class:`stereotrack.prompt.Prompter`)."""
