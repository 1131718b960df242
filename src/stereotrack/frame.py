"""What flows through the pipeline: one stereo frame in, one result per frame out."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from stereotrack.camera import StereoCamera


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Ground truth a synthetic or annotated recording carries for one frame. Never used as input."""

    depth: np.ndarray | None = None
    """(H, W) float32 metric depth in the left camera, NaN where unknown."""
    masks: np.ndarray | None = None
    """(H, W) uint16 instance ids, 0 = background."""
    labels: dict[int, str] = field(default_factory=dict)
    """Instance id -> plain label ("apple", "single banana", ...)."""

    def object_mask(self, obj_id: int) -> np.ndarray:
        """Boolean mask of one instance (all False when absent or when there are no GT masks)."""
        if self.masks is None:
            raise ValueError("this frame has no ground-truth masks")
        return np.asarray(np.asarray(self.masks == obj_id))


@dataclass(frozen=True, eq=False)
class StereoFrame:
    """A rectified stereo pair with optional measured depth, as a Source delivers it."""

    left: np.ndarray
    """(H, W, 3) uint8 RGB, left (reference) camera."""
    right: np.ndarray
    """(H, W, 3) uint8 RGB, right camera, rectified to the left."""
    camera: StereoCamera
    """Calibration of the pair at this frame's resolution."""
    index: int = 0
    """Frame number in its stream."""
    timestamp: float = 0.0
    """Capture time, seconds (stream-relative or epoch, as the source gives it)."""
    depth: np.ndarray | None = None
    """(H, W) float32 depth the camera itself measured (m), NaN where unknown; None if it measures none."""
    gt: GroundTruth | None = None
    """Ground truth when the source has it (synthetic scenes, annotated recordings)."""
    pose: np.ndarray | None = None
    """4x4 T_world_cam of the left camera when known (robot kinematics, simulation)."""

    def __post_init__(self) -> None:
        h, w = self.camera.height, self.camera.width
        for name in ("left", "right"):
            img = getattr(self, name)
            if img.shape != (h, w, 3) or img.dtype != np.uint8:
                raise ValueError(
                    f"StereoFrame {self.index}: {name} image is {img.shape} {img.dtype}, expected "
                    f"({h}, {w}, 3) uint8 RGB to match the camera ({w}x{h})"
                )
        if self.depth is not None and self.depth.shape != (h, w):
            raise ValueError(f"StereoFrame {self.index}: depth is {self.depth.shape}, expected {(h, w)}")
        if self.pose is not None:  # checked here: a wrong shape would fail far later, in the 3-D stage
            pose = np.asarray(self.pose)
            if (
                pose.shape != (4, 4)
                or not np.issubdtype(pose.dtype, np.number)
                or not np.isfinite(pose).all()
            ):
                raise ValueError(
                    f"StereoFrame {self.index}: pose is {pose.shape} {pose.dtype}, expected a 4x4 T_world_cam "
                    "of finite numbers (or pose=None when the camera's pose is unknown)"
                )

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.camera.width, self.camera.height


@dataclass(frozen=True, eq=False)
class ObjectState:
    """One tracked object in one frame: a row view of a FrameResult."""

    id: int
    label: str
    score: float
    present: bool
    mask: np.ndarray
    bbox_xyxy: np.ndarray
    depth_median_m: float
    centroid_m: np.ndarray
    extent_m: np.ndarray
    n_points: int
    normal: np.ndarray


_ROW_FIELDS: dict[str, int | None] = {
    "scores": None,
    "present": None,
    "depth_median_m": None,
    "centroids_m": 3,
    "extents_m": 3,
    "normals": 3,
    "n_points": None,
}
"""FrameResult's per-object arrays: their column count (None: one value per object)."""


