"""Oriented 3-D boxes of objects: upright on the support plane when it is known, else PCA.

A stereo camera sees an object's top and the sides facing it, never its back or bottom. On a known
table plane the box is therefore built from what a single view does show reliably:

- the footprint: the object's points projected on the plane, turned to the minimum-area rectangle of
  their robust percentile spans (yaw about the plane normal);
- the height: the highest points above the plane (the top is visible from above);
- the bottom: on the plane itself, so a half-seen object is not given half its height above the table.

Without a plane the box is geometry's PCA box (thinnest axis = least variance, min-area in the other
two). Camera frame: OpenCV optical frame, metres; plane ``n . x + d = 0`` in that frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from stereotrack.geometry import mask_bbox, pca_box, quantile_sorted, robust_inliers

__all__ = ["Box3D", "object_box", "plane_in_camera", "support_box", "trim_occlusion_edges"]


@dataclass(frozen=True, eq=False)
class Box3D:
    """An oriented box in the left camera frame."""

    center_m: np.ndarray
    """(3,) box centre."""
    size_m: np.ndarray
    """(3,) side lengths along the rotation's columns. On a plane: (length, width, height) with length >=
    width in the plane and height along the plane normal; PCA: longest extent first."""
    rotation: np.ndarray
    """(3, 3) right-handed; columns are the box axes (on a plane the third is the plane normal, up)."""
    on_plane: bool
    """True when built upright on a support plane (bottom on it), False for the PCA fallback."""
    seen_size_m: np.ndarray | None = None
    """(3,) on a plane, the extents along the same axes before the far side a round object hides was added
    (``support_box``'s ``hidden_back``): what this view shows, a lower bound of the object's size."""

    def corners(self) -> np.ndarray:
        """(8, 3) corner points."""
        signs = np.array(
            [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64
        )
        return np.asarray(self.center_m + (signs * self.size_m / 2) @ self.rotation.T)

    def quaternion_xyzw(self) -> np.ndarray:
        """(4,) the rotation as a unit quaternion (x, y, z, w), as viewers (rerun, ROS) take it."""
        from scipy.spatial.transform import Rotation

        return np.asarray(Rotation.from_matrix(self.rotation).as_quat())

    def yaw_about(self, up: np.ndarray) -> float:
        """Angle (rad, in [0, pi): a box is symmetric under a half turn) of the length axis about ``up``,
        measured from the x axis of the frame ``up`` lives in; e.g. ``box.rotated(R).yaw_about(z)``."""
        u = self.rotation[:, 0] - (self.rotation[:, 0] @ up) * up
        return float(np.arctan2(u[1], u[0]) % np.pi)

    def transformed(self, T: np.ndarray) -> Box3D:
        """The same box in another frame (``T`` maps camera to that frame, e.g. T_world_cam)."""
        R, t = T[:3, :3], T[:3, 3]
        seen = None if self.seen_size_m is None else self.seen_size_m.copy()
        return Box3D(R @ self.center_m + t, self.size_m.copy(), R @ self.rotation, self.on_plane, seen)

    def to_dict(self, decimals: int = 4) -> dict[str, object]:
        """JSON form: centre, size, rotation (row-major 3x3), on_plane."""
        return {
            "center": np.round(self.center_m, decimals).tolist(),
            "size": np.round(self.size_m, decimals).tolist(),
            "rotation": np.round(self.rotation, 5).tolist(),
            "on_plane": self.on_plane,
        }


def plane_in_camera(
    T_world_cam: np.ndarray, plane_world: tuple[float, float, float, float] = (0, 0, 1, 0)
) -> tuple[np.ndarray, float]:
    """(normal (3,), d) of a world plane ``n_w . x + d_w = 0`` in the camera frame of ``T_world_cam``."""
    n_w, d_w = np.asarray(plane_world[:3], dtype=np.float64), float(plane_world[3])
    R, t = np.asarray(T_world_cam)[:3, :3], np.asarray(T_world_cam)[:3, 3]
    return R.T @ n_w, float(n_w @ t + d_w)


def support_box(
    points: np.ndarray,
    normal: np.ndarray,
    d: float,
    percentile: float = 1.0,
    height_percentile: float = 90.0,
    min_height_m: float = 0.004,
    sample: int = 1024,
    hidden_back: bool = True,
    top_fraction: float = 0.9,
    gap_m: float = 0.015,
    principal_tolerance: float = 0.12,
) -> Box3D | None:
    """Box upright on the plane ``normal . x + d = 0`` (camera frame) from an object's (N, 3) points.

        Points closer than ``min_height_m`` to the plane are dropped (table pixels that leak into a mask's
        edge). The yaw is the angle whose ``percentile`` .. 100-``percentile`` spans of the projected points
        have the least area (5 deg steps, then 0.5 deg); a span of the central 98 % of uniformly spread
        points is 98 % of the side, so spans are divided by that fraction (never beyond the full min-max
        span). Height is the ``height_percentile`` height above the plane (tops are flat faces or ridges,
    where visible heights pile up, so a lower percentile loses little and ignores what a translucent or
    mis-matched patch puts above); the bottom is the plane. None when
        fewer than 10 points are above the plane.

        Points floating above a gap in the heights (wider than ``gap_m`` and a quarter of the median
        height) are dropped first: a glossy or clear object's highlights match wrongly and put a cluster
        of points well above its top (a lying PET bottle: 13 % of its points at 15 cm, its top at 6.6),
        while a real object's visible surface rises without a break from its front to its top.

        ``principal_tolerance``: a footprint that is not a rectangle (a cup: a disc and its handle) has
        its least-area rectangle at an angle to the object's own axes (a complete 8 cm cup with its 11 cm
        handle: 10 x 8 cm, 32 deg off the handle), so no view, however complete, gives its length. When
        the footprint's principal axis (clearly longer than the other) gives an area within this
        fraction of the least one, that axis is the yaw (a rectangle's principal axis is its long side,
        so a box keeps its least-area yaw); 0 turns it off.

        ``hidden_back``: a round object (a lying bottle, a fruit) shows its front and top but hides the
        lower back, so its visible footprint stops short on the far side (a cylinder seen from 40 deg
        above shows 1 + sin 40 = 1.64 of its 2 radii in depth) and its centre is pulled towards the
        camera. Its highest points (within ``top_fraction`` of the height) sit over its middle, and so
        do a flat top's: per footprint axis with a near end (the camera beyond it), the extent becomes
        twice the distance from that near end to the middle of the top points when that is longer than
        what is seen (never more than twice it); a box with its top in view keeps its visible extent.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normal, dtype=np.float64)
    n_len = float(np.linalg.norm(n))
    if not n_len > 0:
        raise ValueError(f"support_box: plane normal must be non-zero, got {normal}")
    n, d = n / n_len, float(d) / n_len
    if d < 0:  # orient the normal up, towards the camera (the origin has positive height)
        n, d = -n, -d
    p = _finite(p)
    h = p @ n + d
    keep = h > min_height_m
    if not keep.all():
        p, h = p[keep], h[keep]
    if len(p) < 10:
        return None
    hs = np.sort(h)  # the heights in order: the gap test and the height percentile read them
    count = _below_gap(hs, gap_m)
    if count < len(h):
        keep = h <= hs[count - 1]
        p, h = p[keep], h[keep]
    hs = hs[:count]
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    m = min(sample, len(p))
    pick = (np.arange(m) * len(p)) // m
    sx, sy = (p @ e1)[pick], (p @ e2)[pick]  # the footprint sample's two coordinates, contiguous
    best = 0.0
    for ang in (np.deg2rad(np.arange(0.0, 90.0, 5.0)), None):
        if ang is None:
            ang = best + np.deg2rad(np.arange(-4.5, 5.0, 0.5))
        areas = _areas(sx, sy, ang, percentile)
        best = float(ang[np.argmin(areas)])
    if principal_tolerance > 0:
        best = _principal_yaw(sx, sy, best, percentile, principal_tolerance)
    u = np.cos(best) * e1 + np.sin(best) * e2
    v = np.cross(n, u)
    local = np.stack([p @ u, p @ v])  # (2, N): reductions along contiguous rows
    lo_hi = _spans(local, percentile)  # (lo, hi) x (u, v)
    full = local.max(axis=1) - local.min(axis=1)
    frac = (100.0 - 2 * percentile) / 100.0
    spans = np.minimum((lo_hi[1] - lo_hi[0]) / frac, full)
    mids = (lo_hi[1] + lo_hi[0]) / 2
    height = float(quantile_sorted(hs, height_percentile / 100))  # np.percentile(h, height_percentile)
    seen = np.array([spans[0], spans[1], height])
    if hidden_back:
        spans, mids = _hidden_back(local, h, height, spans, mids, percentile, top_fraction)
    center = mids[0] * u + mids[1] * v + (height / 2 - d) * n
    size = np.array([spans[0], spans[1], height])
    rot = np.stack([u, v, n], axis=1)
    if size[1] > size[0]:  # length first; keep the frame right-handed
        size[[0, 1]] = size[[1, 0]]
        seen[[0, 1]] = seen[[1, 0]]
        rot = np.stack([v, -u, n], axis=1)
    return Box3D(center, size, rot, True, seen)


