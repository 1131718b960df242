"""The 3-D tracks' prediction as a gate for the 2-D tracker's re-identification (one job: where to look
for a lost object, and whether a candidate is where its motion model puts it)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stereotrack.track3d import Prediction, Tracker3D

__all__ = ["OFFSET_SHARE", "MotionGate"]

OFFSET_SHARE = 0.5
"""Sigma, in object radii, allowed between a visible surface's median and the tracked box centre."""


@dataclass(frozen=True, eq=False)
class MotionGate:
    """The 3-D tracks' prediction at one frame's time, for the 2-D tracker's re-identification.

    The pipeline builds one per frame before the tracker runs (the tracks then hold the previous
    frames), so a lost object is searched for where its motion model puts it now, within its
    uncertainty, instead of within a fixed distance of where it was last seen."""

    tracks: Tracker3D
    t: float
    """The frame's timestamp, s."""
    T_world_cam: np.ndarray | None = None
    """The frame's camera pose (None: the tracks' latest, or the camera frame without poses)."""
    ready: Callable[[], None] | None = None
    """Blocks until ``tracks`` hold the frame before (the pipeline's overlapped iteration: its 3-D step
    may still run); called before every read, so a frame without a lost object never waits."""

    def prediction(self, obj_id: int) -> Prediction | None:
        """Where the object's track puts it at ``t`` in this frame's camera frame; None without a live
        track (never seen, or absent longer than ``max_predict_s``) or one not yet trusted to gate
        (``gate_min_updates``)."""
        if self.ready is not None:
            self.ready()
        track = self.tracks.tracks.get(int(obj_id))
        cfg = self.tracks.config
        if track is None or self.t - track.last_seen > cfg.max_predict_s:
            return None
        if track.updates < cfg.gate_min_updates or track.rejections > 0:
            return None  # motion not known yet, or the track disagrees with the masks: no gate
        return self.tracks.predict_camera(int(obj_id), self.t, self.T_world_cam)

    def search_region(self, obj_id: int, object_radius_m: float) -> tuple[np.ndarray, float] | None:
        """(centre (3,), radius m) in this frame's camera frame that holds a lost object's pixels: the
        predicted position, the object's radius plus the gate's number of sigmas of the prediction's
        largest spread and of the offset allowance (``accepts``). None without a live track."""
        pred = self.prediction(obj_id)
        if pred is None:
            return None
        spread2 = (
            max(float(np.linalg.eigvalsh(pred.covariance)[-1]), 0.0) + (OFFSET_SHARE * object_radius_m) ** 2
        )
        return pred.position_m, object_radius_m + float(np.sqrt(self.tracks.config.gate_chi2 * spread2))

    def accepts(self, obj_id: int, point_cam: np.ndarray, object_radius_m: float = 0.0) -> bool:
        """A candidate whose visible surface has its median at ``point_cam`` passes the track's Mahalanobis
        gate (True without a live track: nothing to gate with). The track follows the box centre, which
        lies up to about half the object's radius behind and below the visible surface's median: that
        offset is allowed as ``OFFSET_SHARE`` x ``object_radius_m`` of extra sigma per axis."""
        if self.prediction(obj_id) is None:
            return True
        extra = OFFSET_SHARE * object_radius_m
        d2 = self.tracks.mahalanobis2(obj_id, point_cam, self.t, self.T_world_cam, extra)
        return d2 <= self.tracks.config.gate_chi2
