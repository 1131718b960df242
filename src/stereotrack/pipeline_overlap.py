"""The pipeline's frame loop, with frame t's 3-D stage beside frame t+1's 2-D stages (``overlap``).

One job: the order of work across frames. A frame's front (prompts, depth, tracking, refinement,
sgbm-roi's next regions: ``Pipeline._front``) runs on the calling thread; its back (per-object
summaries, 3-D boxes and tracks: ``Pipeline._back``) runs on the 3-D worker while the calling thread
takes the next frame's front. Nothing runs between two ``next()`` calls (the back stage starts when the
caller asks for the next result and is joined before that result is yielded), so the caller's loop body,
``predict`` and the commands never meet a running back stage. What the next front reads of the frame
before waits for its back stage only where it is used: the motion gate when a lost object is searched
for, a prompter that reads 3-D fields (one that declares ``reads_2d_only`` gets the 2-D result). The
results are the ones ``Pipeline.process`` gives frame by frame; what changes is when commands apply: at
the first frame not yet started, one later than without overlap while iterating.
"""

from __future__ import annotations

import contextlib
import os
import queue
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, wait
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from stereotrack.capture import END
from stereotrack.frame import FrameResult, StereoFrame

if TYPE_CHECKING:
    from stereotrack.pipeline import Pipeline

__all__ = ["Behind", "Front", "emit", "frames", "lower_priority"]

DONE = object()
"""The loop ends (source ended or failed, stop(), max_frames)."""


@dataclass(frozen=True)
class Front:
    """A frame after its 2-D stages: the result without the 3-D fields, and the wall ms they took."""

    result: FrameResult
    ms: float


@dataclass(frozen=True)
class Behind:
    """The frame before, still in its back stage: its 2-D result and the back stage's job."""

    result: FrameResult
    job: Future[FrameResult]

    def waiter(self) -> Callable[[], None]:
        """Blocks until the back stage is done, never raises (its error surfaces where it is collected)."""
        job = self.job

        def ready() -> None:
            if not job.done():
                wait([job])

        return ready


def frames(pipe: Pipeline, overlap: bool) -> Iterator[FrameResult]:
    """The processed frames of ``pipe``'s source in order; with ``overlap`` the back stage of each frame
    runs beside the next one's front. A stage error is a PipelineError naming the frame; a back stage's
    error comes before the next frame's."""
    from stereotrack.pipeline import PipelineError

    held: Front | None = None  # front done, back not started
    pipe._last_out = time.perf_counter()
    while True:
        behind = None if held is None else Behind(held.result, pipe._back_pool.submit(pipe._back, held))
        item: Any = None  # commands apply between frames, after the held frame's back stage
        if behind is None or not pipe._commands:
            item = _next_item(
                pipe, None if behind is None else behind.job, pipe.frames_done + (held is not None)
            )
        front: Front | None = None
        error: PipelineError | None = None
        if isinstance(item, tuple):
            frame, capture_ms = item
            if behind is None:
                pipe._apply_commands()
            try:
                front = pipe._front(frame, capture_ms, behind)
            except Exception as err:
                error = PipelineError(f"frame {frame.index}: {type(err).__name__}: {err}")
                error.__cause__ = err
            except BaseException:  # Ctrl-C: the frame before is done or nearly; its result still goes out
                if behind is not None:
                    with contextlib.suppress(Exception):
                        _finish(pipe, _collect(behind))
                raise
        if behind is not None:
            yield _finish(pipe, _collect(behind))
        if error is not None:
            raise error
        if front is not None and not overlap:  # the back stage on this thread, as process() runs it
            try:
                result = pipe._back(front)
            except Exception as err:
                raise PipelineError(f"frame {front.result.index}: {type(err).__name__}: {err}") from err
            result.timings_ms["3d_wait"] = result.timings_ms["3d"]
            yield _finish(pipe, result)
            front = None
        held = front
        if item is DONE and held is None:
            return


