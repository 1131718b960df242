"""An object's 3-D velocity from the motion of its visible surface between two frames (scene flow).

One job: for one object, 2-D optical flow on its mask pixels from the previous left image to this one,
each pixel's depth at both ends, so each visible point gives a 3-D displacement; their median over the
frame interval is a velocity measurement.

Why beside the tracked centre: a partly hidden object's centre (of the box or of the visible points) moves
with the part that is visible, so while a hand or an edge slides over it, or while the camera's view of
its far side changes, the centre's track reads that as motion (an apple going behind a box was measured
3-7 cm/s off in the few frames it was fully seen). The displacement of the points that *are* seen in both
frames is the object's motion whatever share of it is visible. Assumes the object translates over one
frame interval (a rolling or spinning object's surface moves faster than its centre on one side).

Only pixels inside both masks, away from their edges (``erode_px``: a mask edge holds mixed or occluder
depth) count; the noise is the displacements' robust spread over the square root of the independent
samples (stereo errors are correlated over a matching block, ``block_px``), never below a floor.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np

from stereotrack.box3d import _disc
from stereotrack.camera import StereoCamera
from stereotrack.config import Range
from stereotrack.geometry import column_median

__all__ = ["SceneFlowConfig", "object_velocity"]


@dataclass(frozen=True)
class SceneFlowConfig:
    """Velocity measurements from the visible surface's motion (``scene_flow``)."""

    enabled: bool = True
    """Measure each object's velocity from optical flow + depth when the stage is given the left images."""
    erode_px: Annotated[int, Range(ge=0, le=100)] = 3
    """Mask pixels closer than this to the mask's edge are not used (mixed or occluder depth there)."""
    max_points: Annotated[int, Range(ge=10, le=1_000_000)] = 2000
    """Pixels sampled per object (evenly)."""
    max_photo_error: Annotated[int, Range(ge=0, le=255)] = 24
    """A point is used only when its gray level at the flow's end is within this of its start (8 bit)."""
    max_window_px: Annotated[int, Range(ge=16, le=100_000)] = 64
    """The flow of an object whose window (mask box + 16 px) is larger than this is computed on the window
    shrunk to this size (Farneback's cost grows with the area: 3 objects at 640x360 took 9 ms at full
    size). 96 -> 64 cut the 3-D stage's CPU by ~3 ms per frame at 1280x720 with 3 objects and did not
    hurt the velocities (benchmarks/track3d_scenes.py, seeds 0-4 at 640x360: the occluded apple's largest
    error while hidden 0.84/0.67/1.52/0.92/2.71 -> 0.87/0.67/1.52/0.92/2.72 cm, the sliding cup's velocity
    error 0.42/0.57/0.86/0.46/0.49 -> 0.49/0.50/0.75/0.34/0.39 cm/s, box sizes unchanged; at 1280x720,
    seeds 0-2: hidden 2.13/4.15/2.36 -> 2.00/2.77/1.75 cm)."""
    min_match_fraction: Annotated[float, Range(ge=0, le=1)] = 0.5
    """Fewer of the object's points matching (``max_photo_error``) than this share: the flow failed
    (random matches of unrelated images pass the gray-level test at ~20 %), no measurement."""
    min_points: Annotated[int, Range(ge=3, le=1_000_000)] = 50
    """Fewer matched points than this give no measurement."""
    block_px: Annotated[float, Range(gt=0, le=10_000)] = 49.0
    """Pixels whose stereo errors move together (about the matching block's area): the noise of the
    median is the spread over sqrt(points / this)."""
    min_sigma_m: Annotated[float, Range(ge=0, le=1)] = 0.0015
    """Floor of the displacement's 1-sigma error per axis, m (over one frame interval). The flow of a
    dark, weakly textured surface with highlights that stay put is biased low (a black cup sliding at
    10 cm/s read 7-8 cm/s, ~1 mm per frame): at 0.5 mm that bias pulled its track (median velocity error
    0.6 -> 1.9 cm/s in benchmarks/track3d_scenes.py's moving); at 1.5 mm the centres dominate while
    they are seen and the flow carries the velocity while they are not (0.5 cm/s)."""


