"""Small sweep specs shared by the sweep tests (frames and images kept tiny)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
TIMING_KEYS = ("fps", "ms_")


def small_spec(hook: str | None = None, seeds: tuple[int, ...] = (0, 1), **extra: Any) -> dict[str, Any]:
    spec: dict[str, Any] = {
        "name": "small",
        "base": {"tracker": "classical", "frames": 3, "resolution": "320x180", "prompts": "gt"},
        "grid": {"scenario": ["apple", "bottle"], "seed": list(seeds)},
        "eval": ["seg", "depth", "timing"],
        "resources": {"cpus": 1, "retries": 1, "timeout_s": 300},
        "table": {"rows": ["scenario"], "metrics": ["iou", "biou", "depth_mae_mm"]},
    }
    if hook:
        spec["hook"] = hook
    spec.update(extra)
    return spec


def worker_env() -> dict[str, str]:
    """The environment Ray workers and CLI subprocesses need: this worktree's src and these hooks."""
    src = HERE.parents[1] / "src"
    path = os.pathsep.join([str(src), str(HERE), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path, "RAY_USAGE_STATS_ENABLED": "0"}


def quality(metrics: dict[str, Any]) -> dict[str, Any]:
    """The metrics that must not depend on where a run executed (timings do)."""
    return {k: v for k, v in metrics.items() if not k.startswith(TIMING_KEYS)}
