"""Rectified stereo camera model: intrinsics of the left camera, baseline, disparity offset."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import yaml


@dataclass(frozen=True)
class StereoCamera:
    """A rectified stereo pair, described in the left camera's pixel frame.

    Depth and disparity are related by ``Z = fx * baseline_m / (d + doffs)``, where
    ``x_right = x_left - d`` (Middlebury convention; ``doffs`` is the principal-point offset
    between the two rectified cameras, 0 for a pair rectified with a common principal point).
    The 3-D frame is OpenCV's optical frame: x right, y down, z forward, in metres.
    """

    fx: float
    """Focal length along x, pixels."""
    fy: float
    """Focal length along y, pixels."""
    cx: float
    """Principal point x, pixels (pixel centres at integer coordinates)."""
    cy: float
    """Principal point y, pixels."""
    baseline_m: float
    """Distance between the two optical centres, metres."""
    width: int
    """Image width, pixels."""
    height: int
    """Image height, pixels."""
    doffs: float = 0.0
    """Disparity offset, pixels: cx_right - cx_left (Middlebury's ``doffs``); 0 for a common principal point."""

    def __post_init__(self) -> None:
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"StereoCamera: focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.baseline_m <= 0:
            raise ValueError(f"StereoCamera: baseline_m must be positive (metres), got {self.baseline_m}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"StereoCamera: width/height must be positive, got {self.width}x{self.height}")

    # ---- construction -------------------------------------------------------------------------
    @classmethod
    def from_fov(cls, width: int, height: int, fx: float, baseline_m: float) -> StereoCamera:
        """Square pixels, principal point at the image centre."""
        return cls(fx, fx, (width - 1) / 2.0, (height - 1) / 2.0, baseline_m, width, height)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.width, self.height

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix of the left camera."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def focal_baseline(self) -> float:
        """fx * baseline, px*m: disparity = focal_baseline / Z - doffs."""
        return self.fx * self.baseline_m

    # ---- depth <-> disparity --------------------------------------------------------------------
    def depth_from_disparity(self, disparity: np.ndarray | float) -> np.ndarray:
        """Metric depth (m) from disparity (px); non-positive or NaN disparity gives NaN."""
        d = np.asarray(disparity, dtype=np.float32) + np.float32(self.doffs)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.float32(self.focal_baseline) / d
        return np.where(d > 0, z, np.nan).astype(np.float32)

    def disparity_from_depth(self, depth: np.ndarray | float) -> np.ndarray:
        """Disparity (px) from metric depth (m); non-positive or NaN depth gives NaN."""
        z = np.asarray(depth, dtype=np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.float32(self.focal_baseline) / z - np.float32(self.doffs)
        return np.where(z > 0, d, np.nan).astype(np.float32)

    # ---- geometry -----------------------------------------------------------------------------------
    def backproject(self, depth: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """3-D points (N, 3) in the left camera frame of the valid depth pixels (inside ``mask``).

        Pixels with NaN, infinite or non-positive depth are skipped; rows follow row-major pixel order.
        """
        depth = np.asarray(depth)
        if depth.shape != (self.height, self.width):
            raise ValueError(
                f"backproject: depth has shape {depth.shape}, camera expects {(self.height, self.width)}; "
                "resize the camera with camera.resized(w, h) to match"
            )
        valid = np.isfinite(depth) & (depth > 0)
        if mask is not None:
            if mask.shape != depth.shape:
                raise ValueError(
                    f"backproject: mask shape {mask.shape} differs from depth shape {depth.shape}"
                )
            valid &= mask.astype(bool)
        v, u = np.nonzero(valid)
        z = depth[v, u].astype(np.float64)
        x = (u - self.cx) * z / self.fx
        y = (v - self.cy) * z / self.fy
        return np.stack([x, y, z], axis=1)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) of 3-D points (N, 3) in the left camera frame."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return np.stack(
            [self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], axis=1
        )

    def resized(self, width: int, height: int) -> StereoCamera:
        """The same camera at another image size (pixel-centre convention: u' = (u + 0.5) * s - 0.5)."""
        sx, sy = width / self.width, height / self.height
        return replace(
            self,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            doffs=self.doffs * sx,
            width=int(width),
            height=int(height),
        )

    # ---- YAML -----------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, float | int]:
        return {k: (int(v) if k in ("width", "height") else float(v)) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict, source: str = "camera dict") -> StereoCamera:
        names = {f.name for f in fields(cls)}
        required = names - {"doffs"}
        missing = sorted(required - data.keys())
        if missing:
            raise ValueError(f"{source}: missing camera field(s) {missing}; expected {sorted(names)}")
        kwargs = {k: data[k] for k in names if k in data}
        kwargs["width"], kwargs["height"] = int(kwargs["width"]), int(kwargs["height"])
        return cls(**{k: (v if k in ("width", "height") else float(v)) for k, v in kwargs.items()})

    def save(self, path: str | Path, **extra: float) -> None:
        """Write camera.yaml; ``extra`` keys (e.g. ``depth_scale``) are stored beside the camera fields."""
        data = {**self.to_dict(), **{k: float(v) for k, v in extra.items()}}
        Path(path).write_text(yaml.safe_dump(data, sort_keys=False))

    @classmethod
    def load(cls, path: str | Path) -> StereoCamera:
        """Read camera.yaml (unknown keys such as ``depth_scale`` are ignored here)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"camera file not found: {path} (a recording folder needs camera.yaml)")
        data = yaml.safe_load(path.read_text()) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a YAML mapping of camera fields, got {type(data).__name__}")
        return cls.from_dict(data, source=str(path))
