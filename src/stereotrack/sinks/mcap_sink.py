"""MCAP sink: every frame's results as ROS 2 messages (CDR, ``ros2`` profile) in one ``.mcap`` file.

Readable by Foxglove, ``ros2 bag play out.mcap`` (rosbag2's MCAP storage) and any MCAP reader. The
channels and their messages come from :mod:`stereotrack.sinks.ros_msgs` (the same bytes the Foxglove
view and the ROS 2 node publish); one message per channel per frame, logged at the frame's timestamp. Conversion and writing
run on the sink's own thread (``background``), so the pipeline thread only hands the result over.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

from stereotrack import ros_codec
from stereotrack.config import Range
from stereotrack.frame import FrameResult
from stereotrack.registry import register, require_extra
from stereotrack.safe_io import require_parent
from stereotrack.sinks import ros_msgs


@dataclass(frozen=True)
class McapConfig:
    """Where and what the MCAP sink writes."""

    path: str = "out.mcap"
    """Output file (``--mcap out.mcap``)."""
    prefix: str = "/stereotrack"
    """Namespace of the topics (``/tf`` stays global)."""
    max_points: Annotated[int, Range(ge=1, le=10_000_000)] = 20000
    """Most points in the per-frame object cloud (random subsample beyond)."""
    overwrite: bool = False
    """Replace an existing file."""
    compression: str = "zstd"
    """Chunk compression: zstd (smallest), lz4 (faster), none."""
    background: bool = True
    """Convert and write on a thread of its own, off the pipeline's (every frame is still written, in order)."""
    queue_size: Annotated[int, Range(ge=1, le=1000)] = 4
    """Frames waiting for the writer thread before ``write`` blocks (backpressure, never a drop)."""


class McapSink:
    """Writes FrameResults into an MCAP file; ``close`` writes the summary (index, statistics)."""

    def __init__(
        self,
        path: str | Path,
        prefix: str = "/stereotrack",
        max_points: int = 20000,
        overwrite: bool = False,
        compression: str = "zstd",
        background: bool = True,
        queue_size: int = 4,
    ) -> None:
        writer_mod = require_extra("mcap.writer", "ros", "the MCAP sink")
        self.path = Path(path)
        if self.path.is_symlink():
            raise FileExistsError(
                f"{self.path} is a symlink; refusing to write through it (pick another --mcap path)"
            )
        if self.path.exists() and not overwrite:
            raise FileExistsError(
                f"{self.path} already exists; choose another --mcap path or pass --overwrite"
            )
        if self.path.suffix.lower() != ".mcap":
            raise ValueError(f"--mcap {self.path}: the file name must end in .mcap")
        require_parent(self.path, "--mcap")  # a typo does not build a tree of folders
        self.topics = ros_msgs.Topics(prefix=prefix)
        self.max_points = max_points
        codecs = {"zstd": "ZSTD", "lz4": "LZ4", "none": "NONE"}
        if compression not in codecs:
            raise ValueError(f"MCAP compression {compression!r} unknown; use one of {sorted(codecs)}")
        self._file = self.path.open("wb")
        self._writer = writer_mod.Writer(
            self._file, compression=writer_mod.CompressionType[codecs[compression]]
        )
        self._writer.start(profile="ros2", library="stereotrack")
        schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        for topic, msgtype in self.topics.channels().items():
            if msgtype not in schemas:
                schemas[msgtype] = self._writer.register_schema(
                    name=msgtype, encoding="ros2msg", data=ros_codec.msgdef(msgtype).encode()
                )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=schemas[msgtype]
            )
        self.frames = 0
        self._closed = False
        self._error: BaseException | None = None
        self._queue: queue.Queue[FrameResult | None] | None = None
        self._thread: threading.Thread | None = None
        if background:
            self._queue = queue.Queue(maxsize=max(1, queue_size))
            self._thread = threading.Thread(target=self._drain, name="stereotrack-mcap", daemon=True)
            self._thread.start()

    def write(self, result: FrameResult) -> None:
        self._raise_error()
        if self._queue is None:
            self._write(result)
        else:
            self._queue.put(result)  # blocks when the writer is behind: a recording keeps every frame

    def _drain(self) -> None:
        assert self._queue is not None
        while (result := self._queue.get()) is not None:
            if self._error is None:
                try:
                    self._write(result)
                except BaseException as err:  # reported on the next write() / close()
                    self._error = err

    def _raise_error(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise OSError(f"MCAP sink {self.path}: writing failed: {type(err).__name__}: {err}") from err

    def _write(self, result: FrameResult) -> None:
        ns = max(0, round(float(result.timestamp) * 1e9))
        for topic, msg in ros_msgs.result_messages(result, self.topics, self.max_points):
            self._writer.add_message(
                self._channels[topic],
                log_time=ns,
                data=ros_codec.serialize(msg),
                publish_time=ns,
                sequence=self.frames,
            )
        self.frames += 1

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self._queue is not None and self._thread is not None:
                self._queue.put(None)
                self._thread.join()
            self._writer.finish()
        finally:
            self._file.close()
        self._raise_error()


register(
    "sink", "mcap", McapSink, help="ROS 2 messages (CDR) in an .mcap file", extra="ros", config=McapConfig
)
