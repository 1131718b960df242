"""OWLv2 through transformers (``Owlv2ForObjectDetection``, ``Owlv2ImageProcessorPil``; needs scipy).

Each phrase is one text query; a box takes the phrase of its best query. torch and transformers are
imported when a detector is built, not when this module is imported.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np

from stereotrack.config import Range
from stereotrack.detect._loading import TransformersDetector, TransformersDetectorConfig
from stereotrack.detect.base import (
    Detections,
    check_rgb,
    nms_per_phrase,
    parse_text_prompt,
)
from stereotrack.registry import register

if TYPE_CHECKING:
    from stereotrack.frame import StereoFrame


@dataclass(frozen=True)
class Owlv2DetectorConfig(TransformersDetectorConfig):
    """Options of the ``owlv2`` detector."""

    model_id: str = "google/owlv2-base-patch16-ensemble"
    score_threshold: Annotated[float, Range(ge=-1, le=1)] = 0.1
    """Keep a box when the sigmoid of its best query logit exceeds this (transformers' default 0.1; a
    negative value keeps every box)."""
    query_template: str = "{}"
    """Text sent per phrase; ``"a photo of a {}"`` is the CLIP-style alternative."""
    nms_iou: Annotated[float, Range(ge=0, le=1)] | None = 0.3
    """OWLv2 emits one box per patch, so overlapping boxes of a phrase are suppressed above this IoU."""


@register(
    "detector",
    "owlv2",
    help="OWLv2 open-vocabulary boxes (transformers)",
    extra="models",
    config=Owlv2DetectorConfig,
)
class Owlv2Detector(TransformersDetector):
    """Open-vocabulary boxes with OWLv2. ``make_detector("owlv2", score_threshold=0.2)`` overrides config fields."""

    backend = "owlv2"
    title = "OWLv2"
    config_class = Owlv2DetectorConfig
    config: Owlv2DetectorConfig

    def _require(self, what: str) -> None:
        try:
            import scipy  # noqa: F401  (Owlv2ImageProcessorPil resizes with scipy)
        except ImportError as e:
            raise ImportError(f"{what} needs scipy for its image processor; `pip install scipy`") from e

    def _classes(self) -> tuple[Any, Any]:
        from transformers import Owlv2ForObjectDetection, Owlv2ImageProcessorPil

        return Owlv2ForObjectDetection, Owlv2ImageProcessorPil

    def _setup(self) -> None:
        cfg = self.config
        if "{}" not in cfg.query_template:
            raise ValueError(
                f"owlv2 detector: query_template {cfg.query_template!r} needs a '{{}}' for the phrase"
            )
        self._max_text = int(self.model.config.text_config.max_position_embeddings)

    def _encode_queries(self, phrases: list[str]) -> dict[str, Any]:
        queries = [self.config.query_template.format(p) for p in phrases]
        lengths = [len(self.tokenizer(q)["input_ids"]) for q in queries]
        too_long = [q for q, n in zip(queries, lengths, strict=True) if n > self._max_text]
        if too_long:
            raise ValueError(
                f"owlv2 detector: queries {too_long} exceed the text encoder's {self._max_text} tokens; shorten them"
            )
        # OWL's text encoder pools at the end-of-text token, so pad every query to the fixed length it was trained at.
        enc = self.tokenizer(queries, padding="max_length", max_length=self._max_text, return_tensors="pt")
        return {"input_ids": enc["input_ids"], "attention_mask": enc["attention_mask"]}

    def detect(
        self, rgb: np.ndarray, text: str | Sequence[str], frame: StereoFrame | None = None
    ) -> Detections:
        rgb = check_rgb(rgb, "OWLv2 detector")
        cfg = self.config
        torch = self._torch
        phrases = parse_text_prompt(text)
        pixels = self.image_processor(images=rgb, return_tensors="pt")
        inputs = {k: v.to(cfg.device) for k, v in {**pixels, **self._encode_queries(phrases)}.items()}
        with torch.inference_mode():
            out = self.model(**inputs)
        logits = out.logits[0].float().cpu().numpy()  # (patches, phrases)
        boxes_cxcywh = out.pred_boxes[0].float().cpu().numpy()
        return self.postprocess(logits, boxes_cxcywh, phrases, rgb.shape[1], rgb.shape[0])

    def postprocess(
        self, logits: np.ndarray, boxes_cxcywh: np.ndarray, phrases: list[str], width: int, height: int
    ) -> Detections:
        """Query logits (Q, P) + boxes relative to the padded square -> pixel Detections labelled by phrase."""
        cfg = self.config
        best = logits.argmax(axis=1)
        # Stable sigmoid: exp(-logaddexp(0, -x)) never overflows for very negative logits.
        scores = np.exp(-np.logaddexp(0.0, -logits[np.arange(len(best)), best]))
        keep = scores > cfg.score_threshold
        cx, cy, w, h = boxes_cxcywh[keep].T
        # The processor pads the image to a square (bottom/right) before resizing, so boxes are relative
        # to the long side for both axes.
        side = max(width, height)
        boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1) * side
        boxes = np.clip(boxes, 0, [width, height, width, height])
        dets = Detections(boxes, scores[keep], [phrases[i] for i in best[keep]])
        dets = dets[dets.areas > 0]  # boxes wholly in the padding
        return nms_per_phrase(dets, cfg.nms_iou)[: cfg.max_detections]
