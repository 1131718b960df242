"""Mono video as a stereo stream: DAVIS-format folders (with GT masks) and a single camera or video.

A mono frame is delivered as a stereo pair with ``right = left`` (the same array) and no depth, so
everything downstream runs unchanged; run the pipeline with ``--depth none`` (stereo on identical
images measures nothing). The camera model is a nominal pinhole (fx = image width, about 53 degrees
horizontal field of view, baseline 0.1 m) because mono video carries no calibration.

DAVIS layouts accepted (``davis:PATH``):

- a sequence folder: ``PATH/JPEGImages/*.jpg`` and optionally ``PATH/Annotations/*.png``;
- a DAVIS release root with ``JPEGImages/480p/<seq>/`` (``davis:ROOT`` + ``sequence=<seq>``);
- a folder of sequence folders (``davis:ROOT`` + ``sequence=<seq>``).

Annotations are palette PNGs (index = object id, 255 = "void" in DAVIS-2017 is ignored) or 8-bit
binary PNGs (non-zero = object 1, as in DAVIS-2016).
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.frame import GroundTruth, StereoFrame
from stereotrack.registry import register

_IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
NOMINAL_BASELINE_M = 0.1
"""Baseline of the nominal camera a mono stream gets (no depth is ever computed from it)."""


def mono_camera(width: int, height: int) -> StereoCamera:
    """The nominal pinhole a mono stream is described by: fx = fy = width, centred principal point."""
    return StereoCamera.from_fov(width, height, float(width), NOMINAL_BASELINE_M)


def read_annotation(path: Path) -> np.ndarray:
    """(H, W) uint16 instance ids of a DAVIS annotation PNG (palette index or binary 0/255 -> 1)."""
    from PIL import Image

    with Image.open(path) as im:
        mode = im.mode
        a = np.asarray(im.convert("L") if mode not in ("P", "L", "1", "I;16", "I") else im)
    if a.ndim == 3:  # an RGB-saved binary mask
        a = a.max(axis=2)
    ids = a.astype(np.uint16)
    if mode != "P":  # binary / greyscale mask: any non-zero pixel is the one object
        return (ids > 0).astype(np.uint16)
    ids[ids == 255] = 0  # DAVIS-2017 "void" border
    return ids


def find_sequences(root: Path) -> list[Path]:
    """Sequence folders (each with JPEGImages/) under ``root``: root itself, root/<seq>, or the
    release layout root/JPEGImages/480p/<seq> (returned as the frame folders themselves)."""
    root = Path(root)
    if (root / "JPEGImages").is_dir() and _frames_in(root / "JPEGImages"):
        return [root]
    release = root / "JPEGImages" / "480p"
    if release.is_dir():
        return sorted(p for p in release.iterdir() if p.is_dir())
    return (
        sorted(p for p in root.iterdir() if p.is_dir() and (p / "JPEGImages").is_dir())
        if root.is_dir()
        else []
    )


def _frames_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)


def _sequence_dirs(seq: Path) -> tuple[Path, Path | None]:
    """(frame folder, annotation folder or None) of a sequence path ``find_sequences`` returned."""
    if (seq / "JPEGImages").is_dir():
        ann = seq / "Annotations"
        return seq / "JPEGImages", ann if ann.is_dir() else None
    # release layout: ROOT/JPEGImages/480p/<seq> -> ROOT/Annotations/480p/<seq>
    ann = seq.parents[2] / "Annotations" / seq.parent.name / seq.name
    return seq, ann if ann.is_dir() else None


@dataclass
class DavisSequence:
    """One DAVIS-format sequence on disk: frame paths and (optional) annotation paths by frame."""

    name: str
    frames: list[Path]
    annotations: dict[int, Path]
    """Frame index -> annotation PNG (DAVIS-2017 test sets annotate only the first frame)."""

    @classmethod
    def open(cls, path: Path | str, sequence: str | None = None) -> DavisSequence:
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"DAVIS folder not found: {path}")
        seqs = find_sequences(path)
        if not seqs:
            raise FileNotFoundError(
                f"{path}: no DAVIS sequence here; expected JPEGImages/*.jpg, <seq>/JPEGImages/ or "
                "JPEGImages/480p/<seq>/"
            )
        if sequence is not None:
            seqs = [s for s in seqs if s.name == sequence]
            if not seqs:
                names = [s.name for s in find_sequences(path)]
                raise FileNotFoundError(f"{path}: no sequence {sequence!r}; found {names}")
        elif len(seqs) > 1:
            raise ValueError(
                f"{path} holds {len(seqs)} sequences; pick one with sequence=<name> "
                f"(one of {[s.name for s in seqs][:10]})"
            )
        return cls.load(seqs[0])

    @classmethod
    def load(cls, seq: Path) -> DavisSequence:
        """A sequence folder as ``find_sequences`` returns it."""
        img_dir, ann_dir = _sequence_dirs(seq)
        frames = _frames_in(img_dir)
        if not frames:
            raise FileNotFoundError(f"{img_dir}: no .jpg/.png frames")
        anns: dict[int, Path] = {}
        if ann_dir is not None:
            for k, f in enumerate(frames):
                a = ann_dir / (f.stem + ".png")
                if a.is_file():
                    anns[k] = a
        return cls(seq.name, frames, anns)

    def image(self, k: int) -> np.ndarray:
        """Frame ``k`` as (H, W, 3) uint8 RGB."""
        bgr = cv2.imread(str(self.frames[k]), cv2.IMREAD_COLOR)
        if bgr is None:
            raise OSError(f"cannot decode {self.frames[k]}")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def annotation(self, k: int) -> np.ndarray | None:
        """(H, W) uint16 instance ids of frame ``k``, None when the frame is not annotated."""
        p = self.annotations.get(k)
        return None if p is None else read_annotation(p)


class DavisSource:
    """A DAVIS-format sequence as a recorded stereo source (right = left, no depth, GT masks)."""

    is_live = False

    def __init__(self, path: Path | str, sequence: str | None = None, max_frames: int | None = None):
        self.sequence = DavisSequence.open(path, sequence)
        n = len(self.sequence.frames)
        self.length = n if max_frames is None else min(n, int(max_frames))
        first = self.sequence.image(0)
        self.camera = mono_camera(first.shape[1], first.shape[0])
        self.labels: dict[int, str] = {}
        a0 = self.sequence.annotation(0)
        if a0 is not None:
            self.labels = {int(i): f"object {int(i)}" for i in np.unique(a0) if i != 0}

    def __len__(self) -> int:
        return self.length

    def __iter__(self) -> Iterator[StereoFrame]:
        for k in range(self.length):
            img = self.sequence.image(k)
            if img.shape[:2] != (self.camera.height, self.camera.width):
                raise ValueError(
                    f"{self.sequence.frames[k]}: {img.shape[1]}x{img.shape[0]}, the sequence is "
                    f"{self.camera.width}x{self.camera.height} (all frames must share one size)"
                )
            ann = self.sequence.annotation(k)
            gt = None if ann is None else GroundTruth(masks=ann, labels=self.labels)
            yield StereoFrame(left=img, right=img, camera=self.camera, index=k, timestamp=k / 30.0, gt=gt)

    def close(self) -> None:
        pass

    def __enter__(self) -> DavisSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class MonoSource:
    """One mono camera (``mono:0``, ``mono:/dev/video0``) or video file (``mono:clip.mp4``) as a stereo
    stream with right = left and no depth. Devices are live (``is_live``); files deliver every frame."""

    def __init__(self, spec: str | int, max_frames: int | None = None, fps: float | None = None):
        dev = isinstance(spec, int) or bool(re.fullmatch(r"\d+|/dev/video\d+", str(spec)))
        if dev:
            index: int | str = int(spec) if str(spec).isdigit() else str(spec)
            self._cap = cv2.VideoCapture(index)
            if not self._cap.isOpened():
                raise OSError(
                    f"cannot open camera {spec!r}: check it is plugged in (ls /dev/video*) and not in use"
                )
        else:
            path = Path(str(spec))
            if not path.is_file():
                raise FileNotFoundError(f"mono video not found: {path} (give a file or a camera index)")
            self._cap = cv2.VideoCapture(str(path))
            if not self._cap.isOpened():
                raise OSError(f"OpenCV cannot decode {path} (codec missing or file damaged)")
        self.is_live = dev
        self.max_frames = max_frames
        rate = fps or self._cap.get(cv2.CAP_PROP_FPS)
        self._fps = rate if rate and rate > 0 else 30.0
        ok, bgr = self._cap.read()
        if not ok or bgr is None:
            self._cap.release()
            raise OSError(f"mono source {spec!r}: no frame could be read")
        self._first: np.ndarray | None = bgr
        self.camera = mono_camera(bgr.shape[1], bgr.shape[0])

    def __iter__(self) -> Iterator[StereoFrame]:
        k = 0
        t0 = time.monotonic()
        while self.max_frames is None or k < self.max_frames:
            if self._first is not None:
                bgr, self._first = self._first, None
            else:
                ok, bgr = self._cap.read()
                if not ok or bgr is None:
                    return
            if bgr.shape[:2] != (self.camera.height, self.camera.width):
                continue  # a device switching modes mid-stream: skip, never mis-sized frames
            img = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            ts = time.monotonic() - t0 if self.is_live else k / self._fps
            yield StereoFrame(left=img, right=img, camera=self.camera, index=k, timestamp=ts)
            k += 1

    def close(self) -> None:
        self._cap.release()

    def __enter__(self) -> MonoSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_davis(arg: str, **options: object) -> DavisSource:
    """``davis:PATH`` (+ ``sequence=NAME``, ``max_frames=N``)."""
    seq = options.pop("sequence", None)
    n = options.pop("max_frames", None)
    if options:
        raise ValueError(f"davis source: unknown option(s) {sorted(options)}; use sequence=, max_frames=")
    return DavisSource(arg, None if seq is None else str(seq), None if n is None else int(str(n)))


def open_mono(arg: str, **options: object) -> MonoSource:
    """``mono:0`` / ``mono:/dev/video0`` / ``mono:clip.mp4`` (+ ``max_frames=N``, ``fps=F``)."""
    n = options.pop("max_frames", None)
    fps = options.pop("fps", None)
    if options:
        raise ValueError(f"mono source: unknown option(s) {sorted(options)}; use max_frames=, fps=")
    return MonoSource(
        arg or "0", None if n is None else int(str(n)), None if fps is None else float(str(fps))
    )


register(
    "source", "davis", open_davis, help="DAVIS-format folder (JPEGImages/ + Annotations/), mono, GT masks"
)
register("source", "mono", open_mono, help="one mono camera or video file (right = left, no depth)")
