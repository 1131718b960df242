"""The Detector protocol: open-vocabulary boxes from a text prompt, plus the shared pieces.

Text follows GroundingDINO's convention: phrases separated by periods, ``"apple. single banana."``.
Every backend returns ``Detections`` whose ``phrases`` are exactly the parsed phrases, so the prompter
can label objects by phrase whatever the backend.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, TypeVar, runtime_checkable

import numpy as np

from stereotrack import registry
from stereotrack.frame import mask_box as mask_box  # re-exported: the one mask-to-box rule

if TYPE_CHECKING:
    from stereotrack.frame import StereoFrame


@dataclass(frozen=True, eq=False)
class Detections:
    """Detections in one image, struct of arrays over N boxes; index it like a numpy array.

    ``dets[dets.scores > 0.5]``, ``dets[[2, 0]]`` and ``dets[1:]`` return new ``Detections``;
    ``dets[i]`` with an int returns a one-row ``Detections`` too (so the type never changes).
    """

    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    """(N, 4) float64 boxes [x0, y0, x1, y1] in pixels of the input image (x1/y1 exclusive, like masks)."""
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(N,) float64 confidence in [0, 1]."""
    phrases: list[str] = field(default_factory=list)
    """(N,) the prompt phrase each box was matched to (one of the parsed phrases)."""

    def __post_init__(self) -> None:
        boxes = np.asarray(self.boxes, dtype=np.float64).reshape(-1, 4)
        scores = np.asarray(self.scores, dtype=np.float64).reshape(-1)
        phrases = list(self.phrases)
        if not (len(boxes) == len(scores) == len(phrases)):
            raise ValueError(
                f"Detections: boxes {len(boxes)}, scores {len(scores)} and phrases {len(phrases)} "
                "must have the same length"
            )
        # Frozen dataclass: normalise the arrays once, at construction.
        object.__setattr__(self, "boxes", boxes)
        object.__setattr__(self, "scores", scores)
        object.__setattr__(self, "phrases", phrases)

    def __len__(self) -> int:
        return len(self.scores)

    def __getitem__(self, index: int | slice | Sequence[int] | np.ndarray) -> Detections:
        if isinstance(index, (int, np.integer)):
            index = [int(index)]
        rows = np.arange(len(self))[index]
        return Detections(self.boxes[rows], self.scores[rows], [self.phrases[i] for i in rows])

    def __repr__(self) -> str:
        items = ", ".join(f"{p}:{s:.2f}" for p, s in zip(self.phrases, self.scores, strict=True))
        return f"Detections(n={len(self)}, [{items}])"

    @classmethod
    def empty(cls) -> Detections:
        return cls()

    @classmethod
    def concatenate(cls, parts: Sequence[Detections]) -> Detections:
        if not parts:
            return cls()
        return cls(
            np.concatenate([p.boxes for p in parts]),
            np.concatenate([p.scores for p in parts]),
            [ph for p in parts for ph in p.phrases],
        )

    def of_phrase(self, phrase: str) -> Detections:
        """The rows matched to one phrase."""
        return self[np.array([p == phrase for p in self.phrases], dtype=bool)]

    def sorted(self) -> Detections:
        """Rows by descending score (stable, so ties keep detector order)."""
        return self[np.argsort(-self.scores, kind="stable")]

    @property
    def areas(self) -> np.ndarray:
        return box_area(self.boxes)


