"""GroundingDINO through transformers (``GroundingDinoForObjectDetection``), PIL preprocessing, no torchvision.

torch and transformers are imported when a detector is built, not when this module is imported.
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
    format_text_prompt,
    nms_per_phrase,
    parse_text_prompt,
)
from stereotrack.registry import register

if TYPE_CHECKING:
    from stereotrack.frame import StereoFrame

# The model splits phrases on these BERT-uncased ids ([CLS], [SEP], ".", "?"); a tokenizer that maps them
# elsewhere would silently merge all phrases into one.
BERT_SPECIAL_IDS = {"[CLS]": 101, "[SEP]": 102, ".": 1012, "?": 1029}


@dataclass(frozen=True)
class GroundingDinoDetectorConfig(TransformersDetectorConfig):
    """Options of the ``grounding-dino`` detector."""

    model_id: str = "IDEA-Research/grounding-dino-tiny"
    box_threshold: Annotated[float, Range(ge=-1, le=1)] = 0.35
    """Keep a query box when its best token probability exceeds this (GroundingDINO's box threshold;
    a negative value keeps every box)."""
    text_threshold: Annotated[float, Range(ge=-1, le=1)] = 0.25
    """Keep a box only if its best phrase's token probability exceeds this (GroundingDINO's text threshold)."""
    shortest_edge: Annotated[int, Range(ge=32, le=8192)] | None = None
    """Resize the image so its short side is this many pixels. With both this and ``longest_edge`` None the
    checkpoint's preprocessor setting applies (800 / 1333 for the hub models); setting one of them makes the
    other default to 800 / max(1333, shortest_edge)."""
    longest_edge: Annotated[int, Range(ge=32, le=8192)] | None = None
    """Cap on the long side after resizing (see ``shortest_edge``)."""
    nms_iou: Annotated[float, Range(ge=0, le=1)] | None = 0.7


@register(
    "detector",
    "grounding-dino",
    help="GroundingDINO open-vocabulary boxes (transformers)",
    extra="models",
    config=GroundingDinoDetectorConfig,
)
class GroundingDinoDetector(TransformersDetector):
    """Open-vocabulary boxes with GroundingDINO.

    Each box is assigned the phrase whose tokens score highest for it; its score is that phrase's best
    token probability. ``make_detector("grounding-dino", box_threshold=0.3)`` overrides config fields.
    """

    backend = "grounding-dino"
    title = "GroundingDINO"
    config_class = GroundingDinoDetectorConfig
    config: GroundingDinoDetectorConfig

    def _classes(self) -> tuple[Any, Any]:
        from transformers import GroundingDinoForObjectDetection, GroundingDinoImageProcessorPil

        return GroundingDinoForObjectDetection, GroundingDinoImageProcessorPil

    def _setup(self) -> None:
        cfg = self.config
        # Resize override applied per call, so it works for loaded and injected processors alike.
        self._size: dict[str, int] | None = None
        if cfg.shortest_edge is not None or cfg.longest_edge is not None:
            short = cfg.shortest_edge or 800
            self._size = {"shortest_edge": short, "longest_edge": cfg.longest_edge or max(1333, short)}
        self._check_tokenizer()

    def _check_tokenizer(self) -> None:
        tok = self.tokenizer
        got = {
            "[CLS]": tok.cls_token_id,
            "[SEP]": tok.sep_token_id,
            ".": tok.convert_tokens_to_ids("."),
            "?": tok.convert_tokens_to_ids("?"),
        }
        wrong = {k: v for k, v in got.items() if v != BERT_SPECIAL_IDS[k]}
        if wrong:
            raise ValueError(
                f"GroundingDINO detector ({self.config.model_id}): tokenizer ids {wrong} differ from BERT-uncased "
                f"{BERT_SPECIAL_IDS}; the model splits phrases on those ids, so use the checkpoint's own BERT "
                "tokenizer (or a vocab that keeps these ids)"
            )

    def _phrase_tokens(self, caption: str, phrases: list[str]) -> tuple[dict[str, Any], np.ndarray]:
        """Tokenise the caption and return (model inputs, (P, T) bool map phrase -> its tokens)."""
        enc = self.tokenizer(
            caption, return_tensors="pt", return_token_type_ids=True, return_offsets_mapping=True
        )
        offsets = enc.pop("offset_mapping")[0].numpy()
        n_tokens = offsets.shape[0]
        max_len = int(self.model.config.max_text_len)
        if n_tokens > max_len:
            raise ValueError(
                f"GroundingDINO detector: text prompt {caption!r} is {n_tokens} tokens, more than the model's "
                f"{max_len}; use fewer or shorter phrases"
            )
        # Character span of each phrase in the caption we built ("p1. p2. ..."), so offsets map tokens to it.
        spans, pos = [], 0
        for p in phrases:
            start = caption.index(p, pos)
            spans.append((start, start + len(p)))
            pos = start + len(p)
        owner = np.zeros((len(phrases), n_tokens), dtype=bool)
        ids = enc["input_ids"][0].tolist()
        for t, (s, e) in enumerate(offsets):
            if e <= s or ids[t] in BERT_SPECIAL_IDS.values():
                continue
            for k, (ps, pe) in enumerate(spans):
                if s >= ps and e <= pe:
                    owner[k, t] = True
        missing = [p for p, row in zip(phrases, owner, strict=True) if not row.any()]
        if missing:
            raise ValueError(f"GroundingDINO detector: phrases {missing} produced no tokens in {caption!r}")
        return dict(enc), owner

    def detect(
        self, rgb: np.ndarray, text: str | Sequence[str], frame: StereoFrame | None = None
    ) -> Detections:
        rgb = check_rgb(rgb, "GroundingDINO detector")
        cfg = self.config
        torch = self._torch
        phrases = parse_text_prompt(text)
        caption = format_text_prompt(phrases)
        text_inputs, owner = self._phrase_tokens(caption, phrases)
        pixels = self.image_processor(
            images=rgb, return_tensors="pt", **({"size": self._size} if self._size else {})
        )
        inputs = {k: v.to(cfg.device) for k, v in {**pixels, **text_inputs}.items()}
        with torch.inference_mode():
            out = self.model(**inputs)
        n_tokens = owner.shape[1]
        probs = torch.sigmoid(out.logits[0, :, :n_tokens]).float().cpu().numpy()  # (Q, T)
        boxes_cxcywh = out.pred_boxes[0].float().cpu().numpy()  # (Q, 4), relative to the image
        return self.postprocess(probs, boxes_cxcywh, owner, phrases, rgb.shape[1], rgb.shape[0])

    def postprocess(
        self,
        probs: np.ndarray,
        boxes_cxcywh: np.ndarray,
        owner: np.ndarray,
        phrases: list[str],
        width: int,
        height: int,
    ) -> Detections:
        """Token probabilities (Q, T) + relative cx,cy,w,h boxes -> pixel Detections labelled by phrase."""
        cfg = self.config
        # Per-phrase score: the best probability over that phrase's tokens.
        phrase_scores = np.stack([np.where(row, probs, 0.0).max(axis=1) for row in owner], axis=1)  # (Q, P)
        box_scores = np.where(owner.any(axis=0), probs, 0.0).max(axis=1)
        best = phrase_scores.argmax(axis=1)
        best_score = phrase_scores[np.arange(len(best)), best]
        keep = (box_scores > cfg.box_threshold) & (best_score > cfg.text_threshold)
        cx, cy, w, h = boxes_cxcywh[keep].T
        boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1) * [
            width,
            height,
            width,
            height,
        ]
        boxes = np.clip(boxes, 0, [width, height, width, height])
        dets = Detections(boxes, best_score[keep], [phrases[i] for i in best[keep]])
        return nms_per_phrase(dets, cfg.nms_iou)[: cfg.max_detections]
