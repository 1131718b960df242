"""Sweep specs: load and validate a YAML spec, expand its grid into runs.

A spec (see ``sweeps/*.yaml`` and README "Sweeps")::

    name: demo
    base: {tracker: classical, frames: 4, resolution: 320x180, prompts: gt}   # every run starts here
    grid: {scenario: [apple, bottle], seed: [0, 1]}     # runs = the product of these lists
    runs: [{refine: none}, {refine: plane}]             # optional: explicit overrides (x the grid)
    eval: [seg, depth, timing]                          # per run: seg, depth, aruco, timing
    resources: {cpus: 1, gpus: auto, timeout_s: 600, retries: 1}
    table: {rows: [scenario], columns: [refine], metrics: [iou, biou]}
    studies: {NAME: {...}}                              # optional: several sub-sweeps sharing the keys above

Keys of ``base`` / ``grid`` / ``runs`` are run keys (see :mod:`stereotrack.sweep.overrides`). Every run
is validated when the spec loads, so a typo fails before any work starts, naming the spec and the key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

EVALS = ("seg", "depth", "aruco", "timing")
"""Evaluations a run can apply (the ``eval`` list)."""

_SPEC_KEYS = {
    "name",
    "base",
    "grid",
    "runs",
    "eval",
    "resources",
    "table",
    "tables",
    "studies",
    "hook",
    "out",
}
_STUDY_KEYS = _SPEC_KEYS - {"name", "studies", "hook", "out"}


class SpecError(ValueError):
    """A spec that cannot run; the message names the spec file, the place and the fix."""


@dataclass(frozen=True)
class Resources:
    """What one run asks of the machine (Ray schedules by these) and how it is retried."""

    cpus: float = 1.0
    """CPU cores reserved per run (Ray's num_cpus)."""
    gpus: float | str = "auto"
    """GPUs per run; ``auto`` = 1 when the run uses a model (SAM2 tracker, or a text prompt with a
    model detector) and 0 otherwise."""
    threads: int | None = None
    """Threads each run may use (cv2.setNumThreads, torch.set_num_threads, OMP_NUM_THREADS);
    None = its CPUs (at least 1) on Ray, and every core for the serial path."""
    timeout_s: float | None = None
    """Wall-clock limit per run, s (None = none); a run past it is killed and marked failed."""
    retries: int = 1
    """Re-runs after a crashed worker (Ray). Exceptions in the run are not retried (they would recur)."""

    def __post_init__(self) -> None:
        if self.cpus <= 0:
            raise ValueError(f"resources.cpus must be > 0, got {self.cpus}")
        if self.gpus != "auto" and (not isinstance(self.gpus, (int, float)) or self.gpus < 0):
            raise ValueError(f"resources.gpus must be a number >= 0 or 'auto', got {self.gpus!r}")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"resources.threads must be >= 1, got {self.threads}")
        if self.timeout_s is not None and self.timeout_s <= 0:
            raise ValueError(f"resources.timeout_s must be > 0, got {self.timeout_s}")
        if self.retries < 0:
            raise ValueError(f"resources.retries must be >= 0, got {self.retries}")


@dataclass(frozen=True)
class TableSpec:
    """One aggregated table: groups by ``rows`` (x ``columns``), mean and spread of ``metrics``."""

    rows: tuple[str, ...] | None = None
    """Group-by axes, one table row per combination; None = every varying axis except ``seed``."""
    columns: tuple[str, ...] = ()
    """Axes spread into columns (e.g. ``resolution`` for the thesis' 720p/1080p columns)."""
    metrics: tuple[str, ...] | None = None
    """Metrics shown; None = every numeric metric the runs report."""
    name: str = ""
    """Suffix of the table's files (table-NAME.md); empty for a study's first table."""


@dataclass(frozen=True)
class Study:
    """One grid of runs with its evaluations (a spec has one, or several under ``studies``)."""

    name: str
    base: dict[str, Any]
    grid: dict[str, list[Any]]
    runs: tuple[dict[str, Any], ...]
    eval: tuple[str, ...]
    resources: Resources
    tables: tuple[TableSpec, ...]

    @property
    def axes(self) -> list[str]:
        """The keys that vary between runs, in spec order (grid first, then explicit runs' keys)."""
        out = list(self.grid)
        for r in self.runs:
            out += [k for k in r if k not in out]
        return out


