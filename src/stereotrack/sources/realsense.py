"""Intel RealSense (D400 family) through ``pyrealsense2``: live cameras and recordings.

Recordings: ``.db3`` (ROS 2 bag, what librealsense >= 2.59 records) and ``.bag`` (ROS 1 bag, older
versions; whether a given pyrealsense2 still reads them is up to that version: see the error).

Two views of the same camera (``stream=``):

- ``color`` (default): left = colour image, depth aligned to it (``rs.align``), metres. A RealSense has
  no second colour camera, so ``right`` is a black image: use the camera's depth, not SGBM
  (``has_right`` is False).
- ``ir``: left/right = the rectified infrared pair (IR1, IR2) as grey RGB, depth in IR1's frame
  (the depth stream is computed from that pair, so no alignment is needed). SGBM works on these.
"""

from __future__ import annotations

import datetime
import logging
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import cv2
import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.config import options
from stereotrack.frame import StereoFrame
from stereotrack.registry import register
from stereotrack.sources.live import (
    CorruptFrame,
    DeviceConfig,
    DeviceSource,
    NoFrameYet,
)

log = logging.getLogger(__name__)

RECORDING_SUFFIXES = (".db3", ".bag")
_NOMINAL_BASELINE_M = 0.05  # D435/D455 are 50/95 mm; only used when a colour-only file hides it


def require_pyrealsense2() -> ModuleType:
    """Import ``pyrealsense2`` or say how to install it."""
    try:
        import pyrealsense2 as rs
    except ImportError as err:
        hint = ""
        if "libusb" in str(err):
            hint = " It also needs the system libusb: apt-get install libusb-1.0-0 (Debian/Ubuntu)."
        raise ImportError(
            f"the RealSense backend needs pyrealsense2: pip install 'stereotrack[realsense]' ({err}).{hint}"
        ) from err
    return rs


@dataclass(frozen=True)
class RealSenseConfig(DeviceConfig):
    """How to open a RealSense camera or recording (``fps`` and ``live`` from DeviceConfig)."""

    serial: str | None = None
    """Live camera serial number; None takes the first camera found."""
    file: str | None = None
    """Recording to play back (.db3, or .bag with a pyrealsense2 that reads ROS 1 bags)."""
    stream: str = "color"
    """'color': colour + depth aligned to it; 'ir': the IR stereo pair as left/right + depth."""
    width: int = 640
    """Live stream width, px."""
    height: int = 480
    """Live stream height, px."""
    depth: bool = True
    """Deliver the camera's depth (metres) with each frame."""
    emitter: bool | None = None
    """Live IR projector on/off (off gives clean IR images for SGBM, but worse camera depth); None keeps it."""
    real_time: bool = False
    """Playback at recorded speed (dropping frames) instead of every frame."""
    timeout_ms: int = 2000
    """Wait for one frameset, ms; a recording that delivers nothing this long has ended."""


