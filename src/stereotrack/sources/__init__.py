"""Frame sources: recordings, synthetic scenes, cameras."""

from stereotrack.sources.base import SOURCES, Source, open_source, register_source
from stereotrack.sources.recording import RecordingSource, RecordingWriter

__all__ = ["SOURCES", "RecordingSource", "RecordingWriter", "Source", "open_source", "register_source"]