Box = tuple[int, int, int, int]
"""(row0, row1, col0, col1), ends exclusive: a mask's tight box (``box3d._bbox``)."""


def _union_box(m0: np.ndarray, m1: np.ndarray) -> Box | None:
    both = m0 | m1
    rows, cols = np.flatnonzero(both.any(axis=1)), np.flatnonzero(both.any(axis=0))
    if not len(rows):
        return None
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def _join(a: Box | None, b: Box | None) -> Box | None:
    if a is None or b is None:
        return a if b is None else b
    return min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3])


def _gray(image: np.ndarray) -> np.ndarray:
    import cv2

    img = np.asarray(image)
    if img.ndim == 3:  # a window of the frame: OpenCV reads its rows in place
        img = cv2.cvtColor(
            img if img.strides[1:] == (3, 1) else np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY
        )
    return np.ascontiguousarray(img, dtype=np.uint8)


def object_velocity(
    prev_image: np.ndarray,
    image: np.ndarray,
    prev_depth: np.ndarray,
    depth: np.ndarray,
    prev_mask: np.ndarray,
    mask: np.ndarray,
    camera: StereoCamera,
    dt: float,
    T_prev: np.ndarray | None = None,
    T_now: np.ndarray | None = None,
    config: SceneFlowConfig | None = None,
    boxes: tuple[Box | None, Box | None] | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """(velocity (3,) m/s, covariance (3, 3)) of one object in this frame's left camera axes, or None.

    ``prev_*`` / unprimed: the previous and this frame's left image (RGB or gray), metric depth and the
    object's mask; ``T_prev`` / ``T_now``: the camera poses (both or neither), so the camera's own motion
    is removed. None when the masks do not overlap enough, ``dt`` is not positive, or too few points
    match. ``boxes``: the two masks' tight boxes (row0, row1, col0, col1), None for an empty mask, when
    the caller has them: the window then costs nothing at the frame's size (the same window).
    """
    import cv2

    cfg = config or SceneFlowConfig()
    if not dt > 0:
        return None
    m0, m1 = np.asarray(prev_mask, dtype=bool), np.asarray(mask, dtype=bool)
    union = _union_box(m0, m1) if boxes is None else _join(*boxes)
    if union is None:
        return None
    h, w = m0.shape
    pad = 16  # the window: both masks' box and a margin (the flow needs some context around the object)
    r0, r1 = max(union[0] - pad, 0), min(union[1] + pad, h)
    c0, c1 = max(union[2] - pad, 0), min(union[3] + pad, w)
    if r1 - r0 < 16 or c1 - c0 < 16:
        return None
    m0, m1 = m0[r0:r1, c0:c1], m1[r0:r1, c0:c1]
    if cfg.erode_px > 0:
        k = _disc(cfg.erode_px)
        m0 = cv2.erode(m0.view(np.uint8), k) > 0
        m1 = cv2.erode(m1.view(np.uint8), k) > 0
    if not m0.any() or not m1.any():
        return None
    g0 = _gray(np.asarray(prev_image)[r0:r1, c0:c1])
    g1 = _gray(np.asarray(image)[r0:r1, c0:c1])
    g0s, g1s = g0, g1
    scale = min(1.0, cfg.max_window_px / max(r1 - r0, c1 - c0))
    if scale < 1.0:  # a large object: its flow at a coarser grid costs a fraction and loses little
        size = (max(round((c1 - c0) * scale), 16), max(round((r1 - r0) * scale), 16))
        g0s = cv2.resize(g0, size, interpolation=cv2.INTER_AREA)
        g1s = cv2.resize(g1, size, interpolation=cv2.INTER_AREA)
    # Farneback rather than DIS: DIS's variational refinement smooths the flow across the mask edge into
    # the static background and read a rolling apple 15 % slow (3 cm/s) next to the box hiding it
    flow = cv2.calcOpticalFlowFarneback(g0s, g1s, None, 0.5, 3, 15, 3, 5, 1.2, 0)
    v, u = np.nonzero(m0)
    if len(v) > cfg.max_points:
        keep = (np.arange(cfg.max_points) * len(v)) // cfg.max_points
        v, u = v[keep], u[keep]
    fy, fx = flow.shape[0] / (r1 - r0), flow.shape[1] / (c1 - c0)
    ri = np.minimum((v * fy).astype(np.int64), flow.shape[0] - 1)
    ci = np.minimum((u * fx).astype(np.int64), flow.shape[1] - 1)
    f = flow[ri, ci]  # (K, 2): both components in one gather
    fu, fv = f[:, 0] / fx, f[:, 1] / fy
    u0, v0 = u + c0, v + r0
    u1, v1 = np.rint(u0 + fu).astype(np.int64), np.rint(v0 + fv).astype(np.int64)
    lu1, lv1 = u1 - c0, v1 - r0  # the end pixel in the window
    inside = (lu1 >= 0) & (lu1 < c1 - c0) & (lv1 >= 0) & (lv1 < r1 - r0)  # in the window (and the image)
    if not inside.all():
        u, v, u0, v0, u1, v1, lu1, lv1, fu, fv = (a[inside] for a in (u, v, u0, v0, u1, v1, lu1, lv1, fu, fv))
    ok = m1[lv1, lu1]
    # the flow must match the image: where the end pixel does not look like the start (a mismatch, a
    # surface that came into view, a lighting change) the point says nothing about the motion
    photo = np.abs(g1[lv1, lu1].astype(np.int16) - g0[v, u].astype(np.int16))
    matched = photo <= cfg.max_photo_error
    if len(matched) == 0 or float(matched.mean()) < cfg.min_match_fraction:
        return None  # the flow failed on this object (too little texture, a jump): no measurement
    ok &= matched
    # gathered, then widened: converting the whole frame's depth first cost ~1.5 ms per map at 720p
    z0 = np.asarray(prev_depth)[v0, u0].astype(np.float64)
    z1 = np.asarray(depth)[v1, u1].astype(np.float64)
    ok &= np.isfinite(z0) & (z0 > 0) & np.isfinite(z1) & (z1 > 0)
    if int(ok.sum()) < cfg.min_points:
        return None
    x0 = u0[ok].astype(np.float64)
    y0 = v0[ok].astype(np.float64)
    # the end point at the flow's sub-pixel position (its depth from the nearest pixel)
    x1, y1 = x0 + fu[ok], y0 + fv[ok]
    z0, z1 = z0[ok], z1[ok]
    p0 = np.stack([(x0 - camera.cx) * z0 / camera.fx, (y0 - camera.cy) * z0 / camera.fy, z0], axis=1)
    p1 = np.stack([(x1 - camera.cx) * z1 / camera.fx, (y1 - camera.cy) * z1 / camera.fy, z1], axis=1)
    if (T_prev is None) != (T_now is None):
        raise ValueError("object_velocity: give both camera poses (T_prev, T_now) or neither")
    if T_prev is not None and T_now is not None:
        A, B = np.asarray(T_prev, dtype=np.float64), np.asarray(T_now, dtype=np.float64)
        # the previous points seen from this frame's camera: p_now = R_now^T (R_prev p + t_prev - t_now)
        rel = np.linalg.solve(B, A)
        p0 = p0 @ rel[:3, :3].T + rel[:3, 3]
    d = p1 - p0
    med = column_median(d)  # np.median(d, axis=0), faster
    mad = column_median(np.abs(d - med)) * 1.4826
    n_eff = max(len(d) / cfg.block_px, 1.0)
    sigma = np.maximum(mad / np.sqrt(n_eff), cfg.min_sigma_m)
    return med / dt, np.diag((sigma / dt) ** 2)
