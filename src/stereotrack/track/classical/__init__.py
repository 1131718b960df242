"""The classical CPU tracker (no learned weights): DIS flow + GrabCut + histogram re-identification."""

from stereotrack.track.classical.config import ClassicalTrackerConfig
from stereotrack.track.classical.tracker import ClassicalTracker

__all__ = ["ClassicalTracker", "ClassicalTrackerConfig"]
