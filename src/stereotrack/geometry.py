"""Object-level 3-D from a depth map and masks: point clouds, robust centroid, PCA box, normal.

Pure math at the bottom of the dependency graph (numpy and the camera model only), so the pipeline,
the refiner and the sinks can all use it. Camera frame: OpenCV optical frame (x right, y down,
z forward), metres.

Typical use (fills the per-object fields of a ``FrameResult``)::

    objs = objects_3d(result.depth, result.masks, camera)
    for name, value in objs.as_fields().items():
        setattr(result, name, value)  # depth_median_m, centroids_m, extents_m, n_points
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, overload

import numpy as np

from stereotrack.camera import StereoCamera

__all__ = [
    "Object3D",
    "Objects3D",
    "dominant_normal",
    "mask_indices",
    "object_3d",
    "objects_3d",
    "pca_box",
    "robust_centroid",
    "robust_inliers",
    "voxel_downsample",
]


RESULT_FIELDS = ("depth_median_m", "centroids_m", "extents_m", "normals", "n_points")
"""The FrameResult fields the 3-D summaries fill (objects_3d and the batched frame_summaries alike)."""


def result_fields(summaries: Any) -> dict[str, np.ndarray]:
    """``summaries``' values of RESULT_FIELDS, for ``FrameResult(**fields)``."""
    return {name: getattr(summaries, name) for name in RESULT_FIELDS}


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
    r0, r1, c0, c1 = _bbox(fg)
    if r0 == r1:
        return np.zeros(0, dtype=np.int64), []
    crop = masks[r0:r1, c0:c1]
    # every id starts a run of equal values in row-major order, and masks are piecewise constant, so
    # the ids are the unique values at run starts: a few thousand, not the whole box
    flat_crop = np.ascontiguousarray(crop).ravel()
    starts = np.r_[0, np.flatnonzero(flat_crop[1:] != flat_crop[:-1]) + 1]
    ids = np.unique(flat_crop[starts])
    ids = ids[ids != 0]
    grid = _pixel_index_grid(h, w)[r0:r1, c0:c1]
    groups = []
    for k in ids:  # per object: one compare over the union box, then its own box
        m = crop == k
        a0, a1, b0, b1 = _bbox(m)
        groups.append(grid[a0:a1, b0:b1][m[a0:a1, b0:b1]])
    return ids.astype(np.int64), groups


def _bbox(m: np.ndarray) -> tuple[int, int, int, int]:
    rows = np.flatnonzero(m.any(axis=1))
    if not len(rows):
        return 0, 0, 0, 0
    r0, r1 = int(rows[0]), int(rows[-1]) + 1
    cols = np.flatnonzero(m[r0:r1].any(axis=0))
    return r0, r1, int(cols[0]), int(cols[-1]) + 1


@lru_cache(maxsize=4)
def _pixel_index_grid(h: int, w: int) -> np.ndarray:
    """(H, W) int64 flat pixel indices, cached per image size (read-only)."""
    grid = np.arange(h * w, dtype=np.int64).reshape(h, w)
    grid.flags.writeable = False
    return grid


def _flat_indices(m: np.ndarray) -> np.ndarray:
    r0, r1, c0, c1 = _bbox(m)
    if r0 == r1:
        return np.zeros(0, dtype=np.int64)
    # boolean indexing of a cached index grid over the bounding box: ~5x faster than nonzero
    return np.asarray(_pixel_index_grid(*m.shape)[r0:r1, c0:c1][m[r0:r1, c0:c1]])


