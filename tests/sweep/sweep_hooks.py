"""Pre-run hooks for the sweep tests (spec key ``hook: sweep_hooks:NAME``); workers import them from
PYTHONPATH, so the tests put this folder on it before Ray starts."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

CRASH_SCENARIO = "apple"
CRASH_SEED = 1


def crash_once(run: Any, sweep_dir: Path) -> None:
    """Kill this worker process (no exception, no cleanup) the first time the apple/seed-1 run starts."""
    if run.overrides.get("scenario") == CRASH_SCENARIO and run.overrides.get("seed") == CRASH_SEED:
        marker = Path(sweep_dir) / "crashed-once"
        if not marker.exists():
            marker.write_text(str(os.getpid()))
            os._exit(17)


def fail_bottle(run: Any, sweep_dir: Path) -> None:
    if run.overrides.get("scenario") == "bottle":
        raise RuntimeError("bottle runs fail on purpose")


def slow(run: Any, sweep_dir: Path) -> None:
    """Make each run last long enough for the test to kill the driver between runs, or spread runs
    over the nodes of a cluster."""
    time.sleep(float(os.environ.get("SWEEP_TEST_SLEEP", "1.0")))


def hang_in_slow_study(run: Any, sweep_dir: Path) -> None:
    """Runs of the study named "slow" hang far past their timeout; the others run normally."""
    crash_once(run, sweep_dir)
    if run.study == "slow":
        time.sleep(600)
