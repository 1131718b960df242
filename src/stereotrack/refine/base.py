"""Refinement types: the config, the per-object report, the result, and the method registry."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np

from stereotrack import registry
from stereotrack.camera import StereoCamera
from stereotrack.config import Range
from stereotrack.geometry import mask_indices


@dataclass(frozen=True)
class RefineConfig:
    """Options of :func:`stereotrack.refine.refine_depth` (pass as keyword options or as ``config=``)."""

    min_points: Annotated[int, Range(ge=3, le=10_000_000)] = 50
    """Objects with fewer valid depth pixels in their mask are skipped (reported, depth unchanged)."""
    min_points_quadric: Annotated[int, Range(ge=6, le=10_000_000)] = 300
    """``auto`` considers the 6-parameter quadric only with at least this many valid pixels."""
    quadric_gain: Annotated[float, Range(gt=0, le=10)] = 0.8
    """``auto`` picks the quadric when its robust residual is below this fraction of the plane's."""
    min_coverage: Annotated[float, Range(ge=0, le=1)] = 0.5
    """``auto`` picks the quadric only when the valid pixels span at least this fraction of the mask's
    spread (std of the pixel coordinates) on both image axes: a quadric extrapolates badly into a
    one-sided hole."""
    max_residual_m: Annotated[float, Range(gt=0, le=10)] | None = 0.01
    """``auto`` skips an object when its chosen fit's robust residual exceeds this (metres): the surface
    model does not describe it and a fill would invent depth. None disables. 1 cm is a grasp tolerance;
    on SGBM depth at 640x360 the dark cup left 9-23 mm (its fills 45-54 mm off), apples and the bottle
    <= 7 mm. Far objects whose stereo noise alone exceeds 1 cm are skipped too."""
    min_inlier_fraction: Annotated[float, Range(ge=0, le=1)] = 0.8
    """``auto`` skips an object when fewer of its valid pixels than this lie within ``tukey_c`` robust
    sigmas of the fit: the robust fit then describes only part of the object (e.g. one side of a depth
    step) and the holes may lie on the other part."""
    replace_outliers: bool = False
    """Also replace valid pixels whose residual exceeds ``outlier_sigma`` robust sigmas (plane, quadric,
    auto). Off by default: refinement then never changes a measured pixel."""
    outlier_sigma: Annotated[float, Range(gt=0, le=100)] = 4.0
    """Residual threshold (robust sigmas) for ``replace_outliers``."""
    irls_iters: Annotated[int, Range(ge=1, le=100)] = 5
    """Iteratively reweighted least-squares iterations (2 Huber, then Tukey biweight)."""
    tukey_c: Annotated[float, Range(gt=0, le=100)] = 4.685
    """Tukey biweight cut-off in robust sigmas (95% efficiency under Gaussian noise)."""
    max_fit_points: Annotated[int, Range(ge=6, le=10_000_000)] = 1500
    """Valid pixels used for a plane/quadric fit are subsampled (evenly, deterministically) to at most
    this many: 1500 points pin 3-6 parameters to ~sigma * sqrt(6 / 1500) = 0.06 sigma of the stereo
    noise, and keep the fits ~1 ms. (``thesis`` uses every valid pixel, as the thesis did.)"""
    depth_range_factor: Annotated[float, Range(ge=1, le=100)] = 2.0
    """Filled depths must lie within [min/f, max*f] of the object's valid depths; others stay holes."""
    thesis_ransac_threshold_m: Annotated[float, Range(gt=0, le=1)] = 0.002
    """``thesis``: RANSAC inlier threshold on |Z - plane| (2 mm in the thesis)."""
    thesis_ransac_trials: Annotated[int, Range(ge=1, le=100_000)] = 100
    """``thesis``: RANSAC hypotheses (the thesis does not say; 100 is scikit-learn's default)."""
    thesis_ransac_range: Annotated[tuple[float, float], Range(ge=0, le=1)] = (0.7, 0.9)
    """``thesis``: RANSAC for lo <= r <= hi; WLS for r < lo; nothing for r > hi (the rule defines none)."""
    thesis_invalid_weight: Annotated[float, Range(ge=0, le=1)] = 0.1
    """``thesis``: WLS weight of invalid pixels (valid pixels weigh 1)."""
    thesis_hole_value: Literal["exclude", "zero"] = "exclude"
    """``thesis``: what an invalid pixel contributes to WLS. The thesis does not say; holes carry no
    depth, so "exclude" (weight 0.1 on nothing) is the favourable reading; "zero" enters them at
    normalised depth 0, as ``nan_to_num`` after normalising would."""
    thesis_replace_all: bool = True
    """``thesis``: write the plane over the whole mask, not only the holes. The thesis' controller had no
    missing depth yet lost its joysticks' relief after refinement, so its module replaced all pixels."""
    seed: Annotated[int, Range(ge=0, le=2**32 - 1)] = 0
    """Seed of the RANSAC sampling (results are deterministic)."""

    def __post_init__(self) -> None:
        if self.min_points < 3:
            raise ValueError(
                f"RefineConfig.min_points must be >= 3 (a plane has 3 parameters), got {self.min_points}"
            )
        if self.min_points_quadric < 6:
            raise ValueError(f"RefineConfig.min_points_quadric must be >= 6, got {self.min_points_quadric}")
        if self.thesis_hole_value not in ("exclude", "zero"):
            raise ValueError(
                f"RefineConfig.thesis_hole_value must be 'exclude' or 'zero', got {self.thesis_hole_value!r}"
            )
        lo, hi = self.thesis_ransac_range
        if not 0 <= lo <= hi <= 1:
            raise ValueError(
                f"RefineConfig.thesis_ransac_range must satisfy 0 <= lo <= hi <= 1, got {(lo, hi)}"
            )
        if self.irls_iters < 1:
            raise ValueError(f"RefineConfig.irls_iters must be >= 1, got {self.irls_iters}")


