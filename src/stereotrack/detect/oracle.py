"""The oracle detector: ground-truth boxes of objects whose label matches a phrase.

For synthetic scenes and annotated recordings, so the prompting logic can be tested and shown on a CPU
without weights. It reads ``frame.gt`` (masks and labels), never the pixels.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np

from stereotrack.config import Range
from stereotrack.detect.base import Detections, apply_options, mask_box, parse_text_prompt
from stereotrack.registry import register

if TYPE_CHECKING:
    from stereotrack.frame import StereoFrame


def _words(text: str) -> list[str]:
    return re.findall(r"[^\W_]+", text.lower())


def phrase_matches_label(phrase: str, label: str) -> bool:
    """Every word of the phrase is a word of the label (case-insensitive, whole words).

    "banana" matches "single banana" and "banana bunch"; "single banana" matches only "single banana";
    "apple" does not match "pineapple".
    """
    words = _words(phrase)
    return bool(words) and set(words) <= set(_words(label))


@dataclass(frozen=True)
class OracleConfig:
    """Options of the ``oracle`` detector."""

    min_visible_px: Annotated[int, Range(ge=0, le=100_000_000)] = 100
    """Ignore objects with fewer visible pixels: a real detector does not fire on a sliver at the border,
    and a sliver makes a poor tracker prompt."""
    score: Annotated[float, Range(ge=0, le=1)] = 1.0
    """Score given to every detection."""


@register(
    "detector", "oracle", help="ground-truth boxes of synthetic/annotated recordings", config=OracleConfig
)
class OracleDetector:
    """Ground-truth boxes for the phrases of the text (needs ``frame.gt`` with masks and labels).

    When an object's label matches several phrases it is reported once, under the most specific one
    (most words; ties go to the earlier phrase), like a real detector that gives each box one label.
    """

    def __init__(self, config: OracleConfig | None = None, **options: Any) -> None:
        self.config = apply_options(config or OracleConfig(), options, "oracle")

    def detect(
        self, rgb: np.ndarray, text: str | Sequence[str], frame: StereoFrame | None = None
    ) -> Detections:
        phrases = parse_text_prompt(text)
        gt = frame.gt if frame is not None else None
        if gt is None or gt.masks is None:
            raise ValueError(
                "oracle detector needs ground truth: pass the StereoFrame (frame=...) of a source with gt masks "
                "and labels (synthetic scenes, annotated recordings); for cameras use grounding-dino or owlv2"
            )
        if rgb is not None and np.asarray(rgb).shape[:2] != gt.masks.shape:
            raise ValueError(
                f"oracle detector: image {np.asarray(rgb).shape[:2]} and gt masks {gt.masks.shape} differ"
            )
        ranked = sorted(enumerate(phrases), key=lambda ip: (-len(_words(ip[1])), ip[0]))
        boxes, phrase_of = [], []
        for obj_id in sorted(gt.labels):
            phrase = next((p for _, p in ranked if phrase_matches_label(p, gt.labels[obj_id])), None)
            if phrase is None:
                continue
            mask = gt.masks == obj_id
            if int(mask.sum()) < max(1, self.config.min_visible_px):
                continue
            box = mask_box(mask)
            assert box is not None  # non-empty mask
            boxes.append(box)
            phrase_of.append(phrase)
        return Detections(np.asarray(boxes).reshape(-1, 4), np.full(len(boxes), self.config.score), phrase_of)
