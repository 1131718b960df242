"""Per-frame 3-D objects for a gripper: support plane, oriented boxes, grasp frames and 3-D tracks.

The stage after the batched per-object summaries: each frame it finds the table (RANSAC on the depth
outside the masks, seeded with the last plane), fits every object's box upright on it (``box3d``), a
grasp frame (``grasp``), and folds each object's box centre (the robust centroid without a plane) into
its Kalman track (``track3d``), in the world frame when the frame has a camera pose.

Why the box centre rather than the centroid of the visible surface: the visible surface changes with
the viewpoint (a camera circling a box sees its centroid wander by centimetres), while the centre of a
box whose bottom is the table and whose footprint comes from the projected points barely moves, so
a moving camera is not read as a moving object.

>>> stage = Objects3DStage(camera)                                           # doctest: +SKIP
>>> out = stage.step(frame.timestamp, ids, masks, present, depth, frame.pose)
>>> out.boxes[0].size_m, out.grasps[0].width_m, out.states.velocity_mps[0]
>>> stage.predict(obj_id, now)                                              # latency compensation
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np

from stereotrack.box3d import Box3D, _bbox, object_box, plane_in_camera, trimmed_crops
from stereotrack.box_fusion import BoxFusion, BoxFusionConfig
from stereotrack.camera import StereoCamera
from stereotrack.config import Range
from stereotrack.geometry import column_median, robust_centroid
from stereotrack.grasp import DEFAULT_STROKE_M, Grasp, grasp_from_box
from stereotrack.motion_gate import MotionGate
from stereotrack.scene_flow import SceneFlowConfig, object_velocity
from stereotrack.track3d import Prediction, Track3DConfig, Track3DStates, Tracker3D

__all__ = ["PLANES", "Frame3D", "Objects3DConfig", "Objects3DStage"]

PLANES = ("ransac", "world", "none")
"""Where the support plane comes from (see ``Objects3DConfig.plane``)."""


@dataclass(frozen=True)
class Objects3DConfig:
    """Boxes, grasps and 3-D tracks."""

    enabled: bool = True
    """Run the 3-D stage (boxes, grasps, tracks) in the pipeline; false leaves FrameResult.objects3d None."""
    plane: str = "ransac"
    """Support plane: ``ransac`` (the dominant plane of the depth outside the masks, each frame),
    ``world`` (the world's z = 0 plane, for sources whose poses put the table there, e.g. synthetic
    scenes) or ``none`` (PCA boxes, approach along the camera ray)."""
    trim_occlusion: Annotated[float, Range(ge=0, lt=0.1)] = 0.0125
    """Mask pixels within this fraction of the image width (8 px at 640) of a nearer object's mask are
    left out of the 3-D: stereo spreads an occluder's depth over the boundary (``trim_occlusion_edges``)."""
    stroke_m: Annotated[float, Range(gt=0, le=10)] = DEFAULT_STROKE_M
    """Gripper stroke (largest opening), m: grasps wider than this are flagged."""
    min_points: Annotated[int, Range(ge=3, le=10_000_000)] = 30
    """Objects with fewer valid 3-D points get no box, grasp or measurement this frame."""
    max_points: Annotated[int, Range(ge=3, le=10_000_000)] = 4096
    """Boxes use an even sample of at most this many of an object's valid pixels (the count of all of
    them still drives the partial-visibility noise)."""
    track: Track3DConfig = field(default_factory=Track3DConfig)
    """The Kalman tracks' noise model, gate and absence handling."""
    flow: SceneFlowConfig = field(default_factory=SceneFlowConfig)
    """Velocity measurements from the visible surface's motion (needs the left images)."""
    box_fusion: BoxFusionConfig = field(default_factory=BoxFusionConfig)
    """Box size fused over each track (``box3d_fused``): what one view hides, an earlier one showed."""

    def __post_init__(self) -> None:
        if self.plane not in PLANES:
            raise ValueError(f"Objects3DConfig.plane must be one of {PLANES}, got {self.plane!r}")
        if not 0 <= self.trim_occlusion < 0.1:
            raise ValueError(f"Objects3DConfig.trim_occlusion must be in [0, 0.1), got {self.trim_occlusion}")
        if not self.stroke_m > 0:
            raise ValueError(f"Objects3DConfig.stroke_m must be > 0, got {self.stroke_m}")