def mask_box(mask: np.ndarray) -> np.ndarray | None:
    """Tight [x0, y0, x1, y1] box of a boolean mask, exclusive end (pixel edges), float64; None if empty.

    The one mask-to-box rule (FrameResult.bboxes_xyxy, the Prompter, the bench and demo prompts).
    """
    ys = np.nonzero(mask.any(axis=1))[0]
    if not len(ys):
        return None
    xs = np.nonzero(mask[ys[0] : ys[-1] + 1].any(axis=0))[0]  # columns in the rows it spans only
    return np.array([xs[0], ys[0], xs[-1] + 1, ys[-1] + 1], dtype=np.float64)


def _empty(n: int, *shape: int, fill: float = np.nan) -> np.ndarray:
    return np.full((n, *shape), fill, dtype=np.float64)


@dataclass(eq=False)
class FrameResult:
    """Everything the pipeline knows about one frame, as a struct of arrays over N objects.

    Arrays are indexed by object row; ``ids`` gives the stable object id of each row.
    Stages fill their fields in turn (tracker: masks/scores, depth: depth, 3-D builder: centroids).
    """

    index: int
    """Frame index of the source frame."""
    timestamp: float
    """Source timestamp, seconds."""
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """(N,) int64 object ids."""
    labels: list[str] = field(default_factory=list)
    """(N,) object labels (text phrase or user label)."""
    masks: np.ndarray | None = None
    """(N, H, W) bool masks at full resolution."""
    scores: np.ndarray | None = None
    """(N,) tracker confidence in [0, 1]."""
    present: np.ndarray | None = None
    """(N,) bool: the tracker believes the object is visible in this frame."""
    depth: np.ndarray | None = None
    """(H, W) float32 metric depth used for 3-D (after refinement when enabled), NaN unknown."""
    depth_median_m: np.ndarray | None = None
    """(N,) median depth inside each mask, NaN when no valid depth."""
    centroids_m: np.ndarray | None = None
    """(N, 3) robust centroid in the left camera frame, metres."""
    extents_m: np.ndarray | None = None
    """(N, 3) oriented-box extents, metres."""
    normals: np.ndarray | None = None
    """(N, 3) unit normal of each object's dominant flat part, pointing at the camera."""
    n_points: np.ndarray | None = None
    """(N,) number of valid 3-D points inside each mask."""
    objects3d: Any = None
    """Boxes, grasp frames and 3-D tracks of the rows (``stereotrack.objects3d.Frame3D``), None when off."""
    zed_objects: dict[int, Any] | None = None
    """The ZED SDK's own objects by our id (ZED source with ``custom_objects``), None otherwise."""
    timings_ms: dict[str, float] = field(default_factory=dict)
    """Per-stage wall time for this frame: capture, depth, detect, track, refine, 3d, sinks; total, 3d_wait,
    interval (``stereotrack.pipeline.STAGES``)."""
    frame: StereoFrame | None = None
    """The input frame (kept for sinks that draw on it; dropped before long-term storage)."""

    def __post_init__(self) -> None:
        # Shapes and lengths agree from construction on: a sink never meets a half-consistent result.
        self.ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        n = len(self.ids)
        where = f"FrameResult {self.index}"
        self.labels = list(self.labels) if len(self.labels) else [""] * n
        if len(self.labels) != n:
            raise ValueError(f"{where}: {len(self.labels)} labels for {n} ids")
        if self.masks is not None:
            masks = np.asarray(self.masks)
            if masks.dtype != bool or masks.ndim != 3 or len(masks) != n:
                raise ValueError(
                    f"{where}: masks must be (N={n}, H, W) bool, got {masks.shape} {masks.dtype}"
                )
            self.masks = masks
        for name, cols in _ROW_FIELDS.items():
            value = getattr(self, name)
            if value is None:
                continue
            arr = np.asarray(value)
            expected = (n,) if cols is None else (n, cols)
            if arr.shape != expected:
                raise ValueError(f"{where}: {name} is {arr.shape}, expected {expected} (one row per id)")
            setattr(self, name, arr)
        if self.depth is not None and self.masks is not None and self.depth.shape != self.masks.shape[1:]:
            raise ValueError(f"{where}: depth is {self.depth.shape}, the masks are {self.masks.shape[1:]}")

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, rows: int | slice | Sequence[int] | np.ndarray) -> FrameResult:
        """The result for a subset of objects: ``result[result.present]``, ``result[[0, 2]]``, ``result[1:]``.

        Per-object arrays and labels are selected, ``zed_objects`` filtered by id; the frame, its depth and
        timings are shared; ``objects3d`` (another stage's rows) is dropped.
        """
        if isinstance(rows, (int, np.integer)):
            rows = [int(rows)]
        picked = np.arange(len(self))[rows]
        values: dict[str, Any] = {
            name: (None if getattr(self, name) is None else getattr(self, name)[picked])
            for name in ("masks", *_ROW_FIELDS)
        }
        ids = self.ids[picked]
        zed = (
            None
            if self.zed_objects is None
            else {int(i): self.zed_objects[int(i)] for i in ids if int(i) in self.zed_objects}
        )
        return replace(
            self, ids=ids, labels=[self.labels[i] for i in picked], objects3d=None, zed_objects=zed, **values
        )

    @property
    def shape(self) -> tuple[int, int]:
        if self.masks is not None:
            return self.masks.shape[1], self.masks.shape[2]
        if self.frame is not None:
            return self.frame.camera.height, self.frame.camera.width
        raise ValueError("FrameResult has neither masks nor a frame, so its image size is unknown")

    def bboxes_xyxy(self) -> np.ndarray:
        """(N, 4) tight pixel boxes [x0, y0, x1, y1] (exclusive end), NaN for empty masks."""
        out = _empty(len(self), 4)
        if self.masks is None:
            return out
        for row, m in enumerate(self.masks):
            box = mask_box(m)
            if box is not None:
                out[row] = box
        return out

    def instance_map(self) -> np.ndarray:
        """(H, W) uint16 instance ids, 0 = background; later rows win where masks overlap."""
        h, w = self.shape
        out = np.zeros((h, w), dtype=np.uint16)
        if self.masks is not None:
            for obj_id, m in zip(self.ids, self.masks, strict=True):
                out[m] = obj_id
        return out

    def objects(self) -> Iterator[ObjectState]:
        """Row views, one per object."""
        n = len(self)
        boxes = self.bboxes_xyxy()
        h, w = self.shape if (self.masks is not None or self.frame is not None) else (0, 0)
        masks = self.masks if self.masks is not None else np.zeros((n, h, w), dtype=bool)
        scores = self.scores if self.scores is not None else np.full(n, np.nan)
        present = self.present if self.present is not None else np.asarray(masks.any(axis=(1, 2)))
        med = self.depth_median_m if self.depth_median_m is not None else _empty(n)
        cen = self.centroids_m if self.centroids_m is not None else _empty(n, 3)
        ext = self.extents_m if self.extents_m is not None else _empty(n, 3)
        npts = self.n_points if self.n_points is not None else np.zeros(n, dtype=np.int64)
        nrm = self.normals if self.normals is not None else _empty(n, 3)
        for i in range(n):
            yield ObjectState(
                id=int(self.ids[i]),
                label=self.labels[i] if i < len(self.labels) else "",
                score=float(scores[i]),
                present=bool(present[i]),
                mask=masks[i],
                bbox_xyxy=boxes[i],
                depth_median_m=float(med[i]),
                centroid_m=np.asarray(cen[i]),
                extent_m=np.asarray(ext[i]),
                n_points=int(npts[i]),
                normal=np.asarray(nrm[i]),
            )

    def row(self, obj_id: int) -> int:
        """Row of an object id; KeyError naming the known ids when absent."""
        hits = np.nonzero(self.ids == obj_id)[0]
        if not len(hits):
            raise KeyError(f"object id {obj_id} not in this frame (ids: {self.ids.tolist()})")
        return int(hits[0])