class _RealSense:
    """One pipeline; shared by the live grabber and the playback iterator."""

    def __init__(self, config: RealSenseConfig) -> None:
        if config.stream not in ("color", "ir"):
            raise ValueError(f"RealSense stream {config.stream!r} unknown; use 'color' or 'ir'")
        self.rs = require_pyrealsense2()
        self.config = config
        self.pipe: Any = None  # pyrealsense2 has no type stubs: its handles are Any
        self.playback: Any = None
        self.camera: StereoCamera
        self.index = 0
        self.depth_scale = 0.001
        self.has_right = config.stream == "ir"

    def open(self) -> None:
        rs, cfg = self.rs, self.config
        rs_cfg = rs.config()
        if cfg.file is not None:
            path = Path(cfg.file)
            if not path.is_file():
                raise FileNotFoundError(f"RealSense recording not found: {path}")
            rs_cfg.enable_device_from_file(str(path), repeat_playback=False)
        else:
            if cfg.serial:
                rs_cfg.enable_device(str(cfg.serial))
            w, h, fps = cfg.width, cfg.height, cfg.fps
            if cfg.depth or cfg.stream == "ir":
                rs_cfg.enable_stream(rs.stream.depth, w, h, rs.format.z16, fps)
            if cfg.stream == "color":
                rs_cfg.enable_stream(rs.stream.color, w, h, rs.format.rgb8, fps)
            else:
                rs_cfg.enable_stream(rs.stream.infrared, 1, w, h, rs.format.y8, fps)
                rs_cfg.enable_stream(rs.stream.infrared, 2, w, h, rs.format.y8, fps)
        pipe = rs.pipeline()
        try:
            profile = pipe.start(rs_cfg)
        except RuntimeError as err:
            raise OSError(self._open_hint(err)) from err
        self.pipe = pipe
        device = profile.get_device()
        if cfg.file is not None:
            # pipe.start() begins playing in real time before set_real_time() can be called, and the
            # first frameset is then lost about a third of the time: rewind in non-real-time mode.
            self.playback = pb = device.as_playback()
            pb.pause()
            pb.set_real_time(cfg.real_time)
            pb.seek(datetime.timedelta(0))
            pb.resume()
        try:
            depth_sensor = device.first_depth_sensor()
            self.depth_scale = float(depth_sensor.get_depth_scale())
        except RuntimeError:
            depth_sensor = None
            if cfg.depth:
                log.warning("%s: no depth sensor; frames carry no depth", self._name)
        live_depth = depth_sensor is not None and cfg.file is None
        if cfg.emitter is not None and live_depth and depth_sensor.supports(rs.option.emitter_enabled):
            depth_sensor.set_option(rs.option.emitter_enabled, 1.0 if cfg.emitter else 0.0)
        self._streams = {(s.stream_type(), s.stream_index()): s for s in profile.get_streams()}
        self._align = rs.align(rs.stream.color) if cfg.stream == "color" and cfg.depth else None
        self.camera = self._read_camera(depth_sensor)
        self._last_numbers: dict[tuple[object, int], int] = {}

    @property
    def _name(self) -> str:
        return f"realsense:{self.config.file or self.config.serial or ''}"

    def _open_hint(self, err: Exception) -> str:
        cfg = self.config
        if cfg.file is not None:
            version = getattr(self.rs, "__version__", "?")
            extra = ""
            if cfg.file.lower().endswith(".bag"):
                extra = (
                    " librealsense 2.59+ records ROS 2 .db3 files; if this pyrealsense2 cannot read a ROS 1 "
                    ".bag, replay it with pyrealsense2<2.59 (pip install 'pyrealsense2<2.59') or convert it."
                )
            return f"cannot play back {cfg.file} with pyrealsense2 {version}: {err}.{extra}"
        return (
            f"cannot start RealSense {cfg.serial or '(first camera)'} at {cfg.width}x{cfg.height}@{cfg.fps} "
            f"({cfg.stream}): {err}; check the USB 3 connection (rs-enumerate-devices) and that the mode exists"
        )

    def _stream(self, kind: str, index: int = 0) -> Any:
        st = getattr(self.rs.stream, kind)
        for (t, i), s in self._streams.items():
            if t == st and (index == 0 or i == index):
                return s
        return None

    def _baseline(self, depth_sensor: Any) -> float | None:
        ir1, ir2 = self._stream("infrared", 1), self._stream("infrared", 2)
        if ir1 is not None and ir2 is not None:
            t = ir1.get_extrinsics_to(ir2).translation
            return float(np.linalg.norm(t))
        if depth_sensor is not None and depth_sensor.supports(self.rs.option.stereo_baseline):
            return float(depth_sensor.get_option(self.rs.option.stereo_baseline)) / 1000.0  # mm
        return None

    def _read_camera(self, depth_sensor: Any) -> StereoCamera:
        cfg = self.config
        baseline = self._baseline(depth_sensor)
        if cfg.stream == "ir":
            ir1, ir2 = self._stream("infrared", 1), self._stream("infrared", 2)
            if ir1 is None or ir2 is None:
                have = sorted(f"{t}:{i}" for t, i in self._streams)
                raise ValueError(
                    f"{self._name}: stream='ir' needs infrared 1 and 2; the device/file has {have}"
                )
            i1 = ir1.as_video_stream_profile().get_intrinsics()
            i2 = ir2.as_video_stream_profile().get_intrinsics()
            doffs = float(i2.ppx - i1.ppx)
        else:
            color = self._stream("color")
            if color is None:
                have = sorted(f"{t}:{i}" for t, i in self._streams)
                raise ValueError(f"{self._name}: no colour stream (streams: {have}); use stream='ir'")
            i1 = color.as_video_stream_profile().get_intrinsics()
            doffs = 0.0
            if baseline is None:
                log.warning(
                    "%s: stereo baseline unknown; using %.3f m (colour mode has no right view)",
                    self._name,
                    _NOMINAL_BASELINE_M,
                )
                baseline = _NOMINAL_BASELINE_M
        if baseline is None or baseline <= 0:
            raise ValueError(f"{self._name}: IR1 -> IR2 extrinsics give no baseline")
        return StereoCamera(
            fx=float(i1.fx),
            fy=float(i1.fy),
            cx=float(i1.ppx),
            cy=float(i1.ppy),
            baseline_m=baseline,
            width=int(i1.width),
            height=int(i1.height),
            doffs=doffs,
        )

    # ---- frames ---------------------------------------------------------------------------------------
    def grab(self) -> StereoFrame | None:
        """The next frame; None when a recording has ended; NoFrameYet / CorruptFrame otherwise."""
        if self.pipe is None:
            raise OSError(f"{self._name} is closed")
        frames = self._fresh_frameset()
        if frames is None:
            return None
        if self._align is not None:
            frames = self._align.process(frames)
        if self.config.stream == "ir":
            left_f, right_f = frames.get_infrared_frame(1), frames.get_infrared_frame(2)
            if not left_f or not right_f:
                self.index += 1
                raise CorruptFrame("frameset without both infrared frames")
            left, right = _to_rgb(self.rs, left_f), _to_rgb(self.rs, right_f)
        else:
            left_f = frames.get_color_frame()
            if not left_f:
                self.index += 1
                raise CorruptFrame("frameset without a colour frame")
            left = _to_rgb(self.rs, left_f)
            right = np.zeros_like(left)
        depth = None
        if self.config.depth:
            d = frames.get_depth_frame()
            if d:
                units = np.asanyarray(d.get_data())
                depth = units.astype(np.float32) * np.float32(self.depth_scale)
                depth[units == 0] = np.nan
        timestamp = float(frames.get_timestamp()) / 1000.0  # librealsense timestamps are ms
        try:
            frame = StereoFrame(
                left=left, right=right, camera=self.camera, index=self.index, timestamp=timestamp, depth=depth
            )
        except ValueError as err:
            self.index += 1
            raise CorruptFrame(str(err)) from err
        self.index += 1
        return frame

    def _fresh_frameset(self) -> Any:
        """Wait for a frameset in which every needed stream has a frame not delivered before.

        The pipeline emits a frameset whenever any stream has a new frame, padding the others with
        their latest one (in playback: one frameset per recorded frame of any stream), so without
        this check a 4-stream recording would be delivered ~3 times over.
        """
        rs = self.rs
        needed = (
            [(rs.stream.infrared, 1), (rs.stream.infrared, 2)]
            if self.config.stream == "ir"
            else [(rs.stream.color, 0)]
        )
        if self.config.depth and self._stream("depth") is not None:
            needed.append((rs.stream.depth, 0))
        while True:
            ok, frames = self.pipe.try_wait_for_frames(self.config.timeout_ms)
            if not ok:
                if self.playback is not None:
                    return None  # nothing more within the timeout: the file is done (or cut short)
                raise NoFrameYet(f"no frameset within {self.config.timeout_ms} ms")
            numbers = {}
            for f in frames:
                prof = f.get_profile()
                numbers[
                    (
                        prof.stream_type(),
                        prof.stream_index() if prof.stream_type() == rs.stream.infrared else 0,
                    )
                ] = f.get_frame_number()
            if any(k not in numbers for k in needed):
                self.index += 1
                raise CorruptFrame(f"frameset lacks {[str(k[0]) for k in needed if k not in numbers]}")
            if all(numbers[k] != self._last_numbers.get(k) for k in needed):
                self._last_numbers = {k: numbers[k] for k in needed}
                return frames

    def close(self) -> None:
        if self.pipe is not None:
            try:
                self.pipe.stop()
            finally:
                self.pipe = None
                self.playback = None


