"""Box size fused over a 3-D track's history: a rigid object's size does not change with the view.

One view shows an object's top and the sides facing the camera; whatever is behind it (a cup's handle
turned away, a lying bottle's thin cap end) is missing from that frame's box. Each frame's extents are
therefore a lower bound of the object's size, not a noisy reading of it: the fused size per axis
(length, width, height) is a high ``quantile`` of the last ``window`` seen extents the track accepted
(``Box3D.seen_size_m``), so a part seen on a share of the frames is kept on the frames that hide it,
while the upper tail of the seen extents does not set it (a mask can leak onto a neighbour). A thin
side's seen width grows with every degree of yaw error (a 14 x 6 cm box: +0.5 cm per 2 deg), so only
frames whose yaw (in the world frame when poses are known: the object at rest, the camera circling) is
within ``yaw_gate_deg`` of the track's mean yaw give seen extents, when at least a few do. A
round object's box also adds the far side no view shows (``box3d``'s hidden back): that estimate errs
both ways (a cup's handle pointing at the camera is read as a round front: +10-18 % length on 14 of
60 orbit frames), so it enters as the median of the window; the fused extent is the larger of the two. The fused box takes the frame's yaw and
near faces and grows the missing size away from the camera (what a view hides lies behind it), its
bottom on the plane. The history restarts with the track (a restarted Kalman track is another object,
or the same one moved by a hand). Geometry only: the 3-D track itself is fed the per-frame box.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np

from stereotrack.box3d import Box3D
from stereotrack.config import Range
from stereotrack.geometry import column_median, quantile_sorted

__all__ = ["BoxFusion", "BoxFusionConfig"]


@dataclass(frozen=True)
class BoxFusionConfig:
    """Size of each object's box fused over its track (``Frame3D.fused_boxes``, results' ``box3d_fused``)."""

    enabled: bool = True
    """Fuse the box size over each track's history; false leaves ``box3d_fused`` out."""
    window: Annotated[int, Range(ge=1, le=100_000)] = 90
    """Accepted per-frame boxes kept per track (3 s at 30 fps): a part seen within that long is kept."""
    quantile: Annotated[float, Range(ge=0.5, le=1)] = 0.75
    """Quantile of the window's seen extents taken as the size: 1 is the largest ever seen (every yaw
    error and leaking mask kept), 0.5 the median (a part hidden on most frames lost)."""

    yaw_gate_deg: Annotated[float, Range(ge=0, le=90)] = 3.0
    """Seen extents are taken from the boxes whose yaw is within this of the track's mean yaw (when at
    least three are; else from all); 90 takes all."""

    def __post_init__(self) -> None:
        if self.window < 1 or not 0.5 <= self.quantile <= 1:
            raise ValueError(
                f"BoxFusionConfig: need window >= 1 and 0.5 <= quantile <= 1, got {self.window}, {self.quantile}"
            )


@dataclass(eq=False)
class _History:
    track: object
    """The Kalman track this history belongs to (a restart replaces it: the history restarts)."""
    seen: deque[np.ndarray] = field(default_factory=deque)
    """Seen extents (lower bounds)."""
    sizes: deque[np.ndarray] = field(default_factory=deque)
    """Extents with the hidden back added (estimates)."""
    yaws: deque[float] = field(default_factory=deque)
    """Length axis' angle about the up axis from ``ref``, rad in [-pi/2, pi/2) (a box is symmetric under
    a half turn)."""
    ref: np.ndarray | None = None
    """Length axis of the first box (tracking frame)."""


