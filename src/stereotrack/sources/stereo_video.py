"""Any calibrated stereo pair through OpenCV: a side-by-side video file or UVC device, or two of them.

This is also the ZED without its SDK: the camera is a UVC device streaming side-by-side frames
(2560x720 for HD), rectified with the factory ``SN<serial>.conf``. Depth is not measured here; the
pipeline's SGBM stage computes it from the rectified pair.

Calibration: any file ``load_calibration`` reads (OpenCV YAML, ROS camera_info left+right, Kalibr,
ZED .conf), or a ``camera.yaml`` of an already rectified pair (then no remapping is done).
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from stereotrack.camera import StereoCamera
from stereotrack.config import options as build_options
from stereotrack.frame import StereoFrame
from stereotrack.registry import register
from stereotrack.sources.calibration import Rectifier, load_calibration
from stereotrack.sources.live import CorruptFrame, LiveConfig, LiveSource, LiveStats

log = logging.getLogger(__name__)

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v")


@dataclass(frozen=True)
class StereoVideoConfig:
    """How to read and rectify a stereo video or device."""

    layout: str = "sbs"
    """'sbs': one stream, left camera in the left half; 'pair': two streams (``right=`` given)."""
    alpha: float = 0.0
    """Rectification free scaling: 0 keeps only valid pixels (no black borders), 1 keeps all."""
    width: int | None = None
    """Devices: requested per-eye width, px (ZED: 1280 for HD, 672 for VGA); None keeps the default."""
    height: int | None = None
    """Devices: requested height, px."""
    fps: float | None = None
    """Devices: requested frame rate; files: override the container's rate for timestamps."""
    swap: bool = False
    """The left image is on the right (some rigs mount the cameras the other way round)."""
    zed_section: str | None = None
    """ZED .conf calibrations: the section (HD, FHD, 2K, VGA...) the stream was scaled from; None picks the
    section the frame size derives from by a whole-number factor (see sources/calib/zed.py)."""
    live: LiveConfig = field(default_factory=LiveConfig)
    """Devices: reconnection and drop behaviour."""


def is_device(spec: str | int) -> bool:
    """True for a camera index ("0") or a V4L2 path ("/dev/video0")."""
    return isinstance(spec, int) or bool(re.fullmatch(r"\d+|/dev/video\d+", str(spec)))


def _open_capture(spec: str | int, cfg: StereoVideoConfig, pair: bool) -> cv2.VideoCapture:
    if is_device(spec):
        index = int(spec) if str(spec).isdigit() else str(spec)
        cap = cv2.VideoCapture(index)
        if cfg.width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, cfg.width * (1 if pair else 2))
        if cfg.height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, cfg.height)
        if cfg.fps:
            cap.set(cv2.CAP_PROP_FPS, cfg.fps)
        if not cap.isOpened():
            raise OSError(
                f"cannot open video device {spec!r}: check it is plugged in (ls /dev/video*), not used by "
                "another program, and that you may read it (group 'video')"
            )
        return cap
    path = Path(str(spec))
    if not path.is_file():
        raise FileNotFoundError(f"stereo video not found: {path}")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise OSError(f"OpenCV cannot decode {path} (its FFmpeg lacks the codec, or the file is damaged)")
    return cap


def _load_rectifier(
    calib: str | Path | StereoCamera | Rectifier,
    calib_right: str | Path | None,
    eye_size: tuple[int, int],
    alpha: float,
    zed_section: str | None = None,
) -> tuple[StereoCamera, Rectifier | None]:
    if isinstance(calib, Rectifier):
        return calib.camera, calib
    cam: StereoCamera | None = None
    if isinstance(calib, StereoCamera):
        cam = calib
    else:
        path = Path(calib)
        if calib_right is None and path.suffix.lower() in (".yaml", ".yml") and path.is_file():
            raw = (
                yaml.safe_load(path.read_text())
                if not path.read_text().lstrip().startswith("%YAML")
                else None
            )
            if isinstance(raw, dict) and "baseline_m" in raw:  # a stereotrack camera.yaml: already rectified
                cam = StereoCamera.load(path)
        if cam is None:
            calib_ = load_calibration(path, right=calib_right, image_size=eye_size, zed_section=zed_section)
            rect = calib_.rectify(alpha=alpha)
            return rect.camera, rect
    assert cam is not None  # set by the StereoCamera branch or the camera.yaml one, else returned above
    if cam.size != eye_size:
        cam = cam.resized(*eye_size)
    return cam, None


