"""A SIGKILLed synth leaves its temporary mesh/texture folder behind; the next start removes it (#13)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from stereotrack.sources.synthetic.render import TMP_PREFIX, remove_stale_tmp_dirs


def test_stale_synth_tmp_dirs_of_dead_processes_are_removed(tmp_path: Path) -> None:
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    stale = tmp_path / f"{TMP_PREFIX}{int(dead.stdout)}-abc"
    alive = tmp_path / f"{TMP_PREFIX}{os.getpid()}-def"
    legacy_old, legacy_new = tmp_path / f"{TMP_PREFIX}x1y2", tmp_path / f"{TMP_PREFIX}z3w4"
    for d in (stale, alive, legacy_old, legacy_new):
        d.mkdir()
        (d / "mesh000.obj").write_text("v 0 0 0\n")
    day_ago = time.time() - 2 * 86400
    os.utime(legacy_old, (day_ago, day_ago))
    removed = remove_stale_tmp_dirs(str(tmp_path))
    assert sorted(removed) == sorted([stale, legacy_old])
    assert alive.is_dir() and legacy_new.is_dir() and not stale.exists()