@dataclass(frozen=True)
class RunSpec:
    """One run: its overrides, the full merged run keys, what to evaluate and what it needs."""

    run_id: str
    """Stable id (readable slug + hash of study, run keys and evaluations): the run's folder name;
    --resume keys on it."""
    study: str
    overrides: dict[str, Any]
    """What this run sets over ``base`` (the grid point and explicit run)."""
    config: dict[str, Any]
    """``base`` merged with ``overrides``: the run keys the worker applies."""
    eval: tuple[str, ...]
    resources: Resources


@dataclass(frozen=True)
class SweepSpec:
    """A loaded, validated spec."""

    name: str
    studies: tuple[Study, ...]
    hook: str | None = None
    """``module:function`` called in the worker before each run with (run, sweep_dir) (tests, site setup)."""
    out: str | None = None
    """Default sweep folder."""
    source: str = "<dict>"
    """Where the spec came from (for messages)."""
    raw: dict[str, Any] = field(default_factory=dict)

    def expand(self) -> list[RunSpec]:
        return [run for study in self.studies for run in expand_study(study)]


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=str, separators=(",", ":"))


def _slug(overrides: dict[str, Any]) -> str:
    parts = []
    for k, v in overrides.items():
        text = _canonical(v).strip('"') if not isinstance(v, str) else v
        parts.append(re.sub(r"[^A-Za-z0-9.]+", "-", f"{k.split('.')[-1]}-{text}" if len(text) < 3 else text))
    slug = "_".join(p.strip("-") for p in parts)[:60].strip("_-")
    return slug or "run"


def run_id(study: str, overrides: dict[str, Any], config: dict[str, Any], evals: tuple[str, ...]) -> str:
    """Readable slug of the overrides + a hash of everything that determines the run's result (study,
    merged run keys, evaluations): --resume never reuses a result computed under other settings."""
    digest = hashlib.sha1(_canonical([study, config, list(evals)]).encode()).hexdigest()[:8]
    return f"{_slug(overrides)}-{digest}"


def expand_study(study: Study) -> list[RunSpec]:
    """Runs = product of the grid's lists, each combined with every explicit run (or just one of them)."""
    keys = list(study.grid)
    points = [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*study.grid.values())]
    explicit: list[dict[str, Any]] = list(study.runs) or [{}]
    out = []
    seen: set[str] = set()
    for point in points:
        for extra in explicit:
            overrides = {**point, **extra}
            config = {**study.base, **overrides}
            rid = run_id(study.name, overrides, config, study.eval)
            if rid in seen:
                continue
            seen.add(rid)
            out.append(RunSpec(rid, study.name, overrides, config, study.eval, study.resources))
    return out


