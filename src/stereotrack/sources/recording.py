"""The recording folder format (DESIGN.md §3): writer and reader.

```
camera.yaml          StereoCamera fields + depth_scale (m per unit, default 0.001)
left/000000.png      RGB (PNG or JPEG)            right/000000.png
depth/000000.png     optional measured depth, uint16 in depth_scale units, 0 = unknown
gt/depth/000000.png  optional ground-truth depth, same encoding; never used as input
gt/masks/000000.png  optional uint16 instance ids, 0 = background
gt/objects.json      optional {"<id>": {"label": "apple"}, ...}
meta.json            optional {"scene": {...}, "T_world_cam": {"<index>": 4x4}}
frames.jsonl         one line per frame: {"index": 0, "timestamp": 0.0, ...}
```
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from stereotrack.camera import StereoCamera
from stereotrack.frame import GroundTruth, StereoFrame

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
DEFAULT_DEPTH_SCALE = 0.001
_META_FLUSH_EVERY = 30


def encode_depth(depth: np.ndarray, depth_scale: float = DEFAULT_DEPTH_SCALE) -> np.ndarray:
    """Metric depth (m, NaN unknown) -> uint16 in depth_scale units, 0 = unknown (saturates at 65535)."""
    units = np.asarray(depth, dtype=np.float64) / depth_scale
    units = np.where(np.isfinite(units) & (units > 0), np.rint(units), 0)
    return np.clip(units, 0, 65535).astype(np.uint16)


def decode_depth(units: np.ndarray, depth_scale: float = DEFAULT_DEPTH_SCALE) -> np.ndarray:
    """uint16 depth image -> float32 metres, NaN where 0."""
    depth = units.astype(np.float32) * np.float32(depth_scale)
    depth[units == 0] = np.nan
    return depth


def read_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise OSError(f"could not read image {path} (missing, truncated or not PNG/JPEG)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_uint16(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise OSError(f"could not read image {path} (missing, truncated or not a PNG)")
    if img.ndim != 2:
        raise ValueError(f"{path}: expected a single-channel 16-bit PNG, got shape {img.shape}")
    return img.astype(np.uint16)


def write_rgb(path: Path, rgb: np.ndarray, jpeg_quality: int = 95) -> None:
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if path.suffix in (".jpg", ".jpeg") else []
    if not cv2.imwrite(str(path), bgr, params):
        raise OSError(f"could not write {path}")


def write_uint16(path: Path, img: np.ndarray) -> None:
    if not cv2.imwrite(str(path), np.ascontiguousarray(img, dtype=np.uint16)):
        raise OSError(f"could not write {path}")


def _atomic_write_json(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


class RecordingWriter:
    """Writes StereoFrames into a recording folder, frame by frame.

    Every frame's files and its frames.jsonl line are on disk when ``write`` returns, so a crash
    keeps all finished frames readable; meta.json and gt/objects.json are rewritten atomically.
    """

    def __init__(
        self,
        root: str | Path,
        camera: StereoCamera,
        depth_scale: float = DEFAULT_DEPTH_SCALE,
        image_format: str = "png",
        jpeg_quality: int = 95,
        overwrite: bool = False,
        scene: dict[str, Any] | None = None,
    ) -> None:
        self.root = Path(root)
        if image_format not in ("png", "jpg"):
            raise ValueError(f"image_format must be 'png' or 'jpg', got {image_format!r}")
        if (self.root / "frames.jsonl").exists() and not overwrite:
            raise FileExistsError(
                f"{self.root} already holds a recording; pick another --out or pass overwrite=True (--overwrite)"
            )
        self.camera = camera
        self.depth_scale = depth_scale
        self.suffix = "." + image_format
        self.jpeg_quality = jpeg_quality
        self.labels: dict[int, str] = {}
        self.scene = dict(scene or {})
        self.poses: dict[str, list[list[float]]] = {}
        for sub in ("left", "right"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        camera.save(self.root / "camera.yaml", depth_scale=depth_scale)
        self._frames = (self.root / "frames.jsonl").open("w")
        self.count = 0
        self._write_meta()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write(self, frame: StereoFrame, **extra: Any) -> None:
        """Write one frame (images, optional depth, ground truth, pose) and its frames.jsonl line."""
        if frame.camera.size != self.camera.size:
            raise ValueError(
                f"frame {frame.index} is {frame.camera.width}x{frame.camera.height}, the recording is "
                f"{self.camera.width}x{self.camera.height}"
            )
        name = f"{frame.index:06d}"
        write_rgb(self.root / "left" / (name + self.suffix), frame.left, self.jpeg_quality)
        write_rgb(self.root / "right" / (name + self.suffix), frame.right, self.jpeg_quality)
        if frame.depth is not None:
            self._write_depth("depth", name, frame.depth)
        if frame.gt is not None:
            if frame.gt.depth is not None:
                self._write_depth("gt/depth", name, frame.gt.depth)
            if frame.gt.masks is not None:
                (self.root / "gt/masks").mkdir(parents=True, exist_ok=True)
                write_uint16(self.root / "gt/masks" / (name + ".png"), frame.gt.masks)
            if any(self.labels.get(k) != v for k, v in frame.gt.labels.items()):
                self.labels.update(frame.gt.labels)
                self._write_labels()
        if frame.pose is not None:
            self.poses[str(frame.index)] = np.asarray(frame.pose, dtype=float).tolist()
        line = {"index": int(frame.index), "timestamp": float(frame.timestamp), **extra}
        self._frames.write(json.dumps(line) + "\n")
        self._frames.flush()
        self.count += 1
        if self.poses and self.count % _META_FLUSH_EVERY == 0:
            self._write_meta()

    def _write_depth(self, sub: str, name: str, depth: np.ndarray) -> None:
        (self.root / sub).mkdir(parents=True, exist_ok=True)
        write_uint16(self.root / sub / (name + ".png"), encode_depth(depth, self.depth_scale))

    def _write_labels(self) -> None:
        (self.root / "gt").mkdir(exist_ok=True)
        data = {str(k): {"label": v} for k, v in sorted(self.labels.items())}
        _atomic_write_json(self.root / "gt/objects.json", data)

    def _write_meta(self) -> None:
        _atomic_write_json(self.root / "meta.json", {"scene": self.scene, "T_world_cam": self.poses})

    def close(self) -> None:
        if not self._frames.closed:
            self._frames.close()
            self._write_meta()


class RecordingSource:
    """Reads a recording folder as a stream of StereoFrames (with ground truth when present).

    Delivers every frame in order (``is_live`` is False); supports ``len()`` and indexing.
    """

    is_live = False

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"recording folder not found: {self.root}")
        cam_path = self.root / "camera.yaml"
        if not cam_path.is_file():
            raise FileNotFoundError(
                f"{cam_path} is missing: a recording folder needs camera.yaml with fx, fy, cx, cy, "
                "baseline_m, width, height (see README, 'Recording folder')"
            )
        self.camera = StereoCamera.load(cam_path)
        raw = yaml.safe_load(cam_path.read_text()) or {}
        self.depth_scale = float(raw.get("depth_scale", DEFAULT_DEPTH_SCALE))
        self._left = self._images("left")
        if not self._left:
            raise FileNotFoundError(f"{self.root / 'left'} holds no PNG/JPEG images")
        right = self._images("right")
        for stem, path in self._left.items():
            if stem not in right:
                raise FileNotFoundError(
                    f"{path} has no right twin: expected {self.root / 'right' / path.name}"
                )
        self._right = right
        self._records = self._read_frames_jsonl()
        self.labels = self._read_labels()
        meta_path = self.root / "meta.json"
        self.meta: dict[str, Any] = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        self._check_size(self._left[self._records[0]["_stem"]])

    def _images(self, sub: str) -> dict[str, Path]:
        folder = self.root / sub
        if not folder.is_dir():
            return {}
        return {p.stem: p for p in sorted(folder.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES}

    def _read_frames_jsonl(self) -> list[dict[str, Any]]:
        path = self.root / "frames.jsonl"
        records: list[dict[str, Any]] = []
        if path.is_file():
            for lineno, line in enumerate(path.read_text().splitlines(), 1):
                if not line.strip():
                    continue
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError as err:
                    # A crash mid-write leaves at most a truncated last line: keep what precedes it.
                    if lineno == len(path.read_text().splitlines()):
                        break
                    raise ValueError(f"{path}:{lineno}: not valid JSON ({err})") from err
                rec["_stem"] = f"{int(rec['index']):06d}"
                if rec["_stem"] in self._left:
                    records.append(rec)
        if not records:  # no frames.jsonl: every left image is a frame, timestamps unknown (0)
            records = [{"index": int(s), "timestamp": 0.0, "_stem": s} for s in self._left if s.isdigit()]
        if not records:
            raise ValueError(
                f"{self.root}: no frames (frames.jsonl is empty and left/ has no numbered images)"
            )
        return records

    def _read_labels(self) -> dict[int, str]:
        path = self.root / "gt/objects.json"
        if not path.is_file():
            return {}
        data = json.loads(path.read_text())
        return {int(k): (v["label"] if isinstance(v, dict) else str(v)) for k, v in data.items()}

    def _check_size(self, path: Path, img: np.ndarray | None = None) -> None:
        if img is None:
            img = read_rgb(path)
        h, w = img.shape[:2]
        if (w, h) != self.camera.size:
            raise ValueError(
                f"{path} is {w}x{h} but {self.root / 'camera.yaml'} says {self.camera.width}x"
                f"{self.camera.height}; fix camera.yaml or re-export the images"
            )

    # ---- access ---------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._records)

    @property
    def indices(self) -> list[int]:
        return [int(r["index"]) for r in self._records]

    @property
    def has_gt(self) -> bool:
        return (self.root / "gt").is_dir()

    def pose(self, index: int) -> np.ndarray | None:
        pose = self.meta.get("T_world_cam", {}).get(str(index))
        return None if pose is None else np.asarray(pose, dtype=np.float64)

    def record(self, i: int) -> dict[str, Any]:
        """The frames.jsonl line of the i-th frame (without internal keys)."""
        return {k: v for k, v in self._records[i].items() if not k.startswith("_")}

    def __getitem__(self, i: int) -> StereoFrame:
        rec = self._records[i]
        stem = rec["_stem"]
        left_path, right_path = self._left[stem], self._right[stem]
        left, right = read_rgb(left_path), read_rgb(right_path)
        self._check_size(left_path, left)
        self._check_size(right_path, right)
        depth = self._optional_depth("depth", stem)
        gt = None
        if self.has_gt:
            gt_masks = self.root / "gt/masks" / (stem + ".png")
            gt = GroundTruth(
                depth=self._optional_depth("gt/depth", stem),
                masks=read_uint16(gt_masks) if gt_masks.is_file() else None,
                labels=dict(self.labels),
            )
        return StereoFrame(
            left=left,
            right=right,
            camera=self.camera,
            index=int(rec["index"]),
            timestamp=float(rec.get("timestamp", 0.0)),
            depth=depth,
            gt=gt,
            pose=self.pose(int(rec["index"])),
        )

    def _optional_depth(self, sub: str, stem: str) -> np.ndarray | None:
        path = self.root / sub / (stem + ".png")
        if not path.is_file():
            return None
        units = read_uint16(path)
        if units.shape != (self.camera.height, self.camera.width):
            raise ValueError(
                f"{path} is {units.shape[1]}x{units.shape[0]}, camera.yaml says {self.camera.size}"
            )
        return decode_depth(units, self.depth_scale)

    def __iter__(self) -> Iterator[StereoFrame]:
        for i in range(len(self)):
            yield self[i]

    def close(self) -> None:
        """Nothing to release; present for the Source protocol."""

    def __enter__(self) -> RecordingSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