@dataclass(frozen=True)
class ObjectReport:
    """What refinement did to one object."""

    id: int
    """Object id (instance-map value, or the row of a masks stack)."""
    row: int
    """Position of the object in the masks input."""
    method: str
    """Fit used: "plane", "quadric", "thesis-wls", "thesis-ransac", or "none" when skipped."""
    n_mask: int
    """Pixels in the mask."""
    n_valid: int
    """Valid (finite, > 0) depth pixels in the mask before refinement."""
    n_filled: int
    """Hole pixels that received a depth."""
    n_replaced: int
    """Valid pixels whose depth was overwritten (``replace_outliers`` or the thesis' whole-mask write)."""
    hole_ratio_before: float
    """Holes / mask pixels before refinement (the thesis' r)."""
    hole_ratio_after: float
    """Holes / mask pixels after refinement."""
    residual_m: float
    """Robust RMS (1.4826 * MAD) of measured minus fitted depth over the valid pixels, metres."""
    ms: float
    """Wall time attributed to this object: its frame's refinement time divided by the objects fitted
    together in one vectorised pass."""
    skipped: str | None = None
    """Why the object was left unchanged, or None."""
    inlier_fraction: float = float("nan")
    """Share of the valid pixels the fit explains (within ``tukey_c`` robust sigmas); plane/quadric/auto."""


@dataclass(frozen=True, eq=False)
class RefineResult:
    """Output of :func:`stereotrack.refine.refine_depth`."""

    depth: np.ndarray
    """(H, W) float32 refined depth, a copy (the input is never modified); pixels not filled keep their
    input value (NaN, inf or <= 0 stay as they came)."""
    reports: tuple[ObjectReport, ...]
    """One report per object, in mask order."""
    ms: float = 0.0
    """Total wall time of the call."""

    def report(self, obj_id: int) -> ObjectReport:
        """Report of one object id; KeyError naming the known ids otherwise."""
        for r in self.reports:
            if r.id == obj_id:
                return r
        raise KeyError(f"object id {obj_id} not refined here (ids: {[r.id for r in self.reports]})")


