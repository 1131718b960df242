"""Rectified stereo camera model: intrinsics of the left camera, baseline, disparity offset."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

MAX_SIDE = 8192
"""Largest image side accepted, pixels (bounds every allocation made from a camera's size)."""
MAX_FOCAL_FACTOR = 100.0
"""Largest focal length accepted, in multiples of the image side (a 0.6 degree field of view)."""
MAX_BASELINE_M = 10.0
"""Largest stereo baseline accepted, metres."""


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
        for name in ("fx", "fy", "cx", "cy", "baseline_m", "doffs", "width", "height"):
            v = getattr(self, name)
            try:
                ok = not isinstance(v, (bool, str)) and math.isfinite(float(v))
                ok = ok and (name not in ("width", "height") or int(v) == v)
            except (TypeError, ValueError, OverflowError):
                ok = False
            if not ok:
                kind = "a whole number of pixels" if name in ("width", "height") else "a finite number"
                raise ValueError(f"StereoCamera: {name} must be {kind}, got {v!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(
                f"StereoCamera: focal lengths must be positive, got fx={self.fx}, fy={self.fy} "
                "(a negative focal length means a mirrored image: fix the calibration)"
            )
        if self.baseline_m <= 0:
            raise ValueError(f"StereoCamera: baseline_m must be positive (metres), got {self.baseline_m}")
        if not (0 < self.width <= MAX_SIDE and 0 < self.height <= MAX_SIDE):
            raise ValueError(
                f"StereoCamera: width/height must be 1..{MAX_SIDE} pixels, got {self.width}x{self.height}"
            )

    def check_plausible(self, source: str = "camera") -> StereoCamera:
        """Range checks for a camera read from a file (a crop made in code may legitimately fail them):
        focal length at most MAX_FOCAL_FACTOR x the image side, baseline at most MAX_BASELINE_M,
        principal point inside the image, |doffs| below the image width. Returns self."""
        problems = []
        if self.fx > MAX_FOCAL_FACTOR * self.width or self.fy > MAX_FOCAL_FACTOR * self.height:
            problems.append(
                f"focal length fx={self.fx}, fy={self.fy} is over {MAX_FOCAL_FACTOR:g}x the image size"
            )
        if self.baseline_m > MAX_BASELINE_M:
            problems.append(
                f"baseline_m={self.baseline_m} is over {MAX_BASELINE_M:g} m (millimetres given as metres?)"
            )
        if not (-0.5 <= self.cx <= self.width - 0.5 and -0.5 <= self.cy <= self.height - 0.5):
            problems.append(
                f"principal point ({self.cx}, {self.cy}) is outside the {self.width}x{self.height} image"
            )
        if not abs(self.doffs) < self.width:
            problems.append(f"|doffs|={abs(self.doffs)} is not below the image width {self.width} px")
        if problems:
            raise ValueError(f"{source}: " + "; ".join(problems))
        return self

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
    def from_dict(cls, data: dict[str, Any], source: str = "camera dict") -> StereoCamera:
        names = {f.name for f in fields(cls)}
        required = names - {"doffs"}
        missing = sorted(required - data.keys())
        if missing:
            raise ValueError(f"{source}: missing camera field(s) {missing}; expected {sorted(names)}")
        kwargs: dict[str, float | int] = {}
        for k in names & data.keys():
            v = data[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{source}: camera field {k} must be a number, got {v!r}")
            if k in ("width", "height"):
                if not (math.isfinite(v) and float(v).is_integer()):
                    raise ValueError(f"{source}: {k} must be a whole number of pixels, got {v!r}")
                kwargs[k] = int(v)
            else:
                kwargs[k] = float(v)
        try:
            camera = cls(**kwargs)  # type: ignore[arg-type]  # keys checked against the fields above
        except ValueError as err:
            raise ValueError(f"{source}: {str(err).removeprefix('StereoCamera: ')}") from None
        return camera.check_plausible(source)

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
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (yaml.YAMLError, UnicodeDecodeError) as err:
            raise ValueError(
                f"{path}: not valid YAML ({str(err).splitlines()[0]}); rewrite the file"
            ) from None
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a YAML mapping of camera fields, got {type(data).__name__}")
        return cls.from_dict(data, source=str(path))
