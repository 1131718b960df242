"""A synthetic scene starts without pybullet's build banner (it writes it to stderr at import)."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytest.importorskip("pybullet")


def test_no_pybullet_banner_on_either_stream() -> None:
    code = "from stereotrack.sources.synthetic.render import pybullet; pybullet(); print('ok')"
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    assert proc.stdout == "ok\n"
    assert "build time" not in proc.stderr, proc.stderr
