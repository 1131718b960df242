"""An OpenCV window viewer with keyboard controls (needs an OpenCV build with GUI support)."""

from __future__ import annotations

from typing import Any

import cv2

from stereotrack.frame import FrameResult
from stereotrack.registry import register
from stereotrack.sinks.video import annotate

KEYS = {"q": "quit", "r": "reset tracker", "t": "toggle refinement", "p": "pause/resume"}


@register("sink", "window", help="OpenCV window with keyboard control")
class WindowSink:
    """Shows each annotated frame; keys: q quit, r reset, t toggle refinement, p pause."""

    def __init__(self, pipeline: Any | None = None, title: str = "stereotrack") -> None:
        self.pipeline = pipeline
        self.title = title
        try:
            cv2.namedWindow(title, cv2.WINDOW_NORMAL)
        except cv2.error as err:
            raise ImportError(
                "--viewer window needs an OpenCV build with a GUI (pip install opencv-contrib-python instead of "
                "the headless wheel) and a display; use --viewer rerun or --video FILE on headless machines"
            ) from err

    def write(self, result: FrameResult) -> None:
        cv2.imshow(self.title, cv2.cvtColor(annotate(result), cv2.COLOR_RGB2BGR))
        key = cv2.waitKey(1) & 0xFF
        if self.pipeline is None or key == 255:
            return
        ch = chr(key)
        if ch == "q":
            self.pipeline.stop()
        elif ch == "r":
            self.pipeline.reset()
        elif ch == "t":
            self.pipeline.toggle_refinement()
        elif ch == "p":
            if self.pipeline.paused:
                self.pipeline.resume()
            else:
                self.pipeline.pause()

    def close(self) -> None:
        cv2.destroyWindow(self.title)
