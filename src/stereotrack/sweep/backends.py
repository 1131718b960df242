"""Where runs execute: serially in this process (``--ray none``) or as Ray tasks (``--ray local`` /
``--ray ADDRESS``). Both yield each run's record as it finishes; only this module imports Ray, lazily.

Ray: one task per run with its resources (num_cpus / num_gpus) and ``max_retries`` for crashed
workers (a worker that dies loses only its run's attempt). The driver keeps no more runs in flight
than the cluster's CPUs/GPUs hold, so a run's timeout counts from its start, not from its time in a
queue; a run past its timeout is cancelled (its worker killed) and recorded as failed.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stereotrack.sweep.spec import RunSpec

Events = Callable[[str, RunSpec], None]
"""Progress callback: ("start" | "retry", run)."""


@dataclass(frozen=True)
class Job:
    """A run with what its executor needs."""

    run: RunSpec
    cpus: float
    gpus: float
    threads: int | None
    timeout_s: float | None
    retries: int


def _failed(run: RunSpec, error: str, **extra: Any) -> dict[str, Any]:
    now = time.time()
    return {
        "run_id": run.run_id,
        "study": run.study,
        "overrides": run.overrides,
        "status": "failed",
        "metrics": {},
        "error": error,
        "started": now,
        "finished": now,
        "duration_s": 0.0,
        **extra,
    }


# ---- serial ------------------------------------------------------------------------------------------
@contextlib.contextmanager
def _alarm(seconds: float | None) -> Iterator[None]:
    """Raise TimeoutError in this (main) thread after ``seconds``; a no-op elsewhere or without a limit."""
    if not seconds or threading.current_thread() is not threading.main_thread():
        yield
        return

    def fire(signum: int, frame: Any) -> None:
        raise TimeoutError(f"run exceeded its timeout of {seconds:g} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run_serial(
    jobs: Sequence[Job], sweep_dir: Path, hook: str | None, events: Events
) -> Iterator[dict[str, Any]]:
    from stereotrack.sweep.execute import execute_run

    for job in jobs:
        events("start", job.run)
        try:
            with _alarm(job.timeout_s):
                record = execute_run(job.run, sweep_dir, job.threads or os.cpu_count() or 1, hook)
        except TimeoutError as err:  # fired after the run returned, before the alarm was cleared
            record = _failed(job.run, f"TimeoutError: {err}")
        yield record


def render_serial(synths: Sequence[dict[str, Any]], root: Path) -> dict[str, str]:
    """Render each recording; returns name -> error for those that failed."""
    from stereotrack.sweep.recordings import ensure_recording, recording_name

    errors = {}
    for synth in synths:
        try:
            ensure_recording(synth, root)
        except Exception as err:
            errors[recording_name(synth)] = f"{type(err).__name__}: {err}"
    return errors


# ---- Ray ---------------------------------------------------------------------------------------------
def _ray_run(job: Job, sweep_dir: str, hook: str | None, submitted: float) -> dict[str, Any]:
    """The Ray task: one run in a worker process."""
    from stereotrack.sweep.execute import execute_run

    record = execute_run(job.run, sweep_dir, job.threads or max(1, int(job.cpus)), hook)
    record["submitted"] = submitted
    return record


def _ray_render(synth: dict[str, Any], root: str, threads: int) -> str | None:
    from stereotrack.sweep.execute import set_threads
    from stereotrack.sweep.recordings import ensure_recording

    set_threads(threads)
    try:
        ensure_recording(synth, root)
    except Exception as err:
        return f"{type(err).__name__}: {err}"
    return None


_LOCAL_ONLY_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
"""Ray's switch for single-machine mode: "0" makes its node address 127.0.0.1 (ray_constants)."""
LEAN_LOCAL_ENV = {
    "RAY_enable_metrics_collection": "0",  # no metrics agent export: nobody scrapes a local sweep
    "RAY_task_events_report_interval_ms": "0",  # no task-event stream to the GCS (state API / timeline)
}
"""Ray settings (read by its daemons when they start) that shorten a local Ray's start; a user's own
value of any of them wins. Measured: benchmarks/sweep_overhead.py, README 'Measured figures'."""


def _loopback_only() -> Callable[[], None]:
    """Make the local Ray this process starts bind 127.0.0.1 only, with the lean settings; returns
    the undo.

    ray.init turns ``_node_ip_address="127.0.0.1"`` into the machine's address (so that other nodes
    could join), and every daemon then listens on all interfaces. Ray's single-machine mode (its
    default on macOS / Windows) keeps the node on loopback: its switch is read from the environment
    when Ray is imported (here, or in the daemons and workers it starts), and from Ray's constants
    when this process imported Ray before (tests do).
    """
    names = (_LOCAL_ONLY_ENV, *LEAN_LOCAL_ENV)
    saved = {k: os.environ.get(k) for k in names}
    os.environ[_LOCAL_ONLY_ENV] = "0"
    for key, value in LEAN_LOCAL_ENV.items():
        os.environ.setdefault(key, value)
    constants: Any = sys.modules.get("ray._private.ray_constants")
    old = getattr(constants, "ENABLE_RAY_CLUSTER", None)
    if constants is not None and old is not None:
        constants.ENABLE_RAY_CLUSTER = False

    def restore() -> None:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        if constants is not None and old is not None:
            constants.ENABLE_RAY_CLUSTER = old

    return restore