def _mapping(value: Any, where: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise SpecError(f"{where}: expected a mapping, got {type(value).__name__}")
    return {str(k): v for k, v in value.items()}


def _tables(raw: dict[str, Any], where: str) -> tuple[TableSpec, ...]:
    items = raw.get("tables")
    if items is None:
        items = [raw["table"]] if raw.get("table") is not None else [{}]
    if not isinstance(items, list):
        raise SpecError(f"{where}.tables: expected a list of tables")
    known = {f.name for f in fields(TableSpec)}
    out = []
    for k, item in enumerate(items):
        item = _mapping(item, f"{where}.tables[{k}]")
        unknown = sorted(set(item) - known)
        if unknown:
            raise SpecError(f"{where}.table: unknown key(s) {unknown}; known: {sorted(known)}")

        def axes(v: Any) -> tuple[str, ...] | None:
            return None if v is None else tuple([v] if isinstance(v, str) else [str(a) for a in v])

        out.append(
            TableSpec(
                rows=axes(item.get("rows")),
                columns=axes(item.get("columns")) or (),
                metrics=axes(item.get("metrics")),
                name=str(item.get("name") or (f"{k + 1}" if k else "")),
            )
        )
    return tuple(out)


def _study(name: str, raw: dict[str, Any], where: str) -> Study:
    unknown = sorted(set(raw) - _STUDY_KEYS)
    if unknown:
        raise SpecError(f"{where}: unknown key(s) {unknown}; known: {sorted(_STUDY_KEYS)}")
    grid = _mapping(raw.get("grid"), f"{where}.grid")
    for k, values in grid.items():
        if not isinstance(values, list) or not values:
            raise SpecError(f"{where}.grid.{k}: expected a non-empty list of values, got {values!r}")
    runs = raw.get("runs") or []
    if not isinstance(runs, list):
        raise SpecError(f"{where}.runs: expected a list of override mappings")
    runs = [_mapping(r, f"{where}.runs[{i}]") for i, r in enumerate(runs)]
    evals = raw.get("eval") or []
    evals = [evals] if isinstance(evals, str) else evals
    bad = [e for e in evals if e not in EVALS]
    if bad or not isinstance(evals, list):
        raise SpecError(f"{where}.eval: unknown evaluation(s) {bad}; choose from {list(EVALS)}")
    if not evals:
        raise SpecError(f"{where}.eval: give at least one of {list(EVALS)} (what each run measures)")
    res = _mapping(raw.get("resources"), f"{where}.resources")
    known = {f.name for f in fields(Resources)}
    if set(res) - known:
        raise SpecError(
            f"{where}.resources: unknown key(s) {sorted(set(res) - known)}; known: {sorted(known)}"
        )
    try:
        resources = Resources(**res)
    except (TypeError, ValueError) as err:
        raise SpecError(f"{where}: {err}") from err
    return Study(
        name=name,
        base=_mapping(raw.get("base"), f"{where}.base"),
        grid=grid,
        runs=tuple(runs),
        eval=tuple(dict.fromkeys(evals)),
        resources=resources,
        tables=_tables(raw, where),
    )


def parse_spec(raw: Any, source: str = "<dict>") -> SweepSpec:
    """Validate plain spec data (a loaded YAML) and check every run's keys; raises SpecError."""
    from stereotrack.sweep.overrides import check_run

    if not isinstance(raw, dict):
        raise SpecError(f"{source}: a sweep spec is a mapping (name, base, grid, eval, ...)")
    unknown = sorted(set(raw) - _SPEC_KEYS)
    if unknown:
        raise SpecError(f"{source}: unknown key(s) {unknown}; known: {sorted(_SPEC_KEYS)}")
    name = str(raw.get("name") or (Path(source).stem if source != "<dict>" else "sweep"))
    shared = {k: v for k, v in raw.items() if k in _STUDY_KEYS}
    studies_raw = _mapping(raw.get("studies"), f"{source}.studies")
    if studies_raw:
        studies = []
        for sname, sraw in studies_raw.items():
            sraw = _mapping(sraw, f"{source}.studies.{sname}")
            merged = {**shared, **sraw}
            # base and resources merge key by key, so a study changes only what it names
            for key in ("base", "resources"):
                merged[key] = {
                    **_mapping(shared.get(key), f"{source}.{key}"),
                    **_mapping(sraw.get(key), f"{source}.studies.{sname}.{key}"),
                }
            studies.append(_study(sname, merged, f"{source}.studies.{sname}"))
    else:
        studies = [_study(name, shared, source)]
    hook = raw.get("hook")
    if hook is not None and (not isinstance(hook, str) or ":" not in hook):
        raise SpecError(f"{source}.hook: expected 'module:function', got {hook!r}")
    spec = SweepSpec(name, tuple(studies), hook, raw.get("out"), source, dict(raw))
    runs = spec.expand()
    if not runs:
        raise SpecError(f"{source}: the spec expands to no runs")
    for run in runs:
        try:
            check_run(run)
        except (ValueError, TypeError, KeyError) as err:
            raise SpecError(f"{source}: study {run.study!r}, run {run.overrides}: {err}") from err
    return spec


def fix_keys(raw: dict[str, Any], fixed: dict[str, Any]) -> dict[str, Any]:
    """``raw`` with run keys ``fixed`` in every run: set in each base, dropped from grids and runs
    (``--set frames=2`` for a quick pass over a shipped spec)."""

    def fix(study: dict[str, Any], top: bool = False) -> dict[str, Any]:
        study = dict(study)
        if top or isinstance(study.get("base"), dict):
            study["base"] = {**(study.get("base") or {}), **fixed}
        if isinstance(study.get("grid"), dict):
            study["grid"] = {k: v for k, v in study["grid"].items() if k not in fixed}
        if isinstance(study.get("runs"), list):
            study["runs"] = [
                {k: v for k, v in r.items() if k not in fixed} if isinstance(r, dict) else r
                for r in study["runs"]
            ]
        return study

    out = fix(raw, top=True)
    if isinstance(raw.get("studies"), dict):
        out["studies"] = {n: fix(s) if isinstance(s, dict) else s for n, s in raw["studies"].items()}
    return out


def load_spec(path: str | Path, fixed: dict[str, Any] | None = None) -> SweepSpec:
    """Load ``path`` (YAML); ``fixed``: run keys set in every run (see :func:`fix_keys`)."""
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"sweep spec not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise SpecError(f"{path}: not valid YAML: {err}".splitlines()[0]) from err
    if fixed and isinstance(raw, dict):
        raw = fix_keys(raw, fixed)
    return parse_spec(raw, str(path))
