"""Anchored GrabCut: one graph cut per frame with colour models that cannot drift onto the background.

Plain GrabCut re-learns its object and background colour models from its own labelling, every
iteration of every frame: once a leak enters the mask, the leak's colour becomes "object" and the
leak grows; once a part is lost, its colour becomes "background". Here the object model is fitted to
pixel samples from the first frame (the anchor, a fixed share) plus the last confident frame, the
background model to the object's surroundings in the current frame, and OpenCV's graph cut runs
once with both frozen (``GC_EVAL_FREEZE_MODEL``). Edges still place the boundary; the spatial prior
enters, as before, as the label map around the flow-warped mask.

Large objects are cut at a working resolution chosen by their size (``target_px`` on the side of
sqrt(area)), so the cost per object is bounded whatever the frame size.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stereotrack.track.classical.segment import BGD, FGD, PR_BGD, PR_FGD, bbox, expand_box

_MIN_SAMPLES = 30


def sample_pixels(image: np.ndarray, mask: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Up to ``n`` random (K, 3) uint8 colours of the pixels in ``mask``."""
    p = image[mask]
    if len(p) > n:
        p = p[rng.choice(len(p), n, replace=False)]
    return np.ascontiguousarray(p)


@dataclass
class ColourSamples:
    """An object's colour memory as pixel samples: the prompt frame's (anchor) and a recent frame's."""

    anchor: np.ndarray
    recent: np.ndarray
    hist: np.ndarray
    """The prompt frame's colour histogram (``appearance.colour_histogram``): the leak guard's model."""

    def object_samples(self, anchor_share: float) -> np.ndarray:
        na = round(anchor_share * len(self.anchor))
        nr = round((1.0 - anchor_share) * len(self.anchor))
        return np.concatenate([self.anchor[:na], self.recent[:nr]])


def fit_models(fg: np.ndarray, bg: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """OpenCV GrabCut GMMs (bgd, fgd), each (1, 65) float64, fitted to (K, 3) uint8 colour samples.

    The samples are laid out as a one-row image labelled sure FG / sure BG and given to ``grabCut``
    with zero iterations: that runs exactly its k-means GMM initialisation and returns the models.
    """
    if len(fg) < _MIN_SAMPLES or len(bg) < _MIN_SAMPLES:
        return None
    img = np.concatenate([fg, bg])[None].astype(np.uint8)
    lab = np.concatenate([np.full(len(fg), FGD, np.uint8), np.full(len(bg), BGD, np.uint8)])[None]
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    try:
        cv2.grabCut(img, lab, (0, 0, 0, 0), bgd, fgd, 0, cv2.GC_INIT_WITH_MASK)  # rect unused with a mask
    except cv2.error:  # degenerate samples (a flat colour): no model
        return None
    return bgd, fgd


def surroundings(mask: np.ndarray, frac: float, gap_px: int = 2, min_px: int = 5) -> np.ndarray:
    """A ring of ``frac`` * sqrt(area) px around a mask, ``gap_px`` off its edge: its local background."""
    r = int(frac * np.sqrt(np.count_nonzero(mask))) + min_px
    out = np.zeros_like(mask, dtype=bool)
    box = bbox(mask)
    if box is None:
        return out
    h, w = mask.shape
    x0, y0, x1, y1 = expand_box(box, r + 1, w, h)
    # Distance to the mask on its box only: linear time, where a large dilation kernel is not.
    dist = cv2.distanceTransform((~mask[y0:y1, x0:x1]).astype(np.uint8), cv2.DIST_L2, 3)
    out[y0:y1, x0:x1] = (dist > gap_px) & (dist <= r)
    return out


def anchored_cut(
    image: np.ndarray,
    labels: np.ndarray,
    fg_samples: np.ndarray,
    bg_samples: np.ndarray,
    target_px: int,
    p_object: np.ndarray | None = None,
    models: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray | None:
    """Graph cut of a full-size label map (cv2.GC_*) with frozen models; bool mask or None.

    Works on the box of the non-background labels; when that object's sqrt(area) exceeds
    ``target_px`` the crop is cut at the reduced scale and the result upsampled smoothly.
    ``p_object`` (P(object | colour) per pixel) is the leak guard: sure-foreground pixels whose colour
    the object hardly shows (< 0.25) become probable foreground, so the cut can give back a leak that
    reached the eroded core of the last mask. ``models`` (bgd, fgd) are used as given instead of
    being fitted to the samples (the caller reuses them, e.g. ``fuse.fuse_prior``).
    """
    if p_object is not None:
        labels = labels.copy()
        labels[(labels == FGD) & (p_object < 0.25)] = PR_FGD
    if models is None:
        models = fit_models(fg_samples, bg_samples)
    box = bbox(labels != BGD)
    if models is None or box is None:
        return None
    h, w = labels.shape
    x0, y0, x1, y1 = expand_box(box, 2, w, h)
    lab = labels[y0:y1, x0:x1]
    img = image[y0:y1, x0:x1]
    size = np.sqrt(np.count_nonzero((lab == FGD) | (lab == PR_FGD)))
    s = min(1.0, target_px / size) if target_px > 0 and size > 0 else 1.0
    if s < 1.0:
        cw, ch = max(round((x1 - x0) * s), 8), max(round((y1 - y0) * s), 8)
        img = cv2.resize(img, (cw, ch), interpolation=cv2.INTER_AREA)
        lab = cv2.resize(lab, (cw, ch), interpolation=cv2.INTER_NEAREST)
    fg_n = np.count_nonzero((lab == FGD) | (lab == PR_FGD))
    if fg_n < _MIN_SAMPLES or np.count_nonzero((lab == BGD) | (lab == PR_BGD)) < _MIN_SAMPLES:
        return None
    lab = lab.copy()
    bgd, fgd = models
    try:
        cv2.grabCut(np.ascontiguousarray(img), lab, (0, 0, 0, 0), bgd, fgd, 1, cv2.GC_EVAL_FREEZE_MODEL)
    except cv2.error:
        return None
    fg = (lab == FGD) | (lab == PR_FGD)
    if s < 1.0:
        up = cv2.resize(fg.astype(np.uint8) * 255, (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR)
        fg = up > 127
    out = np.zeros((h, w), bool)
    out[y0:y1, x0:x1] = fg
    return out


__all__ = [
    "BGD",
    "FGD",
    "PR_BGD",
    "PR_FGD",
    "ColourSamples",
    "anchored_cut",
    "fit_models",
    "sample_pixels",
    "surroundings",
]
