"""Point-set math at the bottom of the dependency graph: mask pixels, robust centroid, PCA box, normal.

numpy only, so the pipeline, the refiner, the sinks and the 3-D stages can all use it. Camera frame:
OpenCV optical frame (x right, y down, z forward), metres. The per-object summaries built from these
(``objects_3d``, the batched ``frame_summaries``) are in :mod:`stereotrack.summaries`.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import overload

import numpy as np

__all__ = [
    "check_points",
    "dominant_normal",
    "mask_bbox",
    "mask_indices",
    "pca_box",
    "pixel_index_grid",
    "robust_centroid",
    "robust_inliers",
    "voxel_downsample",
]


# ---- masks ----------------------------------------------------------------------------------------
def mask_indices(masks: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Object ids and the sorted flat pixel indices of each object's mask.

    ``masks`` is either an (N, H, W) bool stack (ids are the rows 0..N-1), an (H, W) bool mask (one
    object, id 0), or an (H, W) integer instance map (ids are its non-zero values, ascending; 0 is
    background). Only the bounding box of each mask is scanned, so a small object in a 720p frame
    costs ~0.1 ms instead of a full-frame ``nonzero``.
    """
    masks = np.asarray(masks)
    h, w = shape
    if masks.ndim == 3:
        if masks.shape[1:] != (h, w):
            raise ValueError(
                f"masks stack has shape {masks.shape}, expected (N, {h}, {w}) to match the depth"
            )
        if masks.dtype != bool:
            raise ValueError(f"a 3-D masks stack must be bool, got {masks.dtype}; pass (N, H, W) bool masks")
        return np.arange(len(masks), dtype=np.int64), [_flat_indices(m) for m in masks]
    if masks.ndim != 2 or masks.shape != (h, w):
        raise ValueError(
            f"masks has shape {masks.shape}, expected an (N, {h}, {w}) bool stack or an ({h}, {w}) instance map"
        )
    if masks.dtype == bool:
        return np.zeros(1, dtype=np.int64), [_flat_indices(masks)]
    if not np.issubdtype(masks.dtype, np.integer):
        raise ValueError(f"an instance map must have an integer dtype (uint16 ids), got {masks.dtype}")
    fg = masks != 0
    r0, r1, c0, c1 = mask_bbox(fg)
    if r0 == r1:
        return np.zeros(0, dtype=np.int64), []
    crop = masks[r0:r1, c0:c1]
    # every id starts a run of equal values in row-major order, and masks are piecewise constant, so
    # the ids are the unique values at run starts: a few thousand, not the whole box
    flat_crop = np.ascontiguousarray(crop).ravel()
    starts = np.r_[0, np.flatnonzero(flat_crop[1:] != flat_crop[:-1]) + 1]
    ids = np.unique(flat_crop[starts])
    ids = ids[ids != 0]
    grid = pixel_index_grid(h, w)[r0:r1, c0:c1]
    groups = []
    for k in ids:  # per object: one compare over the union box, then its own box
        m = crop == k
        a0, a1, b0, b1 = mask_bbox(m)
        groups.append(grid[a0:a1, b0:b1][m[a0:a1, b0:b1]])
    return ids.astype(np.int64), groups