@dataclass(eq=False)
class BoxFusion:
    """Per-object box size histories; ``update`` once per frame and object."""

    config: BoxFusionConfig = field(default_factory=BoxFusionConfig)
    _hist: dict[int, _History] = field(default_factory=dict)

    def update(
        self,
        obj_id: int,
        box: Box3D | None,
        track: object | None,
        accepted: bool,
        T_world_cam: np.ndarray | None = None,
    ) -> Box3D | None:
        """The fused box of ``obj_id`` this frame: ``box`` (the frame's, None without one) with the fused
        size. ``track``: the object's 3-D track object (its identity marks a restart); ``accepted``: the
        track took this frame's measurement (a gated-out box is not added); ``T_world_cam``: the frame's
        pose (yaws compared in the world; None: in the camera frame). A PCA box (no plane) is returned
        as it is."""
        cfg = self.config
        h = self._hist.get(int(obj_id))
        if h is None or h.track is not track:
            w = cfg.window
            h = self._hist[int(obj_id)] = _History(track, deque(maxlen=w), deque(maxlen=w), deque(maxlen=w))
        if box is None or not box.on_plane:
            return box
        seen_now = box.size_m if box.seen_size_m is None else box.seen_size_m
        rot = box.rotation if T_world_cam is None else np.asarray(T_world_cam)[:3, :3] @ box.rotation
        if h.ref is None:
            h.ref = rot[:, 0].copy()
        yaw = _half_turn(float(np.arctan2(np.cross(h.ref, rot[:, 0]) @ rot[:, 2], h.ref @ rot[:, 0])))
        if accepted and np.isfinite(box.size_m).all() and np.isfinite(seen_now).all():
            h.seen.append(np.asarray(seen_now, dtype=np.float64).copy())
            h.sizes.append(np.asarray(box.size_m, dtype=np.float64).copy())
            h.yaws.append(yaw)
        if not h.sizes:
            return box
        yaws, seen_all = np.asarray(h.yaws), np.stack(h.seen)
        # a footprint without a long side (a cup whose handle is hidden: a disc) has no yaw to speak of
        directed = seen_all[:, 0] > DIRECTED_RATIO * seen_all[:, 1]
        use = directed if directed.sum() >= min(3, len(yaws)) else np.ones(len(yaws), dtype=bool)
        mean = 0.5 * float(np.arctan2(np.sin(2 * yaws[use]).sum(), np.cos(2 * yaws[use]).sum()))
        gate = np.deg2rad(cfg.yaw_gate_deg)
        aligned = use & (np.abs(_half_turn(yaws - mean)) <= gate)
        if aligned.sum() >= min(3, len(yaws)):
            seen_all = seen_all[aligned]
        # np.quantile(seen_all, q, axis=0) and np.median(sizes, axis=0), the same values for less
        q_seen = quantile_sorted(np.sort(seen_all, axis=0), cfg.quantile)
        fused = np.maximum(q_seen, column_median(np.stack(h.sizes)))
        if abs(_half_turn(yaw - mean)) <= gate:
            fused = np.maximum(fused, seen_now)  # never smaller than what this (aligned) frame shows
        return _grown(box, fused)

    def remove(self, obj_id: int) -> None:
        self._hist.pop(int(obj_id), None)

    def reset(self) -> None:
        self._hist.clear()


DIRECTED_RATIO = 1.15
"""Seen length over width above which a footprint has a direction (its yaw says something)."""


def _half_turn(a: Any) -> Any:
    """Angles (rad) wrapped to [-pi/2, pi/2): a box's axis is the same after half a turn."""
    return (a + np.pi / 2) % np.pi - np.pi / 2


def _grown(box: Box3D, size: np.ndarray) -> Box3D:
    """``box`` with ``size``: the bottom stays on the plane, and each horizontal axis grows away from the
    camera (at the origin) in proportion to how much it points away (an axis across the view grows on
    both sides)."""
    rot = box.rotation
    up = rot[:, 2]
    c = np.asarray(box.center_m, dtype=np.float64)
    away = c - (c @ up) * up
    norm = float(np.linalg.norm(away))
    away = away / norm if norm > 0 else np.zeros(3)
    grow = size - box.size_m
    center = c + grow[2] / 2 * up
    for a in range(2):
        center = center + grow[a] / 2 * float(rot[:, a] @ away) * rot[:, a]
    return Box3D(center, np.asarray(size, dtype=np.float64), rot.copy(), box.on_plane)
