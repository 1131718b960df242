"""Object-level depth refinement: fill the depth holes inside each object's mask with a fitted surface.

    from stereotrack.refine import refine_depth
    res = refine_depth(depth, masks, camera)             # method="auto"
    res.depth                                            # refined copy, float32, NaN still unknown
    for r in res.reports: print(r.id, r.method, r.hole_ratio_before, r.hole_ratio_after, r.residual_m)

Methods (``refiner_names()``, registered with ``stereotrack.registry``): ``auto`` (default: robust plane or quadric per object, skipping objects with too
few valid pixels or that no such surface describes), ``plane`` (robust plane in inverse depth),
``quadric`` (robust quadric in inverse depth, for curved objects) and ``thesis`` (the thesis' RANSAC/WLS
rule by hole ratio, for comparison). Only hole pixels inside masks change (unless
``replace_outliers=True``, or ``thesis``, which writes its plane over the whole mask as the thesis did);
pixels outside every mask are never touched. All objects of a frame are fitted in one batched pass.
Options are the fields of :class:`RefineConfig`; new methods register with ``@register("name")``.

The 3-D summaries of the refined objects come from :func:`stereotrack.summaries.objects_3d`.
"""

from __future__ import annotations

import time

import numpy as np

from stereotrack import registry
from stereotrack.camera import StereoCamera
from stereotrack.config import options as build_options
from stereotrack.refine import auto as _auto  # noqa: F401  (registers "auto")
from stereotrack.refine import fits as _fits  # noqa: F401  (registers "plane", "quadric", "thesis")
from stereotrack.refine.base import (
    ObjectReport,
    RefineConfig,
    Refiner,
    RefineResult,
    gather,
    refiner_names,
    register,
)

__all__ = [
    "ObjectReport",
    "RefineConfig",
    "RefineResult",
    "Refiner",
    "refine_depth",
    "refiner_names",
    "register",
]


def refine_depth(
    depth: np.ndarray,
    masks: np.ndarray,
    camera: StereoCamera,
    method: str = "auto",
    config: RefineConfig | None = None,
    **options: object,
) -> RefineResult:
    """Fill depth holes inside object masks; return the refined copy and a report per object.

    Args:
        depth: (H, W) float depth in metres of the left camera; NaN, inf or <= 0 mark holes.
        masks: (N, H, W) bool stack (object ids are the rows) or an (H, W) integer instance map (ids are
            its non-zero values, ascending). A 2-D bool array is one object with id 0.
        camera: calibration at the depth's resolution (the fits work in ray coordinates).
        method: a registered refiner (``refiner_names()``): "auto", "plane", "quadric" or "thesis".
        config: a :class:`RefineConfig`; ``options`` override its fields, e.g.
            ``refine_depth(d, m, cam, replace_outliers=True, min_points=100)``.

    Returns:
        :class:`RefineResult` with ``depth`` ((H, W) float32, input untouched) and ``reports``
        (:class:`ObjectReport`: method used, hole ratio before/after, robust residual, time, skip reason).
        Where masks overlap, the later object's fill wins. Objects with too few valid pixels are skipped
        and keep their holes: nothing is invented.
    """
    t0 = time.perf_counter()
    refiner: Refiner = registry.get("refiner", method).load()
    cfg = build_options(RefineConfig, options, "refine_depth", base=config or RefineConfig())
    batch = gather(depth, masks, camera, cfg)
    out = np.array(batch.depth, dtype=np.float32, copy=True)
    if not len(batch):
        return RefineResult(out, (), (time.perf_counter() - t0) * 1e3)
    fit = refiner(batch, cfg)
    flat = out.ravel()  # a view: writes land in ``out``
    filled, replaced = [], []
    for i in range(len(batch)):  # per object: scatter its already computed values
        nf = nr = 0
        if fit.replace_pix and len(fit.replace_pix[i]):
            good = np.isfinite(fit.replace_depth[i])
            flat[np.compress(good, fit.replace_pix[i])] = np.compress(good, fit.replace_depth[i])
            nr = int(np.count_nonzero(good))
        hd = fit.hole_depth[i]
        if hd is not None and len(hd):
            good = np.isfinite(hd)
            flat[np.compress(good, batch.hole_pix[i])] = np.compress(good, hd)
            nf = int(np.count_nonzero(good))
        filled.append(nf)
        replaced.append(nr)
    ms = (time.perf_counter() - t0) * 1e3
    n_fitted = max(1, sum(s is None for s in fit.skipped))
    reports = []
    for i in range(len(batch)):
        n_mask = len(batch.mask_pix[i])
        # valid pixels stay valid (every written depth is finite and > 0): only holes can change
        z_after = flat[batch.hole_pix[i]]
        holes_after = int(len(z_after) - np.count_nonzero(np.isfinite(z_after) & (z_after > 0)))
        reports.append(
            ObjectReport(
                id=int(batch.ids[i]),
                row=i,
                method=fit.method[i],
                n_mask=n_mask,
                n_valid=len(batch.valid_pix[i]),
                n_filled=filled[i],
                n_replaced=replaced[i],
                hole_ratio_before=len(batch.hole_pix[i]) / n_mask if n_mask else float("nan"),
                hole_ratio_after=holes_after / n_mask if n_mask else float("nan"),
                residual_m=float(fit.residual_m[i]),
                ms=ms / n_fitted if fit.skipped[i] is None else 0.0,
                skipped=fit.skipped[i],
                inlier_fraction=float(fit.inlier_fraction[i])
                if fit.inlier_fraction is not None
                else float("nan"),
            )
        )
    return RefineResult(out, tuple(reports), ms)