# ---- point-set statistics -------------------------------------------------------------------------
def robust_inliers(points: np.ndarray, k: float = 4.0, min_scale_m: float = 0.002) -> np.ndarray:
    """Bool (N,) of points within ``k`` robust sigmas (1.4826 * MAD) of the median on every axis.

    Stereo outliers (edge fattening, mismatches) lie mostly along the viewing ray, far beyond a surface's
    own spread, while a uniform surface patch has |x - median| <= 1.35 sigma_MAD, so k = 4 keeps every
    point of a clean object. ``min_scale_m`` floors the scale so an exactly flat patch (MAD 0 in z) is
    not cut to a sliver.
    """
    p = _check_points(points)
    if len(p) == 0:
        return np.zeros(0, dtype=bool)
    med = np.median(p, axis=0)
    dev = np.abs(p - med)
    scale = np.maximum(1.4826 * np.median(dev, axis=0), min_scale_m)
    return np.asarray(np.all(dev <= k * scale, axis=1))


def robust_centroid(points: np.ndarray, k: float = 4.0, min_scale_m: float = 0.002) -> np.ndarray:
    """(3,) mean of the :func:`robust_inliers` (NaN for an empty cloud): a trimmed mean, as precise as the
    mean on clean data and insensitive to the background depth that leaks into mask edges."""
    p = _check_points(points)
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
    p = _check_points(points)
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
    p = _check_points(points)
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
    p = _check_points(points)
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


def _check_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be an (N, 3) array, got shape {p.shape}")
    return p


# ---- objects --------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Object3D:
    """One object's 3-D summary in the left camera frame (metres). NaN fields when it has no valid depth."""

    id: int
    """Object id (instance-map value, or the row of a masks stack)."""
    points: np.ndarray
    """(M, 3) float64 point cloud of the valid depth pixels inside the mask (voxel-averaged if asked)."""
    n_points: int
    """Number of valid depth pixels inside the mask (before any voxel downsampling)."""
    depth_median_m: float
    """Median depth of those pixels."""
    centroid_m: np.ndarray
    """(3,) robust centroid: mean of the points within 4 robust sigmas of the median on every axis."""
    box_center_m: np.ndarray
    """(3,) centre of the PCA-oriented box of the inlier points."""
    box_rotation: np.ndarray
    """(3, 3) rotation whose columns are the box axes (largest spread first), right-handed."""
    extents_m: np.ndarray
    """(3,) box side lengths along those axes."""
    normal: np.ndarray
    """(3,) unit normal of the dominant planar part, pointing towards the camera."""
    pixels: np.ndarray
    """(n_points,) flat pixel indices (row * W + col) of the valid points, in row-major order."""


@dataclass(frozen=True, eq=False)
class Objects3D:
    """All objects of one frame, as a tuple of :class:`Object3D` and struct-of-arrays views."""

    objects: tuple[Object3D, ...]
    """One entry per mask, in mask order."""

    @property
    def ids(self) -> np.ndarray:
        return np.array([o.id for o in self.objects], dtype=np.int64)

    @property
    def depth_median_m(self) -> np.ndarray:
        """(N,) median depth per object (FrameResult.depth_median_m)."""
        return np.array([o.depth_median_m for o in self.objects], dtype=np.float64)

    @property
    def centroids_m(self) -> np.ndarray:
        """(N, 3) robust centroids (FrameResult.centroids_m)."""
        return np.array([o.centroid_m for o in self.objects], dtype=np.float64).reshape(-1, 3)

    @property
    def extents_m(self) -> np.ndarray:
        """(N, 3) PCA-box extents (FrameResult.extents_m)."""
        return np.array([o.extents_m for o in self.objects], dtype=np.float64).reshape(-1, 3)

    @property
    def n_points(self) -> np.ndarray:
        """(N,) valid point counts (FrameResult.n_points)."""
        return np.array([o.n_points for o in self.objects], dtype=np.int64)

    @property
    def normals(self) -> np.ndarray:
        """(N, 3) dominant normals."""
        return np.array([o.normal for o in self.objects], dtype=np.float64).reshape(-1, 3)

    def as_fields(self) -> dict[str, np.ndarray]:
        """The FrameResult fields this fills (RESULT_FIELDS: median depth, centroids, extents, normals, points)."""
        return result_fields(self)

    def __len__(self) -> int:
        return len(self.objects)

    def __iter__(self) -> Iterator[Object3D]:
        return iter(self.objects)