@dataclass(eq=False)
class ObjectBatch:
    """The objects of one frame gathered for a vectorised fit (internal to the refiners).

    Per-object arrays are padded to the largest object; ``*_real`` mark the real entries (packed first in
    each row). Coordinates are ray coordinates ((u - cx) / fx, (v - cy) / fy), centred and scaled by
    each mask's mean and std so that the fits are well conditioned.
    """

    ids: np.ndarray
    depth: np.ndarray  # (H, W) input, never written
    camera: StereoCamera
    mask_pix: list[np.ndarray]  # flat pixel indices per object, sorted
    valid_pix: list[np.ndarray]
    hole_pix: list[np.ndarray]
    fit_pix: list[np.ndarray]  # valid pixels used for fitting (evenly subsampled)
    coord_mean: np.ndarray  # (N, 2)
    coord_scale: np.ndarray  # (N, 2)
    _cache: dict[str, tuple[np.ndarray, ...]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.ids)

    def coords(
        self, pix: list[np.ndarray], rows: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Padded normalised coordinates (s, t) of per-object pixel lists and the (N, M) bool of real
        entries; ``rows`` names the objects the lists belong to (default: all, in order)."""
        rows = np.arange(len(self)) if rows is None else np.asarray(rows)
        flat, real = pad_int(pix)
        v = flat // self.camera.width
        u = flat - v * self.camera.width
        cam = self.camera
        mean, scale = self.coord_mean[rows], self.coord_scale[rows]
        # s = ((u - cx) / fx - mean) / scale, folded into one multiply-add per pixel
        su, sv = 1.0 / (cam.fx * scale[:, :1]), 1.0 / (cam.fy * scale[:, 1:])
        s = u * su + (-cam.cx / cam.fx - mean[:, :1]) / scale[:, :1]
        t = v * sv + (-cam.cy / cam.fy - mean[:, 1:]) / scale[:, 1:]
        return s, t, real

    def fit_data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(s, t, real, z) of the fit pixels, computed once per batch."""
        if "fit" not in self._cache:
            s, t, real = self.coords(self.fit_pix)
            z, _ = pad([self.depth.ravel()[p].astype(np.float64) for p in self.fit_pix], fill=1.0)
            self._cache["fit"] = (s, t, real, z)
        return self._cache["fit"]  # type: ignore[return-value]  # the cache holds the Fit under 'fit'

    def pixel_coords(self, row: int, pix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised float32 coordinates (s, t) of one object's flat pixel indices (no padding)."""
        cam = self.camera
        v = pix // cam.width
        u = pix - v * cam.width
        mean, scale = self.coord_mean[row], self.coord_scale[row]
        f = np.float32  # hole pixels are many and their depth is float32 anyway: half the memory traffic
        s = u.astype(f) * f(1.0 / (cam.fx * scale[0])) + f((-cam.cx / cam.fx - mean[0]) / scale[0])
        t = v.astype(f) * f(1.0 / (cam.fy * scale[1])) + f((-cam.cy / cam.fy - mean[1]) / scale[1])
        return s, t


def pad_int(arrs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Like :func:`pad` for int64 pixel indices (padding 0)."""
    n = np.array([len(a) for a in arrs], dtype=np.int64)
    m = max(int(n.max(initial=0)), 1)
    out = np.zeros((len(arrs), m), dtype=np.int64)
    real = np.arange(m)[None, :] < n[:, None]
    if n.sum():
        out[real] = np.concatenate(arrs)
    return out, real


def pad(arrs: list[np.ndarray], fill: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Stack 1-D arrays into an (N, max len) float64 array padded with ``fill``, and its real-entry mask."""
    n = np.array([len(a) for a in arrs], dtype=np.int64)
    m = max(int(n.max(initial=0)), 1)
    out = np.full((len(arrs), m), fill, dtype=np.float64)
    real = np.arange(m)[None, :] < n[:, None]
    if n.sum():
        out[real] = np.concatenate(arrs)
    return out, real


@dataclass(frozen=True, eq=False)
class Fit:
    """What a refiner returns for a batch: per object, depth at hole pixels and optional replacements."""

    method: list[str]
    """Fit name per object."""
    hole_depth: list[np.ndarray | None]
    """Predicted depth at ``batch.hole_pix[i]`` (NaN where the fit declines), or None when not fitted."""
    residual_m: np.ndarray
    """(N,) robust RMS residual in metres over the valid pixels (NaN if not fitted)."""
    skipped: list[str | None]
    """Why an object was not fitted, or None."""
    replace_pix: list[np.ndarray] = field(default_factory=list)
    """Valid pixels to overwrite per object (may be empty arrays)."""
    replace_depth: list[np.ndarray] = field(default_factory=list)
    """Their new depths."""
    inlier_fraction: np.ndarray | None = None
    """(N,) share of the valid pixels within the robust cut-off of the fit (None: not computed)."""


Refiner = Callable[[ObjectBatch, RefineConfig], Fit]
"""A refinement method: fits every object of a batch in one vectorised pass."""


def register(name: str, help: str = "") -> Callable[[Refiner], Refiner]:
    """Decorator that registers a refiner under ``name`` (kind ``refiner`` of ``stereotrack.registry``)."""

    def deco(fn: Refiner) -> Refiner:
        registry.register("refiner", name, fn, help=help, config=RefineConfig)
        return fn

    return deco


def refiner_names() -> list[str]:
    """Registered refinement methods (``none`` is not one: it means no refinement)."""
    return registry.names("refiner")


def gather(depth: np.ndarray, masks: np.ndarray, camera: StereoCamera, cfg: RefineConfig) -> ObjectBatch:
    """Validate the inputs and collect each object's mask, valid and hole pixels."""
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"refine_depth: depth must be an (H, W) array, got shape {depth.shape}")
    if depth.shape != (camera.height, camera.width):
        raise ValueError(
            f"refine_depth: depth has shape {depth.shape}, camera expects {(camera.height, camera.width)}; "
            "use camera.resized(w, h)"
        )
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"refine_depth: depth must be float metres (NaN = unknown), got dtype {depth.dtype}")
    ids, mask_pix = mask_indices(masks, depth.shape)
    flat_depth = depth.ravel()
    valid_pix, hole_pix, fit_pix = [], [], []
    mean = np.zeros((len(ids), 2))
    scale = np.ones((len(ids), 2))
    for i, pix in enumerate(mask_pix):  # per object; pixel work below is vectorised
        z = flat_depth.take(pix)
        ok = (z > 0) & (z < np.inf)  # NaN compares False
        valid_pix.append(np.compress(ok, pix))  # compress: ~4x faster than boolean indexing here
        hole_pix.append(np.compress(~ok, pix))
        fit_pix.append(_even(valid_pix[-1], cfg.max_fit_points))
        if len(pix):  # normalisation only needs rough moments: an even subset of the mask is enough
            sub = _even(pix, 4096)
            v = sub // camera.width
            xs, ys = (sub - v * camera.width - camera.cx) / camera.fx, (v - camera.cy) / camera.fy
            mean[i] = xs.mean(), ys.mean()
            scale[i] = max(xs.std(), 1e-6), max(ys.std(), 1e-6)  # so mask coordinates have unit std
    return ObjectBatch(ids, depth, camera, mask_pix, valid_pix, hole_pix, fit_pix, mean, scale)


def _even(pix: np.ndarray, m: int) -> np.ndarray:
    """At most ``m`` evenly spaced entries of ``pix`` (all of them when it is short)."""
    if len(pix) <= m:
        return pix
    return pix[(np.arange(m) * len(pix)) // m]
