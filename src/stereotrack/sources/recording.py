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

import contextlib
import json
import logging
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from stereotrack.camera import StereoCamera
from stereotrack.formats import (  # the shared file formats (re-exported: sources' public names)
    DEFAULT_DEPTH_SCALE,
    check_depth_scale,
    check_object_id,
    decode_depth,
    encode_depth,
    read_jsonl,
    read_rgb,
    read_uint16,
    write_rgb,
    write_uint16,
)
from stereotrack.frame import GroundTruth, StereoFrame
from stereotrack.registry import register
from stereotrack.safe_io import (
    AppendLog,
    DurableBatch,
    atomic_write_bytes,
    atomic_write_json,
    clear_outputs,
    make_dirs,
)

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
RECORDING_FILES = ("left", "right", "depth", "gt", "frames.jsonl", "meta.json", "camera.yaml")
"""What a RecordingWriter writes (and ``overwrite`` removes first)."""


def check_pose(value: Any, source: str) -> np.ndarray:
    """A 4x4 finite rigid transform (T_world_cam)."""
    try:
        pose = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        pose = np.zeros(0)
    if pose.shape != (4, 4) or not np.isfinite(pose).all():
        raise ValueError(f"{source}: a pose must be a 4x4 matrix of finite numbers, got {value!r:.80}")
    return pose


