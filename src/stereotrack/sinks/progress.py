"""Progress for people watching a run: a bar for recordings, a live status line for cameras."""

from __future__ import annotations

import contextlib
import math
import sys
import time
from typing import Any

from stereotrack.frame import FrameResult


def _stage_text(timings: dict[str, float]) -> str:
    keys = ("depth", "detect", "track", "refine", "3d", "sinks")
    return " ".join(f"{k} {timings[k]:.0f}" for k in keys if k in timings and timings[k] >= 0.5)


class ProgressReporter:
    """tqdm bar when the source has a length, else a one-line status (FPS, per-stage ms, objects)."""

    def __init__(self, pipeline: Any, quiet: bool = False) -> None:
        self.quiet = quiet
        self.fps = float("nan")
        self._t0: float | None = None
        self._n = 0
        self._bar = None
        self._live = bool(getattr(pipeline.source, "is_live", False))
        total = None
        with contextlib.suppress(TypeError):
            total = len(pipeline.source)
        if pipeline.config.max_frames is not None:
            total = min(total or pipeline.config.max_frames, pipeline.config.max_frames)
        if not quiet and not self._live:
            from tqdm import tqdm

            self._bar = tqdm(total=total, unit="frame", dynamic_ncols=True)

    def update(self, result: FrameResult) -> None:
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now
        else:
            self.fps = self._n / max(now - self._t0, 1e-9)
        self._n += 1
        if self.quiet:
            return
        objects = sum(bool(p) for p in (result.present if result.present is not None else []))
        text = f"{self.fps:.1f} FPS | {objects}/{len(result)} objects | ms: {_stage_text(result.timings_ms)}"
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)
            self._bar.update(1)
        else:
            sys.stderr.write(f"\rframe {result.index} | {text}   ")
            sys.stderr.flush()

    def message(self, text: str) -> None:
        if self._bar is not None:
            self._bar.write(text)
        else:
            sys.stderr.write("\n" + text + "\n")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
        elif not self.quiet and self._n:
            sys.stderr.write("\n")
        if not math.isfinite(self.fps):
            self.fps = 0.0
