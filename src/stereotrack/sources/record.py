"""Record any Source into a recording folder (DESIGN.md §3), for ``stereotrack record``.

Every frame is on disk when the next one is read (RecordingWriter flushes per frame), so Ctrl-C, a
camera being unplugged or a source raising mid-stream stop the recording with all written frames kept.
Why it stopped, and the source's drop/corrupt counters, go to meta.json under ``"record"``.
"""

from __future__ import annotations

import dataclasses
import errno
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any

from stereotrack.safe_io import OutputError, describe_os_error
from stereotrack.sources.base import Source
from stereotrack.sources.recording import DEFAULT_DEPTH_SCALE, RecordingWriter

log = logging.getLogger(__name__)

_STATUS_EVERY_S = 0.5


class SourceFailedError(RuntimeError):
    """The source failed mid-recording (``record(strict=True)``); the frames before it are saved."""


def _stats_dict(source: Source) -> dict[str, Any]:
    stats = getattr(source, "stats", None)
    if stats is None:
        return {}
    if dataclasses.is_dataclass(stats) and not isinstance(stats, type):
        return dataclasses.asdict(stats)
    return dict(stats) if isinstance(stats, dict) else {}


def record(
    source: Source,
    out_dir: str | Path,
    frames: int | None = None,
    seconds: float | None = None,
    progress: bool = True,
    overwrite: bool = False,
    image_format: str = "png",
    depth_scale: float = DEFAULT_DEPTH_SCALE,
    strict: bool = False,
) -> int:
    """Write frames of ``source`` to ``out_dir``; returns the number of frames written.

    ``strict`` (the CLI): a source that fails mid-stream raises :class:`SourceFailedError` once the
    recording is closed (a non-zero exit), instead of returning the count; meta.json's ``record``
    entry says ``complete: false`` and why in both cases. A failed write always raises.

    Stops after ``frames`` frames, after ``seconds`` (wall clock for live sources, stream time for
    recorded ones), at the end of the source, on Ctrl-C, or when the source fails; in every case the
    frames written so far form a valid recording. The source is not closed (the caller owns it).
    ``progress``: a tqdm bar for finite sources, a status line on stderr for live ones.
    """
    if frames is not None and (isinstance(frames, bool) or not isinstance(frames, int) or frames < 1):
        raise ValueError(f"record: frames must be >= 1, got {frames}; pass a positive --frames")
    if seconds is not None and not (isinstance(seconds, (int, float)) and 0 < seconds < math.inf):
        raise ValueError(f"record: seconds must be > 0 and finite, got {seconds}; pass a positive --seconds")
    live = bool(getattr(source, "is_live", False))
    total: int | None = frames
    if not live:
        try:
            n = len(source)  # type: ignore[arg-type]  # recordings have __len__; live ones raise TypeError here
            total = n if total is None else min(total, n)
        except TypeError:
            pass
    writer = RecordingWriter(  # before the bar: a refused --out is one line, no bar drawn above it
        out_dir, source.camera, depth_scale=depth_scale, image_format=image_format, overwrite=overwrite
    )
    bar = None
    if progress and not live:
        from tqdm import tqdm

        bar = tqdm(total=total, desc=f"record {Path(out_dir).name}", unit="frame")
    written, last_index = 0, -1
    reason = "end of source"
    write_error: BaseException | None = None
    start_wall = time.monotonic()
    start_ts: float | None = None
    last_status = 0.0
    try:
        for frame in source:
            if start_ts is None:
                start_ts = frame.timestamp
            if seconds is not None:
                elapsed = time.monotonic() - start_wall if live else frame.timestamp - start_ts
                if elapsed > seconds:
                    reason = f"{seconds:g} s recorded"
                    break
            if (
                frame.index <= last_index
            ):  # a source that restarted its counter (reconnect): keep files unique
                frame = dataclasses.replace(frame, index=last_index + 1)
            try:
                writer.write(frame)
            except Exception as err:  # our fault (disk full, read-only, a frame we refuse), not the source's
                write_error = err
                raise
            written += 1
            last_index = frame.index
            if bar is not None:
                bar.update(1)
            elif progress and time.monotonic() - last_status > _STATUS_EVERY_S:
                last_status = time.monotonic()
                _status_line(source, written, last_status - start_wall)
            if frames is not None and written >= frames:
                reason = f"{frames} frames recorded"
                break
    except KeyboardInterrupt:
        reason = "interrupted (Ctrl-C)"
        log.warning("record: %s after %d frames; all written frames kept", reason, written)
    except Exception as err:  # a failing source must not lose what was recorded
        if write_error is not None:
            reason = f"writing failed: {type(err).__name__}: {err}"
        else:
            reason = f"source failed: {type(err).__name__}: {err}"
            log.warning("record: %s after %d frames; all written frames kept", reason, written)
    finally:
        stop = getattr(source, "stop_reason", None)
        stats = _stats_dict(source)
        if reason == "end of source" and (stop or stats.get("stop_reason")):
            reason = f"end of source ({stop or stats.get('stop_reason')})"
        writer.scene["record"] = {
            "frames": written,
            "complete": write_error is None and not reason.startswith(("source failed", "interrupted")),
            "stop_reason": reason,
            "seconds": round(time.monotonic() - start_wall, 3),
            "source": type(source).__name__,
            "source_stats": stats,
        }
        try:
            writer.close()
        except OSError as err:  # meta.json on a full disk: frames.jsonl still lists every frame
            if write_error is None:
                write_error = err
            log.warning("record: could not write %s/meta.json: %s", out_dir, err)
        if bar is not None:
            bar.close()
        elif progress and live:
            _status_line(source, written, time.monotonic() - start_wall)
            sys.stderr.write("\n")
    if write_error is not None:
        msg = (
            describe_os_error(write_error, out_dir) if isinstance(write_error, OSError) else str(write_error)
        )
        raise OutputError(
            getattr(write_error, "errno", None) or errno.EIO,
            f"record: writing to {out_dir} failed after {written} frames ({msg}); the {written} frames "
            "before it form a valid recording",
        ) from write_error
    if strict and reason.startswith("source failed"):
        raise SourceFailedError(
            f"record: {reason} after {written} frames; the {written} frames before it are saved in {out_dir}"
        )
    if progress:
        log.info("record: %d frames to %s (%s)", written, out_dir, reason)
    return written


def _status_line(source: Source, written: int, elapsed: float) -> None:
    stats = _stats_dict(source)
    fps = written / elapsed if elapsed > 0 else 0.0
    extra = ", ".join(f"{k} {stats[k]}" for k in ("dropped", "corrupt", "reconnects") if k in stats)
    sys.stderr.write(
        f"\rrecording: {written} frames, {fps:5.1f} fps" + (f", {extra}" if extra else "") + "   "
    )
    sys.stderr.flush()