def _collect(behind: Behind) -> FrameResult:
    from stereotrack.pipeline import PipelineError

    t = time.perf_counter()
    try:
        result = behind.job.result()
    except Exception as err:
        raise PipelineError(f"frame {behind.result.index}: {type(err).__name__}: {err}") from err
    result.timings_ms["3d_wait"] = (time.perf_counter() - t) * 1e3  # the 3-D stage not hidden
    return result


def _finish(pipe: Pipeline, result: FrameResult) -> FrameResult:
    now = time.perf_counter()
    result.timings_ms["interval"] = (now - pipe._last_out) * 1e3  # since the previous result: 1/FPS
    pipe._last_out = now
    emit(pipe, result)
    pipe._previous = result
    pipe.frames_done += 1
    return result


def emit(pipe: Pipeline, result: FrameResult) -> None:
    """Every sink's write. Sinks that record results see every stage's time except their own; 'sinks' is
    the time the non-recording sinks (video, viewer, callbacks) took, measured before the recorder writes.
    Recorders write on the sink thread, one frame behind: PNG/JSON encoding beside the next frame. The
    previous frame's write is awaited before this frame goes out anywhere (video, viewer, the caller): a
    kill then loses at most the frame in flight, never an earlier one."""
    from stereotrack.sinks.recorder import RunRecorder

    pipe._wait_sinks()
    t = time.perf_counter()
    recorders = [s for s in pipe.sinks if isinstance(s, RunRecorder)]
    for sink in pipe.sinks:
        if not isinstance(sink, RunRecorder):
            sink.write(result)
    result.timings_ms["sinks"] = (time.perf_counter() - t) * 1e3
    if recorders:
        pipe._sink_job = pipe._sink_pool.submit(pipe._write_all, recorders, result)


def _next_item(pipe: Pipeline, job: Future[FrameResult] | None, started: int) -> Any:
    """The next (frame, capture ms) from the capture queue, DONE, or None while ``job`` (the held frame's
    back stage) runs and no frame is ready when it ends, or the run is paused: the held result first."""
    limit = pipe.config.max_frames
    while True:
        if pipe._stop.is_set():
            pipe.stop_reason = pipe.stop_reason or "stopped"
            return DONE
        if limit is not None and started >= limit:
            pipe.stop_reason = pipe.stop_reason or "max_frames reached"
            return DONE
        if pipe._paused.is_set():
            if job is not None:
                return None
            time.sleep(0.02)
            pipe._apply_commands()
            continue
        try:
            item = pipe._queue.get(timeout=0.1 if job is None else 0.002)
        except queue.Empty:
            if job is None:
                pipe._apply_commands()
            elif job.done() and pipe.source.is_live:
                return None  # a live source slower than the pipeline: the result does not wait for it
            # (a recording or file waits: a command given while holding result t then applies from t+2
            # however fast the source reads, and a run repeats exactly)
            continue
        if item is END:
            pipe.stop_reason = "source ended"
            return DONE
        if isinstance(item, Exception):
            pipe.stop_reason = f"source failed: {item}"
            if pipe.on_status:
                pipe.on_status(f"source stopped: {item}; every processed frame is saved")
            return DONE
        frame: StereoFrame = item[0]
        return frame, float(item[1])


def lower_priority(delta: int) -> None:
    """Lower the calling thread's priority by ``delta`` nice levels (Linux; elsewhere nothing): the 3-D
    worker then takes the cores the critical path (depth, tracking) leaves idle instead of slowing it.
    On 2 cores, 720p, 3 objects, priority-raised interleaved runs: +5 nice gave 7.7 -> 8.3 FPS (sgbm-roi)
    and 16.1 -> 16.9 (camera depth) over the same overlap at equal priority."""
    if delta <= 0 or not sys.platform.startswith("linux"):
        return
    with contextlib.suppress(OSError):
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + delta)
