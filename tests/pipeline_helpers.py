"""Small stereo streams with exact ground truth and a tracker that replays it, for pipeline tests."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from stereotrack import GroundTruth, StereoCamera, StereoFrame
from stereotrack.sources import RecordingWriter
from stereotrack.track.base import TrackOutput

CAM = StereoCamera.from_fov(160, 120, 100.0, 0.1)  # fx*B = 10 px*m


def textured_frame(i: int, plane_z: float = 0.5, box_z: float = 0.4) -> StereoFrame:
    """A fronto-parallel textured plane with a nearer textured square moving right by 2 px/frame."""
    rng = np.random.default_rng(i)
    h, w = CAM.height, CAM.width
    d_plane, d_box = round(CAM.focal_baseline / plane_z), round(CAM.focal_baseline / box_z)
    tex = rng.integers(0, 256, (h, w + 64), dtype=np.uint8)
    left = tex[:, :w].copy()
    right = tex[:, d_plane : d_plane + w].copy()
    x0, y0, size = 50 + 2 * (i % 30), 40, 30
    box_tex = rng.integers(0, 256, (size, size), dtype=np.uint8)
    left[y0 : y0 + size, x0 : x0 + size] = box_tex
    right[y0 : y0 + size, x0 - d_box : x0 - d_box + size] = box_tex
    depth = np.full((h, w), plane_z, np.float32)
    depth[y0 : y0 + size, x0 : x0 + size] = box_z
    masks = np.zeros((h, w), np.uint16)
    masks[y0 : y0 + size, x0 : x0 + size] = 1
    rgb = lambda g: np.repeat(g[..., None], 3, axis=2)  # noqa: E731
    return StereoFrame(
        rgb(left), rgb(right), CAM, index=i, timestamp=i / 30, gt=GroundTruth(depth, masks, {1: "box"})
    )


def write_recording(root: Path, n: int) -> Path:
    with RecordingWriter(root, CAM) as w:
        for i in range(n):
            w.write(textured_frame(i))
    return root


class ReplayTracker:
    """Returns the GT masks of the frames it is fed, for the objects it was prompted with."""

    def __init__(self, frames: list[StereoFrame], delay_s: float = 0.0) -> None:
        self.frames = frames
        self.delay_s = delay_s
        self.ids: set[int] = set()
        self.steps: list[int] = []
        self.prompts: list[tuple[int, dict]] = []

    @property
    def object_ids(self) -> list[int]:
        return sorted(self.ids)

    def add_object(self, obj_id: int, **prompt: np.ndarray) -> None:
        self.ids.add(obj_id)
        self.prompts.append((obj_id, prompt))

    def remove_object(self, obj_id: int) -> None:
        self.ids.discard(obj_id)

    def reset(self) -> None:
        self.ids.clear()

    def step(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> TrackOutput:
        if self.delay_s:
            time.sleep(self.delay_s)
        match = next(f for f in self.frames if np.array_equal(f.left, rgb))  # identify the frame by content
        self.steps.append(match.index)
        ids = np.array(self.object_ids, dtype=np.int64)
        masks = (
            np.stack([match.gt.masks == i for i in ids]) if len(ids) else np.zeros((0, *rgb.shape[:2]), bool)
        )
        n = len(ids)
        return TrackOutput(ids, masks, np.ones(n), np.full(n, np.nan), masks.any(axis=(1, 2)))


class LiveSource:
    """A camera-like source: produces frames at a fixed rate whether or not anyone reads them."""

    is_live = True

    def __init__(self, frames: list[StereoFrame], period_s: float, fail_after: int | None = None) -> None:
        self.camera = CAM
        self.frames, self.period_s, self.fail_after = frames, period_s, fail_after

    def __iter__(self) -> Iterator[StereoFrame]:
        for i, f in enumerate(self.frames):
            if self.fail_after is not None and i == self.fail_after:
                raise ConnectionError("camera unplugged")
            time.sleep(self.period_s)
            yield f

    def close(self) -> None:
        pass


def gt_box_args(frame: StereoFrame) -> list[str]:
    """``--box ID:x0,y0,x1,y1`` arguments for every object in ``frame``'s GT masks (tight, exclusive end)."""
    assert frame.gt is not None and frame.gt.masks is not None
    boxes: list[str] = []
    for obj_id in sorted(int(i) for i in np.unique(frame.gt.masks) if i):
        ys, xs = np.nonzero(frame.gt.masks == obj_id)
        boxes += ["--box", f"{obj_id}:{xs.min()},{ys.min()},{xs.max() + 1},{ys.max() + 1}"]
    return boxes
