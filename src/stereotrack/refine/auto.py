"""The default refiner: per object, a plane or a quadric, whichever the data supports."""

from __future__ import annotations

import numpy as np

from stereotrack.refine.base import Fit, ObjectBatch, RefineConfig, register
from stereotrack.refine.fits import fit_surface, outliers, too_few


def _coverage(batch: ObjectBatch) -> np.ndarray:
    """(N,) min over the two image axes of std(valid pixel coords) / std(mask pixel coords)."""
    out = np.zeros(len(batch))
    w = batch.camera.width
    for i, (valid, mask) in enumerate(zip(batch.fit_pix, batch.mask_pix, strict=True)):
        if len(valid) < 2:
            continue
        vv, vu = np.divmod(valid, w)
        mv, mu = np.divmod(mask[(np.arange(4096) * len(mask)) // 4096] if len(mask) > 4096 else mask, w)
        out[i] = min(vu.std() / max(mu.std(), 1e-9), vv.std() / max(mv.std(), 1e-9))
    return out


@register("auto")
def refine_auto(batch: ObjectBatch, cfg: RefineConfig) -> Fit:
    """Fit a robust plane and a robust quadric (both in inverse depth, all objects batched) and keep,
    per object, the quadric only when it explains the valid pixels clearly better (robust residual below
    ``quadric_gain`` x the plane's), there are ``min_points_quadric`` valid pixels and they cover the mask
    (``min_coverage``); otherwise the plane. Objects with fewer than ``min_points`` valid pixels or a
    degenerate layout are skipped. Only holes are filled unless ``replace_outliers``.
    """
    skipped = too_few(batch, cfg)
    plane = fit_surface(batch, cfg, "plane")
    quad = fit_surface(batch, cfg, "quadric")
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
    ok = np.array([s is None for s in skipped], dtype=bool)
    qrows, prows = np.flatnonzero(ok & use_quad), np.flatnonzero(ok & ~use_quad)
    holes = {**plane.fill_holes(batch, prows, cfg.depth_range_factor),
             **quad.fill_holes(batch, qrows, cfg.depth_range_factor)}  # fmt: skip
    rp, rz = outliers(batch, plane, cfg, prows if cfg.replace_outliers else prows[:0])
    if cfg.replace_outliers:
        qp, qz = outliers(batch, quad, cfg, qrows)
        for i in qrows:
            rp[i], rz[i] = qp[i], qz[i]
    return Fit(
        method=["none" if not ok[i] else ("quadric" if use_quad[i] else "plane") for i in range(len(batch))],
        hole_depth=[holes.get(i) for i in range(len(batch))],
        residual_m=np.where(ok, np.where(use_quad, quad.residual_m, plane.residual_m), np.nan),
        skipped=skipped,
        replace_pix=rp,
        replace_depth=rz,
    )
