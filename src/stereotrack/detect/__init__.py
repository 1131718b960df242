"""Open-vocabulary detection from text, and the Prompter that turns detections into tracker prompts.

Importing this package does not import torch: the model backends load it when a detector is built.
Backends register with ``stereotrack.registry`` (kind ``detector``).
"""

from stereotrack.detect._loading import DetectorWeightsNotFoundError
from stereotrack.detect.base import (
    Detections,
    Detector,
    available_detectors,
    box_iou,
    format_text_prompt,
    make_detector,
    mask_box,
    nms,
    parse_text_prompt,
)
from stereotrack.detect.oracle import OracleConfig, OracleDetector, phrase_matches_label
from stereotrack.detect.prompter import (  # Prompter: old name
    DetectionRound,
    Prompter,
    PrompterConfig,
    TextPrompter,
)
from stereotrack.prompt import Prompt

__all__ = [
    "DetectionRound",
    "Detections",
    "Detector",
    "DetectorWeightsNotFoundError",
    "OracleConfig",
    "OracleDetector",
    "Prompt",
    "Prompter",
    "PrompterConfig",
    "TextPrompter",
    "available_detectors",
    "box_iou",
    "format_text_prompt",
    "make_detector",
    "mask_box",
    "nms",
    "parse_text_prompt",
    "phrase_matches_label",
]
