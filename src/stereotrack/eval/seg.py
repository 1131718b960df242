"""Segmentation evaluation of a folder of predicted instance masks against a recording's ground truth.

A mask folder is ``DIR/masks/`` (a run folder) or ``DIR/gt/masks/`` (a recording) holding uint16
instance PNGs named by frame index (``000000.png``), 0 = background.

Matching (``match``): predicted ids are arbitrary (a run numbers its objects in prompt order, a text
prompt in detection order), so by default (``"overlap"``) each predicted object is assigned to at most
one GT object by the Hungarian algorithm on their mean IoU over the evaluated frames (the same
frames and averaging as the scores below; pairs that never overlap are never matched), as DAVIS and
MOTS evaluations do; the assignment is reported as ``assignment`` (predicted id -> GT id). A GT object
left unmatched is a miss (scored 0 wherever it appears); a predicted object left unmatched is a false
positive, listed under ``extra_pred_ids``. ``"id"`` scores predicted id N against GT id N, for runs
prompted with GT ids.

Averaging: each GT object is scored on every evaluated frame where it appears in the GT or in the
prediction (a frame where only one side has it scores 0 on every metric; frames where neither has it
are skipped, so an object entering late is not rewarded for the frames before it). Its scores are the
means over those frames; the ``mean`` row averages over objects (each object weighs the same, as in
DAVIS). Predicted ids that never occur in the GT masks are listed under ``extra_pred_ids``.

JSON format (``evaluate_segmentation``'s return value, also ``stereotrack eval seg --json``)::

    {"per_object": [{"id": 1, "label": "apple", "iou": 0.93, "biou": 0.71, "j_and_f": 0.88,
                     "j": 0.93, "f": 0.83, "frames": 30}, ...],
     "mean": {"iou": ..., "biou": ..., "j_and_f": ..., "j": ..., "f": ...},
     "frames": [0, 1, 2, ...],
     "skipped": {"missing_in_pred": [...], "missing_in_gt": [...]},
     "extra_pred_ids": [...],
     "match": "overlap", "assignment": {"1": 3, "2": 4},
     "pred_dir": "...", "gt_dir": "..."}

``j`` (DAVIS J) equals ``iou``; ``f`` is the DAVIS boundary F-measure; ``frames`` per object is the
number of frames it was scored on. ``label`` is null when gt/objects.json does not name the id; ``mean`` values are null without objects.

Several runs side by side, per test case (the thesis' Table 5.1): :mod:`stereotrack.eval.seg_cases`.
Frame selection and the mask folders: :mod:`stereotrack.eval.selection`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from stereotrack.eval.metrics import boundary_iou, j_and_f_scores
from stereotrack.eval.report import fmt_value
from stereotrack.eval.selection import (
    FramesArg,
    find_mask_dir,
    frame_stems,
    keyframes,
    read_labels,
    select_frames,
)
from stereotrack.formats import read_uint16

__all__ = ["MATCH_MODES", "evaluate_segmentation", "format_seg_table", "match_by_overlap"]


def _read_mask(path: Path, shape: tuple[int, int] | None, other: Path) -> np.ndarray:
    img = read_uint16(path)
    if shape is not None and img.shape != shape:
        raise ValueError(
            f"{path} is {img.shape[1]}x{img.shape[0]} but {other} is {shape[1]}x{shape[0]}: predicted "
            "masks must be at the recording's resolution (run the tracker at full size or resize the "
            "masks with nearest-neighbour interpolation)"
        )
    return img


def evaluate_segmentation(
    pred_dir: str | Path,
    gt_dir: str | Path,
    frames: FramesArg = None,
    dilation_ratio: float = 0.02,
    bound_th: float = 0.008,
    only: Sequence[int | str] | None = None,
    match: str = "overlap",
) -> dict[str, Any]:
    """Per-object and mean IoU, Boundary IoU and DAVIS J&F of ``pred_dir``'s masks against ``gt_dir``'s.

    ``only``: score just these objects, by GT id (int) or label (str, e.g. "apple": every GT object so
    labelled), as when only the apples of a fruit scene were the target; other ids are ignored on both sides.

    ``pred_dir``: a folder holding ``masks/`` (preferred) or ``gt/masks/``; ``gt_dir``: one holding
    ``gt/masks/`` (preferred) or ``masks/``, with labels from ``gt_dir/gt/objects.json``. See the
    module docstring for the frame selection, the averaging and the returned (JSON-able) dict.
    """
    if gt_dir is None:
        raise ValueError("eval seg: --pred needs --gt REC (the recording with gt/masks/)")
    pred_masks = find_mask_dir(pred_dir, prefer="masks", what="prediction")
    gt_masks = find_mask_dir(gt_dir, prefer="gt/masks", what="ground-truth")
    pred_files, gt_files = frame_stems(pred_masks), frame_stems(gt_masks)
    if isinstance(frames, str) and frames.strip().startswith("keyframes"):
        frames = keyframes(gt_dir, frames.strip().partition(":")[2] or "keyframe")
    selected, skipped = select_frames(pred_files, gt_files, frames, str(pred_masks), str(gt_masks))
    labels = read_labels(gt_dir)
    keep: set[int] | None = None
    if only is not None:
        keep = {int(o) for o in only if not isinstance(o, str)}
        wanted = {o for o in only if isinstance(o, str)}
        keep |= {i for i, name in labels.items() if name in wanted}
        if not keep:
            raise ValueError(
                f"only={list(only)}: no GT object has these ids or labels; {gt_dir}'s labels: {sorted(set(labels.values()))}"
            )

    if match not in MATCH_MODES:
        raise ValueError(f"match={match!r}: choose one of {list(MATCH_MODES)}")
    assignment: dict[int, int] | None = None
    if match == "overlap":
        assignment = match_by_overlap([(pred_files[i], gt_files[i]) for i in selected], _read_mask)
    relabel = _Relabel(assignment)

    # Per object: sums of (iou, biou, j, f, j_and_f) and the number of frames scored.
    sums: dict[int, np.ndarray] = {}
    counts: dict[int, int] = {}
    gt_ids: set[int] = set()
    pred_only_ids: set[int] = set()
    for index in selected:
        gt = _read_mask(gt_files[index], None, gt_files[index])
        pred = relabel(_read_mask(pred_files[index], gt.shape, gt_files[index]))
        in_gt = set(np.unique(gt).tolist()) - {0}
        in_pred = set(np.unique(pred).tolist()) - {0}
        if keep is not None:
            in_gt, in_pred = in_gt & keep, in_pred & keep
        gt_ids |= in_gt
        pred_only_ids |= in_pred - in_gt
        for obj in in_gt | in_pred:
            g, p = gt == obj, pred == obj
            jf = j_and_f_scores(p, g, bound_th)
            scores = np.array([jf.j, boundary_iou(p, g, dilation_ratio), jf.j, jf.f, jf.j_and_f])
            sums[obj] = sums.get(obj, np.zeros(5)) + scores
            counts[obj] = counts.get(obj, 0) + 1

    # Only ids the GT knows are objects; an id the GT never shows is a spurious track.
    per_object = []
    for obj in sorted(gt_ids):
        m = sums[obj] / counts[obj]
        per_object.append(
            {
                "id": int(obj),
                "label": labels.get(obj),
                "iou": float(m[0]),
                "biou": float(m[1]),
                "j_and_f": float(m[4]),
                "j": float(m[2]),
                "f": float(m[3]),
                "frames": counts[obj],
            }
        )
    keys = ("iou", "biou", "j_and_f", "j", "f")
    mean = {k: (float(np.mean([o[k] for o in per_object])) if per_object else None) for k in keys}
    return {
        "per_object": per_object,
        "mean": mean,
        "frames": selected,
        "skipped": skipped,
        "extra_pred_ids": sorted(relabel.original(int(i)) for i in pred_only_ids - gt_ids),
        "match": match,
        "assignment": None if assignment is None else {str(p): g for p, g in sorted(assignment.items())},
        "pred_dir": str(pred_masks),
        "gt_dir": str(gt_masks),
    }


MATCH_MODES = ("overlap", "id")
"""How predicted objects are paired with GT objects (see the module docstring)."""

_UNMATCHED = 1 << 20  # unmatched predicted ids are moved above every uint16 GT id


def match_by_overlap(pairs: Sequence[tuple[Path, Path]], read: Any, min_iou: float = 1e-9) -> dict[int, int]:
    """Predicted id -> GT id maximising the summed mean IoU (Hungarian), over (pred, gt) mask files.

    ``read(path, shape, other)`` reads one uint16 instance mask (checking its shape against ``other``'s).

    A pair's mean IoU averages its per-frame IoU over the frames where either object appears (the
    scoring rule of ``evaluate_segmentation``), so an assignment and its scores agree.
    """
    from scipy.optimize import linear_sum_assignment

    iou_sum: dict[tuple[int, int], float] = {}
    pred_frames: dict[int, int] = {}
    gt_frames: dict[int, int] = {}
    both_frames: dict[tuple[int, int], int] = {}
    for pred_path, gt_path in pairs:
        gt = read(gt_path, None, gt_path).astype(np.int64)
        pred = read(pred_path, gt.shape, gt_path).astype(np.int64)
        p_ids, p_area = np.unique(pred, return_counts=True)
        g_ids, g_area = np.unique(gt, return_counts=True)
        p_area_of = {int(i): int(a) for i, a in zip(p_ids, p_area, strict=True) if i}
        g_area_of = {int(i): int(a) for i, a in zip(g_ids, g_area, strict=True) if i}
        for i in p_area_of:
            pred_frames[i] = pred_frames.get(i, 0) + 1
            for j in g_area_of:
                both_frames[(i, j)] = both_frames.get((i, j), 0) + 1
        for j in g_area_of:
            gt_frames[j] = gt_frames.get(j, 0) + 1
        fg = (pred > 0) & (gt > 0)
        codes, inter = np.unique(pred[fg] * 65536 + gt[fg], return_counts=True)
        for code, n in zip(codes.tolist(), inter.tolist(), strict=True):
            key = (code // 65536, code % 65536)
            union = p_area_of[key[0]] + g_area_of[key[1]] - n
            iou_sum[key] = iou_sum.get(key, 0.0) + n / union
    if not iou_sum:
        return {}
    preds = sorted({p for p, _ in iou_sum})
    gts = sorted({g for _, g in iou_sum})
    score = np.zeros((len(preds), len(gts)))
    for (p, g), total in iou_sum.items():
        either = pred_frames[p] + gt_frames[g] - both_frames[(p, g)]
        score[preds.index(p), gts.index(g)] = total / either
    rows, cols = linear_sum_assignment(-score)
    return {preds[r]: gts[c] for r, c in zip(rows, cols, strict=True) if score[r, c] > min_iou}


class _Relabel:
    """Maps a predicted mask's ids to GT ids by an assignment; unmatched ids move out of GT's range."""

    def __init__(self, assignment: dict[int, int] | None) -> None:
        self.assignment = assignment
        self.back = {} if assignment is None else {g: p for p, g in assignment.items()}

    def __call__(self, pred: np.ndarray) -> np.ndarray:
        if self.assignment is None:
            return pred
        out = pred.astype(np.int64) + _UNMATCHED * (pred > 0)
        for p, g in self.assignment.items():
            out[pred == p] = g
        return out

    def original(self, obj: int) -> int:
        if self.assignment is None:
            return obj
        return self.back.get(obj, obj - _UNMATCHED)


def format_seg_table(result: dict[str, Any]) -> str:
    """Markdown table of an ``evaluate_segmentation`` result: one row per object, then the mean."""
    lines = [
        "| id | label | frames | IoU (J) | BIoU | F | J&F |",
        "|---:|:------|-------:|--------:|-----:|--:|----:|",
    ]
    for o in result["per_object"]:
        lines.append(
            f"| {o['id']} | {o['label'] or '-'} | {o['frames']} | {fmt_value(o['iou'])} | {fmt_value(o['biou'])} | "
            f"{fmt_value(o.get('f'))} | {fmt_value(o['j_and_f'])} |"
        )
    m = result["mean"]
    lines.append(
        f"| **mean** | {len(result['per_object'])} objects | {len(result['frames'])} | {fmt_value(m['iou'])} | "
        f"{fmt_value(m['biou'])} | {fmt_value(m.get('f'))} | {fmt_value(m['j_and_f'])} |"
    )
    notes = []
    skipped = result.get("skipped", {})
    if skipped.get("missing_in_pred"):
        notes.append(f"frames without predicted masks (not scored): {_compact(skipped['missing_in_pred'])}")
    if skipped.get("missing_in_gt"):
        notes.append(
            f"predicted frames without ground truth (not scored): {_compact(skipped['missing_in_gt'])}"
        )
    if result.get("extra_pred_ids"):
        notes.append(f"predicted ids matched to no GT object (false positives): {result['extra_pred_ids']}")
    moved = {p: g for p, g in (result.get("assignment") or {}).items() if int(p) != g}
    if moved:
        pairs = ", ".join(f"{p}->{g}" for p, g in moved.items())
        notes.append(f"matched by overlap (predicted id -> GT id): {pairs}; --match id scores by id number")
    return "\n".join(lines + (["", *notes] if notes else []))


def _compact(frames: list[int], limit: int = 12) -> str:
    text = ", ".join(str(f) for f in frames[:limit])
    return text + (f", ... ({len(frames)} in all)" if len(frames) > limit else "")
