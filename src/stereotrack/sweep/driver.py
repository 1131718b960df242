"""The sweep driver: expand the spec, skip finished runs (resume), render the shared recordings, run
the rest on the chosen backend, write each run's record as it finishes, aggregate the tables.

Sweep folder::

    OUT/sweep.json                 the spec and its run ids
    OUT/recordings/NAME/           synthetic recordings, rendered once, shared by the runs
    OUT/runs/RUN_ID/result.json    one record per finished run (ok or failed): overrides, metrics, error
    OUT/runs/RUN_ID/masks/ ...     the run folder (results.jsonl, masks/, depth/ with eval depth)
    OUT/tables/STUDY.{md,csv,json,png}
    OUT/summary.json               every record and table (also what --json prints, less the details)
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from stereotrack.sweep.spec import RunSpec, SweepSpec


def _atomic_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, default=str))
    os.replace(tmp, path)


def read_record(out: Path, run: RunSpec) -> dict[str, Any] | None:
    path = out / "runs" / run.run_id / "result.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


class Progress:
    """A live bar on stderr: runs done / running / failed, with tqdm's rate and ETA."""

    def __init__(self, total: int, done: int, enabled: bool) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=total, initial=done, desc="sweep", unit="run", file=sys.stderr, disable=not enabled
        )
        self.started: set[str] = set()
        self.done = done
        self.failed = 0
        self._show()

    def _show(self) -> None:
        self.bar.set_postfix_str(f"running {len(self.started)}, failed {self.failed}", refresh=True)

    def event(self, kind: str, run: RunSpec) -> None:
        if kind == "start":
            self.started.add(run.run_id)
        self._show()

    def finished(self, record: dict[str, Any]) -> None:
        self.started.discard(record["run_id"])  # a run refused before it started was never counted
        self.failed += record.get("status") != "ok"
        self.done += 1
        self.bar.update(1)
        self._show()

    def close(self) -> None:
        self.bar.close()


def _jobs(runs: Sequence[RunSpec]) -> list[Any]:
    from stereotrack.sweep.backends import Job
    from stereotrack.sweep.overrides import pipeline_config, split_run, uses_model

    jobs = []
    for run in runs:
        res = run.resources
        gpus = res.gpus
        if gpus == "auto":
            plan = split_run(run.config, run.eval)
            pipe = {k: v for k, v in plan.pipeline.items() if k != "device"}
            needs = "aruco" not in run.eval or len(run.eval) > 1
            gpus = 1.0 if needs and uses_model(pipeline_config(pipe)) else 0.0
        jobs.append(Job(run, float(res.cpus), float(gpus), res.threads, res.timeout_s, res.retries))
    return jobs


def _prepare(
    out: Path, spec: SweepSpec, runs: list[RunSpec], resume: bool, overwrite: bool
) -> dict[str, dict]:
    if out.is_symlink() or out.is_file():
        raise FileExistsError(f"sweep folder {out} is a file or a link: choose another --out")
    finished = {}
    existing = [p for p in (out / "runs").glob("*/result.json")] if (out / "runs").is_dir() else []
    if existing and not (resume or overwrite):
        raise FileExistsError(
            f"{out} already holds {len(existing)} run result(s): pass --resume to finish that sweep, "
            "or --overwrite to run every run again"
        )
    if overwrite:
        for p in existing:
            p.unlink()
    elif resume:
        for run in runs:
            rec = read_record(out, run)
            if rec is not None and rec.get("status") == "ok":
                finished[run.run_id] = rec
    _atomic_json(
        out / "sweep.json",
        {"name": spec.name, "spec": spec.raw, "source": spec.source, "runs": [r.run_id for r in runs]},
    )
    return finished


