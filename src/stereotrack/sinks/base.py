"""The Sink protocol: consumers of FrameResults (run folder, video, viewer, callbacks)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

from stereotrack.frame import FrameResult


@runtime_checkable
class Sink(Protocol):
    """Receives every processed frame in order; ``close`` flushes everything it holds."""

    def write(self, result: FrameResult) -> None: ...

    def close(self) -> None: ...


class CallbackSink:
    """Calls a user function with each FrameResult (the Python API's hook into a run)."""

    def __init__(self, fn: Callable[[FrameResult], None]) -> None:
        self.fn = fn

    def write(self, result: FrameResult) -> None:
        self.fn(result)

    def close(self) -> None:
        """Nothing buffered."""
