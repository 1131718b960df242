"""The real-time pipeline: source -> (depth beside tracking) -> refinement -> 3-D objects -> sinks.

Threads: a capture thread reads the source into a bounded queue (live sources keep only the newest
frame and count drops; recordings block, so every frame is processed); depth runs on a worker beside
tracking on the calling thread (OpenCV and torch release the GIL), or before it when the tracker reads
depth, unless that tracker takes depth later (``depth_later``: the classical tracker starts its flow and
colour work, then waits for the depth). While iterating with ``overlap``, frame t's 3-D stage runs on the
3-D worker beside frame t+1's depth and tracking (``pipeline_overlap``). The run-folder recorder writes
frame k on a sink thread while frame k+1 is processed (other sinks run after each frame). An
object-focused depth backend (``observe``: sgbm-roi) learns where the objects are from each 2-D result,
and a frame's prompts are known before its depth, so a frame that brings a new object gets a full pass.
Runtime commands (reset, prompts, refinement toggle, pause, stop) are queued from any thread and
applied between frames.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import replace
from typing import Any

import numpy as np

from stereotrack import registry
from stereotrack.capture import Capture
from stereotrack.config import to_dict
from stereotrack.frame import FrameResult, StereoFrame
from stereotrack.geometry import mask_bbox
from stereotrack.objects3d import Objects3DStage
from stereotrack.pipeline_config import PipelineConfig
from stereotrack.pipeline_overlap import Behind, Front, frames, lower_priority
from stereotrack.prompt import Prompt, Prompter
from stereotrack.sinks.base import Sink
from stereotrack.sources.base import Source, capture_stats
from stereotrack.track.base import Tracker, TrackOutput

__all__ = ["STAGES", "Pipeline", "PipelineConfig", "PipelineError", "Prompt", "PromptSpec", "build_tracker"]

STAGES = ("capture", "depth", "detect", "track", "refine", "3d", "sinks")
"""Per-stage timings every FrameResult carries (ms). Also: 'total' the frame's own work after capture
(its stages' wall time), '3d_wait' how long the calling thread waited for the 3-D stage (all of it
without overlap), 'interval' the time since the previous result (1 / FPS)."""


PromptSpec = Prompt
"""Older name of :class:`stereotrack.prompt.Prompt`."""


class PipelineError(RuntimeError):
    """A stage failed; the message names the stage and the frame."""


log = logging.getLogger(__name__)


class Pipeline:
    """Iterate to process frames: ``for result in Pipeline(config): ...``.

    Stages can be passed in as objects (for the Python API and tests); otherwise they are built
    from ``config`` by their registered names. Use as a context manager or call ``close()``:
    closing stops the capture thread and flushes every sink.
    """

    def __init__(
        self,
        config: PipelineConfig | None = None,
        *,
        source: Source | None = None,
        tracker: Tracker | None = None,
        depth: Any | None = None,
        detector: Any | None = None,
        prompter: Prompter | None = None,
        sinks: Sequence[Sink] = (),
        on_status: Callable[[str], None] | None = None,
    ) -> None:
        self.config = config or PipelineConfig()
        cfg = self.config
        self.source = source if source is not None else self._build_source()
        self.camera = self.source.camera
        self.depth = depth if depth is not None else self._build_depth()
        self.tracker = tracker if tracker is not None else build_tracker(cfg, self.camera)
        self.prompter: Prompter | None = prompter
        if prompter is None and cfg.text is not None:
            self.prompter = self._build_prompter(detector)
        self.sinks: list[Sink] = list(sinks)
        self.on_status = on_status
        self.refine_method = cfg.refine
        self.objects3d = Objects3DStage(self.camera, cfg.objects3d) if cfg.objects3d.enabled else None
        self.labels: dict[int, str] = {}
        self.frames_done = 0
        self._commands: collections.deque[Callable[[], None]] = collections.deque()
        self._paused = threading.Event()
        self._stop = threading.Event()
        self._queue: queue.Queue[Any] = queue.Queue(
            maxsize=1 if self.source.is_live else max(1, cfg.queue_size)
        )
        self._reader = Capture(self.source, self._queue, self._stop)
        self._capture: threading.Thread | None = None
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="stereotrack-depth")
        self._sink_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="stereotrack-sinks")
        self._sink_job: Any = None
        self._back_pool = ThreadPoolExecutor(
            max_workers=1,
            thread_name_prefix="stereotrack-3d",
            initializer=lower_priority,
            initargs=(cfg.overlap_nice,),
        )
        self._lock = threading.RLock()  # the 3-D tracks: the back stage's step against predict()
        self._last_out = time.perf_counter()
        self._closed = False
        self._previous: FrameResult | None = None
        self.stop_reason: str | None = None
        for p in cfg.prompts:
            self.prompt(p)

    # ---- construction from names ---------------------------------------------------------------
    def _build_source(self) -> Source:
        from stereotrack.sources.base import open_source

        return open_source(self.config.source, **self.config.source_options)

    def _build_depth(self) -> Any:
        cfg = self.config
        name = cfg.depth
        if name == "auto":  # live cameras: object-focused SGBM (same depth in the masks, ~5-10x less work)
            name = "sgbm-roi" if self.source.is_live else "sgbm"
        entry = registry.get("depth", name)
        if entry.config is None:
            return entry.load()(self.camera)
        conf = cfg.backend_config("depth", name)
        if "sgbm" in {f.name for f in dataclasses.fields(conf)} and "sgbm" not in cfg.backends.get(name, {}):
            conf = dataclasses.replace(conf, sgbm=cfg.sgbm)  # sgbm-roi matches with the run's SGBM settings
        return entry.load()(self.camera, config=conf)

    def _build_prompter(self, detector: Any | None) -> Prompter:
        from stereotrack.detect.prompter import TextPrompter

        cfg = self.config
        assert cfg.text is not None
        if detector is None:
            opts: dict[str, Any] = {} if cfg.detector_model is None else {"model_id": cfg.detector_model}
            entry = registry.get("detector", cfg.detector)
            if entry.config is not None:
                base = cfg.backend_config("detector", cfg.detector)
                if "device" in {f.name for f in dataclasses.fields(entry.config)}:
                    opts["device"] = cfg.device
                opts["config"] = base
            detector = entry.load()(**opts)
        return TextPrompter(detector, cfg.text, cfg.prompter)

    # ---- runtime commands (thread-safe; applied before the next frame) --------------------------
    def add_prompt(
        self,
        obj_id: int | None = None,
        *,
        box: Sequence[float] | np.ndarray | None = None,
        points: Sequence[Sequence[float]] | np.ndarray | None = None,
        labels: Sequence[int] | np.ndarray | None = None,
        mask: np.ndarray | None = None,
        label: str = "",
    ) -> int:
        """Add an object, or correct an existing one (same id). Returns the id used."""
        if obj_id is None:
            obj_id = max([*self.labels, *self.tracker.object_ids, 0]) + 1
        return self.prompt(Prompt.make(obj_id, box=box, points=points, labels=labels, mask=mask, label=label))

    def prompt(self, prompt: Prompt) -> int:
        """Queue one :class:`Prompt` (checked against the image now, applied before the next frame)."""
        checked = prompt.validate(self.camera.width, self.camera.height)
        self._commands.append(lambda: self._apply_prompt(checked))
        return checked.obj_id

    def _apply_prompt(self, prompt: Prompt) -> None:
        self.tracker.add_object(prompt.obj_id, **prompt.tracker_kwargs())
        if hasattr(self.depth, "request_full"):  # object-focused depth: the new object's region is unknown
            self.depth.request_full("objects")
        self.labels[prompt.obj_id] = prompt.label or self.labels.get(prompt.obj_id, "")

    def remove_object(self, obj_id: int) -> None:
        def apply() -> None:
            self.tracker.remove_object(obj_id)
            self.labels.pop(obj_id, None)
            if self.objects3d is not None:
                self.objects3d.remove(obj_id)
            if self.prompter is not None:
                self.prompter.remove_object(obj_id)  # or the next detection round would bring it back

        self._commands.append(apply)

    def reset(self) -> None:
        """Forget every object and the tracker memory; models stay loaded, the source keeps streaming."""

        def apply() -> None:
            self.tracker.reset()
            if hasattr(self.depth, "reset"):
                self.depth.reset()
            self.labels.clear()
            if self.objects3d is not None:
                self.objects3d.reset()
            self._previous = None
            if self.prompter is not None:
                self.prompter.reset()

        self._commands.append(apply)

    def predict(self, obj_id: int, t: float) -> Any:
        """Where object ``obj_id`` is at time ``t`` (the source's clock, like ``FrameResult.timestamp``):
        its 3-D track extrapolated, in the left camera frame of the latest frame (``stereotrack.track3d.
        Prediction``: position_m, velocity_mps, covariance, predicted). Latency compensation: pass *now*."""
        if self.objects3d is None:
            raise RuntimeError("3-D tracks are off (objects3d.enabled=false)")
        with self._lock:
            return self.objects3d.predict(obj_id, t)

    def set_refinement(self, method: str) -> None:
        """Switch depth refinement at runtime: none, thesis, plane, quadric, auto."""
        if method != "none":
            registry.get("refiner", method)  # an unknown name raises, listing the valid ones
        self._commands.append(lambda: setattr(self, "refine_method", method))

    def toggle_refinement(self) -> None:
        """Off when on; when off, back to the configured method (auto if the run started without one)."""
        configured = self.config.refine if self.config.refine != "none" else "auto"
        self.set_refinement("none" if self.refine_method != "none" else configured)

    @property
    def dropped(self) -> int:
        """Stale live frames the capture thread replaced by newer ones."""
        return self._reader.dropped

    @property
    def paused(self) -> bool:
        return self._paused.is_set()

    def pause(self) -> None:
        self._paused.set()

    def resume(self) -> None:
        self._paused.clear()

    def stop(self) -> None:
        """Finish after the current frame (safe from any thread or a signal handler)."""
        self._stop.set()
        self._paused.clear()

    # ---- processing ----------------------------------------------------------------------------
    def _apply_commands(self) -> None:
        while self._commands:
            self._commands.popleft()()

    def process(self, frame: StereoFrame, capture_ms: float = 0.0) -> FrameResult:
        """Run every stage on one frame (also usable without the capture thread)."""
        return self._back(self._front(frame, capture_ms))

    def _front(self, frame: StereoFrame, capture_ms: float = 0.0, behind: Behind | None = None) -> Front:
        """The frame's 2-D stages: prompts, depth, tracking, refinement, sgbm-roi's next regions.

        ``behind``: the previous frame's back stage, still running on the 3-D worker (overlapped
        iteration): what reads its state (the motion gate, a prompter that reads 3-D fields) waits for it
        first, so the result is the one ``process`` gives."""
        timings: dict[str, float] = {"capture": capture_ms}
        t_frame = time.perf_counter()
        needs_depth = bool(getattr(self.tracker, "uses_depth", False))
        focused = hasattr(self.depth, "observe")  # object-focused depth: this frame's prompts come first
        if focused:
            self._detect(frame, timings, behind)
        depth_future = None
        depth: np.ndarray | None = None
        later = needs_depth and bool(getattr(self.tracker, "depth_later", False))
        if needs_depth and not later:
            t = time.perf_counter()
            depth = self.depth.estimate(frame)
            timings["depth"] = (time.perf_counter() - t) * 1e3
        else:  # beside tracking; a tracker that takes depth later asks for it after its flow started
            depth_future = self._pool.submit(_timed, self.depth.estimate, frame)

        if not focused:
            self._detect(frame, timings, behind)

        waited = [0.0]

        def depth_now() -> np.ndarray:
            assert depth_future is not None
            t_wait = time.perf_counter()
            value = depth_future.result()[0]
            waited[0] = (time.perf_counter() - t_wait) * 1e3
            return value

        if self.objects3d is not None and hasattr(self.tracker, "motion_gate"):
            # re-identification searches where the 3-D tracks (up to the last frame) put the lost objects;
            # lazily: only a lost object's search waits for the previous frame's 3-D step
            gate = self.objects3d.motion_gate(frame.timestamp, frame.pose)
            self.tracker.motion_gate = gate if behind is None else replace(gate, ready=behind.waiter())
        t = time.perf_counter()
        step: Callable[..., TrackOutput] = self.tracker.step  # depth_later: takes a callable too
        out = step(frame.left, depth_now if later else depth)
        timings["track"] = (time.perf_counter() - t) * 1e3 - waited[0]  # not the wait for depth
        if depth_future is not None:
            depth, timings["depth"] = depth_future.result()
        assert depth is not None

        masks = out.masks if len(out) else np.zeros((0, self.camera.height, self.camera.width), bool)
        if hasattr(self.depth, "complete") and len(out):  # mask pixels outside the predicted regions
            t = time.perf_counter()
            depth = self.depth.complete(frame, depth, masks)
            timings["depth"] += (time.perf_counter() - t) * 1e3

        t = time.perf_counter()
        if self.refine_method != "none" and len(out) and getattr(self.depth, "measures_depth", True):
            from stereotrack.refine import refine_depth

            depth = refine_depth(
                depth, masks, self.camera, method=self.refine_method, config=self.config.refinement
            ).depth
        timings["refine"] = (time.perf_counter() - t) * 1e3

        t = time.perf_counter()
        result = FrameResult(  # the 2-D result; the back stage adds the 3-D fields
            index=frame.index,
            timestamp=frame.timestamp,
            ids=np.asarray(out.ids, dtype=np.int64),
            labels=[self.labels.get(int(i), "") for i in out.ids],
            masks=masks,
            scores=np.asarray(out.scores, dtype=np.float64),
            present=np.asarray(out.present, dtype=bool),
            depth=depth,
            frame=frame,
            timings_ms=timings,
        )
        if len(out) and getattr(getattr(self.source, "config", None), "custom_objects", False):
            result.zed_objects = self.source.ingest_custom_masks(result.ids, masks, result.scores)  # type: ignore[attr-defined]  # only the ZED source has it (checked via custom_objects)
        timings["3d"] = (time.perf_counter() - t) * 1e3
        if focused:
            t = time.perf_counter()
            self.depth.observe(result)  # where each object is (ids, masks, present): the next frame's regions
            timings["depth"] += (time.perf_counter() - t) * 1e3
        return Front(result, (time.perf_counter() - t_frame) * 1e3)

    def _back(self, front: Front) -> FrameResult:
        """The frame's 3-D stage: per-object summaries, boxes and tracks (``objects3d``)."""
        t = time.perf_counter()
        base = front.result
        fields3d: dict[str, Any] = {}
        boxes: list[tuple[int, int, int, int] | None] = []
        if len(base):  # batched per-object summaries: the fast path (on a worker beside the 3-D stage
            # it was slower: both are many small numpy calls that queue for the GIL)
            from stereotrack.summaries import frame_summaries

            assert base.masks is not None and base.depth is not None
            boxes = [_box(m) for m in base.masks]  # found once: the summaries and the 3-D stage read them
            fields3d = frame_summaries(base.depth, base.masks, self.camera, boxes=boxes).as_fields()
        result = replace(base, **fields3d)  # validated again: every per-object field has one row per id
        if self.objects3d is not None:
            assert base.frame is not None and base.masks is not None and base.depth is not None
            frame = base.frame
            with self._lock:  # predict() from another thread sees the tracks before or after, never during
                result.objects3d = self.objects3d.step(
                    frame.timestamp,
                    result.ids,
                    base.masks,
                    result.present,
                    base.depth,
                    frame.pose,
                    frame.left,
                    boxes if len(base) else None,
                )
        timings = result.timings_ms
        back_ms = (time.perf_counter() - t) * 1e3
        timings["3d"] += back_ms
        timings["total"] = front.ms + back_ms  # the frame's own work (overlapped: spread over two threads)
        return result

    def _detect(self, frame: StereoFrame, timings: dict[str, float], behind: Behind | None = None) -> None:
        t = time.perf_counter()
        if self.prompter is not None:
            previous = self._previous
            if behind is not None:  # the frame before is still in its 3-D stage
                if getattr(self.prompter, "reads_2d_only", False):
                    previous = behind.result  # its 2-D result: all such a prompter reads
                else:
                    wait([behind.job])  # its error, if any, surfaces where the pipeline collects it
                    previous = None if behind.job.exception() else behind.job.result()
            for prompt in self.prompter.prompts(frame, previous):
                self._apply_prompt(prompt.validate(frame.camera.width, frame.camera.height))
        timings["detect"] = (time.perf_counter() - t) * 1e3

    @staticmethod
    def _write_all(sinks: Sequence[Sink], result: FrameResult) -> None:
        for sink in sinks:
            sink.write(result)

    def _wait_sinks(self) -> None:
        """Finish the recorder's previous frame; its error surfaces here, one frame late."""
        job, self._sink_job = self._sink_job, None
        if job is not None:
            job.result()

    def __iter__(self) -> Iterator[FrameResult]:
        if self._closed:
            raise RuntimeError("this Pipeline is closed; build a new one")
        if self._capture is None:
            self._capture = threading.Thread(target=self._reader.run, name="stereotrack-capture", daemon=True)
            self._capture.start()
        try:
            yield from frames(self, self.config.overlap)
        except GeneratorExit:  # the caller stopped iterating
            self.stop_reason = self.stop_reason or "stopped"
            raise
        except BaseException as err:
            if self.stop_reason is None:
                interrupted = isinstance(err, KeyboardInterrupt)
                self.stop_reason = "interrupted (Ctrl-C)" if interrupted else f"failed: {err}"
            try:  # the original error propagates; a sink that cannot close after it is only logged
                self.close()
            except Exception as close_err:
                log.warning("after %s: %s", type(err).__name__, close_err)
            raise
        finally:
            self.close()

    def run(self) -> int:
        """Process until the source ends (or stop()); returns the number of frames."""
        for _ in self:
            pass
        return self.frames_done

    def close(self) -> None:
        """Stop capture, flush and close every sink, release the source. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._capture is not None:
            while self._capture.is_alive():
                with contextlib.suppress(queue.Empty):
                    self._queue.get_nowait()
                self._capture.join(timeout=0.05)
        self._pool.shutdown(wait=True)
        self._back_pool.shutdown(wait=True)
        errors = []
        try:
            self._wait_sinks()
        except Exception as err:
            errors.append(f"recorder: {err}")
        self._sink_pool.shutdown(wait=True)
        # How the run ended, for run.json: complete only when the source ended or max_frames was reached.
        complete = self.stop_reason in ("source ended", "max_frames reached")
        skipped = int(getattr(self.source, "skipped", 0) or 0)
        for sink in self.sinks:
            finish = getattr(sink, "finish", None)
            if callable(finish):
                finish(self.stop_reason or "closed before the end", complete=complete, skipped=skipped)
        for sink in self.sinks:
            try:
                sink.close()
            except Exception as err:  # keep closing the others: never lose a sink's data to another's bug
                errors.append(f"{type(sink).__name__}: {err}")
        self.source.close()
        if errors:
            raise PipelineError("sinks failed to close: " + "; ".join(errors))

    def __enter__(self) -> Pipeline:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def summary(self) -> dict[str, Any]:
        return {
            "frames": self.frames_done,
            "dropped": self.dropped + capture_stats(self.source).dropped,
            "stop_reason": self.stop_reason,
        }

    def config_dict(self) -> dict[str, Any]:
        return to_dict(self.config)


def _box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """A mask's tight (row0, row1, col0, col1) box, None when empty."""
    box = mask_bbox(mask)
    return None if box[0] == box[1] else box


def _timed(fn: Callable[[StereoFrame], np.ndarray], frame: StereoFrame) -> tuple[np.ndarray, float]:
    t = time.perf_counter()
    out = fn(frame)
    return out, (time.perf_counter() - t) * 1e3


def build_tracker(config: PipelineConfig, camera: Any) -> Tracker:
    """The tracker backend named in the config, with its settings from the config tree."""
    return registry.create(
        "tracker",
        config.tracker,
        camera,
        config=config.backend_config("tracker", config.tracker),
        device=config.device,
    )
