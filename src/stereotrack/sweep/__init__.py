"""Evaluation and benchmark sweeps: a grid of pipeline runs x evaluations, serial or on Ray.

``load_spec(path)`` / ``parse_spec(dict)`` validate a spec, ``run_sweep(spec, out, ray="local")`` runs
it (``ray="none"``: serially in this process, no Ray needed; a cluster address: on that cluster) and
returns ``{"runs": [{"overrides", "status", "metrics", ...}], "table": [...], "failed": [...]}``.
Ray is imported only when a sweep runs on it (``pip install 'stereotrack[ray]'``).
"""

from stereotrack.sweep.driver import run_sweep
from stereotrack.sweep.spec import (
    Resources,
    RunSpec,
    SpecError,
    Study,
    SweepSpec,
    TableSpec,
    load_spec,
    parse_spec,
)

__all__ = [
    "Resources",
    "RunSpec",
    "SpecError",
    "Study",
    "SweepSpec",
    "TableSpec",
    "load_spec",
    "parse_spec",
    "run_sweep",
]