class _Reader:
    """Reads raw frames from one or two captures and turns them into rectified StereoFrames."""

    def __init__(
        self,
        video: str | int,
        right: str | int | None,
        calib: str | Path | StereoCamera | Rectifier,
        calib_right: str | Path | None,
        cfg: StereoVideoConfig,
    ) -> None:
        self.video, self.right, self.cfg = video, right, cfg
        self.calib, self.calib_right = calib, calib_right
        self.caps: list[cv2.VideoCapture] = []
        self.index = 0
        self.camera: StereoCamera
        self.rectifier: Rectifier | None = None
        self._eye: tuple[int, int] | None = None

    def open(self) -> None:
        pair = self.right is not None
        self.caps = [_open_capture(self.video, self.cfg, pair)]
        if self.right is not None:
            self.caps.append(_open_capture(self.right, self.cfg, pair))
        w = int(self.caps[0].get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(self.caps[0].get(cv2.CAP_PROP_FRAME_HEIGHT))
        if w <= 0 or h <= 0:
            raise OSError(f"{self.video}: the stream reports no frame size")
        if not pair and w % 2:
            raise ValueError(
                f"{self.video} is {w}x{h}: a side-by-side stream has an even width (two {w // 2}px halves); "
                "for two separate cameras pass right=... (spec 'left,right')"
            )
        eye = (w, h) if pair else (w // 2, h)
        if self._eye is None:
            self.camera, self.rectifier = _load_rectifier(
                self.calib, self.calib_right, eye, self.cfg.alpha, self.cfg.zed_section
            )
            self._eye = eye
        elif eye != self._eye:
            raise OSError(f"{self.video} came back at {eye} per eye, was {self._eye}")

    def read_raw(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """(left, right, timestamp) BGR raw images; None at the end of a file."""
        images = []
        for cap in self.caps:
            ok, img = cap.read()
            if not ok or img is None:
                return None
            images.append(img)
        ts_ms = self.caps[0].get(cv2.CAP_PROP_POS_MSEC)
        if len(images) == 1:
            img = images[0]
            eye = self._eye
            assert eye is not None  # open() sets it before the first read
            if img.shape[1] != 2 * eye[0] or img.shape[0] != eye[1]:
                raise CorruptFrame(f"frame {self.index} is {img.shape[1]}x{img.shape[0]}")
            half = img.shape[1] // 2
            left, right = img[:, :half], img[:, half:]
        else:
            left, right = images
            if left.shape != right.shape or left.shape[1::-1] != self._eye:
                raise CorruptFrame(f"frame {self.index}: left {left.shape} / right {right.shape}")
        if self.cfg.swap:
            left, right = right, left
        return left, right, ts_ms / 1000.0

    def to_frame(self, left: np.ndarray, right: np.ndarray, timestamp: float) -> StereoFrame:
        if self.rectifier is not None:
            left, right = self.rectifier(left, right)
        frame = StereoFrame(
            left=cv2.cvtColor(np.ascontiguousarray(left), cv2.COLOR_BGR2RGB),
            right=cv2.cvtColor(np.ascontiguousarray(right), cv2.COLOR_BGR2RGB),
            camera=self.camera,
            index=self.index,
            timestamp=timestamp,
        )
        self.index += 1
        return frame

    def close(self) -> None:
        for cap in self.caps:
            cap.release()
        self.caps = []


class _DeviceGrabber:
    """Grabber (live.py) over a UVC device: frames get wall-clock timestamps."""

    def __init__(self, reader: _Reader) -> None:
        self.reader = reader
        self.camera: StereoCamera

    def open(self) -> None:
        self.reader.open()
        self.camera = self.reader.camera

    def grab(self) -> StereoFrame:
        raw = self.reader.read_raw()
        if raw is None:
            raise OSError(f"device {self.reader.video!r} returned no frame (unplugged?)")
        left, right, _ = raw
        return self.reader.to_frame(left, right, time.time())

    def close(self) -> None:
        self.reader.close()


class StereoVideoSource:
    """Rectified StereoFrames from a stereo video file (every frame, in order) or from a device (live).

    ``video``: a file path, a device index ("0") or "/dev/videoN"; ``right``: the right camera's
    file/device when the two eyes are separate streams. ``calib``: calibration file (see module doc).
    """

    def __init__(
        self,
        video: str | int | Path,
        calib: str | Path | StereoCamera | Rectifier | None = None,
        right: str | int | Path | None = None,
        calib_right: str | Path | None = None,
        config: StereoVideoConfig | None = None,
    ) -> None:
        cfg = config or StereoVideoConfig()
        if right is not None and cfg.layout == "sbs":
            cfg = StereoVideoConfig(**{**cfg.__dict__, "layout": "pair"})
        if cfg.layout not in ("sbs", "pair"):
            raise ValueError(f"layout {cfg.layout!r} unknown; use 'sbs' (side by side) or 'pair'")
        if cfg.layout == "pair" and right is None:
            raise ValueError("layout='pair' needs the right camera: right=FILE_OR_DEVICE")
        if calib is None:
            raise ValueError(
                f"stereo video {video}: no calibration; pass calib=FILE (--calib FILE): an OpenCV stereo YAML "
                "(K1 D1 K2 D2 R T), ROS camera_info left,right, a Kalibr camchain.yaml, a ZED SN<serial>.conf "
                "(download: https://www.stereolabs.com/developers/calib/?SN=<serial>), or a camera.yaml of "
                "an already rectified pair"
            )
        self.config = cfg
        video = str(video) if isinstance(video, Path) else video
        right = str(right) if isinstance(right, Path) else right
        self.is_live = is_device(video)
        self._reader = _Reader(video, right, calib, calib_right, cfg)
        self._live: LiveSource | None = None
        self.frames_read = 0
        self.corrupt = 0
        self.stop_reason: str | None = None
        if self.is_live:
            self._live = LiveSource(_DeviceGrabber(self._reader), cfg.live, name=f"uvc:{video}")
        else:
            self._reader.open()
        self.camera: StereoCamera = self._reader.camera
        self.rectifier = self._reader.rectifier
        self._expected = 0 if self.is_live else int(self._reader.caps[0].get(cv2.CAP_PROP_FRAME_COUNT))

    @property
    def stats(self) -> LiveStats | dict[str, object]:
        """LiveStats for a device; for a file a short dict of counters."""
        if self._live is not None:
            return self._live.stats
        return {"frames": self.frames_read, "corrupt": self.corrupt, "stop_reason": self.stop_reason}

    def __len__(self) -> int:
        if self.is_live:
            raise TypeError("a live device has no length")
        return self._expected

    def __iter__(self) -> Iterator[StereoFrame]:
        if self._live is not None:
            yield from self._live
            return
        fps = self.config.fps or self._reader.caps[0].get(cv2.CAP_PROP_FPS) or 0.0
        while self._reader.caps:
            try:
                raw = self._reader.read_raw()
            except CorruptFrame as err:
                self.corrupt += 1
                self._reader.index += 1
                log.warning("%s: %s; skipped", self._reader.video, err)
                continue
            except cv2.error as err:
                self.stop_reason = f"decoder error after {self.frames_read} frames: {err}"
                log.warning("%s: %s", self._reader.video, self.stop_reason)
                return
            if raw is None:
                if self._expected and self.frames_read < self._expected:
                    self.stop_reason = f"ended after {self.frames_read} of {self._expected} frames (file truncated or damaged)"
                    log.warning("%s: %s", self._reader.video, self.stop_reason)
                else:
                    self.stop_reason = "end of file"
                return
            left, right, ts = raw
            if fps and self.config.fps:
                ts = self._reader.index / fps
            self.frames_read += 1
            yield self._reader.to_frame(left, right, ts)

    def close(self) -> None:
        if self._live is not None:
            self._live.close()
        self._reader.close()

    def __enter__(self) -> StereoVideoSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@register(
    "source",
    "video",
    help="side-by-side video: video:FILE or video:LEFT,RIGHT (+ calib=)",
    suffixes=(".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v"),
)
@register("source", "uvc", help="side-by-side UVC camera: uvc:0, uvc:/dev/video0, uvc:0,1 (+ calib=)")
def open_stereo_video(arg: str, **options: object) -> StereoVideoSource:
    """``open_source`` factory: 'FILE', 'DEVICE', or 'LEFT,RIGHT'; options calib=, calib_right=, config=.

    ``calib`` may be 'left.yaml,right.yaml' for ROS camera_info pairs.
    """
    left, _, right = str(arg).partition(",")
    calib = options.pop("calib", None)
    calib_right = options.pop("calib_right", None)
    if isinstance(calib, str) and "," in calib and calib_right is None:
        calib, calib_right = calib.split(",", 1)
    config = options.pop("config", None)
    if config is not None and not isinstance(config, StereoVideoConfig):
        raise ValueError(
            f"stereo video source: config= must be a StereoVideoConfig, got {type(config).__name__}"
        )
    if calib is not None and not isinstance(calib, str | Path | StereoCamera | Rectifier):
        raise ValueError(f"stereo video source: calib= must be a calibration file path, got {calib!r}")
    if calib_right is not None and not isinstance(calib_right, str | Path):
        raise ValueError(
            f"stereo video source: calib_right= must be a calibration file path, got {calib_right!r}"
        )
    if options:  # the rest are StereoVideoConfig fields (plus calib, calib_right above)
        config = build_options(StereoVideoConfig, options, "stereo video source", config)
    return StereoVideoSource(
        left or "0", calib=calib, right=right or None, calib_right=calib_right, config=config
    )
