"""Every shell example in README.md, run as written (a changed flag breaks this test, not a user).

The examples run in order in one scratch folder (later ones use what earlier ones wrote, as a reader
would), with ``$STEREOTRACK_MAX_FRAMES`` capping frame counts, no display and no network. Examples that
need hardware, weights, ROS 2 or a cluster run to their error, which must be one clear line (exit
non-zero, no traceback). Set-up lines (pip, venv, scripts/*.sh, hf download) are checked by CI itself;
blocks fenced as ```` ```bash norun ```` are for other machines (a ROS 2 workspace, a Ray cluster).
The scratch folder links the repository's sweeps/ and benchmarks/, as a clone's root has them.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"

# Commands that cannot succeed here: a camera, model weights, ROS 2, a cluster, a user's own files.
NEEDS_OUTSIDE = (
    r"zed:",
    r"realsense:",
    r"uvc:",
    r"mono:\d",
    r"\.svo2?\b",
    r"--tracker sam2(?!.*--random-weights)",
    r"--text(?!.*--detector oracle)",
    r"^stereotrack ros2",
    r"--ray \d",
    r"--calib ",
    r"\b(take|rec|video)\.(mcap|bag|mkv|mp4|db3)\b",
    r"bag_dir/",
    r"--viewer (window|foxglove|rerun\+serve)",
    r"--device cuda",
)
SETUP = (
    "pip ",
    "python -m venv",
    "python3 -m venv",
    "scripts/",
    "./scripts/",
    "hf ",
    "ray start",
    "cd ",
    "git ",
)


def readme_commands(text: str) -> list[str]:
    """Shell commands of the README's ```bash blocks, continuation lines joined, comments dropped."""
    commands: list[str] = []
    for block in re.findall(r"```(?:bash|sh|shell)[ \t]*\n(.*?)```", text, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words:
                commands.append(shlex.join(words))
    return commands


def _outside(command: str) -> bool:
    return any(re.search(p, command) for p in NEEDS_OUTSIDE)


COMMANDS = [c for c in readme_commands(README.read_text()) if not c.startswith(SETUP)]


def test_readme_has_examples_and_the_two_setup_commands() -> None:
    text = README.read_text()
    assert len(COMMANDS) >= 10
    first_block = readme_commands(text)[:2]
    assert first_block == ["scripts/demo.sh", "scripts/test.sh"], first_block
    ci = (README.parent / ".ci/run").read_text()
    assert "scripts/test.sh" in ci  # CI runs the README's test command


@pytest.mark.slow
def test_every_readme_example_runs(tmp_path: Path) -> None:
    for name in ("sweeps", "benchmarks"):
        (tmp_path / name).symlink_to(README.parent / name)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(
        STEREOTRACK_MAX_FRAMES="2",
        HF_HUB_OFFLINE="1",
        MPLBACKEND="Agg",
        PATH=f"{Path(os.path.abspath(sys.executable)).parent}{os.pathsep}{env.get('PATH', '')}",
    )
    failures = []
    for command in COMMANDS:
        proc = subprocess.run(
            command, shell=True, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
        )
        err_lines = [line for line in proc.stderr.splitlines() if line.strip()]
        if "Traceback" in proc.stderr:
            failures.append(f"{command}\n  traceback:\n{proc.stderr[-2000:]}")
        elif _outside(command):
            errors = [line for line in err_lines if "error" in line.lower()]
            if proc.returncode == 0 or len(errors) != 1:
                failures.append(
                    f"{command}\n  expected one clear error, got rc={proc.returncode}: {err_lines[-3:]}"
                )
        elif proc.returncode != 0:
            failures.append(f"{command}\n  exit {proc.returncode}: {err_lines[-3:]}")
    assert not failures, "\n\n".join(failures)


@pytest.mark.slow
def test_readme_python_api_example_runs(tmp_path: Path) -> None:
    """The first Python example (the pipeline API, an object added mid-stream) runs and tracks both."""
    block = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)[0]
    script = tmp_path / "example.py"
    script.write_text(block)
    proc = subprocess.run(
        [os.path.abspath(sys.executable), str(script)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    last = [line.split()[:4] for line in proc.stdout.splitlines() if line[:1].isdigit()]
    final = [row for row in last if row[0] == last[-1][0]]
    assert {(row[1], row[2], row[3]) for row in final} == {("1", "apple", "True"), ("2", "banana", "True")}