class RaySession:
    """A connection to Ray: a local one started on demand (every daemon on 127.0.0.1, no dashboard) or a
    cluster."""

    def __init__(self, address: str = "local", num_cpus: int | None = None) -> None:
        from stereotrack.registry import require_extra

        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report over the network
        t0 = time.perf_counter()
        self._restore: Callable[[], None] | None = None
        running = sys.modules.get("ray")
        if address == "local" and not (running is not None and running.is_initialized()):
            self._restore = _loopback_only()  # before Ray is imported and started
        self.ray = require_extra("ray", "ray", "stereotrack sweep --ray local|ADDRESS")
        self.owned = not self.ray.is_initialized()
        if self.owned:
            if address == "local":
                self.ray.init(
                    address="local",  # always a new local instance, never a cluster found on the machine
                    num_cpus=num_cpus,
                    object_store_memory=256 * 2**20,  # runs return small records, never images
                    include_dashboard=False,
                    dashboard_host="127.0.0.1",
                    _node_ip_address="127.0.0.1",
                    log_to_driver=False,
                    configure_logging=False,
                )
            else:
                try:
                    self.ray.init(address=address, log_to_driver=False, configure_logging=False)
                except ConnectionError as err:
                    raise ConnectionError(
                        f"--ray {address}: no Ray cluster answers there ({err}); start one with "
                        "`ray start --head --port PORT` or use --ray local"
                    ) from err
        self.start_s = time.perf_counter() - t0

    def capacity(self) -> tuple[float, float]:
        res = self.ray.cluster_resources()
        return float(res.get("CPU", 0.0)), float(res.get("GPU", 0.0))

    def nodes(self) -> list[str]:
        return [n["NodeID"] for n in self.ray.nodes() if n.get("Alive")]

    def close(self) -> None:
        if self.owned and self.ray.is_initialized():
            self.ray.shutdown()
        if self._restore is not None:
            self._restore()
            self._restore = None

    def render(self, synths: Sequence[dict[str, Any]], root: Path) -> dict[str, str]:
        from stereotrack.sweep.recordings import recording_name

        task = self.ray.remote(_ray_render).options(num_cpus=1, max_retries=2)
        refs = {recording_name(s): task.remote(s, str(root), 1) for s in synths}
        errors = {}
        for name, ref in refs.items():
            try:
                err = self.ray.get(ref)
            except Exception as exc:
                err = f"{type(exc).__name__}: {exc}".splitlines()[0]
            if err:
                errors[name] = err
        return errors

    def run(
        self, jobs: Sequence[Job], sweep_dir: Path, hook: str | None, events: Events
    ) -> Iterator[dict[str, Any]]:
        ray = self.ray
        remote = ray.remote(_ray_run)
        queue = list(jobs)
        inflight: dict[Any, tuple[Job, float]] = {}
        used_cpu = used_gpu = 0.0
        cpu, gpu = self.capacity()
        checked = time.monotonic()
        while queue or inflight:
            if time.monotonic() - checked > 2.0:  # nodes may join or leave
                cpu, gpu = self.capacity()
                checked = time.monotonic()
            while queue:
                job = queue[0]
                if job.cpus > cpu or job.gpus > gpu:
                    queue.pop(0)
                    need = f"{job.cpus:g} CPU" + (f" and {job.gpus:g} GPU" if job.gpus else "")
                    yield _failed(
                        job.run,
                        f"the run needs {need} but the Ray cluster has {cpu:g} CPU / {gpu:g} GPU in all "
                        "(lower resources.cpus / set resources.gpus: 0, or add nodes)",
                    )
                    continue
                if inflight and (used_cpu + job.cpus > cpu + 1e-9 or used_gpu + job.gpus > gpu + 1e-9):
                    break
                queue.pop(0)
                submitted = time.time()
                ref = remote.options(
                    num_cpus=job.cpus, num_gpus=job.gpus, max_retries=job.retries, retry_exceptions=False
                ).remote(job, str(sweep_dir), hook, submitted)
                inflight[ref] = (job, submitted)
                used_cpu += job.cpus
                used_gpu += job.gpus
                events("start", job.run)
            if not inflight:  # every queued run was refused above
                continue
            done, _ = ray.wait(list(inflight), num_returns=1, timeout=0.5)
            now = time.time()
            for ref in done:
                job, submitted = inflight.pop(ref)
                used_cpu -= job.cpus
                used_gpu -= job.gpus
                try:
                    record = ray.get(ref)
                    record["received"] = time.time()
                except Exception as err:  # the worker died on every attempt, or the task was lost
                    first = str(err).strip().splitlines()[0] if str(err).strip() else ""
                    record = _failed(
                        job.run, f"{type(err).__name__} after {job.retries + 1} attempt(s): {first}"
                    )
                yield record
            for ref, (job, submitted) in list(inflight.items()):
                if job.timeout_s and now - submitted > job.timeout_s:
                    ray.cancel(ref, force=True)  # kills the worker; a cancelled task is not retried
                    inflight.pop(ref)
                    used_cpu -= job.cpus
                    used_gpu -= job.gpus
                    yield _failed(job.run, f"TimeoutError: run exceeded its timeout of {job.timeout_s:g} s")
