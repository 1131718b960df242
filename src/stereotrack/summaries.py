"""Per-object 3-D summaries of a frame from its depth map and masks: the fields a ``FrameResult`` carries.

Two entry points over the same statistics (:mod:`stereotrack.geometry`): ``objects_3d`` keeps every
object's point cloud and full-resolution box (eval, refinement benchmarks, the demo), ``frame_summaries``
computes only the per-frame arrays in one batched pass (the pipeline's fast path).

Typical use (fills the per-object fields of a ``FrameResult``)::

    objs = objects_3d(result.depth, result.masks, camera)
    for name, value in objs.as_fields().items():
        setattr(result, name, value)  # depth_median_m, centroids_m, extents_m, normals, n_points
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.geometry import (
    check_points,
    dominant_normal,
    mask_bbox,
    mask_indices,
    pca_box,
    pixel_index_grid,
    robust_inliers,
    voxel_downsample,
)

__all__ = [
    "RESULT_FIELDS",
    "FrameSummaries",
    "Object3D",
    "Objects3D",
    "frame_summaries",
    "object_3d",
    "objects_3d",
]


RESULT_FIELDS = ("depth_median_m", "centroids_m", "extents_m", "normals", "n_points")
"""The FrameResult fields the 3-D summaries fill (objects_3d and the batched frame_summaries alike)."""


def result_fields(summaries: Any) -> dict[str, np.ndarray]:
    """``summaries``' values of RESULT_FIELDS, for ``FrameResult(**fields)``."""
    return {name: getattr(summaries, name) for name in RESULT_FIELDS}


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
    p = check_points(points)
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
    """np.median without its NaN checks and generic reduction, the same values: the axis made the last,
    contiguous one, one single-kth partition, the lower middle as the max below it (two kth, or a
    strided axis, cost numpy ~4x more here)."""
    n = a.shape[axis]
    k = n // 2
    rows = np.ascontiguousarray(np.moveaxis(a, axis, -1))
    part = np.partition(rows, k, axis=-1)
    hi = part[..., k]
    return np.asarray(hi if n % 2 else 0.5 * (hi + part[..., :k].max(axis=-1)))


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
    boxes: Sequence[tuple[int, int, int, int] | None] | None = None,
) -> FrameSummaries:
    """The per-frame fields of every object in one batched pass: the pipeline's fast path.

    Same statistics as :func:`objects_3d` (robust inliers, centroid, PCA extents, RANSAC normal), but
    every object is resampled to exactly ``sample`` valid pixels (evenly spread over its mask; small
    objects repeat pixels) so all objects go through one set of array operations instead of ~60 small
    numpy calls each: per-object Python overhead was ~2.5 ms, more than the arithmetic. Differences to
    the full-resolution statistics: centroid ~0.1-0.5 mm, extents within a pixel footprint (the box is
    PCA-aligned, not min-area rotated). Objects without valid depth get NaN. ``boxes``: each mask's tight
    (row0, row1, col0, col1) box (None: empty) when the caller has them (for an (N, H, W) stack).
    """
    depth = np.asarray(depth)
    masks = np.asarray(masks)
    if masks.ndim == 3 and masks.dtype == bool and masks.shape[1:] == depth.shape:
        # mask and depth validity tested together on each mask's bounding box: no full-mask gathers
        grid = pixel_index_grid(*depth.shape)
        valid_groups = []
        for i, m in enumerate(masks):
            box = mask_bbox(m) if boxes is None else boxes[i]
            r0, r1, c0, c1 = (0, 0, 0, 0) if box is None else box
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
