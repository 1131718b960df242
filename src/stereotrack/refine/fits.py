"""Batched surface fits: robust plane and quadric in inverse depth, and the thesis' hybrid rule.

Every function fits all objects of a frame at once on padded (N, M, k) design matrices: numpy's batched
matmul and solve do the work, Python only loops over IRLS iterations.

Why inverse depth: for a plane n . X = d, 1/Z = (n_x x + n_y y + n_z) / d with ray coordinates
x = (u - cx) / fx, y = (v - cy) / fy, so 1/Z is exactly linear in the pixel coordinates and a plane fit
in 1/Z has no model bias (Z itself is not linear in (u, v) for a tilted plane). Stereo noise is
roughly constant in disparity, i.e. in 1/Z, so least squares in 1/Z is also the right weighting. The
quadric adds the second-order terms of 1/Z in the same normalised coordinates (exact for planes, a
~2 mm model error on a 10 cm sphere at 0.5 m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stereotrack.refine.base import Fit, ObjectBatch, RefineConfig, Refiner, pad, register

_MAD = 1.4826  # MAD -> sigma for Gaussian noise
_SCALE_SAMPLES = 1023  # residuals used for the robust scale (an evenly spaced subset)
N_PARAMS = {"plane": 3, "quadric": 6}


def design(s: np.ndarray, t: np.ndarray, kind: str) -> np.ndarray:
    """(N, k, M) transposed design of a plane [1, s, t] or quadric [1, s, t, s^2, st, t^2]."""
    one = np.ones_like(s)
    if kind == "plane":
        return np.stack([one, s, t], axis=1)
    if kind == "quadric":
        return np.stack([one, s, t, s * s, s * t, t * t], axis=1)
    raise ValueError(f"unknown surface kind {kind!r}; expected 'plane' or 'quadric'")


def poly(coef: np.ndarray, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Evaluate :func:`design` @ coef without building the design matrix: (N, k) coef, (N, M) s, t."""
    c = [coef[:, j : j + 1] for j in range(coef.shape[1])]
    out = c[0] + c[1] * s + c[2] * t
    if len(c) == 6:
        out += (c[3] * s + c[4] * t) * s + c[5] * (t * t)
    return out


def scale_index(real: np.ndarray) -> np.ndarray:
    """(N, m) flat indices into an (N, M) array of evenly spaced real entries per row (real entries are
    packed first), m odd so the median is one element."""
    n_rows, width = real.shape
    n = real.sum(axis=1)
    m = min(width, _SCALE_SAMPLES)
    m -= 1 - m % 2
    return (np.arange(m)[None, :] * n[:, None]) // m + (np.arange(n_rows) * width)[:, None]


def robust_scale(
    r: np.ndarray, real: np.ndarray, floor: float = 0.0, idx: np.ndarray | None = None
) -> np.ndarray:
    """(N,) 1.4826 * median |r| over the real entries of each row, from an evenly spaced subset."""
    idx = scale_index(real) if idx is None else idx
    sub = np.abs(np.ascontiguousarray(r).ravel().take(idx))
    mid = idx.shape[1] // 2
    return np.maximum(_MAD * np.partition(sub, mid, axis=1)[:, mid], floor)