@dataclass(frozen=True, eq=False)
class Frame3D:
    """One frame's boxes, grasps and track states, rows aligned with ``ids``."""

    ids: np.ndarray
    """(N,) object ids."""
    boxes: list[Box3D | None]
    """Oriented box per object in the left camera frame (None: too few points)."""
    grasps: list[Grasp | None]
    """Grasp frame per object (None without a box)."""
    states: Track3DStates
    """Filtered position, velocity, covariance, predicted flag (and world-frame values with poses)."""
    plane: tuple[np.ndarray, float] | None
    """Support plane (normal, d) in the left camera frame, normal towards the camera; None if not found."""
    measured_m: np.ndarray
    """(N, 3) the point fed to each track this frame (box centre, or centroid without a plane), NaN none."""
    T_world_cam: np.ndarray | None = None
    """The frame's camera pose when known (for world-frame yaw)."""
    fused_boxes: list[Box3D | None] | None = None
    """Per object, the frame's box with its size fused over the track (``box_fusion``); None when off."""

    def record(self, row: int) -> dict[str, Any]:
        """The results.jsonl fields of one object (README "Run folder"); NaN -> None, rounded."""
        st = self.states
        box, grasp = self.boxes[row], self.grasps[row]
        out: dict[str, Any] = {
            "position_filtered_m": _json(st.position_m[row]),
            "velocity_mps": _json(st.velocity_mps[row]),
            "covariance": _json(st.covariance[row], 8),
            "predicted": bool(st.predicted[row]),
            "box3d": None,
            "grasp": None if grasp is None else grasp.to_dict(),
        }
        if box is not None:
            out["box3d"] = box.to_dict()
            if self.T_world_cam is not None and box.on_plane:
                out["box3d"]["yaw_world_rad"] = round(box.transformed(self.T_world_cam).yaw_about(_UP), 5)
        fused = None if self.fused_boxes is None else self.fused_boxes[row]
        if fused is not None:
            out["box3d_fused"] = fused.to_dict()
        if st.position_world_m is not None and st.velocity_world_mps is not None:
            out["position_world_m"] = _json(st.position_world_m[row])
            out["velocity_world_mps"] = _json(st.velocity_world_mps[row])
        return out

    def plane_record(self) -> list[float] | None:
        """The frame's support plane as [nx, ny, nz, d] (camera frame), or None."""
        if self.plane is None:
            return None
        return _json(np.r_[self.plane[0], self.plane[1]], 6)


_UP = np.array([0.0, 0.0, 1.0])


def _json(a: np.ndarray, decimals: int = 5) -> Any:
    """Nested lists with NaN as None (strict JSON)."""
    arr = np.round(np.asarray(a, dtype=np.float64), decimals)
    out = arr.astype(object)
    out[~np.isfinite(arr)] = None
    return out.tolist()