def _to_rgb(rs: ModuleType, frame: Any) -> np.ndarray:
    data = np.asanyarray(frame.get_data())
    fmt = frame.get_profile().format()
    if fmt == rs.format.rgb8:
        return np.array(data, dtype=np.uint8, copy=True)
    if fmt == rs.format.bgr8:
        return cv2.cvtColor(data, cv2.COLOR_BGR2RGB)
    if fmt == rs.format.rgba8:
        return cv2.cvtColor(data, cv2.COLOR_RGBA2RGB)
    if fmt == rs.format.bgra8:
        return cv2.cvtColor(data, cv2.COLOR_BGRA2RGB)
    if fmt == rs.format.yuyv:
        return cv2.cvtColor(data, cv2.COLOR_YUV2RGB_YUYV)
    if fmt == rs.format.y8:
        return cv2.cvtColor(data, cv2.COLOR_GRAY2RGB)
    if fmt == rs.format.y16:
        return cv2.cvtColor((data >> 8).astype(np.uint8), cv2.COLOR_GRAY2RGB)
    raise CorruptFrame(f"unsupported RealSense image format {fmt}")


class RealSenseSource(DeviceSource):
    """StereoFrames from a RealSense camera (live, newest frame only) or a recording (every frame)."""

    def __init__(self, config: RealSenseConfig | None = None) -> None:
        self.config = cfg = config or RealSenseConfig()
        self._rs = _RealSense(cfg)
        self._read_errors = (RuntimeError, OSError)
        playback = None if cfg.file is None else str(cfg.file)
        self._start(self._rs, cfg.live, playback, "RealSense stream ended", self._rs._name)
        self.has_right = self._rs.has_right
        self.depth_scale = self._rs.depth_scale

    def _grab_file(self) -> StereoFrame | None:
        return self._rs.grab()

    def _close_device(self) -> None:
        self._rs.close()


# Bare .bag/.db3 paths go to the bag source, which hands librealsense recordings (/device_0/ topics) here.
@register(
    "source",
    "realsense",
    help="RealSense: realsense:, realsense:SERIAL, realsense:FILE.db3 (options: stream=ir, width, ...)",
    extra="realsense",
)
def open_realsense(arg: str = "", **opts: object) -> RealSenseSource:
    """``open_source`` factory: '' (first camera), a serial number, or a .db3/.bag recording.

    Options are RealSenseConfig fields (stream='ir', width=848, height=480, fps=30, ...).
    """
    arg = str(arg).strip()
    fields = dict(opts)
    if arg.lower().endswith(RECORDING_SUFFIXES):
        fields["file"] = arg
    elif arg:
        fields["serial"] = arg
    return RealSenseSource(options(RealSenseConfig, fields, "realsense source"))
