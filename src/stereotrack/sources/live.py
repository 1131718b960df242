"""Shared behaviour of live cameras: newest-frame capture thread, reconnection, drop/corrupt counting.

A backend supplies a ``Grabber`` (open / grab one frame / close); ``LiveSource`` runs it on a
background thread that keeps only the newest frame, so a slow consumer always sees the present
instead of a growing backlog. Failures never escape into the consumer:

- ``CorruptFrame`` from ``grab`` (bad size, decode error, SDK "corrupted frame"): counted, skipped.
- any other exception, or no frame for ``stall_timeout_s``: a disconnect. The grabber is closed and
  re-opened with exponential backoff; after ``reconnect_attempts`` failures the stream stops and
  iteration ends. ``stats.stop_reason`` and a log warning say why.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol

from stereotrack.camera import StereoCamera
from stereotrack.frame import StereoFrame

log = logging.getLogger(__name__)


class CorruptFrame(Exception):
    """A grabbed frame is unusable; the stream counts it and continues."""


class NoFrameYet(Exception):
    """``grab`` timed out without a frame; not an error unless it lasts ``stall_timeout_s``."""


class Grabber(Protocol):
    """Backend-specific part of a live source; called from the capture thread only (after ``open``)."""

    camera: StereoCamera
    """Valid after ``open``."""

    def open(self) -> None:
        """Connect to the device; raise with a message naming the device and the fix on failure."""

    def grab(self) -> StereoFrame:
        """Block until the next frame; raise CorruptFrame, NoFrameYet, or anything else on disconnect."""

    def close(self) -> None:
        """Release the device; must tolerate being called after a failed open or twice."""


class DeviceGrabber:
    """The Grabber over an SDK device wrapper (ZED, RealSense): ``open()``, then ``camera``,
    ``grab() -> StereoFrame | None`` and ``close()``; a grab that returns None means the device went away."""

    def __init__(self, device: Any, ended: str) -> None:
        self.device = device
        self.ended = ended
        self.camera: StereoCamera

    def open(self) -> None:
        self.device.open()
        self.camera = self.device.camera

    def grab(self) -> StereoFrame:
        frame = self.device.grab()
        if frame is None:
            raise OSError(self.ended)
        return frame

    def close(self) -> None:
        self.device.close()


@dataclass(frozen=True)
class LiveConfig:
    """How a live source reacts to a slow consumer and to failing hardware."""

    reconnect_attempts: int = 5
    """Re-open attempts after a disconnect before the stream stops for good (0: stop at once)."""
    backoff_s: float = 0.5
    """Wait before the first reconnection attempt, seconds."""
    backoff_factor: float = 2.0
    """Each further attempt waits this many times longer."""
    backoff_max_s: float = 8.0
    """Longest wait between attempts, seconds."""
    stall_timeout_s: float = 5.0
    """No frame for this long counts as a disconnect, seconds."""
    max_corrupt_in_row: int = 50
    """This many corrupt frames in a row count as a disconnect (a cable going bad)."""
    first_frame_timeout_s: float = 10.0
    """``__iter__`` gives up if the first frame has not arrived after this long (device opened but silent)."""


@dataclass(frozen=True)
class DeviceConfig:
    """What every SDK camera's config has (ZedConfig, RealSenseConfig add their device's fields)."""

    fps: int = 30
    """Live frame rate, frames per second."""
    live: LiveConfig = field(default_factory=LiveConfig)
    """Live cameras: reconnection and drop behaviour."""


@dataclass
class LiveStats:
    """Counters of one live stream (read them any time; the capture thread updates them)."""

    captured: int = 0
    """Good frames grabbed from the device."""
    delivered: int = 0
    """Frames handed to the consumer."""
    dropped: int = 0
    """Good frames replaced by a newer one before the consumer took them."""
    corrupt: int = 0
    """Frames the backend rejected as corrupt."""
    disconnects: int = 0
    """Times the device was lost."""
    reconnects: int = 0
    """Successful re-opens after a disconnect."""
    stop_reason: str | None = None
    """Why the stream ended (None while running)."""

    def summary(self) -> str:
        text = (
            f"{self.captured} captured, {self.delivered} delivered, {self.dropped} dropped, "
            f"{self.corrupt} corrupt, {self.disconnects} disconnects, {self.reconnects} reconnects"
        )
        return text + (f"; stopped: {self.stop_reason}" if self.stop_reason else "")


class LiveSource:
    """A Source over a Grabber: background capture keeping only the newest frame.

    The device is opened in the constructor (so a wrong serial fails at once, in the caller's
    thread); capture starts with the first ``__iter__``. Iteration ends when the stream stops
    (``close()``, or a disconnect that reconnection could not repair): check ``stats``.
    """

    is_live = True

    def __init__(self, grabber: Grabber, config: LiveConfig | None = None, name: str = "camera") -> None:
        self.grabber = grabber
        self.config = config or LiveConfig()
        self.name = name
        self.stats = LiveStats()
        self._cond = threading.Condition()
        self._slot: StereoFrame | None = None
        self._stop = threading.Event()
        self._done = False
        self._thread: threading.Thread | None = None
        grabber.open()
        self.camera: StereoCamera = grabber.camera

    # ---- capture thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        cfg = self.config
        last_frame = time.monotonic()
        corrupt_in_row = 0
        reason = "closed"
        try:
            while not self._stop.is_set():
                failure: str | None = None
                try:
                    frame = self.grabber.grab()
                except CorruptFrame as err:
                    self.stats.corrupt += 1
                    corrupt_in_row += 1
                    log.debug("%s: corrupt frame skipped (%s)", self.name, err)
                    if corrupt_in_row >= cfg.max_corrupt_in_row:
                        failure = f"{corrupt_in_row} corrupt frames in a row (last: {err})"
                except NoFrameYet:
                    if time.monotonic() - last_frame > cfg.stall_timeout_s:
                        failure = f"no frame for {cfg.stall_timeout_s:.1f} s"
                except Exception as err:  # the SDKs raise RuntimeError/OSError/their own: all mean "lost"
                    failure = f"{type(err).__name__}: {err}"
                else:
                    corrupt_in_row = 0
                    last_frame = time.monotonic()
                    with self._cond:
                        if self._slot is not None:
                            self.stats.dropped += 1
                        self._slot = frame
                        self.stats.captured += 1
                        self._cond.notify_all()
                    continue
                if failure is None or self._stop.is_set():
                    continue
                self.stats.disconnects += 1
                log.warning("%s: disconnected (%s); trying to reconnect", self.name, failure)
                if not self._reconnect():
                    reason = f"device lost ({failure}); {cfg.reconnect_attempts} reconnection attempts failed"
                    break
                corrupt_in_row = 0
                last_frame = time.monotonic()
        finally:
            with self._cond:
                self._done = True
                if self.stats.stop_reason is None:
                    self.stats.stop_reason = reason
                self._cond.notify_all()
            if reason != "closed":
                log.warning("%s: stream stopped: %s", self.name, self.stats.summary())

    def _reconnect(self) -> bool:
        cfg = self.config
        delay = cfg.backoff_s
        for attempt in range(1, cfg.reconnect_attempts + 1):
            self._safe_close()
            if self._stop.wait(delay):
                return False
            try:
                self.grabber.open()
            except Exception as err:
                log.warning("%s: reconnect %d/%d failed: %s", self.name, attempt, cfg.reconnect_attempts, err)
                delay = min(delay * cfg.backoff_factor, cfg.backoff_max_s)
                continue
            if self.grabber.camera.size != self.camera.size:
                log.warning(
                    "%s: reconnected at another resolution %s; stopping", self.name, self.grabber.camera.size
                )
                return False
            self.stats.reconnects += 1
            log.warning("%s: reconnected (attempt %d)", self.name, attempt)
            return True
        self._safe_close()
        return False

    def _safe_close(self) -> None:
        try:
            self.grabber.close()
        except Exception as err:  # closing a device that is already gone may fail; nothing to recover
            log.debug("%s: close failed: %s", self.name, err)

    # ---- consumer side ------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the capture thread (``__iter__`` does this for you)."""
        if self._thread is None and not self._done:
            self._thread = threading.Thread(target=self._run, name=f"capture-{self.name}", daemon=True)
            self._thread.start()

    def read(self, timeout: float | None = None) -> StereoFrame | None:
        """The newest frame not yet delivered, waiting up to ``timeout`` s; None when stopped/timed out."""
        self.start()
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while self._slot is None and not self._done:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self._cond.wait(remaining)
            frame, self._slot = self._slot, None
            if frame is not None:
                self.stats.delivered += 1
            return frame

    def __iter__(self) -> Iterator[StereoFrame]:
        first = self.read(timeout=self.config.first_frame_timeout_s)
        if first is None:
            if not self._done:
                self.stats.stop_reason = (
                    f"no frame within {self.config.first_frame_timeout_s:.0f} s of starting"
                )
                log.warning("%s: %s", self.name, self.stats.stop_reason)
                self.close()
            return
        yield first
        while True:
            frame = self.read()
            if frame is None:
                return
            yield frame

    def close(self) -> None:
        """Stop capturing and release the device (idempotent)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            # A grab blocked inside an SDK may not return promptly; don't hang the caller for it.
            self._thread.join(timeout=max(2.0, self.config.stall_timeout_s))
        with self._cond:
            self._done = True
            if self.stats.stop_reason is None:
                self.stats.stop_reason = "closed"
            self._cond.notify_all()
        self._safe_close()

    def __enter__(self) -> LiveSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class DeviceSource:
    """What SDK sources (ZED, RealSense) share: live through a LiveSource, files frame by frame.

    Subclasses call ``_start`` with their device wrapper, set ``_read_errors``, and implement
    ``_grab_file`` (None at the end of the file) and ``_close_device``.
    """

    _live: LiveSource | None = None
    _playback_name: str = "recording"
    _read_errors: tuple[type[BaseException], ...] = (OSError,)
    frames_read: int = 0
    corrupt: int = 0
    stop_reason: str | None = None

    is_live: bool = True
    camera: StereoCamera

    def _start(self, device: Any, live: LiveConfig, playback: str | None, ended: str, name: str) -> None:
        """Live (``playback`` None): capture on a LiveSource, which opens ``device`` now; a file: open it
        and read it frame by frame. ``ended`` is the disconnect message, ``name`` the stream's in logs."""
        self.is_live = playback is None
        self._playback_name = playback or ""
        if playback is None:
            self._live = LiveSource(DeviceGrabber(device, ended), live, name=name)
        else:
            device.open()
        self.camera = device.camera

    def _grab_file(self) -> StereoFrame | None:
        raise NotImplementedError

    def _close_device(self) -> None:
        raise NotImplementedError

    @property
    def stats(self) -> LiveStats | dict[str, object]:
        if self._live is not None:
            return self._live.stats
        return {"frames": self.frames_read, "corrupt": self.corrupt, "stop_reason": self.stop_reason}

    def __iter__(self) -> Iterator[StereoFrame]:
        if self._live is not None:
            yield from self._live
            return
        while True:
            try:
                frame = self._grab_file()
            except CorruptFrame as err:
                self.corrupt += 1
                log.warning("%s: corrupt frame skipped (%s)", self._playback_name, err)
                continue
            except self._read_errors as err:  # a truncated file ends the stream, reported
                self.stop_reason = f"playback failed after {self.frames_read} frames: {err}"
                log.warning("%s: %s", self._playback_name, self.stop_reason)
                return
            if frame is None:
                self.stop_reason = "end of file"
                return
            self.frames_read += 1
            yield frame

    def close(self) -> None:
        if self._live is not None:
            self._live.close()
        self._close_device()

    def __enter__(self) -> DeviceSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