def mask_bbox(m: np.ndarray) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1) half-open bounding box of a bool mask; all zeros when the mask is empty."""
    rows = np.flatnonzero(m.any(axis=1))
    if not len(rows):
        return 0, 0, 0, 0
    r0, r1 = int(rows[0]), int(rows[-1]) + 1
    cols = np.flatnonzero(m[r0:r1].any(axis=0))
    return r0, r1, int(cols[0]), int(cols[-1]) + 1


@lru_cache(maxsize=4)
def pixel_index_grid(h: int, w: int) -> np.ndarray:
    """(H, W) int64 flat pixel indices, cached per image size (read-only)."""
    grid = np.arange(h * w, dtype=np.int64).reshape(h, w)
    grid.flags.writeable = False
    return grid


def _flat_indices(m: np.ndarray) -> np.ndarray:
    r0, r1, c0, c1 = mask_bbox(m)
    if r0 == r1:
        return np.zeros(0, dtype=np.int64)
    # boolean indexing of a cached index grid over the bounding box: ~5x faster than nonzero
    return np.asarray(pixel_index_grid(*m.shape)[r0:r1, c0:c1][m[r0:r1, c0:c1]])


# ---- point-set statistics -------------------------------------------------------------------------
def robust_inliers(points: np.ndarray, k: float = 4.0, min_scale_m: float = 0.002) -> np.ndarray:
    """Bool (N,) of points within ``k`` robust sigmas (1.4826 * MAD) of the median on every axis.

    Stereo outliers (edge fattening, mismatches) lie mostly along the viewing ray, far beyond a surface's
    own spread, while a uniform surface patch has |x - median| <= 1.35 sigma_MAD, so k = 4 keeps every
    point of a clean object. ``min_scale_m`` floors the scale so an exactly flat patch (MAD 0 in z) is
    not cut to a sliver.
    """
    p = check_points(points)
    if len(p) == 0:
        return np.zeros(0, dtype=bool)
    # on the (3, N) columns: the medians partition contiguous rows, the test is one AND per axis (a
    # reduction over 3-element rows is slow in numpy); the values are the ones of the (N, 3) layout
    cols = np.ascontiguousarray(p.T)
    med = _row_median(cols)
    dev = np.abs(cols - med[:, None])
    lim = k * np.maximum(1.4826 * _row_median(dev), min_scale_m)
    return np.asarray((dev[0] <= lim[0]) & (dev[1] <= lim[1]) & (dev[2] <= lim[2]))


def column_median(p: np.ndarray) -> np.ndarray:
    """``np.median(p, axis=0)`` of an (N, k) array, the same values ~5x faster: one single-kth partition
    of each column made contiguous (numpy partitions the strided axis with two kth for even N), the
    lower middle as the max below it. Non-finite input goes to np.median (its NaN rule)."""
    return _row_median(np.ascontiguousarray(np.asarray(p).T))


def _row_median(rows: np.ndarray) -> np.ndarray:
    """``np.median(rows, axis=1)`` of a (k, N) array (see ``column_median``)."""
    n = rows.shape[1]
    if n == 0 or not np.isfinite(rows).all():
        return np.asarray(np.median(rows, axis=1))
    half = n // 2
    part = np.partition(rows, half, axis=1)
    upper = part[:, half]
    if n % 2:
        return np.asarray(upper)
    return np.asarray((part[:, :half].max(axis=1) + upper) / 2)


def quantile_sorted(s: np.ndarray, q: float) -> np.ndarray:
    """``np.quantile(a, q, axis=0)`` (linear) read off ``s = np.sort(a, axis=0)`` of a finite, non-empty
    ``a``: numpy's own index and interpolation (its ``_lerp``), so the same values, without its
    per-call machinery (~50 us on a small array, most of the cost where the sort is shared)."""
    n = len(s)
    virtual = (n - 1) * q
    if virtual >= n - 1:
        return np.asarray(s[-1])
    below = math.floor(virtual)
    gamma = virtual - below
    lo, hi = s[below], s[below + 1]
    diff = hi - lo
    return np.asarray(hi - diff * (1 - gamma) if gamma >= 0.5 else lo + diff * gamma)


def robust_centroid(points: np.ndarray, k: float = 4.0, min_scale_m: float = 0.002) -> np.ndarray:
    """(3,) mean of the :func:`robust_inliers` (NaN for an empty cloud): a trimmed mean, as precise as the
    mean on clean data and insensitive to the background depth that leaks into mask edges."""
    p = check_points(points)
    if len(p) == 0:
        return np.full(3, np.nan)
    return np.asarray(p[robust_inliers(p, k, min_scale_m)].mean(axis=0))


def pca_box(points: np.ndarray, sample: int = 512) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Oriented bounding box: (centre (3,), rotation (3, 3), extents (3,)).

    The thinnest axis is PCA's least-variance direction; within the plane of the other two, the box
    is turned to the minimum-area rectangle (searched coarse-to-fine to 0.5 deg, scored on an even
    ``sample`` of the points), because PCA's in-plane axes are arbitrary for a square or a disc and
    give boxes up to 41% too long. Rotation columns are the box axes, longest extent first, forming a
    right-handed frame; ``points @ rotation`` gives box coordinates. Extents are full min-max spans
    over all points and the centre is the middle of those spans. NaNs for fewer than 3 points.
    """
    p = check_points(points)
    if len(p) < 3:
        return np.full(3, np.nan), np.full((3, 3), np.nan), np.full(3, np.nan)
    mean = p.mean(axis=0)
    q = p - mean
    _, vecs = np.linalg.eigh(q.T @ q)  # ascending eigenvalues
    rot = vecs[:, ::-1].copy()
    m = min(sample, len(q))
    sub = q[(np.arange(m) * len(q)) // m] @ rot[:, :2]
    best = 0.0
    for ang in (np.deg2rad(np.arange(0.0, 90.0, 5.0)), None):  # 5 deg steps, then 0.5 deg around the best
        if ang is None:
            ang = best + np.deg2rad(np.arange(-4.5, 5.0, 0.5))
        c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
        x = c * sub[None, :, 0] + s * sub[None, :, 1]
        y = c * sub[None, :, 1] - s * sub[None, :, 0]
        best = float(ang[np.argmin(np.ptp(x, axis=1) * np.ptp(y, axis=1))])
    cb, sb = np.cos(best), np.sin(best)
    rot[:, :2] = rot[:, :2] @ np.array([[cb, -sb], [sb, cb]])
    local = q @ rot
    lo, hi = local.min(axis=0), local.max(axis=0)
    if hi[1] - lo[1] > hi[0] - lo[0]:  # longest first
        rot[:, [0, 1]] = rot[:, [1, 0]]
        lo[[0, 1]], hi[[0, 1]] = lo[[1, 0]], hi[[1, 0]]
    if np.linalg.det(rot) < 0:
        rot[:, 2] *= -1
        lo[2], hi[2] = -hi[2], -lo[2]
    return mean + rot @ ((lo + hi) / 2), rot, hi - lo


def dominant_normal(
    points: np.ndarray,
    threshold_m: float = 0.003,
    trials: int = 48,
    sample: int = 1024,
    seed: int = 0,
) -> np.ndarray:
    """Unit normal (3,) of the largest planar part of the cloud, oriented towards the camera (n . c < 0).

    A vectorised RANSAC (``trials`` 3-point planes scored on a ``sample``-point subset, inlier distance
    ``threshold_m``) picks the dominant face, e.g. the top of a box even when a side is visible too; the
    normal is then refined by PCA on that face's inliers. For a curved object it is the normal of the
    best-supported tangent patch. NaN for fewer than 3 points.
    """
    p = check_points(points)
    if len(p) < 3:
        return np.full(3, np.nan)
    rng = np.random.default_rng(seed)
    sub = p[rng.choice(len(p), size=min(sample, len(p)), replace=False)] if len(p) > sample else p
    tri = sub[rng.integers(0, len(sub), size=(trials, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    if ok.any():
        n = n[ok] / norm[ok, None]
        offsets = np.einsum("ij,ij->i", tri[ok, 0], n)  # plane k: n_k . x = offset_k
        d = np.abs(sub @ n.T - offsets[None, :])  # (sample, trials) in one GEMM
        k = int(np.argmax((d < threshold_m).sum(axis=0)))
        inl = np.abs((p - tri[ok][k, 0]) @ n[k]) < threshold_m
        if inl.sum() < 3:
            inl = np.ones(len(p), dtype=bool)
    else:  # all sampled triples collinear: fall back to PCA of everything
        inl = np.ones(len(p), dtype=bool)
    q = p[inl] - p[inl].mean(axis=0)
    _, vecs = np.linalg.eigh(q.T @ q)
    normal = vecs[:, 0]
    if normal @ p[inl].mean(axis=0) > 0:
        normal = -normal
    return normal


@overload
def voxel_downsample(points: np.ndarray, voxel_m: float, colors: None = None) -> np.ndarray: ...


@overload
def voxel_downsample(
    points: np.ndarray, voxel_m: float, colors: np.ndarray
) -> tuple[np.ndarray, np.ndarray]: ...


def voxel_downsample(
    points: np.ndarray, voxel_m: float, colors: np.ndarray | None = None
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Average the points (and colours) falling into each cubic voxel of side ``voxel_m``.

    Returns the (M, 3) downsampled points, or ``(points, colors)`` when ``colors`` (N, C) is given
    (colours averaged and cast back to their dtype). Voxels are ordered by their integer grid key.
    """
    p = check_points(points)
    if not voxel_m > 0:
        raise ValueError(f"voxel_downsample: voxel_m must be > 0, got {voxel_m}")
    if colors is not None and len(colors) != len(p):
        raise ValueError(f"voxel_downsample: {len(colors)} colours for {len(p)} points")
    if len(p) == 0:
        return (p, np.asarray(colors)) if colors is not None else p
    keys = np.floor(p / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    if np.prod(span.astype(np.float64)) < 2**62:  # one int64 key per voxel: 1-D unique is ~10x faster
        lin = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
        _, inverse, counts = np.unique(lin, return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    out = np.stack([np.bincount(inverse, weights=p[:, i]) for i in range(3)], axis=1) / counts[:, None]
    if colors is None:
        return out
    c = np.asarray(colors)
    cols = (
        np.stack([np.bincount(inverse, weights=c[:, i]) for i in range(c.shape[1])], axis=1) / counts[:, None]
    )
    if np.issubdtype(c.dtype, np.integer):
        cols = np.round(cols)
    return out, cols.astype(c.dtype)


def check_points(points: np.ndarray) -> np.ndarray:
    """``points`` as an (N, 3) float64 array; ValueError naming the shape otherwise."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be an (N, 3) array, got shape {p.shape}")
    return p
