"""One run, in whichever process executes it (the driver for ``--ray none``, a Ray worker otherwise):
set the thread counts, get the recording, run the pipeline into the run folder, apply the evaluations.

Returns plain data (small: metrics and summaries, never images), so a Ray task ships little back.
"""

from __future__ import annotations

import importlib
import os
import socket
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from stereotrack.sweep.spec import RunSpec

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def set_threads(threads: int) -> None:
    """Cap this process' compute threads so parallel runs do not oversubscribe the cores."""
    for var in THREAD_VARS:
        os.environ[var] = str(threads)
    import cv2

    cv2.setNumThreads(threads)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


def threads_in_use() -> dict[str, int]:
    """The compute threads OpenCV (and torch, when a run imported it) use in this process now."""
    import cv2

    out = {"opencv": int(cv2.getNumThreads())}
    if "torch" in sys.modules:
        out["torch"] = int(sys.modules["torch"].get_num_threads())
    return out


def _node() -> str:
    ray = sys.modules.get("ray")
    if ray is not None and ray.is_initialized():
        try:
            return str(ray.get_runtime_context().get_node_id())
        except Exception:  # not inside a Ray worker
            pass
    return socket.gethostname()


def _call_hook(hook: str | None, run: RunSpec, sweep_dir: Path) -> None:
    if not hook:
        return
    module, _, attr = hook.partition(":")
    getattr(importlib.import_module(module), attr)(run, sweep_dir)