class RecordingWriter:
    """Writes StereoFrames into a recording folder, frame by frame.

    Per frame, every image is written to a temporary name and renamed into place, then the frame's
    frames.jsonl line (with its pose) is appended last: a frame exists once its line does, so a
    crash at any moment leaves a recording whose every listed frame is complete. Every
    ``SYNC_EVERY`` frames and at close the images, then the lines, are fsynced (a power cut loses at
    most the frames since the last sync). meta.json and
    gt/objects.json are rewritten atomically. ``overwrite`` first removes what a previous recording
    in ``root`` left (its left/, right/, depth/, gt/ and files), so no stale frame survives.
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
        self.depth_scale = check_depth_scale(depth_scale, "RecordingWriter")
        if (self.root / "frames.jsonl").exists() or (self.root / "frames.jsonl").is_symlink():
            if not overwrite:
                raise FileExistsError(
                    f"{self.root} already holds a recording; pick another --out or pass overwrite=True (--overwrite)"
                )
            clear_outputs(self.root, RECORDING_FILES)
        self.camera = camera
        self.suffix = "." + image_format
        self.jpeg_quality = jpeg_quality
        self.labels: dict[int, str] = {}
        self.scene = dict(scene or {})
        self.poses: dict[str, list[list[float]]] = {}
        make_dirs(self.root, "left", "right")
        cam = {**camera.to_dict(), "depth_scale": self.depth_scale}
        atomic_write_bytes(
            self.root / "camera.yaml", yaml.safe_dump(cam, sort_keys=False).encode(), self.root
        )
        self._write_meta()
        self._frames = AppendLog(self.root / "frames.jsonl", self.root)
        self._durable = DurableBatch(self._frames)
        self.count = 0
        self._indices: set[int] = set()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write(self, frame: StereoFrame, **extra: Any) -> None:
        """Write one frame (images, optional depth, ground truth, pose), then its frames.jsonl line."""
        if frame.camera.size != self.camera.size:
            raise ValueError(
                f"frame {frame.index} is {frame.camera.width}x{frame.camera.height}, the recording is "
                f"{self.camera.width}x{self.camera.height}"
            )
        index = int(frame.index)
        if index < 0 or index in self._indices:
            raise ValueError(f"frame index {index} is negative or already recorded in {self.root}")
        if not math.isfinite(float(frame.timestamp)):
            raise ValueError(f"frame {index}: timestamp {frame.timestamp} is not finite")
        name = f"{index:06d}"
        written = [self.root / "left" / (name + self.suffix), self.root / "right" / (name + self.suffix)]
        write_rgb(written[0], frame.left, self.jpeg_quality, self.root)
        write_rgb(written[1], frame.right, self.jpeg_quality, self.root)
        if frame.depth is not None:
            written.append(self._write_depth("depth", name, frame.depth))
        if frame.gt is not None:
            if frame.gt.depth is not None:
                written.append(self._write_depth("gt/depth", name, frame.gt.depth))
            if frame.gt.masks is not None:
                make_dirs(self.root, "gt/masks")
                written.append(self.root / "gt/masks" / (name + ".png"))
                write_uint16(written[-1], frame.gt.masks, self.root)
            if any(self.labels.get(k) != v for k, v in frame.gt.labels.items()):
                for k in frame.gt.labels:
                    check_object_id(k, f"frame {index} ground-truth labels")
                self.labels.update(frame.gt.labels)
                self._write_labels()
        line: dict[str, Any] = {"index": index, "timestamp": float(frame.timestamp), **extra}
        if frame.pose is not None:
            pose = check_pose(frame.pose, f"frame {index}").tolist()
            self.poses[str(index)] = pose
            line["T_world_cam"] = pose  # with the frame's line: a killed recording keeps every pose
        self._frames.append(line)
        self._durable.added(*written)  # every SYNC_EVERY frames: the images, then the lines, durable
        self._indices.add(index)
        self.count += 1

    def _write_depth(self, sub: str, name: str, depth: np.ndarray) -> Path:
        make_dirs(self.root, sub)
        path = self.root / sub / (name + ".png")
        write_uint16(path, encode_depth(depth, self.depth_scale), self.root)
        return path

    def _write_labels(self) -> None:
        make_dirs(self.root, "gt")
        data = {str(k): {"label": v} for k, v in sorted(self.labels.items())}
        atomic_write_json(self.root / "gt/objects.json", data, self.root)

    def _write_meta(self) -> None:
        atomic_write_json(
            self.root / "meta.json", {"scene": self.scene, "T_world_cam": self.poses}, self.root
        )

    def close(self) -> None:
        if not self._frames.closed:
            with contextlib.suppress(OSError):  # a full disk: the write that failed was reported
                self._durable.sync()
            self._frames.close()
            self._write_meta()


class RecordingSource:
    """Reads a recording folder as a stream of StereoFrames (with ground truth when present).

    frames.jsonl is the list of frames: a frame is listed once all its files were written, so
    images it does not list (a frame in flight when a recording was killed) are ignored, with a
    warning. Every listed frame must have its left and right image; indices must be unique; a
    truncated last line (a crash mid-write) is dropped with a warning. A folder without
    frames.jsonl (made by hand) lists every numbered left image. Delivers every frame in order
    (``is_live`` is False); supports ``len()`` and indexing.
    """

    is_live = False

    def __init__(self, root: str | Path, on_bad_frame: str = "stop", **unknown: Any) -> None:
        """``on_bad_frame``: what iteration does with a frame whose files are unreadable, the wrong size
        or the wrong type: ``stop`` (raise; the run ends, reported as incomplete) or ``skip`` (warn,
        count it in ``skipped``, go on)."""
        self.root = Path(root)
        if unknown:  # e.g. --calib: a recording is already rectified and carries camera.yaml
            names = ", ".join(sorted(unknown))
            raise ValueError(
                f"recording folder {self.root} takes no option {names} (it holds rectified images and "
                "camera.yaml); drop the option, or give the raw video/camera source it applies to"
            )
        if on_bad_frame not in ("stop", "skip"):
            raise ValueError(f"on_bad_frame must be 'stop' or 'skip', got {on_bad_frame!r}")
        self.on_bad_frame = on_bad_frame
        self.skipped = 0
        self.bad_frames: list[str] = []  # the first reasons, for run.json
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
        self.depth_scale = check_depth_scale(raw.get("depth_scale", DEFAULT_DEPTH_SCALE), str(cam_path))
        self._left = self._images("left")
        self._right = self._images("right")
        self._records = self._read_frames_jsonl()
        self.labels = self._read_labels()
        self._meta_poses: dict[int, np.ndarray] = {}
        self.meta = self._read_meta()
        self._poses = {r["index"]: r["_pose"] for r in self._records if "_pose" in r}
        self._check_size(self._left[self._records[0]["_stem"]])

    def _images(self, sub: str) -> dict[str, Path]:
        folder = self.root / sub
        if not folder.is_dir():
            return {}
        return {
            p.stem: p
            for p in sorted(folder.iterdir())
            if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")
        }

    def _read_frames_jsonl(self) -> list[dict[str, Any]]:
        path = self.root / "frames.jsonl"
        if not path.is_file():  # a hand-made folder: every numbered left image is a frame
            stems = [s for s in self._left if s.isdigit()]
            if not stems:
                raise FileNotFoundError(
                    f"{self.root}: no frames.jsonl and no numbered PNG/JPEG images in {self.root / 'left'}"
                )
            for stem in stems:
                self._require_pair(stem, f"{self.root / 'left'}")
            return [{"index": int(s), "timestamp": 0.0, "_stem": s} for s in stems]
        records: list[dict[str, Any]] = []
        seen: dict[int, int] = {}
        for lineno, rec in read_jsonl(path):  # a truncated last line (a crash mid-write) is skipped
            records.append(self._check_record(rec, f"{path}:{lineno}", seen, lineno))
        if not records:
            raise ValueError(f"{path} lists no frames: the recording holds nothing to replay")
        unlisted = sorted(set(self._left) - {r["_stem"] for r in records})
        if unlisted:
            log.warning(
                "%s: %d image(s) in left/ not listed in frames.jsonl are ignored (e.g. %s; a frame that "
                "was being written when the recording stopped)",
                self.root,
                len(unlisted),
                unlisted[0],
            )
        return records

    def _check_record(self, rec: Any, where: str, seen: dict[int, int], lineno: int) -> dict[str, Any]:
        if not isinstance(rec, dict):
            raise ValueError(
                f'{where}: expected a JSON object like {{"index": 0, "timestamp": 0.0}}, got {rec!r:.60}'
            )
        index = rec.get("index")
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise ValueError(f"{where}: 'index' must be a non-negative integer, got {index!r}")
        if index in seen:
            raise ValueError(f"{where}: frame index {index} is listed twice (first on line {seen[index]})")
        seen[index] = lineno
        ts = rec.get("timestamp", 0.0)
        if isinstance(ts, bool) or not isinstance(ts, (int, float)) or not math.isfinite(ts):
            raise ValueError(f"{where}: 'timestamp' must be a finite number of seconds, got {ts!r}")
        if "T_world_cam" in rec:
            rec["_pose"] = check_pose(rec["T_world_cam"], f"{where}: T_world_cam")
        stem = f"{index:06d}"
        self._require_pair(stem, where)
        rec["_stem"] = stem
        return rec

    def _require_pair(self, stem: str, where: str) -> None:
        if stem not in self._left:
            raise FileNotFoundError(
                f"{where}: frame {stem} has no left image {self.root / 'left' / stem}.png (or .jpg); "
                "restore it or delete the frame's line from frames.jsonl"
            )
        if stem not in self._right:
            path = self._left[stem]
            raise FileNotFoundError(f"{path} has no right twin: expected {self.root / 'right' / path.name}")

    def _read_json(self, path: Path) -> Any:
        try:
            return json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"{path}: not valid JSON ({err}); rewrite or delete it") from None

    def _read_labels(self) -> dict[int, str]:
        path = self.root / "gt/objects.json"
        if not path.is_file():
            return {}
        data = self._read_json(path)
        if not isinstance(data, dict):
            raise ValueError(
                f'{path}: expected {{"<id>": {{"label": "apple"}}, ...}}, got a {type(data).__name__}'
            )
        labels = {}
        for k, v in data.items():
            obj_id = check_object_id(k, str(path))
            label = v.get("label", "") if isinstance(v, dict) else v
            if not isinstance(label, str):
                raise ValueError(f"{path}: object {k}: the label must be a string, got {label!r}")
            labels[obj_id] = label
        return labels

    def _read_meta(self) -> dict[str, Any]:
        path = self.root / "meta.json"
        if not path.is_file():
            return {}
        meta = self._read_json(path)
        if not isinstance(meta, dict):
            raise ValueError(
                f"{path}: expected a JSON object with 'scene' and 'T_world_cam', got {meta!r:.60}"
            )
        poses = meta.get("T_world_cam", {})
        if not isinstance(poses, dict):
            raise ValueError(f'{path}: T_world_cam must map frame indices to 4x4 matrices ({{"0": [[...]]}})')
        for k, v in poses.items():
            if not (isinstance(k, str) and k.isdigit()):
                raise ValueError(f"{path}: T_world_cam key {k!r} is not a frame index")
            self._meta_poses[int(k)] = check_pose(v, f"{path}: T_world_cam[{k}]")
        return meta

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
        """T_world_cam of frame ``index``: its frames.jsonl line, else meta.json, else None."""
        pose = self._poses.get(int(index), self._meta_poses.get(int(index)))
        return None if pose is None else np.array(pose)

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
            masks = read_uint16(gt_masks) if gt_masks.is_file() else None
            if masks is not None and masks.shape != (self.camera.height, self.camera.width):
                raise ValueError(
                    f"{gt_masks} is {masks.shape[1]}x{masks.shape[0]}, camera.yaml says {self.camera.size}"
                )
            gt = GroundTruth(
                depth=self._optional_depth("gt/depth", stem),
                masks=masks,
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
            try:
                frame = self[i]
            except (OSError, ValueError) as err:
                if self.on_bad_frame != "skip":
                    raise
                self.skipped += 1
                if len(self.bad_frames) < 20:
                    self.bad_frames.append(str(err))
                log.warning("skipping frame %s: %s", self._records[i]["index"], err)
                continue
            yield frame

    @property
    def stats(self) -> dict[str, Any]:
        """Counters for run.json / meta.json: frames skipped as unreadable (``on_bad_frame="skip"``)."""
        return {"skipped": self.skipped, "bad_frames": list(self.bad_frames)}

    def close(self) -> None:
        """Nothing to release; present for the Source protocol."""

    def __enter__(self) -> RecordingSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@register(
    "source",
    "recording",
    help="a recording folder (left/, right/, camera.yaml): recording:FOLDER or the folder",
)
def open_recording(root: str | Path, **options: Any) -> RecordingSource:
    """``open_source`` factory for recording folders: ``on_bad_frame`` (stop|skip) is their one option."""
    return RecordingSource(root, **options)
