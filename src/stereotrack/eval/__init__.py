"""Evaluation: metrics (pure numpy/OpenCV) and folder-level segmentation and depth evaluation.

``stereotrack.eval.iou(a, b)``, ``boundary_iou(a, b, dilation_ratio=0.02)``, ``f_measure(pred, gt)``,
``j_and_f(pred, gt)`` and ``depth_errors(pred, gt, mask=None, z_range=None)`` work on arrays;
``evaluate_segmentation`` / ``evaluate_depth`` (in ``stereotrack.eval.seg`` / ``.depth``) on folders.
Those two are imported on first access, so stages may import the metrics without pulling in the
folder readers (metrics sit at the bottom of the dependency graph, the folder tools on top).
"""

from typing import Any

from stereotrack.eval.metrics import (
    DepthErrors,
    FScores,
    JFScores,
    boundary_iou,
    depth_errors,
    f_measure,
    f_measure_scores,
    iou,
    j_and_f,
    j_and_f_scores,
    mask_to_boundary,
)

__all__ = [
    "DepthErrors",
    "FScores",
    "JFScores",
    "boundary_iou",
    "depth_errors",
    "evaluate_depth",
    "evaluate_segmentation",
    "f_measure",
    "f_measure_scores",
    "format_depth_table",
    "format_seg_table",
    "iou",
    "j_and_f",
    "j_and_f_scores",
    "mask_to_boundary",
]

_LAZY = {
    "evaluate_segmentation": "stereotrack.eval.seg",
    "format_seg_table": "stereotrack.eval.seg",
    "evaluate_depth": "stereotrack.eval.depth",
    "format_depth_table": "stereotrack.eval.depth",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'stereotrack.eval' has no attribute {name!r}")