def _points_from_pixels(
    depth: np.ndarray, flat: np.ndarray, camera: StereoCamera
) -> tuple[np.ndarray, np.ndarray]:
    z = depth.ravel()[flat]
    ok = np.isfinite(z) & (z > 0)
    flat, z = flat[ok], z[ok].astype(np.float64)
    v, u = np.divmod(flat, camera.width)
    pts = np.stack([(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z], axis=1)
    return pts, flat


def object_3d(
    obj_id: int,
    points: np.ndarray,
    pixels: np.ndarray | None = None,
    voxel_m: float | None = None,
    inlier_k: float = 4.0,
    normal_threshold_m: float = 0.003,
    n_points: int | None = None,
) -> Object3D:
    """The :class:`Object3D` of one point cloud (N, 3) in the camera frame.

    Statistics (centroid, box, normal) use the :func:`robust_inliers` of the full-resolution cloud;
    ``voxel_m`` only thins the stored ``points``.
    """
    p = _check_points(points)
    n = len(p) if n_points is None else int(n_points)
    if n == 0:
        nan3 = np.full(3, np.nan)
        return Object3D(obj_id, p, 0, np.nan, nan3, nan3, np.full((3, 3), np.nan), nan3, nan3,
                        np.zeros(0, dtype=np.int64))  # fmt: skip
    inl = robust_inliers(p, inlier_k)
    core = p[inl]
    centre, rot, ext = pca_box(core)
    return Object3D(
        id=int(obj_id),
        points=voxel_downsample(p, voxel_m) if voxel_m else p,
        n_points=n,
        depth_median_m=float(np.median(p[:, 2])),
        centroid_m=core.mean(axis=0),
        box_center_m=centre,
        box_rotation=rot,
        extents_m=ext,
        normal=dominant_normal(core, normal_threshold_m),
        pixels=np.zeros(0, dtype=np.int64) if pixels is None else np.asarray(pixels, dtype=np.int64),
    )


def objects_3d(
    depth: np.ndarray,
    masks: np.ndarray,
    camera: StereoCamera,
    voxel_m: float | None = None,
    inlier_k: float = 4.0,
    normal_threshold_m: float = 0.003,
    max_points: int | None = 4096,
) -> Objects3D:
    """3-D summaries of every object in a frame.

    Args:
        depth: (H, W) metric depth (m) of the left camera; NaN, inf and <= 0 mean unknown.
        masks: (N, H, W) bool stack, or an (H, W) uint16 instance map (0 = background); see
            :func:`mask_indices` for how ids are assigned.
        camera: calibration at the depth map's resolution.
        voxel_m: when set, each object's stored cloud is voxel-averaged at this size (statistics are
            computed before thinning).
        inlier_k: robust-sigma cut of :func:`robust_inliers` for centroid, box and normal.
        normal_threshold_m: RANSAC inlier distance of :func:`dominant_normal`.
        max_points: objects with more mask pixels use an even subsample of about this many for the
            statistics and the stored cloud (``n_points`` still counts every valid pixel); None = all.
            This keeps the 3-D stage near 1 ms per object at 1080p.

    Returns:
        :class:`Objects3D`; ``.as_fields()`` gives the arrays of FrameResult's per-object fields.
    """
    depth = np.asarray(depth)
    if depth.shape != (camera.height, camera.width):
        raise ValueError(
            f"objects_3d: depth has shape {depth.shape}, camera expects {(camera.height, camera.width)}"
        )
    ids, groups = mask_indices(masks, depth.shape)
    out = []
    for obj_id, flat in zip(ids, groups, strict=True):  # per object, all pixel work is vectorised
        n_valid = None
        if max_points is not None and len(flat) > max_points:
            # Statistics from an even pixel subsample: centroid/box/normal move by < 0.5 mm at 4k points
            # (sampling error ~ spread / sqrt(n)); cost drops from ~20 ms to ~1.5 ms per 50k-px object.
            z = depth.ravel()[flat]
            n_valid = int(np.count_nonzero(np.isfinite(z) & (z > 0)))
            flat = flat[:: -(-len(flat) // max_points)]
        pts, pix = _points_from_pixels(depth, flat, camera)
        out.append(object_3d(int(obj_id), pts, pix, voxel_m, inlier_k, normal_threshold_m, n_valid))
    return Objects3D(tuple(out))


def _median(a: np.ndarray, axis: int) -> np.ndarray:
    """np.median without its NaN checks and generic reduction: two partitions, ~5x faster on our arrays."""
    n = a.shape[axis]
    k = n // 2
    part = np.partition(a, [k - 1, k] if n % 2 == 0 and n > 1 else [k], axis=axis)
    hi = np.take(part, k, axis=axis)
    return np.asarray(hi if n % 2 else 0.5 * (hi + np.take(part, k - 1, axis=axis)))


@dataclass(frozen=True, eq=False)
class FrameSummaries:
    """Per-object 3-D summaries of one frame as arrays (what FrameResult stores), from ``frame_summaries``."""

    depth_median_m: np.ndarray
    """(N,) median depth of the valid pixels."""
    centroids_m: np.ndarray
    """(N, 3) robust centroid (mean of the robust inliers)."""
    extents_m: np.ndarray
    """(N, 3) PCA-box side lengths of the inliers, longest first (in-plane axes not min-area searched)."""
    normals: np.ndarray
    """(N, 3) normal of the dominant flat part, towards the camera."""
    n_points: np.ndarray
    """(N,) valid depth pixels inside each mask (all of them, not the sample)."""

    def as_fields(self) -> dict[str, np.ndarray]:
        """The FrameResult fields this fills (RESULT_FIELDS: median depth, centroids, extents, normals, points)."""
        return result_fields(self)


def frame_summaries(
    depth: np.ndarray,
    masks: np.ndarray,
    camera: StereoCamera,
    sample: int = 2048,
    inlier_k: float = 4.0,
    normal_threshold_m: float = 0.003,
    trials: int = 48,
    seed: int = 0,
) -> FrameSummaries:
    """The per-frame fields of every object in one batched pass: the pipeline's fast path.

    Same statistics as :func:`objects_3d` (robust inliers, centroid, PCA extents, RANSAC normal), but
    every object is resampled to exactly ``sample`` valid pixels (evenly spread over its mask; small
    objects repeat pixels) so all objects go through one set of array operations instead of ~60 small
    numpy calls each: per-object Python overhead was ~2.5 ms, more than the arithmetic. Differences to
    the full-resolution statistics: centroid ~0.1-0.5 mm, extents within a pixel footprint (the box is
    PCA-aligned, not min-area rotated). Objects without valid depth get NaN.
    """
    depth = np.asarray(depth)
    masks = np.asarray(masks)
    if masks.ndim == 3 and masks.dtype == bool and masks.shape[1:] == depth.shape:
        # mask and depth validity tested together on each mask's bounding box: no full-mask gathers
        grid = _pixel_index_grid(*depth.shape)
        valid_groups = []
        for m in masks:
            r0, r1, c0, c1 = _bbox(m)
            d = depth[r0:r1, c0:c1]
            valid_groups.append(grid[r0:r1, c0:c1][m[r0:r1, c0:c1] & (d > 0) & (d < np.inf)])
    else:
        _, groups = mask_indices(masks, depth.shape)
        zf = depth.ravel()
        valid_groups = [f[np.isfinite(zf[f]) & (zf[f] > 0)] for f in groups]
    n = len(valid_groups)
    nan = np.full((n, 3), np.nan)
    counts = np.zeros(n, dtype=np.int64)
    if n == 0:
        return FrameSummaries(np.zeros(0), nan, nan.copy(), nan.copy(), counts)
    zflat = depth.ravel()
    rows, picks = [], []
    for i, good in enumerate(valid_groups):
        counts[i] = len(good)
        if len(good) >= 3:
            rows.append(i)
            picks.append(good[(np.arange(sample) * len(good)) // sample])
    out_med = np.full(n, np.nan)
    out_cen, out_ext, out_nrm = nan, nan.copy(), nan.copy()
    if rows:
        flat = np.stack(picks)  # (B, S) flat pixel indices
        z = zflat[flat].astype(np.float64)
        v, u = np.divmod(flat, camera.width)
        p = np.stack(
            [(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z], axis=2
        )  # (B, S, 3)
        med = _median(p, axis=1)[:, None, :]
        dev = np.abs(p - med)
        lim = inlier_k * np.maximum(1.4826 * _median(dev, axis=1), 0.002)  # (B, 3)
        inl = (
            (dev[..., 0] <= lim[:, None, 0])
            & (dev[..., 1] <= lim[:, None, 1])
            & (dev[..., 2] <= lim[:, None, 2])
        )
        w = inl / inl.sum(axis=1, keepdims=True)
        cen = np.matmul(w[:, None, :], p)[:, 0]  # matmul, not einsum: BLAS, ~5x faster here
        q = p - cen[:, None, :]
        cov = np.matmul((q * w[:, :, None]).transpose(0, 2, 1), q)
        _, vecs = np.linalg.eigh(cov)  # ascending
        rot = vecs[:, :, ::-1]
        local = np.matmul(q, rot)
        # outliers moved to the inliers' mean (0 here), which lies inside their span: min/max unchanged
        kept = local * inl[..., None]
        ext = kept.max(axis=1) - kept.min(axis=1)
        # RANSAC normal: `trials` planes from random triples, scored on all samples in one batched GEMM.
        rng = np.random.default_rng(seed)
        tri = np.take_along_axis(
            p[:, :, None, :], rng.integers(0, sample, (len(rows), trials * 3))[:, :, None, None], 1
        )
        tri = tri.reshape(len(rows), trials, 3, 3)
        nv = np.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])
        nv /= np.maximum(np.linalg.norm(nv, axis=2, keepdims=True), 1e-12)
        off = np.einsum("bti,bti->bt", tri[:, :, 0], nv)
        score_idx = np.arange(0, sample, max(1, sample // 256))  # planes are scored on ~256 spread samples
        dist = np.abs(np.matmul(p[:, score_idx], nv.transpose(0, 2, 1)) - off[:, None, :])
        best = np.argmax(((dist < normal_threshold_m) & inl[:, score_idx, None]).sum(axis=1), axis=1)
        nb = np.take_along_axis(nv, best[:, None, None], 1)[:, 0]  # (B, 3) winning plane
        ob = np.take_along_axis(off, best[:, None], 1)
        face = (np.abs(np.matmul(p, nb[:, :, None])[:, :, 0] - ob) < normal_threshold_m) & inl
        face[face.sum(axis=1) < 3] = inl[face.sum(axis=1) < 3]
        wf = face / face.sum(axis=1, keepdims=True)
        cf = np.matmul(wf[:, None, :], p)[:, 0]
        qf = p - cf[:, None, :]
        _, fvecs = np.linalg.eigh(np.matmul((qf * wf[:, :, None]).transpose(0, 2, 1), qf))
        nrm = fvecs[:, :, 0]
        nrm *= np.where(np.einsum("bi,bi->b", nrm, cf) > 0, -1.0, 1.0)[:, None]
        out_med[rows] = _median(z, axis=1)
        out_cen[rows], out_ext[rows], out_nrm[rows] = cen, ext, nrm
    return FrameSummaries(out_med, out_cen, out_ext, out_nrm, counts)
