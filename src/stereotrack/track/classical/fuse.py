"""Prior fusion: the flow-warped mask as a spatial prior beside the colour model, decided per pixel.

The anchored graph cut (``propagate.py``) sees the warped mask only as a label map: inside its band
every pixel is decided by colour and edges alone, so one frame's cut already trims what the colour
model finds ambiguous (a black goat's hair against dark shadow, a leg, a wheel rim) and the next
frame warps the trimmed mask: the object shrinks and never recovers. Here each uncertain pixel's
log-odds add the two cues, as independent evidence does:

    logit = w * log(p(c | object) / p(c | background)) + d / tau

with the two frozen GMMs of the cut for the colour term, ``d`` the pixel's distance (px) inside the
warped mask's edge and ``tau`` a fraction of the band (how far the flow may be off). Deep inside the
warped mask the prior outweighs a background-like colour, near its edge colour decides. Outside it the
prior says nothing (``d`` = 0): the band is where the object may have moved beyond its warp, and a
flow that lagged a fast object is no evidence against its leading edge (with a prior falling to -2
outside, a fast disc's edge whose colour the lagging ring had put into the background model was
trimmed: IoU 0.84); there colour and the cut decide, and the result stays within the cut. The posterior is smoothed edge-aware by a guided filter (cost-volume filtering,
Rhemann et al. 2011: the filtered posterior's 0.5 level snaps to image edges like a graph cut's
pairwise term) and thresholded. The result may only hold pixels that the cut or the warped mask
holds: a pixel both reject stays background, so the fusion adds no leak that neither cue proposed.
"""

from __future__ import annotations

import cv2
import numpy as np

from stereotrack.track.classical.segment import BGD, FGD, bbox, expand_box

_COMPONENTS = 5  # OpenCV's GrabCut GMM: 5 components, model row = 5 weights, 5x3 means, 5x3x3 covariances
_LLR_CLIP = 6.0  # colour log-likelihood ratios beyond this say nothing more (pixels are not independent)


def gmm_log_likelihood(model: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """log p(colour) of (N, 3) pixels under an OpenCV GrabCut GMM (a (1, 65) float64 model row)."""
    m = np.asarray(model, np.float64).ravel()
    weights, means, covs = m[:_COMPONENTS], m[5:20].reshape(5, 3), m[20:65].reshape(5, 3, 3)
    x = np.asarray(pixels, np.float32).reshape(-1, 3)
    terms = []
    for k in range(_COMPONENTS):
        if weights[k] <= 0:
            continue
        c = covs[k] + np.eye(3) * 0.01  # a tiny ridge keeps a flat-colour component invertible
        chol = np.linalg.cholesky(c)
        # Whitened offsets L^-1 (x - mean): a 3x3 product per pixel (einsum, not a threaded BLAS call:
        # on N x 3 its threads spin for more CPU than they save).
        z = np.einsum("ni,ji->nj", x - means[k].astype(np.float32), np.linalg.inv(chol).astype(np.float32))
        maha = np.einsum("ij,ij->i", z, z)
        log_norm = np.log(weights[k]) - 1.5 * np.log(2 * np.pi) - np.log(np.diag(chol)).sum()
        terms.append(np.float32(log_norm) - 0.5 * maha)
    if not terms:
        return np.full(len(x), -np.inf)
    t = np.stack(terms)
    top = t.max(axis=0)
    return np.asarray(top + np.log(np.exp(t - top).sum(axis=0)))


def signed_distance(mask: np.ndarray) -> np.ndarray:
    """float32 distance (px) to the mask's edge: positive inside, negative outside."""
    m = mask.astype(np.uint8)
    inside = cv2.distanceTransform(m, cv2.DIST_L2, 3)
    outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, 3)
    return np.asarray(inside - outside, np.float32)


