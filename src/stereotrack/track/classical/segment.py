"""Colour segmentation primitives: GrabCut seeded by a box, by a prior mask, or by grown points."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# GrabCut labels (cv2.GC_*), named once for readability.
BGD, FGD, PR_BGD, PR_FGD = cv2.GC_BGD, cv2.GC_FGD, cv2.GC_PR_BGD, cv2.GC_PR_FGD
_MIN_SAMPLES = 30  # GrabCut needs pixels of both classes to fit its colour models


def disk(radius: int) -> np.ndarray:
    r = max(int(radius), 0)
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def _morph(op: int, mask: np.ndarray, radius: int) -> np.ndarray:
    """Erosion/dilation by a disk on the mask's box grown by radius + 1 only: the same result as on
    the whole frame (nothing farther than the radius can change; the image border is kept), at the
    cost of the object instead of the frame."""
    if radius <= 0:
        return mask.astype(bool, copy=True)
    out = np.zeros(mask.shape, bool)
    box = bbox(mask)
    if box is None:
        return out
    h, w = mask.shape
    x0, y0, x1, y1 = expand_box(box, radius + 1, w, h)
    out[y0:y1, x0:x1] = cv2.morphologyEx(mask[y0:y1, x0:x1].astype(np.uint8), op, disk(radius)) > 0
    return out


def erode(mask: np.ndarray, radius: int) -> np.ndarray:
    return _morph(cv2.MORPH_ERODE, mask, radius)


def dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    return _morph(cv2.MORPH_DILATE, mask, radius)


def bbox(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) inclusive-exclusive box of a mask, None when empty."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    y0, y1 = int(rows[0]), int(rows[-1]) + 1
    cols = np.flatnonzero(mask[y0:y1].any(axis=0))  # the columns read on the mask's rows only
    return int(cols[0]), y0, int(cols[-1]) + 1, y1


def expand_box(
    box: tuple[int, int, int, int], pad: int, width: int, height: int
) -> tuple[int, int, int, int]:
    x0, y0, x1, y1 = box
    return max(x0 - pad, 0), max(y0 - pad, 0), min(x1 + pad, width), min(y1 + pad, height)


def keep_components(mask: np.ndarray, seed: np.ndarray, min_frac: float = 0.0) -> np.ndarray:
    """Connected components of ``mask`` that touch ``seed`` (else the largest), dropping any smaller
    than ``min_frac`` of the largest kept one: GrabCut leaves specks of look-alike colour around."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return mask
    hit = np.zeros(n, dtype=bool)
    hit[np.unique(lab[seed & mask])] = True
    hit[0] = False
    areas = stats[:, cv2.CC_STAT_AREA]
    if not hit.any():
        hit[1 + int(np.argmax(areas[1:]))] = True
    if min_frac > 0:
        hit &= areas >= min_frac * areas[hit].max()
    return hit[lab]


@dataclass
class ColourModels:
    """One object's GrabCut colour models (cv2's 1x65 float64 bgd/fgd GMM arrays) from its last cut, and
    how many cuts in a row started from them: ``refine_mask`` reads and replaces them, so each object
    must own one (its cuts run one at a time, on any thread)."""

    bgd: np.ndarray | None = None
    fgd: np.ndarray | None = None
    warm_runs: int = 0

    def reset(self) -> None:
        self.bgd = self.fgd = None
        self.warm_runs = 0


def run_grabcut(
    image: np.ndarray,
    labels: np.ndarray,
    iterations: int,
    models: ColourModels | None = None,
    max_warm: int = 0,
) -> np.ndarray | None:
    """GrabCut from a label map (cv2.GC_*) on a crop; bool foreground, None when a class lacks samples.

    With ``models`` holding the object's last GMMs (and fewer than ``max_warm`` warm starts in a row) the
    cut starts from them (cv2.GC_EVAL: each iteration assigns components with the current models, then
    re-learns them from this crop's labels) instead of a fresh k-means fit; the models after the cut are
    stored back (reset when it fails)."""
    fg = np.count_nonzero((labels == FGD) | (labels == PR_FGD))
    bg = np.count_nonzero((labels == BGD) | (labels == PR_BGD))
    if fg < _MIN_SAMPLES or bg < _MIN_SAMPLES:
        if models is not None:
            models.reset()
        return None
    lab = labels.astype(np.uint8).copy()
    warm = models is not None and models.bgd is not None and models.warm_runs < max_warm
    if warm:
        assert models is not None and models.bgd is not None and models.fgd is not None
        bgd, fgd, mode = models.bgd.copy(), models.fgd.copy(), cv2.GC_EVAL
    else:
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        mode = cv2.GC_INIT_WITH_MASK
    try:
        cv2.grabCut(np.ascontiguousarray(image), lab, None, bgd, fgd, iterations, mode)  # type: ignore[call-overload]  # rect is unused with a mask; the stubs do not allow None
    except cv2.error:
        # Degenerate colour models (e.g. a perfectly flat crop): fall back to the prior.
        if models is not None:
            models.reset()
        return None
    if models is not None:
        models.bgd, models.fgd = bgd, fgd
        models.warm_runs = models.warm_runs + 1 if warm else 0
    return (lab == FGD) | (lab == PR_FGD)


