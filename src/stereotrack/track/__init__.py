"""Trackers: object identities and masks over a stream.

``Sam2Tracker`` and ``MemoryConfig`` are imported lazily (they need torch); importing this package does not.
Backends register with ``stereotrack.registry`` (kind ``tracker``, see ``track/backends.py``).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from stereotrack.track.base import ObjectMask, Tracker, TrackOutput

if TYPE_CHECKING:
    from stereotrack.track.classical import ClassicalTracker, ClassicalTrackerConfig
    from stereotrack.track.sam2 import MemoryConfig, Sam2Tracker

_LAZY = {
    "Sam2Tracker": "stereotrack.track.sam2",
    "MemoryConfig": "stereotrack.track.sam2",
    "ClassicalTracker": "stereotrack.track.classical",
    "ClassicalTrackerConfig": "stereotrack.track.classical",
}

__all__ = [
    "ClassicalTracker",
    "ClassicalTrackerConfig",
    "MemoryConfig",
    "ObjectMask",
    "Sam2Tracker",
    "TrackOutput",
    "Tracker",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