def box_area(boxes: np.ndarray) -> np.ndarray:
    """(N,) areas of (N, 4) xyxy boxes; degenerate boxes have area 0."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) IoU between (N, 4) and (M, 4) xyxy boxes; 0 where a union is empty."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    union = box_area(a)[:, None] + box_area(b)[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy non-maximum suppression; returns kept row indices by descending score."""
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    keep: list[int] = []
    while len(order):
        i = int(order[0])
        keep.append(i)
        rest = order[1:]
        order = rest[box_iou(boxes[i], boxes[rest])[0] <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


def nms_per_phrase(dets: Detections, iou_threshold: float | None) -> Detections:
    """NMS within each phrase (boxes of different phrases never suppress each other); sorted by score."""
    if iou_threshold is None or len(dets) == 0:
        return dets.sorted()
    keep: list[int] = []
    phrases = np.asarray(dets.phrases, dtype=object)
    for phrase in dict.fromkeys(dets.phrases):
        rows = np.nonzero(phrases == phrase)[0]
        keep.extend(rows[nms(dets.boxes[rows], dets.scores[rows], iou_threshold)].tolist())
    return dets[np.asarray(keep, dtype=np.int64)].sorted()


# --- text prompts ---------------------------------------------------------------------------------

_PROMPT_EXAMPLE = "'apple. single banana.'"


def parse_text_prompt(text: str | Sequence[str]) -> list[str]:
    """Split a GroundingDINO-style text prompt into normalised phrases.

    ``"Apple. single  banana."`` -> ``["apple", "single banana"]``: phrases are separated by ``.``, the
    final period is optional, case and runs of whitespace are normalised, duplicates are dropped.
    A list of phrases is accepted as well (each must be one phrase, no periods).

    Raises ``ValueError`` for empty text, empty phrases (``"apple..banana"``), phrases without letters
    or digits, and ``?`` (GroundingDINO splits phrases on it, so it would silently cut a phrase).
    """
    if isinstance(text, str):
        raw = text
        # GroundingDINO captions end with "."; drop one trailing period so "apple." and "apple" agree.
        body = raw.strip()
        if not body:
            raise ValueError(
                f"text prompt is empty; give phrases separated by periods, e.g. {_PROMPT_EXAMPLE}"
            )
        if body.endswith("."):
            body = body[:-1]
        parts = body.split(".")
    elif isinstance(text, Sequence) and all(isinstance(t, str) for t in text):
        raw = repr(list(text))
        if not text:
            raise ValueError(
                f"text prompt is an empty list; give at least one phrase, e.g. {_PROMPT_EXAMPLE}"
            )
        for t in text:
            if "." in t.strip().rstrip("."):
                raise ValueError(
                    f"text prompt {raw}: list item {t!r} holds several phrases; pass one phrase per item "
                    f"or a single string like {_PROMPT_EXAMPLE}"
                )
        parts = [t.strip().rstrip(".") for t in text]
    else:
        raise TypeError(
            f"text prompt must be a str like {_PROMPT_EXAMPLE} or a list of phrases, got {type(text).__name__}"
        )
    phrases: list[str] = []
    for i, part in enumerate(parts):
        phrase = re.sub(r"\s+", " ", part).strip().lower()
        if not phrase:
            raise ValueError(
                f"text prompt {raw!r}: phrase {i + 1} is empty (two periods in a row or a leading period); "
                f"separate phrases with single periods, e.g. {_PROMPT_EXAMPLE}"
            )
        if "?" in phrase:
            raise ValueError(
                f"text prompt {raw!r}: phrase {phrase!r} contains '?', which GroundingDINO treats as a phrase "
                "separator; remove it"
            )
        if not re.search(r"[^\W_]", phrase):
            raise ValueError(f"text prompt {raw!r}: phrase {phrase!r} has no letters or digits")
        if phrase not in phrases:
            phrases.append(phrase)
    return phrases


def format_text_prompt(phrases: Sequence[str]) -> str:
    """The canonical caption for phrases: ``["apple", "single banana"]`` -> ``"apple. single banana."``."""
    return "".join(f"{p}. " for p in phrases).strip()


# --- protocol and registry ------------------------------------------------------------------------


@runtime_checkable
class Detector(Protocol):
    """Finds boxes for text phrases in one RGB image.

    ``text`` is a prompt string (``"apple. single banana."``) or a list of phrases; each returned
    detection's phrase is one of ``parse_text_prompt(text)``. ``frame`` is the StereoFrame the image came
    from, for detectors that need more than pixels (the oracle reads its ground truth); model-based
    detectors ignore it.
    """

    def detect(
        self, rgb: np.ndarray, text: str | Sequence[str], frame: StereoFrame | None = None
    ) -> Detections:
        """(H, W, 3) uint8 RGB -> detections with pixel boxes, sorted by descending score."""
        ...


def available_detectors() -> list[str]:
    """Registered detector names (``registry.names("detector")``)."""
    return registry.names("detector")


def make_detector(name: str, **options: object) -> Detector:
    """Build a detector by registry name: ``make_detector("grounding-dino", box_threshold=0.3)``."""
    return registry.create("detector", name, **options)


def check_rgb(rgb: np.ndarray, who: str) -> np.ndarray:
    """Validate an (H, W, 3) uint8 RGB image, naming the detector in the error."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"{who}: expected an (H, W, 3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
    return rgb


C = TypeVar("C")


def apply_options(config: C, options: dict[str, object], who: str) -> C:
    """``config`` with ``options`` replacing fields; unknown or mistyped ones are an error naming ``who``."""
    from stereotrack.config import options as build

    return build(type(config), options, f"{who} detector", base=config)
