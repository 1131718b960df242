"""The pipeline's capture thread: a source read into a bounded queue.

Live sources keep only the newest frame (a robot wants now, not a backlog) and count what they drop;
recordings block, so every frame is processed. The run ends with ``END`` or the exception the source
raised (a camera that disconnects ends the run cleanly, reported).
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from typing import Any

END = object()
"""Put on the queue when the source ends."""


class Capture:
    """Reads ``source`` into ``out`` until it ends or ``stop`` is set; ``dropped`` counts stale frames."""

    def __init__(self, source: Any, out: queue.Queue[Any], stop: threading.Event) -> None:
        self.source, self.out, self.stop = source, out, stop
        self.dropped = 0

    def run(self) -> None:
        live = self.source.is_live
        try:
            it = iter(self.source)
            while not self.stop.is_set():
                t0 = time.perf_counter()
                try:
                    frame = next(it)
                except StopIteration:
                    break
                item = (frame, (time.perf_counter() - t0) * 1e3)
                if live:
                    self._put_newest(item)
                else:
                    while not self.stop.is_set():
                        try:
                            self.out.put(item, timeout=0.1)
                            break
                        except queue.Full:
                            continue
        except Exception as err:  # a camera that disconnects ends the run cleanly, reported
            self._put_final(err)
            return
        self._put_final(END)

    def _put_newest(self, item: Any) -> None:
        try:
            self.out.put_nowait(item)
        except queue.Full:
            try:
                self.out.get_nowait()
                self.dropped += 1
            except queue.Empty:
                pass
            self.out.put_nowait(item)

    def _put_final(self, item: Any) -> None:
        while True:
            try:
                self.out.put(item, timeout=0.1)
                return
            except queue.Full:
                if self.stop.is_set():
                    with contextlib.suppress(queue.Empty):
                        self.out.get_nowait()
