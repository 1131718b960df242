"""Frame sources: recordings, synthetic scenes, cameras (each registered with ``stereotrack.registry``)."""

from stereotrack.sources.base import CaptureStats, Source, capture_stats, open_source
from stereotrack.sources.recording import RecordingSource, RecordingWriter

__all__ = ["CaptureStats", "RecordingSource", "RecordingWriter", "Source", "capture_stats", "open_source"]
