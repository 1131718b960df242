"""Open-vocabulary detection from text, and the Prompter that turns detections into tracker prompts.

Importing this package does not import torch: the model backends load it when a detector is built.
"""

from stereotrack.detect._loading import DetectorWeightsNotFoundError
from stereotrack.detect.base import (
    DETECTORS,
    Detections,
    Detector,
    available_detectors,
    box_iou,
    format_text_prompt,
    make_detector,
    mask_box,
    nms,
    parse_text_prompt,
    register_detector,
)
from stereotrack.detect.oracle import OracleConfig, OracleDetector, phrase_matches_label
from stereotrack.detect.prompter import DetectionRound, Prompt, Prompter, PrompterConfig

__all__ = [
    "DETECTORS",
    "DetectionRound",
    "Detections",
    "Detector",
    "DetectorWeightsNotFoundError",
    "OracleConfig",
    "OracleDetector",
    "Prompt",
    "Prompter",
    "PrompterConfig",
    "available_detectors",
    "box_iou",
    "format_text_prompt",
    "make_detector",
    "mask_box",
    "nms",
    "parse_text_prompt",
    "phrase_matches_label",
    "register_detector",
]
