"""Segmentation and depth metrics: pure numpy/OpenCV, no stage imports (bottom of the dependency graph).

Masks are 2-D arrays of any dtype; non-zero means foreground. Conventions for empty masks follow the
reference implementations and are stated per function:

- ``iou``: DAVIS' J (both empty = 1.0, one empty = 0.0).
- ``boundary_iou``: Cheng et al. 2021 (boundary-iou-api, ``mask_to_boundary``); both empty = 1.0 (the
  reference divides 0 by 0), one empty = 0.0.
- ``f_measure``: DAVIS 2017 ``f_measure`` / ``_seg2bmap`` exactly, including its empty-mask rules.

Depth maps are float metres with NaN (or inf, or <= 0) meaning unknown.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

__all__ = [
    "DepthErrors",
    "FScores",
    "JFScores",
    "boundary_iou",
    "depth_errors",
    "errors_from_residuals",
    "f_measure",
    "f_measure_scores",
    "iou",
    "j_and_f",
    "j_and_f_scores",
    "mask_to_boundary",
]


def _as_masks(a: np.ndarray, b: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.asarray(a), np.asarray(b)
    if a.ndim != 2 or a.shape != b.shape:
        raise ValueError(f"{name}: expected two 2-D masks of the same shape, got {a.shape} and {b.shape}")
    return a.astype(bool, copy=False), b.astype(bool, copy=False)


def _union_box(a: np.ndarray, b: np.ndarray, margin: int) -> tuple[slice, slice] | None:
    """Bounding box of a | b grown by ``margin`` px and clipped to the image; None when both are empty.

    Metrics below are computed on this crop: it gives the same counts as the full image (shown in
    the comments at each use) and is ~100x cheaper for a small object at 720p.
    """
    rows = np.flatnonzero(a.any(axis=1) | b.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(a.any(axis=0) | b.any(axis=0))
    h, w = a.shape
    return (
        slice(max(rows[0] - margin, 0), min(rows[-1] + margin + 1, h)),
        slice(max(cols[0] - margin, 0), min(cols[-1] + margin + 1, w)),
    )


# ---- region and boundary IoU --------------------------------------------------------------------------
def iou(a: np.ndarray, b: np.ndarray) -> float:
    """|A ∩ B| / |A ∪ B| of two masks; 1.0 when both are empty (DAVIS' J convention), 0.0 when one is."""
    a, b = _as_masks(a, b, "iou")
    union = np.count_nonzero(a | b)
    if union == 0:
        return 1.0
    return np.count_nonzero(a & b) / union


def _boundary_dilation(shape: tuple[int, ...], dilation_ratio: float) -> int:
    return max(1, round(dilation_ratio * math.hypot(shape[0], shape[1])))


def _inner_boundary(mask: np.ndarray, d: int) -> np.ndarray:
    """Mask minus its erosion by a (2d+1)^2 square, with a 1-px zero ring so image borders are boundary.

    Same as boundary-iou-api's ``mask_to_boundary`` (3x3 kernel, d iterations: OpenCV folds those into
    one (2d+1)^2 rectangle). Pixels beyond the ring count as foreground (OpenCV's erode border), but any
    square reaching past the ring contains the ring, so the result only depends on the ring.
    """
    m = mask.astype(np.uint8)
    padded = cv2.copyMakeBorder(m, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    eroded = cv2.erode(padded, np.ones((3, 3), np.uint8), iterations=d)[1:-1, 1:-1]
    return m > eroded


def mask_to_boundary(mask: np.ndarray, dilation_ratio: float = 0.02) -> np.ndarray:
    """Boolean boundary band of a mask as Boundary IoU defines it (G_d ∩ G in Cheng et al. 2021).

    The band holds the mask pixels within Chebyshev distance d = max(1, round(dilation_ratio * image
    diagonal)) of a background pixel or of the image border.
    """
    mask = np.asarray(mask).astype(bool, copy=False)
    if mask.ndim != 2:
        raise ValueError(f"mask_to_boundary: expected a 2-D mask, got shape {mask.shape}")
    return _inner_boundary(mask, _boundary_dilation(mask.shape, dilation_ratio))


def boundary_iou(a: np.ndarray, b: np.ndarray, dilation_ratio: float = 0.02) -> float:
    """Boundary IoU (Cheng et al. 2021): IoU of the two masks' boundary bands (see ``mask_to_boundary``).

    d is taken from the full image diagonal (0.02 * diagonal: 29 px at 1280x720). Both masks empty
    gives 1.0 (the reference divides 0 by 0), one empty gives 0.0.
    """
    a, b = _as_masks(a, b, "boundary_iou")
    d = _boundary_dilation(a.shape, dilation_ratio)
    # Cropping to the union box is exact: a square that leaves the crop on an inner side covers
    # background of both masks there, just as the crop's zero ring does.
    box = _union_box(a, b, margin=1)
    if box is None:
        return 1.0
    ga, gb = _inner_boundary(a[box], d), _inner_boundary(b[box], d)
    union = np.count_nonzero(ga | gb)
    return np.count_nonzero(ga & gb) / union if union else 0.0


# ---- DAVIS J & F ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class FScores:
    """DAVIS boundary F-measure of one predicted mask against its ground truth."""

    precision: float
    """Fraction of predicted boundary pixels within the tolerance of a GT boundary pixel."""
    recall: float
    """Fraction of GT boundary pixels within the tolerance of a predicted boundary pixel."""
    f: float
    """Harmonic mean 2PR/(P+R); 0 when P+R is 0."""


@dataclass(frozen=True)
class JFScores:
    """DAVIS region and boundary scores of one mask pair."""

    j: float
    """Region similarity J = IoU (both empty = 1)."""
    f: float
    """Boundary F-measure (``f_measure``)."""
    j_and_f: float
    """(J + F) / 2."""


def _seg2bmap(seg: np.ndarray) -> np.ndarray:
    """1-px boundary map of a binary mask, as DAVIS' ``_seg2bmap`` at the native size.

    A pixel is boundary when it differs from its east, south or south-east neighbour; outside the
    image counts as background on the east/south side except that the last row/column only compare
    along themselves (so image borders are not boundary), and the bottom-right pixel never is.
    """
    e = np.zeros_like(seg)
    s = np.zeros_like(seg)
    se = np.zeros_like(seg)
    e[:, :-1] = seg[:, 1:]
    s[:-1, :] = seg[1:, :]
    se[:-1, :-1] = seg[1:, 1:]
    b = (seg ^ e) | (seg ^ s) | (seg ^ se)
    b[-1, :] = seg[-1, :] ^ e[-1, :]
    b[:, -1] = seg[:, -1] ^ s[:, -1]
    b[-1, -1] = False
    return np.asarray(b)


def _disk(radius: int) -> np.ndarray:
    """skimage.morphology.disk(radius): x^2 + y^2 <= r^2 on a (2r+1)^2 grid, uint8."""
    r = np.arange(-radius, radius + 1)
    return (r[:, None] ** 2 + r[None, :] ** 2 <= radius**2).astype(np.uint8)


def f_measure_scores(pred: np.ndarray, gt: np.ndarray, bound_th: float = 0.008) -> FScores:
    """DAVIS boundary precision, recall and F of ``pred`` against ``gt``.

    Boundaries are 1 px wide (``_seg2bmap``); a boundary pixel matches when the other boundary lies
    within a disk of radius ``bound_th`` px if ``bound_th >= 1``, else ceil(bound_th * image diagonal)
    (6 px at 640x360, 12 px at 1280x720). Empty boundaries follow DAVIS: none in pred but some in GT
    gives P=1, R=0; the reverse P=0, R=1; neither gives P=R=1.
    """
    pred, gt = _as_masks(pred, gt, "f_measure")
    radius = int(bound_th if bound_th >= 1 else math.ceil(bound_th * math.hypot(*pred.shape)))
    # Crop with a 1-px margin: _seg2bmap marks the pixel above/left of a mask edge, and with a zero
    # row/column kept at inner crop edges its special last-row/column rules agree with the full image.
    box = _union_box(pred, gt, margin=1)
    if box is None:
        return FScores(1.0, 1.0, 1.0)
    pb, gb = _seg2bmap(pred[box]), _seg2bmap(gt[box])
    n_p, n_g = np.count_nonzero(pb), np.count_nonzero(gb)
    if n_p == 0 and n_g == 0:
        precision, recall = 1.0, 1.0
    elif n_p == 0:
        precision, recall = 1.0, 0.0
    elif n_g == 0:
        precision, recall = 0.0, 1.0
    else:
        kernel = _disk(radius)
        p_dil = cv2.dilate(pb.view(np.uint8), kernel).view(bool)
        g_dil = cv2.dilate(gb.view(np.uint8), kernel).view(bool)
        precision = np.count_nonzero(pb & g_dil) / n_p
        recall = np.count_nonzero(gb & p_dil) / n_g
    f = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
    return FScores(float(precision), float(recall), float(f))


def f_measure(pred: np.ndarray, gt: np.ndarray, bound_th: float = 0.008) -> float:
    """DAVIS boundary F-measure (see ``f_measure_scores``)."""
    return f_measure_scores(pred, gt, bound_th).f


def j_and_f_scores(pred: np.ndarray, gt: np.ndarray, bound_th: float = 0.008) -> JFScores:
    """DAVIS J (IoU), F (boundary F-measure) and their mean for one mask pair."""
    j = iou(pred, gt)
    f = f_measure(pred, gt, bound_th)
    return JFScores(j=float(j), f=f, j_and_f=(j + f) / 2.0)


def j_and_f(pred: np.ndarray, gt: np.ndarray, bound_th: float = 0.008) -> float:
    """DAVIS J&F = (J + F) / 2 for one mask pair; ``j_and_f_scores`` gives J and F separately."""
    return j_and_f_scores(pred, gt, bound_th).j_and_f


# ---- depth ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DepthErrors:
    """Errors of a predicted depth map against ground truth over the pixels both know.

    Error fields are NaN when no pixel could be compared (``n == 0``); ``to_dict`` maps NaN to None.
    """

    mae_m: float
    """Mean absolute error |pred - gt|, metres."""
    rmse_m: float
    """Root mean square error, metres."""
    median_abs_m: float
    """Median absolute error, metres (robust to the outliers stereo produces at edges)."""
    bias_m: float
    """Mean signed error pred - gt, metres (positive: prediction too far)."""
    valid_fraction: float
    """Share of the GT-valid pixels (inside the mask and z_range) where the prediction is valid too."""
    n: int
    """Pixels compared (GT and prediction both valid)."""
    n_gt: int
    """GT-valid pixels considered (inside the mask and z_range)."""

    def to_dict(self) -> dict[str, float | int | None]:
        """JSON-able dict of the fields, NaN as None."""
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(self).items()}


def _valid_depth(z: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.asarray(np.isfinite(z) & (z > 0))


def depth_errors(
    pred: np.ndarray,
    gt: np.ndarray,
    mask: np.ndarray | None = None,
    z_range: tuple[float, float] | None = None,
) -> DepthErrors:
    """Depth errors of ``pred`` against ``gt`` (metres, any equal shapes).

    NaN, inf and non-positive values mean unknown on both sides. The pixels considered are those with
    valid GT inside ``mask`` (non-zero = inside) whose GT depth lies in ``z_range`` = (z_min, z_max),
    inclusive; errors are taken where the prediction is valid too, and ``valid_fraction`` says how many
    of the considered pixels that was (NaN when none are considered).
    """
    pred, gt = np.asarray(pred), np.asarray(gt)
    if pred.shape != gt.shape:
        raise ValueError(f"depth_errors: prediction {pred.shape} and ground truth {gt.shape} differ in shape")
    considered = _valid_depth(gt)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != gt.shape:
            raise ValueError(f"depth_errors: mask {mask.shape} and ground truth {gt.shape} differ in shape")
        considered &= mask.astype(bool, copy=False)
    if z_range is not None:
        z_min, z_max = z_range
        with np.errstate(invalid="ignore"):
            considered &= (gt >= z_min) & (gt <= z_max)
    both = considered & _valid_depth(pred)
    # float64 so that sums over millions of pixels stay exact to ~1e-12 m.
    err = pred[both].astype(np.float64) - gt[both].astype(np.float64)
    return errors_from_residuals(err, int(np.count_nonzero(considered)))


def errors_from_residuals(residuals: np.ndarray, n_gt: int) -> DepthErrors:
    """DepthErrors from the signed residuals pred - gt of the compared pixels (NaN entries = pred
    unknown, skipped) out of ``n_gt`` considered GT pixels; lets callers pool frames in one array."""
    err = np.asarray(residuals, dtype=np.float64).ravel()
    err = err[np.isfinite(err)]
    n = int(err.size)
    valid_fraction = n / n_gt if n_gt else math.nan
    if n == 0:
        nan = math.nan
        return DepthErrors(nan, nan, nan, nan, valid_fraction, 0, int(n_gt))
    abs_err = np.abs(err)
    return DepthErrors(
        mae_m=float(abs_err.mean()),
        rmse_m=float(np.sqrt(np.mean(err * err))),
        median_abs_m=float(np.median(abs_err)),
        bias_m=float(err.mean()),
        valid_fraction=float(valid_fraction),
        n=n,
        n_gt=int(n_gt),
    )