def object_box(
    points: np.ndarray,
    plane: tuple[np.ndarray, float] | None = None,
    min_height_m: float = 0.004,
    inlier_k: float | None = 4.0,
) -> Box3D:
    """The support box on ``plane`` (normal, d) when given and enough points stand on it, else PCA.

    ``inlier_k``: first keep geometry's robust inliers (within k robust sigmas of the median per axis),
    which drops the far surfaces a mask edge or a translucent object lets through; None keeps all.
    """
    points = _finite(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    if inlier_k is not None and len(points):
        points = points[robust_inliers(points, inlier_k)]
    if plane is not None:
        box = support_box(points, plane[0], plane[1], min_height_m=min_height_m)
        if box is not None:
            return box
    center, rot, ext = pca_box(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    return Box3D(center, ext, rot, False)


def trim_occlusion_edges(
    masks: np.ndarray,
    radius_px: int = 3,
    depths: np.ndarray | None = None,
    boxes: list[tuple[int, int, int, int] | None] | None = None,
) -> np.ndarray:
    """(N, H, W) bool masks without the pixels within ``radius_px`` of a nearer object's mask.

    Where one object hides part of another, stereo matching spreads the nearer surface's depth a few
    pixels over the boundary (edge fattening), into the hidden object's mask: its box and centre are
    dragged towards the occluder. Only the farther object is trimmed: ``depths`` (N,) (e.g. median depth
    per object) says which is nearer; without it every object is trimmed at every shared boundary. Edges
    against the table need no trimming (those pixels have table depth, below ``min_height_m``).
    ``boxes``: each mask's ``_bbox`` when the caller has them (saves a pass over every frame-sized mask).
    """
    m = np.asarray(masks, dtype=bool)
    if m.ndim != 3 or len(m) < 2 or radius_px <= 0:
        return m.copy()
    boxes = [_bbox(x) for x in m] if boxes is None else boxes
    out = m.copy()
    for i, (crop, box) in enumerate(zip(trimmed_crops(m, radius_px, depths, boxes), boxes, strict=True)):
        if crop is not None and box is not None:
            out[i, box[0] : box[1], box[2] : box[3]] = crop
    return out


def trimmed_crops(
    masks: np.ndarray,
    radius_px: int,
    depths: np.ndarray | None,
    boxes: list[tuple[int, int, int, int] | None],
) -> list[np.ndarray | None]:
    """Per mask of an (N, H, W) stack, its pixels on its tight box ``boxes[i]`` after
    ``trim_occlusion_edges``, or None where trimming removes none: the same trim without frame-sized
    copies (the 3-D stage reads only the boxes)."""
    import cv2

    m = masks
    h, w = m.shape[1:]
    kernel = _disc(radius_px)
    z = None if depths is None else np.asarray(depths, dtype=np.float64)
    out: list[np.ndarray | None] = []
    for i, bi in enumerate(boxes):
        out.append(None)
        if bi is None:
            continue
        # only the window of object i matters, grown by the radius so a neighbour just outside counts
        r0, r1 = max(bi[0] - radius_px, 0), min(bi[1] + radius_px, h)
        c0, c1 = max(bi[2] - radius_px, 0), min(bi[3] + radius_px, w)
        near = np.zeros((r1 - r0, c1 - c0), dtype=np.uint8)
        for j, bj in enumerate(boxes):
            if j == i or bj is None or (z is not None and not z[j] < z[i]):
                continue
            if (
                bj[0] >= r1 + radius_px
                or bj[1] <= r0 - radius_px
                or bj[2] >= c1 + radius_px
                or bj[3] <= c0 - radius_px
            ):
                continue  # too far away to touch
            near |= m[j, r0:r1, c0:c1].view(np.uint8)
        if near.any():
            grown = cv2.dilate(near, kernel) > 0
            own = m[i, bi[0] : bi[1], bi[2] : bi[3]]  # the mask lies in its box, the box in the window
            kept = own & ~grown[bi[0] - r0 : bi[1] - r0, bi[2] - c0 : bi[3] - c0]
            if (kept != own).any():
                out[-1] = kept
    return out


RIDGE_FRACTION = (0.75, 0.95)
"""A round top's highest points cover ~70 % of its visible depth (1.2 of 1.64 radii from 40 deg up), a
flat top's all of it: the growth is taken in full below the first share, not at all above the second,
and blended in between (a switch would make the box, and the track's centre, jump between frames)."""


def _hidden_back(
    local: np.ndarray,
    h: np.ndarray,
    height: float,
    spans: np.ndarray,
    mids: np.ndarray,
    percentile: float,
    top_fraction: float,
    ridge_fraction: tuple[float, float] = RIDGE_FRACTION,
) -> tuple[np.ndarray, np.ndarray]:
    """Extents and middles of the footprint axes grown to the far side a round object hides (see
    ``support_box``): ``local`` (2, N) in-plane coordinates (the camera's foot at the origin)."""
    top = local[:, h >= top_fraction * height]
    if top.shape[1] < 10:
        return spans, mids
    t_lo, t_hi = _spans(top, percentile)
    middle = (t_lo + t_hi) / 2
    dist = float(np.hypot(*mids))
    # only what faces away from the camera is hidden: an axis across the view shows its full extent (and
    # growing it would mirror whatever sticks out on the near side, e.g. a cup's handle)
    along_view = (mids / dist) ** 2 if dist > 0 else np.zeros(2)
    spans, mids = spans.copy(), mids.copy()
    for a in range(2):
        lo, hi = mids[a] - spans[a] / 2, mids[a] + spans[a] / 2
        if lo > 0:  # the camera's foot is below lo along this axis: lo is the near end
            near, sign = lo, 1.0
        elif hi < 0:
            near, sign = hi, -1.0
        else:
            continue  # the camera is over the object along this axis: both ends are in view
        share = (t_hi[a] - t_lo[a]) / spans[a] if spans[a] > 0 else 1.0
        weight = float(np.clip((ridge_fraction[1] - share) / (ridge_fraction[1] - ridge_fraction[0]), 0, 1))
        weight *= float(along_view[a])
        full = min(2.0 * sign * (middle[a] - near), 2.0 * spans[a])
        if weight > 0 and full > spans[a]:  # a flat top spans the footprint: nothing hidden behind it
            spans[a] += weight * (full - spans[a])
            mids[a] = near + sign * spans[a] / 2
    return spans, mids


PRINCIPAL_RATIO = 1.3
"""Variance ratio of the footprint's principal axes above which it has a direction (a disc or a square has
none: any axis is as good, so the least-area yaw stays)."""


def _areas(sx: np.ndarray, sy: np.ndarray, ang: np.ndarray, percentile: float) -> np.ndarray:
    """(len(ang),) areas of the robust-span rectangles of the footprint sample (``sx``, ``sy``: its (N,)
    coordinates) at yaws ``ang`` (rad)."""
    c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
    a = len(ang)
    xy = np.empty((2 * a, len(sx)))  # x rows, then y rows: one pair of partitions for both
    x, y = xy[:a], xy[a:]
    np.multiply(c, sx, out=x)
    x += s * sy  # x = c sx + s sy, y = c sy - s sx (the same roundings as written out)
    np.multiply(c, sy, out=y)
    y -= s * sx
    lo, hi = _spans(xy, percentile)
    width = hi - lo
    return np.asarray(width[:a] * width[a:])


def _principal_yaw(sx: np.ndarray, sy: np.ndarray, best: float, percentile: float, tolerance: float) -> float:
    """The footprint's principal axis when it has one and its rectangle's area is within ``tolerance`` of
    the least one at ``best`` (see ``support_box``), else ``best``."""
    cov = np.cov(np.stack([sx, sy], axis=1).T)  # the (N, 2) sample's transpose, as np.cov sums it
    vals, vecs = np.linalg.eigh(cov)
    if not vals[1] > PRINCIPAL_RATIO * max(vals[0], 0.0):
        return best
    axis = float(np.arctan2(vecs[1, 1], vecs[0, 1]))
    a_axis, a_best = _areas(sx, sy, np.array([axis, best]), percentile)
    return axis if a_axis <= (1.0 + tolerance) * a_best else best


def _finite(p: np.ndarray) -> np.ndarray:
    """The rows of (N, 3) points that are finite, contiguous (no copy when all are)."""
    ok = _finite_rows(p)
    return np.ascontiguousarray(p) if ok.all() else p[ok]


def _finite_rows(p: np.ndarray) -> np.ndarray:
    """``np.isfinite(p).all(axis=1)`` of (N, 3) points, per column: ~15x faster (reductions over
    3-element rows are slow in numpy)."""
    return np.asarray(np.isfinite(p[:, 0]) & np.isfinite(p[:, 1]) & np.isfinite(p[:, 2]))


def _below_gap(hs: np.ndarray, gap_m: float) -> int:
    """How many of the sorted heights ``hs`` lie below the first gap (> ``gap_m`` and a quarter of the
    median) above their median; all of them when there is none."""
    half = len(hs) // 2
    upper = hs[half:]
    gaps = np.flatnonzero(np.diff(upper) > max(gap_m, 0.25 * float(upper[0])))
    return half + int(gaps[0]) + 1 if len(gaps) else len(hs)


def _spans(a: np.ndarray, percentile: float) -> np.ndarray:
    """(2, rows) the ``percentile`` and ``100 - percentile`` order statistics of each row of (rows, N),
    no interpolation (np.percentile costs 5x more here and the sample is dense). Two single-kth
    partitions, the second on the first's lower part: numpy's partition with two kth at once was ~10x
    slower (the boxes' yaw search spent most of its time there); the values are the same."""
    n = a.shape[1]
    lo = round(percentile / 100 * (n - 1))
    hi = n - 1 - lo
    first, last = min(lo, hi), max(lo, hi)  # (lo > hi only for a percentile near 50)
    part = np.partition(a, last, axis=1)
    below = part[:, first] if first == last else np.partition(part[:, :last], first, axis=1)[:, first]
    values = {first: below, last: part[:, last]}
    return np.stack([values[lo], values[hi]])


@lru_cache(maxsize=8)
def _disc(radius_px: int) -> np.ndarray:
    import cv2

    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius_px + 1, 2 * radius_px + 1))


def _bbox(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    box = mask_bbox(mask)  # the columns looked for in the rows the mask spans only
    return None if box[0] == box[1] else box
