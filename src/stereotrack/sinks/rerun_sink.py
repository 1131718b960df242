"""rerun-sdk viewer sink: live viewer or an .rrd file.

Entity layout (OpenCV optical frame, RDF): ``world/camera`` pinhole logged once,
``world/camera/image`` (left RGB), ``.../depth``, ``.../segmentation``; ``world/objects/<id>``
point clouds and ``world/centroids``; timeline ``frame`` (sequence) and ``time`` (seconds).
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np

from stereotrack.frame import FrameResult
from stereotrack.sinks.video import colour_of


def _require_rerun() -> ModuleType:
    try:
        import rerun as rr
    except ImportError as err:
        raise ImportError("the rerun viewer needs rerun-sdk: pip install 'stereotrack[viewer]'") from err
    return rr


class RerunSink:
    """Logs every FrameResult to rerun. ``save`` writes an .rrd file instead of spawning a viewer."""

    def __init__(self, save: str | Path | None = None, spawn: bool = True, max_points: int = 20000) -> None:
        self.rr = _require_rerun()
        self.rr.init("stereotrack", spawn=spawn and save is None)
        if save is not None:
            self.rr.save(str(save))
        self.max_points = max_points
        self._camera_logged = False

    def _set_time(self, result: FrameResult) -> None:
        rr = self.rr
        if hasattr(rr, "set_time"):
            rr.set_time("frame", sequence=int(result.index))
            rr.set_time("time", duration=float(result.timestamp))
        else:  # rerun < 0.23
            rr.set_time_sequence("frame", int(result.index))
            rr.set_time_seconds("time", float(result.timestamp))

    def write(self, result: FrameResult) -> None:
        rr = self.rr
        frame = result.frame
        self._set_time(result)
        if frame is not None:
            cam = frame.camera
            if not self._camera_logged:
                rr.log(
                    "world/camera",
                    rr.Pinhole(image_from_camera=cam.K, resolution=[cam.width, cam.height]),
                    static=True,
                )
                rr.log("world", rr.ViewCoordinates.RDF, static=True)
                self._camera_logged = True
            rr.log("world/camera/image", rr.Image(frame.left))
        if result.depth is not None:
            rr.log("world/camera/depth", rr.DepthImage(np.nan_to_num(result.depth, nan=0.0), meter=1.0))
        if result.masks is not None:
            rr.log("world/camera/segmentation", rr.SegmentationImage(result.instance_map()))
        if result.depth is not None and result.masks is not None and frame is not None:
            rng = np.random.default_rng(0)
            for obj_id, mask in zip(result.ids, result.masks, strict=True):
                pts = frame.camera.backproject(result.depth, mask)
                if len(pts) > self.max_points:
                    pts = pts[rng.choice(len(pts), self.max_points, replace=False)]
                rr.log(
                    f"world/objects/{int(obj_id)}", rr.Points3D(pts, colors=colour_of(obj_id), radii=0.002)
                )
        if result.centroids_m is not None and len(result):
            ok = np.isfinite(result.centroids_m).all(axis=1)
            rr.log(
                "world/centroids",
                rr.Points3D(
                    result.centroids_m[ok],
                    colors=[colour_of(i) for i in result.ids[ok]],
                    labels=[
                        f"{i} {lab}" for i, lab, k in zip(result.ids, result.labels, ok, strict=True) if k
                    ],
                    radii=0.01,
                ),
            )

    def close(self) -> None:
        if hasattr(self.rr, "disconnect"):
            self.rr.disconnect()
