"""Streaming SAM2 tracker (needs the ``models`` extra: torch, transformers, safetensors)."""

from stereotrack.track.sam2.engine import Sam2Tracker, StepDetails
from stereotrack.track.sam2.loading import WeightsNotFoundError
from stereotrack.track.sam2.memory import MemoryConfig, ObjectMemory

__all__ = ["MemoryConfig", "ObjectMemory", "Sam2Tracker", "StepDetails", "WeightsNotFoundError"]