def irls(
    at: np.ndarray, y: np.ndarray, real: np.ndarray, iters: int, c: float, rel_floor: float = 1e-9
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Robust linear fits of y ~ coef @ at per row: 2 Huber iterations, then Tukey's biweight.

    ``at`` is the transposed design, (N, k, M) with padding columns zeroed: the (k, M) layout makes the
    weighting and the normal equations ~1.5x faster than (M, k). Returns (coef (N, k), sigma (N,) robust
    residual scale, weights (N, M), degenerate (N,) bool). A row is degenerate when its points do not
    determine the parameters (e.g. all on a line); all-zero parameter rows are ignored for that test.
    """
    w = real.astype(np.float64)
    k = at.shape[1]
    eye = np.eye(k)
    a = at.transpose(0, 2, 1)
    coef = np.zeros((at.shape[0], k, 1))
    degenerate = np.zeros(at.shape[0], dtype=bool)
    idx = scale_index(real)
    for it in range(iters):
        aw = at * w[:, None, :]
        ata = aw @ a
        aty = aw @ y[..., None]
        tr = np.trace(ata, axis1=1, axis2=2)[:, None, None] / k
        if it == 0:
            norm = ata / np.maximum(tr, 1e-300)
            diag = np.einsum("nii->ni", norm)
            diag[diag == 0] = 1.0  # all-zero columns (a plane inside a quadric batch) are not degeneracy
            degenerate = np.linalg.eigvalsh(norm)[:, 0] < 1e-7
        coef = np.linalg.solve(ata + (1e-12 * tr + 1e-300) * eye, aty)
        if it == iters - 1:
            break
        r = y - (coef.transpose(0, 2, 1) @ at)[:, 0]
        sigma = robust_scale(r, real, rel_floor, idx)
        if it < 2:
            w = 1.0 / np.maximum(np.abs(r) / (1.345 * sigma[:, None]), 1.0)
        else:
            u = r / (c * sigma[:, None])
            w = np.clip(1 - u * u, 0, None) ** 2
        w *= real
    r = y - (coef.transpose(0, 2, 1) @ at)[:, 0]
    return coef[..., 0], robust_scale(r, real, rel_floor, idx), w, degenerate


@dataclass(frozen=True, eq=False)
class SurfaceFit:
    """Robust inverse-depth surfaces for a batch: 1/Z = poly(coef, s, t) / z0."""

    kind: str
    coef: np.ndarray  # (N, k)
    z0: np.ndarray  # (N,) median valid depth: the fit's unit of inverse depth
    sigma: np.ndarray  # (N,) robust scale of the inverse-depth residuals (units of 1/z0)
    residual_m: np.ndarray  # (N,) robust RMS depth residual, metres
    inlier_fraction: np.ndarray  # (N,) share of fit points within tukey_c robust sigmas
    zrange: np.ndarray  # (N, 2) min, max valid depth
    degenerate: np.ndarray  # (N,) bool
    n_fit: np.ndarray  # (N,) valid points used

    def depth_at(self, s: np.ndarray, t: np.ndarray, rows: np.ndarray, factor: float) -> np.ndarray:
        """(R, M) depth of objects ``rows`` at padded coordinates (computed in the dtype of ``s``); NaN
        where the surface is behind the camera or outside [min / factor, max * factor] of the object's
        valid depths."""
        coef = self.coef[rows].astype(s.dtype)
        yhat = poly(coef, s, t)
        z0 = self.z0[rows, None].astype(s.dtype)
        # range test on 1/Z: z in [lo, hi]  <=>  yhat in [z0 / hi, z0 / lo]
        ok = (yhat >= z0 / (self.zrange[rows, 1:] * factor)) & (yhat <= z0 / (self.zrange[rows, :1] / factor))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(ok, z0 / yhat, np.nan)

    def fill_holes(self, batch: ObjectBatch, rows: np.ndarray, factor: float) -> dict[int, np.ndarray]:
        """Depth at each hole pixel of the objects ``rows``: {row: (n_holes,) depth}. Evaluated per object
        on its own pixel list (vectorised; padding 40k-pixel hole lists would cost more than the fit)."""
        out = {}
        for i in rows:
            i = int(i)
            s, t = batch.pixel_coords(i, batch.hole_pix[i])
            out[i] = self.depth_at(s[None], t[None], np.array([i]), factor)[0]
        return out


def fit_surface(batch: ObjectBatch, cfg: RefineConfig, kind: str) -> SurfaceFit:
    """Robust fit of a plane or quadric in inverse depth to every object's valid pixels."""
    return fit_surfaces(batch, cfg, (kind,))[0]


def fit_surfaces(batch: ObjectBatch, cfg: RefineConfig, kinds: tuple[str, ...]) -> list[SurfaceFit]:
    """Robust fits of several surface kinds to every object, in one batched IRLS: a plane is a quadric
    whose second-order columns are zero (the ridge term then pins those coefficients to 0)."""
    s, t, real, z = batch.fit_data()
    n_fit = real.sum(axis=1)
    z0 = np.array([np.median(zz[:n]) if n else 1.0 for zz, n in zip(z, n_fit, strict=True)])
    zr = np.array(
        [(zz[:n].min(), zz[:n].max()) if n else (np.nan, np.nan) for zz, n in zip(z, n_fit, strict=True)]
    )
    y = np.where(real, z0[:, None] / z, 0.0)
    k = max(N_PARAMS[kd] for kd in kinds)
    full = design(s, t, "quadric" if k == 6 else "plane") * real[:, None, :]
    blocks = []
    for kd in kinds:
        a = full.copy() if len(kinds) > 1 else full
        a[:, N_PARAMS[kd] :] = 0.0
        blocks.append(a)
    nk = len(kinds)
    coef, sigma, _, degenerate = irls(
        np.concatenate(blocks), np.tile(y, (nk, 1)), np.tile(real, (nk, 1)), cfg.irls_iters, cfg.tukey_c
    )
    out = []
    nb = len(batch)
    for j, kd in enumerate(kinds):
        rows = slice(j * nb, (j + 1) * nb)
        c = coef[rows, : N_PARAMS[kd]]
        with np.errstate(divide="ignore", invalid="ignore"):
            zhat = z0[:, None] / poly(c, s, t)
        residual_m = robust_scale(np.where(real, z - zhat, 0.0), real)
        residual_m[n_fit == 0] = np.nan
        r = np.tile(y, (nk, 1))[rows] - poly(c, s, t)
        inl = ((np.abs(r) <= cfg.tukey_c * sigma[rows, None]) & real).sum(axis=1) / np.maximum(n_fit, 1)
        degen = degenerate[rows] | (n_fit < N_PARAMS[kd])
        out.append(SurfaceFit(kd, c, z0, sigma[rows], residual_m, inl, zr, degen, n_fit))
    return out


def outliers(
    batch: ObjectBatch, fit: SurfaceFit, cfg: RefineConfig, rows: np.ndarray
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Valid pixels of objects ``rows`` whose inverse-depth residual exceeds ``cfg.outlier_sigma`` robust
    sigmas, and the surface depth there: (pixels, depths), one array per object (empty for other rows)."""
    pix_out: list[np.ndarray] = [np.zeros(0, dtype=np.int64) for _ in range(len(batch))]
    z_out: list[np.ndarray] = [np.zeros(0) for _ in range(len(batch))]
    if not len(rows):
        return pix_out, z_out
    pix = [batch.valid_pix[i] for i in rows]
    s, t, _ = batch.coords(pix, rows)
    yhat = poly(fit.coef[rows], s, t)
    flat = batch.depth.ravel()
    for j, i in enumerate(rows):
        n = len(pix[j])
        y = fit.z0[i] / flat[pix[j]].astype(np.float64)
        bad = (np.abs(y - yhat[j, :n]) > cfg.outlier_sigma * fit.sigma[i]) & (yhat[j, :n] > 0)
        pix_out[i], z_out[i] = pix[j][bad], fit.z0[i] / yhat[j, :n][bad]
    return pix_out, z_out


def too_few(batch: ObjectBatch, cfg: RefineConfig) -> list[str | None]:
    """Skip reasons shared by all methods (empty mask, too few valid points), None where fittable."""
    out: list[str | None] = []
    for mask, valid in zip(batch.mask_pix, batch.valid_pix, strict=True):
        if not len(mask):
            out.append("empty mask")
        elif len(valid) < cfg.min_points:
            out.append(f"only {len(valid)} valid depth pixels (min_points={cfg.min_points})")
        else:
            out.append(None)
    return out


def surface_refiner(kind: str) -> Refiner:
    """A refiner that fills every fittable object's holes with one surface kind."""

    def refine(batch: ObjectBatch, cfg: RefineConfig) -> Fit:
        skipped = too_few(batch, cfg)
        fit = fit_surface(batch, cfg, kind)
        for i in range(len(batch)):
            if skipped[i] is None and fit.degenerate[i]:
                skipped[i] = f"valid pixels do not determine a {kind} (degenerate layout)"
        ok = np.array([s is None for s in skipped], dtype=bool)
        rows = np.flatnonzero(ok)
        holes = fit.fill_holes(batch, rows, cfg.depth_range_factor)
        rp, rz = outliers(batch, fit, cfg, rows if cfg.replace_outliers else rows[:0])
        return Fit(
            method=[kind if s is None else "none" for s in skipped],
            hole_depth=[holes.get(i) for i in range(len(batch))],
            residual_m=np.where(ok, fit.residual_m, np.nan),
            skipped=skipped,
            inlier_fraction=np.where(ok, fit.inlier_fraction, np.nan),
            replace_pix=rp,
            replace_depth=rz,
        )

    refine.__name__ = f"refine_{kind}"
    refine.__doc__ = (
        f"Robust {kind} in inverse depth (IRLS, Tukey); fills holes only unless replace_outliers."
    )
    return refine


register("plane", help="robust plane in inverse depth")(surface_refiner("plane"))
register("quadric", help="robust quadric in inverse depth (curved objects)")(surface_refiner("quadric"))


# ---- the thesis' rule -----------------------------------------------------------------------------
@register("thesis", help="the thesis RANSAC/WLS rule by hole ratio (comparison)")
def refine_thesis(batch: ObjectBatch, cfg: RefineConfig) -> Fit:
    """The thesis' co-planar hybrid fit (section 3.2.2), reproduced for comparison.

    Per object, r = holes / mask pixels. The plane Z = a x + b y + c (pixel coordinates x, y) is fitted to
    min-max normalised depth: by RANSAC (|residual| < 2 mm scored, best hypothesis refitted on its
    inliers) when 0.7 <= r <= 0.9, by weighted least squares (valid 1, invalid 0.1) when r < 0.7; the
    thesis names no method for r > 0.9, so those objects are left unchanged. The plane is written over
    the whole mask (``thesis_replace_all``), then de-normalised.
    """
    skipped = too_few(batch, cfg)
    n = len(batch)
    lo, hi = cfg.thesis_ransac_range
    ratio = np.array([len(h) / max(len(m), 1) for h, m in zip(batch.hole_pix, batch.mask_pix, strict=True)])
    for i in range(n):
        if skipped[i] is None and ratio[i] > hi:
            skipped[i] = f"hole ratio {ratio[i]:.2f} > {hi}: the thesis rule defines no fit"
    zs = [batch.depth.ravel()[p].astype(np.float64) for p in batch.valid_pix]
    zmin = np.array([z.min() if len(z) else 0.0 for z in zs])
    span = np.array([max(z.max() - z.min(), 1e-9) if len(z) else 1.0 for z in zs])
    coef = np.zeros((n, 3))
    method = ["none"] * n
    wls = [i for i in range(n) if skipped[i] is None and ratio[i] < lo]
    rsc = [i for i in range(n) if skipped[i] is None and lo <= ratio[i] <= hi]
    w = batch.camera.width

    def uv1(pix: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        flat, real = pad([p.astype(np.float64) for p in pix])
        v, u = np.divmod(flat, w)
        return np.stack([u, v, np.ones_like(u)], axis=-1) * real[..., None], real

    if wls:
        pix = [batch.valid_pix[i] for i in wls]
        zn = [(zs[i] - zmin[i]) / span[i] for i in wls]
        wt = [np.ones(len(p)) for p in pix]
        if cfg.thesis_hole_value == "zero":
            pix = [np.concatenate([p, batch.hole_pix[i]]) for p, i in zip(pix, wls, strict=True)]
            zn = [np.concatenate([z, np.zeros(len(batch.hole_pix[i]))]) for z, i in zip(zn, wls, strict=True)]
            wt = [np.concatenate([x, np.full(len(batch.hole_pix[i]), cfg.thesis_invalid_weight)])
                  for x, i in zip(wt, wls, strict=True)]  # fmt: skip
        a, _ = uv1(pix)
        y, _ = pad(zn)
        ww, _ = pad(wt)
        aw = a * ww[..., None]
        ata = np.matmul(aw.transpose(0, 2, 1), a)
        aty = np.matmul(aw.transpose(0, 2, 1), y[..., None])
        coef[wls] = np.linalg.solve(ata + 1e-9 * np.eye(3), aty)[..., 0]
        for i in wls:
            method[i] = "thesis-wls"
    if rsc:
        coef[rsc] = _ransac_planes(
            *uv1([batch.valid_pix[i] for i in rsc]),
            pad([(zs[i] - zmin[i]) / span[i] for i in rsc])[0],
            cfg.thesis_ransac_threshold_m / span[rsc],
            cfg.thesis_ransac_trials,
            np.random.default_rng(cfg.seed),
        )
        for i in rsc:
            method[i] = "thesis-ransac"

    fitted = np.array([m != "none" for m in method], dtype=bool)
    target = [batch.mask_pix[i] if cfg.thesis_replace_all else batch.hole_pix[i] for i in range(n)]
    a, _ = uv1(target)
    zhat = (np.matmul(a, coef[..., None])[..., 0]) * span[:, None] + zmin[:, None]
    zhat = np.where(zhat > 0, zhat, np.nan)
    flat_depth = batch.depth.ravel()
    hole_depth: list[np.ndarray | None] = [None] * n
    rp = [np.zeros(0, dtype=np.int64) for _ in range(n)]
    rz = [np.zeros(0) for _ in range(n)]
    residual = np.full(n, np.nan)
    for i in np.flatnonzero(fitted).tolist():
        zi = zhat[i, : len(target[i])]
        if cfg.thesis_replace_all:
            valid = np.isfinite(flat_depth[target[i]]) & (flat_depth[target[i]] > 0)
            rp[i], rz[i] = target[i][valid], zi[valid]
            hole_depth[i] = zi[~valid]  # mask pixels are sorted, as are the holes: same order
            residual[i] = _MAD * np.median(np.abs(flat_depth[target[i][valid]] - zi[valid]))
        else:
            hole_depth[i] = zi
            v, u = np.divmod(batch.valid_pix[i], w)
            zv = coef[i, 0] * u + coef[i, 1] * v + coef[i, 2]
            residual[i] = _MAD * np.median(np.abs(flat_depth[batch.valid_pix[i]] - (zv * span[i] + zmin[i])))
    return Fit(method, hole_depth, residual, skipped, rp, rz)


def _ransac_planes(
    a: np.ndarray, real: np.ndarray, y: np.ndarray, thr: np.ndarray, trials: int, rng: np.random.Generator
) -> np.ndarray:
    """Batched RANSAC of y ~ a @ coef (3 parameters) per row, then a least-squares refit on the inliers."""
    nrow = a.shape[0]
    n = real.sum(axis=1)
    idx = rng.integers(0, n[:, None, None], size=(nrow, trials, 3))
    pa = np.take_along_axis(a[:, None, :, :], idx[..., None], axis=2)  # (R, T, 3, 3)
    py = np.take_along_axis(y[:, None, :], idx, axis=2)  # (R, T, 3)
    det = np.linalg.det(pa)
    good = np.abs(det) > 1e-9
    hyp = np.linalg.solve(np.where(good[..., None, None], pa, np.eye(3)), py[..., None])[..., 0]  # (R, T, 3)
    score = np.zeros((nrow, trials), dtype=np.int64)
    for t0 in range(0, trials, 25):  # chunks keep the (R, M, T) residual block small
        res = y[..., None] - np.matmul(a, hyp[:, t0 : t0 + 25].transpose(0, 2, 1))
        score[:, t0 : t0 + 25] = ((np.abs(res) < thr[:, None, None]) & real[..., None]).sum(axis=1)
    score[~good] = -1
    best = hyp[np.arange(nrow), np.argmax(score, axis=1)]
    inl = (np.abs(y - np.matmul(a, best[..., None])[..., 0]) < thr[:, None]) & real
    aw = a * inl[..., None]
    ata = np.matmul(aw.transpose(0, 2, 1), a)
    aty = np.matmul(aw.transpose(0, 2, 1), y[..., None])
    refit = np.linalg.solve(ata + 1e-9 * np.eye(3), aty)[..., 0]
    return np.where((inl.sum(axis=1) >= 3)[:, None], refit, best)