def fuse_prior(
    image: np.ndarray,
    labels: np.ndarray,
    prior: np.ndarray,
    cut: np.ndarray,
    models: tuple[np.ndarray, np.ndarray],
    *,
    tau_px: float,
    colour_weight: float,
    radius_px: int,
    eps: float,
    sure: np.ndarray | None = None,
    target_px: int = 0,
) -> np.ndarray:
    """Full-size bool mask of the fused posterior (see the module docstring).

    ``labels`` (cv2.GC_*) is the cut's label map: sure background stays out, sure foreground is in
    unless ``sure`` (a bool map, e.g. the leak guard's verdict) withdraws it; ``cut`` the graph cut's
    mask, ``prior`` the warped mask, ``models`` the cut's frozen (bgd, fgd) GMMs. ``eps`` is the guided
    filter's regulariser on colours scaled to [0, 1]. Where the object's sqrt(area) exceeds
    ``target_px`` (> 0) the posterior is computed at the scale that brings it there and upsampled.
    """
    h, w = prior.shape
    box = bbox(labels != BGD)
    out = np.zeros((h, w), bool)
    if box is None:
        return out
    x0, y0, x1, y1 = expand_box(box, radius_px + 1, w, h)
    crop = (slice(y0, y1), slice(x0, x1))
    lab, img, pri = labels[crop], np.ascontiguousarray(image[crop]), prior[crop]
    core = lab == FGD
    if sure is not None:
        core &= sure[crop]
    size = np.sqrt(np.count_nonzero(lab != BGD))
    s = min(1.0, target_px / size) if target_px > 0 and size > 0 else 1.0
    if s < 1.0:  # large objects at the cut's reduced scale: the cost per object is bounded
        cw, ch = max(round((x1 - x0) * s), 8), max(round((y1 - y0) * s), 8)
        img = cv2.resize(img, (cw, ch), interpolation=cv2.INTER_AREA)
        lab = cv2.resize(lab, (cw, ch), interpolation=cv2.INTER_NEAREST)
        core = cv2.resize(core.astype(np.uint8), (cw, ch), interpolation=cv2.INTER_NEAREST) > 0
        pri = cv2.resize(pri.astype(np.uint8), (cw, ch), interpolation=cv2.INTER_NEAREST) > 0
        tau_px, radius_px = tau_px * s, max(1, round(radius_px * s))
    open_ = (lab != BGD) & ~core  # the pixels the fusion decides
    logit = np.where(core, np.float32(20.0), np.float32(-20.0))
    if open_.any():
        # Only inside the warped mask does the prior speak (see the module docstring).
        prior_logit = np.maximum(signed_distance(pri), np.float32(0.0)) / np.float32(max(tau_px, 1.0))
        logit[open_] = prior_logit[open_]
        # Colour can flip only pixels whose prior log-odds it can outweigh: evaluate the GMMs there.
        ask = open_ & (np.abs(prior_logit) < colour_weight * _LLR_CLIP)
        bgd, fgd = models
        px = img[ask]
        llr = np.clip(gmm_log_likelihood(fgd, px) - gmm_log_likelihood(bgd, px), -_LLR_CLIP, _LLR_CLIP)
        logit[ask] += np.float32(colour_weight) * llr.astype(np.float32)
    post = (1.0 / (1.0 + np.exp(-logit))).astype(np.float32)
    # Normalised filtering (Knutsson & Westin 1993; the guided filter is linear in its input): only
    # the band and core vote. Sure background beyond the band is no colour evidence, only where the
    # cut stopped looking; as zeros it pulled the posterior under 0.5 for a filter radius inside the
    # band's outer edge and trimmed a fast object's leading edge, which the band exists to catch.
    valid = (lab != BGD).astype(np.float32)
    both = cv2.ximgproc.guidedFilter(img, np.dstack([post * valid, valid]), radius_px, eps * 255.0 * 255.0)
    smooth = np.where(valid > 0, both[..., 0] / np.maximum(both[..., 1], np.float32(1e-3)), np.float32(0.0))
    if s < 1.0:
        smooth = cv2.resize(smooth, (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR)
    out[crop] = (smooth > 0.5) & (labels[crop] != BGD) & (cut[crop] | prior[crop])
    return out


__all__ = ["fuse_prior", "gmm_log_likelihood", "signed_distance"]
