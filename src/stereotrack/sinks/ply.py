"""PLY export of object point clouds (trimesh, imported lazily: ``pip install stereotrack[mesh]``).

    from stereotrack.sinks.ply import PlySink, write_ply
    write_ply("apple.ply", points, colors)              # one cloud
    with PlySink(run_dir / "objects", voxel_m=0.003) as sink:
        for result in pipeline:
            sink.write(result)                           # objects/000012_id3.ply, one file per object

Points are in the left camera's optical frame (x right, y down, z forward), metres.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from stereotrack.geometry import mask_indices, voxel_downsample
from stereotrack.registry import register

__all__ = ["PlySink", "object_clouds", "write_ply"]


def _trimesh() -> ModuleType:
    try:
        import trimesh
    except ImportError as e:  # optional dependency
        raise ImportError("PLY export needs trimesh: pip install stereotrack[mesh]") from e
    return trimesh


def write_ply(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None) -> Path:
    """Write an (N, 3) point cloud (and optional (N, 3) uint8 RGB colours) as a binary PLY file."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"write_ply: points must be (N, 3), got shape {pts.shape}")
    if colors is not None:
        colors = np.asarray(colors)
        if colors.shape != pts.shape:
            raise ValueError(
                f"write_ply: colors must be (N, 3) like the points {pts.shape}, got {colors.shape}"
            )
        if colors.dtype != np.uint8:
            raise ValueError(f"write_ply: colors must be uint8 RGB, got {colors.dtype}")
    trimesh = _trimesh()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cloud = trimesh.PointCloud(
        pts, colors=None if colors is None else np.c_[colors, np.full(len(pts), 255, np.uint8)]
    )
    cloud.export(path, file_type="ply")
    return path


def object_clouds(
    depth: np.ndarray,
    masks: np.ndarray,
    camera: Any,
    rgb: np.ndarray | None = None,
    voxel_m: float | None = None,
) -> dict[int, tuple[np.ndarray, np.ndarray | None]]:
    """{object id: (points (M, 3), colours (M, 3) uint8 or None)} of the valid depth inside each mask.

    ``masks`` as in :func:`stereotrack.geometry.mask_indices` ((N, H, W) bool or an instance map);
    ``rgb`` is the (H, W, 3) uint8 left image; ``voxel_m`` voxel-averages each cloud.
    """
    depth = np.asarray(depth)
    if depth.shape != (camera.height, camera.width):
        raise ValueError(
            f"object_clouds: depth {depth.shape} does not match the camera {(camera.height, camera.width)}"
        )
    if rgb is not None and rgb.shape[:2] != depth.shape:
        raise ValueError(f"object_clouds: rgb {rgb.shape} does not match the depth {depth.shape}")
    ids, groups = mask_indices(masks, depth.shape)
    out: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
    flat_depth = depth.ravel()
    for obj_id, pix in zip(ids, groups, strict=True):
        z = flat_depth[pix]
        ok = (z > 0) & (z < np.inf)
        pix, z = pix[ok], z[ok].astype(np.float64)
        v = pix // camera.width
        u = pix - v * camera.width
        pts = np.stack([(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z], axis=1)
        cols = None if rgb is None else rgb.reshape(-1, 3)[pix]
        if voxel_m:
            if cols is None:
                pts = voxel_downsample(pts, voxel_m)
            else:
                pts, cols = voxel_downsample(pts, voxel_m, cols)
        out[int(obj_id)] = (pts, cols)
    return out


@register("sink", "ply", help="PLY point cloud per object and frame")
class PlySink:
    """Writes one PLY per object per frame: ``<out_dir>/<frame index:06d>_id<object id>.ply``.

    Consumes ``FrameResult``s that carry ``depth``, ``masks`` and ``frame`` (for the camera, and the left
    image for colours). Objects without valid depth are not written.
    """

    def __init__(
        self, out_dir: str | Path, every: int = 1, voxel_m: float | None = None, colored: bool = True
    ):
        """
        Args:
            out_dir: folder for the files (created on first write).
            every: write every n-th frame only (by frame index).
            voxel_m: voxel size for downsampling the clouds, None keeps every point.
            colored: store the left image's RGB per point.
        """
        if every < 1:
            raise ValueError(f"PlySink: every must be >= 1, got {every}")
        _trimesh()  # fail at construction, not on the first frame
        self.out_dir = Path(out_dir)
        self.every = every
        self.voxel_m = voxel_m
        self.colored = colored
        self.written: list[Path] = []

    def write(self, result: Any) -> list[Path]:
        """Export the objects of one FrameResult; returns the paths written."""
        if result.index % self.every or result.masks is None or not len(result.ids):
            return []
        if result.depth is None or result.frame is None:
            raise ValueError(
                f"PlySink: frame {result.index} has no depth or no input frame; the pipeline must keep both"
            )
        rgb = result.frame.left if self.colored else None
        clouds = object_clouds(result.depth, result.masks, result.frame.camera, rgb, self.voxel_m)
        paths = []
        for row, (pts, cols) in clouds.items():
            if len(pts):
                obj_id = int(result.ids[row])
                paths.append(write_ply(self.out_dir / f"{result.index:06d}_id{obj_id}.ply", pts, cols))
        self.written.extend(paths)
        return paths

    __call__ = write

    def close(self) -> None:
        """Nothing is buffered; present for the sink interface."""

    def __enter__(self) -> PlySink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