def _synths(runs: Sequence[RunSpec]) -> dict[str, dict[str, Any]]:
    from stereotrack.sweep.overrides import split_run
    from stereotrack.sweep.recordings import recording_name

    out: dict[str, dict[str, Any]] = {}
    for run in runs:
        plan = split_run(run.config, run.eval)
        if plan.synth is not None:
            out.setdefault(recording_name(plan.synth), plan.synth)
    return out


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    ray: str = "local",
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    studies: Sequence[str] | None = None,
    num_cpus: int | None = None,
) -> dict[str, Any]:
    """Run ``spec`` into the sweep folder ``out``; ``ray``: "none" (serial, in-process), "local" (a
    local Ray started on demand) or a cluster address. Returns {"runs", "table", "failed", "timing"}."""
    from stereotrack.sweep.aggregate import write_tables

    t0 = time.perf_counter()
    out = Path(out)
    chosen = [s for s in spec.studies if not studies or s.name in studies]
    if studies and len(chosen) != len(set(studies)):
        known = [s.name for s in spec.studies]
        raise ValueError(f"--study {list(studies)}: unknown study; the spec has {known}")
    runs = [r for s in chosen for r in _expand(s)]
    finished = _prepare(out, spec, runs, resume, overwrite)
    todo = [r for r in runs if r.run_id not in finished]
    bar = Progress(len(runs), len(finished), progress)
    records: dict[str, dict[str, Any]] = dict(finished)
    timing: dict[str, Any] = {"backend": ray, "runs": len(runs), "skipped": len(finished)}
    session = None
    try:
        if ray != "none" and todo:
            from stereotrack.sweep.backends import RaySession

            session = RaySession(ray, num_cpus=num_cpus)
            timing["ray_start_s"] = session.start_s
            timing["nodes"] = len(session.nodes())
        synths = _synths(todo)
        t_render = time.perf_counter()
        if synths:
            if session is not None:
                errors = session.render(list(synths.values()), out / "recordings")
            else:
                from stereotrack.sweep.backends import render_serial

                errors = render_serial(list(synths.values()), out / "recordings")
        else:
            errors = {}
        timing["render_s"] = time.perf_counter() - t_render
        jobs = _jobs(todo)
        if errors:
            jobs = _fail_unrendered(jobs, errors, out, records, bar)
        t_runs = time.perf_counter()
        stream = (
            session.run(jobs, out, spec.hook, bar.event)
            if session is not None
            else _serial(jobs, out, spec.hook, bar.event)
        )
        for record in stream:
            t_write = time.perf_counter()
            _atomic_json(out / "runs" / record["run_id"] / "result.json", record)
            record["write_s"] = time.perf_counter() - t_write
            records[record["run_id"]] = record
            bar.finished(record)
        timing["runs_s"] = time.perf_counter() - t_runs
    finally:
        bar.close()
        if session is not None:
            session.close()
    t_agg = time.perf_counter()
    ordered = [records[r.run_id] for r in runs if r.run_id in records]
    tables = []
    for study in chosen:
        tables += write_tables(study, [r for r in ordered if r.get("study") == study.name], out / "tables")
    timing["aggregate_s"] = time.perf_counter() - t_agg
    timing["total_s"] = time.perf_counter() - t0
    failed = [r for r in ordered if r.get("status") != "ok"]
    result = {
        "name": spec.name,
        "out": str(out),
        "runs": [_public(r) for r in ordered],
        "table": tables,
        "failed": [
            {"run_id": r["run_id"], "overrides": r["overrides"], "error": r.get("error")} for r in failed
        ],
        "timing": timing,
    }
    _atomic_json(out / "summary.json", {**result, "records": ordered})
    return result


def _expand(study: Any) -> list[RunSpec]:
    from stereotrack.sweep.spec import expand_study

    return expand_study(study)


def _serial(jobs: list[Any], out: Path, hook: str | None, events: Any) -> Any:
    from stereotrack.sweep.backends import run_serial

    return run_serial(jobs, out, hook, events)


def _fail_unrendered(
    jobs: list[Any], errors: dict[str, str], out: Path, records: dict[str, dict[str, Any]], bar: Progress
) -> list[Any]:
    from stereotrack.sweep.backends import _failed
    from stereotrack.sweep.overrides import split_run
    from stereotrack.sweep.recordings import recording_name

    keep = []
    for job in jobs:
        plan = split_run(job.run.config, job.run.eval)
        name = recording_name(plan.synth) if plan.synth is not None else None
        if name in errors:
            record = _failed(job.run, f"rendering recording {name} failed: {errors[name]}")
            _atomic_json(out / "runs" / job.run.run_id / "result.json", record)
            records[job.run.run_id] = record
            bar.finished(record)
        else:
            keep.append(job)
    return keep


def _public(record: dict[str, Any]) -> dict[str, Any]:
    keys = (
        "run_id",
        "study",
        "overrides",
        "status",
        "metrics",
        "error",
        "attempt",
        "node",
        "threads",
        "duration_s",
    )
    out = {k: record.get(k) for k in keys if k in record}
    out["metrics"] = {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v)
        for k, v in record.get("metrics", {}).items()
    }
    return out