def prior_labels(
    prior: np.ndarray,
    core_px: int,
    band_px: int,
    sure_bg: np.ndarray | None = None,
    far: np.ndarray | None = None,
    near: np.ndarray | None = None,
) -> np.ndarray:
    """GrabCut labels from a prior mask: eroded core sure FG, the rest of the prior probable FG, a band
    around it probable BG, everything beyond sure BG. ``sure_bg`` (other objects) overrides all;
    ``far`` (depth-inconsistent pixels) demotes probable labels only: depth is a soft cue, so the core
    stays foreground even where stereo disagrees (translucent and dark objects)."""
    labels = np.full(prior.shape, BGD, np.uint8)
    labels[dilate(prior, band_px)] = PR_BGD
    labels[prior] = PR_FGD
    if near is not None:  # above the table and close to the object: probably a part the warp missed
        labels[near & (labels == PR_BGD)] = PR_FGD
    if far is not None:
        labels[far & (labels == PR_BGD)] = BGD
        labels[far & (labels == PR_FGD)] = PR_BGD
    labels[erode(prior, core_px)] = FGD
    if sure_bg is not None:
        labels[sure_bg] = BGD
    return labels


def _snap(fg: np.ndarray, image: np.ndarray, step: float) -> np.ndarray:
    """A reduced-resolution mask brought to ``image``'s size: upsampled linearly, then guided-filtered
    with the full-resolution image as guide over one reduced pixel (``step`` px), which moves its 0.5
    level onto the image's edges. Upsampling alone leaves the boundary up to half a reduced pixel off,
    an IoU loss of ~0.8 / target_px on sharp edges; snapped, < 0.002 down to 48 px (tests)."""
    h, w = image.shape[:2]
    up = cv2.resize(fg.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    r = max(1, int(np.ceil(step)))
    return np.asarray(cv2.ximgproc.guidedFilter(np.ascontiguousarray(image), up, r, 1e-2 * 255.0 * 255.0))


def refine_mask(
    image: np.ndarray,
    prior: np.ndarray,
    *,
    core_px: int,
    band_px: int,
    iterations: int,
    sure_bg: np.ndarray | None = None,
    far: np.ndarray | None = None,
    sure_fg: np.ndarray | None = None,
    near: np.ndarray | None = None,
    target_px: int = 0,
    models: ColourModels | None = None,
    max_warm: int = 0,
) -> np.ndarray:
    """Re-segment an object around a prior mask with GrabCut on a crop; returns a full-size bool mask.

    With ``target_px`` > 0, an object whose sqrt(area) exceeds it is cut at the reduced scale that
    brings it to ``target_px`` (GrabCut's cost is linear in its pixels) and the cut is upsampled and
    snapped to the image's edges (``_snap``); sure-foreground and sure-background labels hold at full
    resolution all the same. ``models``/``max_warm``: the object's colour models, warm-started
    (``run_grabcut``).
    """
    h, w = prior.shape
    box = bbox(prior)
    if box is None:
        return prior.copy()
    x0, y0, x1, y1 = expand_box(box, 2 * band_px + 2, w, h)
    crop = (slice(y0, y1), slice(x0, x1))
    labels = prior_labels(
        prior[crop],
        core_px,
        band_px,
        None if sure_bg is None else sure_bg[crop],
        None if far is None else far[crop],
        None if near is None else near[crop],
    )
    if sure_fg is not None:
        labels[sure_fg[crop]] = FGD
    size = np.sqrt(np.count_nonzero(prior[crop]))
    s = min(1.0, target_px / size) if target_px > 0 and size > 0 else 1.0
    if s < 1.0:
        cw, ch = max(round((x1 - x0) * s), 8), max(round((y1 - y0) * s), 8)
        small = cv2.resize(image[crop], (cw, ch), interpolation=cv2.INTER_AREA)
        small_labels = cv2.resize(labels, (cw, ch), interpolation=cv2.INTER_NEAREST)
        fg = run_grabcut(small, small_labels, iterations, models, max_warm)
        if fg is not None:
            fg = ((_snap(fg, image[crop], 1.0 / s) > 0.5) | (labels == FGD)) & (labels != BGD)
    else:
        fg = run_grabcut(image[crop], labels, iterations, models, max_warm)
    out = np.zeros_like(prior)
    if fg is None:
        out[crop] = labels != BGD
        out[crop] &= prior[crop]
        return out
    out[crop] = keep_components(fg, labels == FGD, min_frac=0.05)
    return out


def segment_box(
    image: np.ndarray, box: tuple[int, int, int, int], margin_px: int, iterations: int
) -> np.ndarray:
    """GrabCut initialised by a rectangle (x0, y0, x1, y1), on a crop with ``margin_px`` of context."""
    h, w = image.shape[:2]
    x0, y0, x1, y1 = box
    rx0, ry0, rx1, ry1 = expand_box(box, margin_px, w, h)
    crop = image[ry0:ry1, rx0:rx1]
    rect = [x0 - rx0, y0 - ry0, x1 - x0, y1 - y0]
    ch, cw = crop.shape[:2]
    # GrabCut needs some background outside the rectangle: inset it by a pixel where it fills the crop.
    if rect[0] == 0 and rect[2] >= cw:
        rect[0], rect[2] = 1, cw - 2
    if rect[1] == 0 and rect[3] >= ch:
        rect[1], rect[3] = 1, ch - 2
    out = np.zeros((h, w), dtype=bool)
    if rect[2] < 2 or rect[3] < 2:
        return out
    lab = np.zeros((ch, cw), np.uint8)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    try:
        cv2.grabCut(np.ascontiguousarray(crop), lab, tuple(rect), bgd, fgd, iterations, cv2.GC_INIT_WITH_RECT)
        fg = (lab == FGD) | (lab == PR_FGD)
    except cv2.error:
        fg = np.zeros((ch, cw), dtype=bool)
        fg[rect[1] : rect[1] + rect[3], rect[0] : rect[0] + rect[2]] = True
    if fg.any():
        cy, cx = (y0 + y1) // 2 - ry0, (x0 + x1) // 2 - rx0
        seed = np.zeros_like(fg)
        seed[max(cy - 2, 0) : cy + 3, max(cx - 2, 0) : cx + 3] = True
        fg = keep_components(fg, seed, min_frac=0.05)
    out[ry0:ry1, rx0:rx1] = fg
    return out


def grow_from_points(
    image: np.ndarray,
    points: np.ndarray,
    labels: np.ndarray,
    depth: np.ndarray | None,
    colour_tol: float,
    depth_tol_m: float,
) -> np.ndarray:
    """Seed region of the foreground points: flood fill in colour (relative to each seed, fixed range),
    blocked where valid depth differs from the seed's by more than ``depth_tol_m``."""
    h, w = image.shape[:2]
    smooth = cv2.GaussianBlur(image, (0, 0), 2.0)  # flood fill follows colour, not texture
    region = np.zeros((h, w), dtype=bool)
    bg_pts = points[labels == 0].astype(int)
    for x, y in points[labels == 1].astype(int):  # loop over prompt points, not pixels
        block = np.zeros((h + 2, w + 2), np.uint8)
        if depth is not None and np.isfinite(depth[y, x]):
            far = np.abs(depth - depth[y, x]) > depth_tol_m  # NaN compares False: never blocks
            block[1:-1, 1:-1][far] = 1
        for bx, by in bg_pts:
            cv2.circle(block, (int(bx) + 1, int(by) + 1), 3, 1, -1)
        flags = 8 | cv2.FLOODFILL_FIXED_RANGE | cv2.FLOODFILL_MASK_ONLY | (255 << 8)
        tol = (colour_tol,) * 3
        cv2.floodFill(smooth, block, (int(x), int(y)), (0, 0, 0), tol, tol, flags)
        region |= block[1:-1, 1:-1] == 255
    return region
