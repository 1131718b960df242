"""Synthetic recordings a sweep needs, rendered once into the sweep folder and shared by its runs.

A recording's folder name is derived from its full SynthConfig (readable prefix + hash), so runs that
differ only in tracker / refinement / evaluation share it, and a resumed sweep finds it again.
Rendering goes to a temporary folder renamed into place, under a lock file: concurrent workers on one
machine render it once; a worker on another node without the shared folder renders its own (same
config, same pixels).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def recording_name(synth: dict[str, Any]) -> str:
    from stereotrack.sources.synthetic import SynthConfig

    cfg = SynthConfig(**synth)
    digest = hashlib.sha1(json.dumps(cfg.to_dict(), sort_keys=True).encode()).hexdigest()[:8]
    w, h = cfg.resolution
    return f"{cfg.scenario}-{w}x{h}-f{cfg.frames}-s{cfg.seed}-{digest}"


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def ensure_recording(synth: dict[str, Any], root: str | Path) -> Path:
    """The recording of ``synth`` (SynthConfig options) under ``root``, rendered if not there yet."""
    from stereotrack.sources.synthetic import SynthConfig, render_recording

    root = Path(root)
    out = root / recording_name(synth)
    if (out / ".complete").is_file():
        return out
    with _locked(root / f".{out.name}.lock"):
        if (out / ".complete").is_file():
            return out
        tmp = root / f".{out.name}.tmp-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        render_recording(SynthConfig(**synth), tmp, progress=False, overwrite=True)
        (tmp / ".complete").write_text("")
        if out.is_symlink() or out.is_file():
            raise FileExistsError(f"{out} exists and is not a recording folder: remove it")
        if out.exists():  # an incomplete folder from an older run
            shutil.rmtree(out)
        os.replace(tmp, out)
    return out