def _attempt(run_dir: Path) -> int:
    """Count this attempt in the run folder (a retried task after a crashed worker is attempt 2)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    log = run_dir / "attempts.log"
    with log.open("a") as fh:
        fh.write(f"{time.time():.3f} {socket.gethostname()} {os.getpid()}\n")
    return len(log.read_text().splitlines())


def _run_pipeline(
    config: Any, recording: Path, run_dir: Path, save_depth: bool, warmup: int
) -> dict[str, Any]:
    import cv2

    from stereotrack.config import to_dict
    from stereotrack.pipeline import Pipeline
    from stereotrack.sinks.recorder import RunRecorder

    # grabCut (classical tracker) draws from OpenCV's per-thread RNG: without a reseed a run's masks
    # would depend on which runs this process did before (serial and Ray would disagree).
    cv2.setRNGSeed(0)
    recorder = RunRecorder(run_dir, to_dict(config), save_depth=save_depth, overwrite=True)
    stages: dict[str, list[float]] = {}
    stamps: list[float] = []
    pipeline = Pipeline(config, sinks=[recorder])
    with pipeline:
        for result in pipeline:
            stamps.append(time.perf_counter())
            for k, v in result.timings_ms.items():
                stages.setdefault(k, []).append(float(v))
    frames = len(stamps)
    timed = np.diff(stamps[warmup:]) * 1e3 if frames > warmup + 1 else np.diff(stamps) * 1e3
    out: dict[str, Any] = {"frames": frames}
    if len(timed):
        out["fps"] = float(1e3 / np.mean(timed))
        out["ms_frame"] = float(np.mean(timed))
    for k, series in stages.items():
        if k != "capture":
            out[f"ms_{k}"] = float(np.mean(series[warmup:] if len(series) > warmup else series))
    return out


def _seg(run_dir: Path, recording: Path, opts: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    from stereotrack.eval.seg import evaluate_segmentation

    only = opts.get("only")
    r = evaluate_segmentation(
        run_dir,
        recording,
        frames=opts.get("frames"),
        dilation_ratio=float(opts.get("dilation_ratio", 0.02)),
        only=[only] if isinstance(only, (str, int)) else only,
        **({"match": opts["match"]} if "match" in opts else {}),
    )
    metrics = {k: r["mean"][k] for k in ("iou", "biou", "j_and_f")}
    metrics["seg_objects"] = len(r["per_object"])
    return metrics, {"per_object": r["per_object"], "frames": r["frames"]}


def _depth(run_dir: Path, recording: Path, opts: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    from stereotrack.eval.depth import evaluate_depth

    z_range = opts.get("z_range", (0.2, 1.0))
    r = evaluate_depth(
        run_dir, recording, z_range=tuple(z_range) if z_range else None, frames=opts.get("frames")
    )

    def mm(v: float | None) -> float | None:
        return None if v is None else 1e3 * float(v)

    objs = [o["mae_m"] for o in r["per_object"] if o.get("mae_m") is not None]
    metrics = {
        "depth_mae_mm": mm(r["overall"]["mae_m"]),
        "depth_rmse_mm": mm(r["overall"]["rmse_m"]),
        "depth_valid": r["overall"]["valid_fraction"],
        "depth_obj_mae_mm": mm(float(np.mean(objs))) if objs else None,
    }
    return metrics, {"overall": r["overall"], "per_object": r["per_object"]}


def _aruco(recording: Path, depth: str, opts: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    from stereotrack.eval.aruco import evaluate_aruco
    from stereotrack.sweep.overrides import EVAL_OPTIONS, aruco_config

    cfg = aruco_config({k: v for k, v in opts.items() if k not in EVAL_OPTIONS["aruco"]})
    r = evaluate_aruco(recording, cfg, depth=opts.get("depth", depth), frames=opts.get("frames"))
    rmse = r["overall"]["rmse_m"]
    metrics = {
        "aruco_rmse_mm": None if rmse is None else 1e3 * rmse,
        "aruco_points": r["overall"]["n"],
        "aruco_frames_detected": r["frames_with_detections"],
    }
    keep = {
        k: r[k]
        for k in (
            "bins",
            "fits",
            "overall",
            "frames",
            "frames_with_detections",
            "depth",
            "camera",
            "config",
            "warnings",
        )
    }
    return metrics, keep


def execute_run(
    run: RunSpec, sweep_dir: str | Path, threads: int | None = None, hook: str | None = None
) -> dict[str, Any]:
    """Run ``run`` and evaluate it; never raises for a failing run (status "failed" with the error)."""
    started = time.time()
    sweep_dir = Path(sweep_dir)
    run_dir = sweep_dir / "runs" / run.run_id
    record: dict[str, Any] = {
        "run_id": run.run_id,
        "study": run.study,
        "overrides": run.overrides,
        "status": "failed",
        "metrics": {},
        "error": None,
        "attempt": _attempt(run_dir),
        "node": _node(),
        "pid": os.getpid(),
        "started": started,
    }
    try:
        if threads:
            set_threads(threads)
            record["threads"] = threads
        _call_hook(hook, run, sweep_dir)
        record["metrics"], record["details"], record["recording"] = _evaluate(run, sweep_dir, run_dir)
        record["status"] = "ok"
        record["threads_used"] = threads_in_use()  # what the libraries ran with, checked after the run
    except Exception as err:
        record["error"] = f"{type(err).__name__}: {err}"
        record["traceback"] = traceback.format_exc()
    record["finished"] = time.time()
    record["duration_s"] = record["finished"] - started
    return record


def _evaluate(run: RunSpec, sweep_dir: Path, run_dir: Path) -> tuple[dict[str, Any], dict[str, Any], str]:
    from stereotrack.sources.recording import RecordingSource
    from stereotrack.sweep.overrides import (
        pipeline_config,
        prompt_specs,
        resolve_device,
        split_run,
        uses_model,
    )
    from stereotrack.sweep.recordings import ensure_recording

    plan = split_run(run.config, run.eval)
    if plan.synth is not None:
        recording = ensure_recording(plan.synth, sweep_dir / "recordings")
    else:
        recording = Path(plan.source)
    pipe = dict(plan.pipeline)
    if pipe.get("device") == "auto":  # torch is imported only for runs that use a model
        pipe["device"] = (
            resolve_device("auto") if uses_model(pipeline_config({**pipe, "device": "cpu"})) else "cpu"
        )
    metrics: dict[str, Any] = {}
    details: dict[str, Any] = {}
    if any(e in run.eval for e in ("seg", "depth", "timing")):
        first = RecordingSource(recording)[0] if plan.prompts == "gt" else None
        config = pipeline_config(
            {
                **pipe,
                "source": str(recording),
                "source_options": plan.source_options,
                "max_frames": plan.max_frames,
            }
        )
        from dataclasses import replace

        config = replace(config, prompts=prompt_specs(plan.prompts, plan.objects, first))
        warmup = int(plan.evals.get("timing", {}).get("warmup", 1))
        timing = _run_pipeline(config, recording, run_dir, "depth" in run.eval, warmup)
        if "timing" in run.eval:
            metrics.update(timing)
    for name in run.eval:
        opts = plan.evals.get(name, {})
        if name == "seg":
            m, d = _seg(run_dir, recording, opts)
        elif name == "depth":
            m, d = _depth(run_dir, recording, opts)
        elif name == "aruco":
            m, d = _aruco(recording, pipe.get("depth", "sgbm"), opts)
        else:
            continue
        metrics.update(m)
        details[name] = d
    return metrics, details, str(recording)