class Objects3DStage:
    """Stateful per-stream stage: keeps the last plane and the 3-D tracks."""

    def __init__(self, camera: StereoCamera, config: Objects3DConfig | None = None) -> None:
        self.camera = camera
        self.config = config or Objects3DConfig()
        self.tracker = Tracker3D(camera, self.config.track)
        self.fusion = BoxFusion(self.config.box_fusion)
        self._plane: Any = None  # classical.plane.Plane of the last frame (RANSAC seed)
        self._rng = np.random.default_rng(0)
        self._prev: (
            tuple[float, np.ndarray, np.ndarray, dict[int, tuple[np.ndarray, Any]], np.ndarray | None] | None
        ) = None
        """(t, left image, depth, (trimmed mask, its box) by id, pose) of the last frame, for the scene flow."""

    def step(
        self,
        t: float,
        ids: np.ndarray,
        masks: np.ndarray,
        present: np.ndarray | None,
        depth: np.ndarray,
        T_world_cam: np.ndarray | None = None,
        left: np.ndarray | None = None,
        mask_boxes: list[tuple[int, int, int, int] | None] | None = None,
    ) -> Frame3D:
        """Boxes, grasps and track states of one frame (``masks``: (N, H, W) bool, ``depth`` in m;
        ``left``: the left image, which adds scene-flow velocity measurements from the second frame on;
        ``mask_boxes``: each mask's tight (row0, row1, col0, col1) box, None when empty, if known)."""
        cfg = self.config
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        masks = np.asarray(masks, dtype=bool)
        n = len(ids)
        if masks.shape != (n, self.camera.height, self.camera.width):
            raise ValueError(
                f"Objects3DStage.step: masks have shape {masks.shape}, expected ({n}, "
                f"{self.camera.height}, {self.camera.width})"
            )
        # Sequential on purpose: on worker threads these many small numpy calls queue for the GIL (each
        # waits up to the 5 ms switch interval) and the stage took 27 ms instead of 15 (720p, 3 objects).
        plane = self._support_plane(depth, masks, T_world_cam)
        radius = round(cfg.trim_occlusion * self.camera.width)
        boxes_px = [_bbox(m) for m in masks] if mask_boxes is None else list(mask_boxes)
        used: list[np.ndarray] = list(masks)
        used_boxes = list(boxes_px)
        clouds = [self._points(depth, m, b) for m, b in zip(masks, boxes_px, strict=True)]
        if n > 1 and radius > 0:  # who hides whom: median depth of each mask, then trim the hidden one
            order = np.array([column_median(p[:, 2:])[0] if len(p) else np.inf for p, _ in clouds])
            # trimming only removes pixels: the mask's box still holds the trimmed mask (crop on it)
            for i, crop in enumerate(trimmed_crops(masks, radius, order, boxes_px)):
                own = boxes_px[i]
                if crop is None or own is None:
                    continue
                r0, r1, c0, c1 = own
                full = np.zeros(masks.shape[1:], dtype=bool)  # untouched zero pages cost nothing
                full[r0:r1, c0:c1] = crop
                used[i] = full
                clouds[i] = self._points(depth, crop, (0, r1 - r0, 0, c1 - c0), (r0, c0))
                inner = _bbox(crop)
                used_boxes[i] = (
                    None if inner is None else (r0 + inner[0], r0 + inner[1], c0 + inner[2], c0 + inner[3])
                )
        boxes: list[Box3D | None] = []
        grasps: list[Grasp | None] = []
        measured = np.full((n, 3), np.nan)
        sizes = np.full(n, np.nan)
        npts = np.zeros(n)
        for i, (pts, count) in enumerate(clouds):
            npts[i] = count
            if count < cfg.min_points:
                boxes.append(None)
                grasps.append(None)
                continue
            box = object_box(pts, plane)
            boxes.append(box)
            grasps.append(grasp_from_box(box, cfg.stroke_m))
            measured[i] = box.center_m if box.on_plane else robust_centroid(pts)
            sizes[i] = float(np.max(box.size_m))
        normal = None if plane is None else plane[0]
        vel, vcov = self._flow_velocities(t, ids, used, used_boxes, present, depth, T_world_cam, left)
        states = self.tracker.update(t, ids, measured, present, T_world_cam, npts, sizes, normal, vel, vcov)
        pose = None if T_world_cam is None else np.asarray(T_world_cam, dtype=np.float64)
        fused = None
        if cfg.box_fusion.enabled:
            tracks = self.tracker.tracks
            fused = [self.fusion.update(int(k), b, tracks.get(int(k)), not p, pose)
                     for k, b, p in zip(ids, boxes, states.predicted, strict=True)]  # fmt: skip
        return Frame3D(ids, boxes, grasps, states, plane, measured, pose, fused)

    def _flow_velocities(
        self,
        t: float,
        ids: np.ndarray,
        masks: list[np.ndarray],
        boxes: list[tuple[int, int, int, int] | None],
        present: np.ndarray | None,
        depth: np.ndarray,
        pose: np.ndarray | None,
        left: np.ndarray | None,
    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Scene-flow velocity per object from the last frame to this one (None without images);
        ``boxes``: the masks' ``_bbox``."""
        if left is None or not self.config.flow.enabled:
            self._prev = None
            return None, None
        n = len(ids)
        vel, cov = np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan)
        prev = self._prev
        seen = np.ones(n, dtype=bool) if present is None else np.asarray(present, dtype=bool).reshape(-1)
        if prev is not None and (prev[4] is None) == (pose is None):
            t0, img0, depth0, masks0, pose0 = prev
            for i, obj_id in enumerate(ids):
                m0 = masks0.get(int(obj_id))
                if m0 is None or not seen[i]:
                    continue
                got = object_velocity(img0, left, depth0, depth, m0[0], masks[i], self.camera, t - t0, pose0,
                                      pose, self.config.flow, (m0[1], boxes[i]))  # fmt: skip
                if got is not None:
                    vel[i], cov[i] = got
        self._prev = (
            float(t),
            np.asarray(left),
            np.asarray(depth),
            {int(k): (masks[i], boxes[i]) for i, k in enumerate(ids) if seen[i]},
            None if pose is None else np.asarray(pose, dtype=np.float64),
        )
        return vel, cov

    def _points(
        self,
        depth: np.ndarray,
        mask: np.ndarray,
        box: tuple[int, int, int, int] | None,
        offset: tuple[int, int] = (0, 0),
    ) -> tuple[np.ndarray, int]:
        """(points of an even sample of at most ``max_points`` valid mask pixels, count of valid pixels);
        ``box`` (``box3d._bbox``) holds every pixel of the mask (None: empty); ``offset``: the (row, col)
        of the mask's pixel (0, 0) in the image (a crop)."""
        if box is None:
            return np.zeros((0, 3)), 0
        r0, r1, c0, c1 = box
        rows, cols = np.nonzero(mask[r0:r1, c0:c1])  # on the bounding box: ~20x less than the frame
        rows, cols = rows + (r0 + offset[0]), cols + (c0 + offset[1])
        z = depth[rows, cols]
        ok = np.isfinite(z) & (z > 0)
        rows, cols, z = rows[ok], cols[ok], z[ok].astype(np.float64)
        count = len(z)
        if count > self.config.max_points:
            keep = (np.arange(self.config.max_points) * count) // self.config.max_points
            rows, cols, z = rows[keep], cols[keep], z[keep]
        cam = self.camera
        return np.stack([(cols - cam.cx) * z / cam.fx, (rows - cam.cy) * z / cam.fy, z], axis=1), count

    def predict(self, obj_id: int, t: float, T_world_cam: np.ndarray | None = None) -> Prediction:
        """A track's state at time ``t`` in the left camera frame of ``T_world_cam`` (default: the latest
        frame's pose; with no poses at all, the camera frame the tracks are kept in)."""
        return self.tracker.predict_camera(obj_id, t, T_world_cam)

    def motion_gate(self, t: float, T_world_cam: np.ndarray | None = None) -> MotionGate:
        """The tracks' prediction at a frame's time ``t`` for the 2-D tracker's re-identification."""
        return MotionGate(self.tracker, float(t), T_world_cam)

    def predict_world(self, obj_id: int, t: float) -> Prediction:
        """A track's state at time ``t`` in the tracking frame (world when the source gives poses)."""
        return self.tracker.predict(obj_id, t)

    def remove(self, obj_id: int) -> None:
        self.tracker.remove(obj_id)
        self.fusion.remove(obj_id)

    def reset(self) -> None:
        self.tracker.reset()
        self.fusion.reset()
        self._plane = None
        self._prev = None

    def _support_plane(
        self, depth: np.ndarray, masks: np.ndarray, T_world_cam: np.ndarray | None
    ) -> tuple[np.ndarray, float] | None:
        mode = self.config.plane
        if mode == "none":
            return None
        if mode == "world":
            if T_world_cam is None:
                raise ValueError(
                    "Objects3DConfig.plane='world' needs camera poses, and this frame has none; "
                    "use plane='ransac'"
                )
            return plane_in_camera(T_world_cam)
        from stereotrack.track.classical.plane import fit_plane  # lazy: cv2 via the package

        cam = self.camera
        # a ~6000-pixel grid of the background is plenty for RANSAC and costs ~1 ms at any resolution
        step = max(1, int(np.sqrt(depth.size / 6000)))
        z = np.asarray(depth[::step, ::step], dtype=np.float64)
        background = ~masks[:, ::step, ::step].any(axis=0) if len(masks) else np.ones(z.shape, dtype=bool)
        v, u = np.nonzero(background & np.isfinite(z) & (z > 0))
        zz = z[v, u]
        pts = np.stack([(u * step - cam.cx) * zz / cam.fx, (v * step - cam.cy) * zz / cam.fy, zz], axis=1)
        # seeded with last frame's plane, far fewer random hypotheses are needed (fit_plane's docstring)
        hyp = 32 if self._plane is not None else 128
        found = fit_plane(pts, self._rng, hypotheses=hyp, samples=3000, previous=self._plane)
        self._plane = found
        if found is None:
            return None
        return np.asarray(found.normal, dtype=np.float64), float(found.d)
