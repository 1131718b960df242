"""The default refiner: per object, a plane or a quadric, whichever the data supports."""

from __future__ import annotations

import numpy as np

from stereotrack.refine.base import Fit, ObjectBatch, RefineConfig, register
from stereotrack.refine.fits import fit_surfaces, outliers, too_few


def _coverage(batch: ObjectBatch) -> np.ndarray:
    """(N,) min over the two image axes of std(valid pixel coords) / std(mask pixel coords): the
    coordinates are normalised to unit std over the mask, so this is the fit points' own std."""
    s, t, real, _ = batch.fit_data()
    n = np.maximum(real.sum(axis=1), 1)
    out = []
    for c in (s, t):
        m = np.where(real, c, 0.0).sum(axis=1) / n
        out.append(np.sqrt(np.where(real, (c - m[:, None]) ** 2, 0.0).sum(axis=1) / n))
    return np.minimum(*out)


@register("auto", help="robust plane or quadric per object, skipping what neither describes")
def refine_auto(batch: ObjectBatch, cfg: RefineConfig) -> Fit:
    """Fit a robust plane and a robust quadric (both in inverse depth, all objects batched) and keep,
    per object, the quadric only when it explains the valid pixels clearly better (robust residual below
    ``quadric_gain`` x the plane's), there are ``min_points_quadric`` valid pixels and they cover the mask
    (``min_coverage``); otherwise the plane. Objects with fewer than ``min_points`` valid pixels, a
    degenerate layout, a residual above ``max_residual_m``, or an inlier
    share below ``min_inlier_fraction`` are skipped (their report keeps residual and inlier share). Only holes are filled unless ``replace_outliers``.
    """
    skipped = too_few(batch, cfg)
    plane, quad = fit_surfaces(batch, cfg, ("plane", "quadric"))  # one batched IRLS for both
    cover = _coverage(batch)
    use_quad = (
        ~quad.degenerate
        & (quad.n_fit >= cfg.min_points_quadric)
        & (cover >= cfg.min_coverage)
        & (quad.residual_m < cfg.quadric_gain * plane.residual_m)
    )
    for i in range(len(batch)):
        if skipped[i] is None and plane.degenerate[i] and not use_quad[i]:
            skipped[i] = "valid pixels do not determine a plane (degenerate layout)"
    fitted = np.array([s is None for s in skipped], dtype=bool)
    chosen = np.where(fitted, np.where(use_quad, quad.residual_m, plane.residual_m), np.nan)
    inliers = np.where(fitted, np.where(use_quad, quad.inlier_fraction, plane.inlier_fraction), np.nan)
    for i in range(len(batch)):
        if skipped[i] is not None:
            continue
        if cfg.max_residual_m is not None and chosen[i] > cfg.max_residual_m:
            skipped[i] = (
                f"fit residual {chosen[i] * 1e3:.1f} mm > max_residual_m={cfg.max_residual_m * 1e3:.1f} mm: "
                "neither a plane nor a quadric describes this object"
            )
        elif inliers[i] < cfg.min_inlier_fraction:
            skipped[i] = (
                f"the fit explains only {inliers[i]:.0%} of the valid pixels "
                f"(min_inlier_fraction={cfg.min_inlier_fraction}): the object is not one smooth surface"
            )
    ok = np.array([s is None for s in skipped], dtype=bool)
    qrows, prows = np.flatnonzero(ok & use_quad), np.flatnonzero(ok & ~use_quad)
    holes = {**plane.fill_holes(batch, prows, cfg.depth_range_factor),
             **quad.fill_holes(batch, qrows, cfg.depth_range_factor)}  # fmt: skip
    rp, rz = outliers(batch, plane, cfg, prows if cfg.replace_outliers else prows[:0])
    if cfg.replace_outliers:
        qp, qz = outliers(batch, quad, cfg, qrows)
        for i in qrows.tolist():
            rp[i], rz[i] = qp[i], qz[i]
    return Fit(
        method=["none" if not ok[i] else ("quadric" if use_quad[i] else "plane") for i in range(len(batch))],
        hole_depth=[holes.get(i) for i in range(len(batch))],
        residual_m=chosen,
        skipped=skipped,
        inlier_fraction=inliers,
        replace_pix=rp,
        replace_depth=rz,
    )
