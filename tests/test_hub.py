"""Missing weights fail fast and say what to do: the cache first, the network once with a short limit."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

from stereotrack import hub


@pytest.fixture
def closed_port() -> int:
    """A local port nothing listens on: connections to it are refused at once."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def no_network(monkeypatch: pytest.MonkeyPatch, tmp_path, closed_port: int) -> None:
    """An empty cache, no offline flag, and a hub endpoint that cannot be reached."""
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    monkeypatch.delenv("TRANSFORMERS_OFFLINE", raising=False)
    monkeypatch.setenv("HF_ENDPOINT", f"http://127.0.0.1:{closed_port}")
    monkeypatch.setattr(hub, "is_cached", lambda model_id, filename="config.json": False)


def test_unreachable_hub_is_refused_within_two_seconds(no_network: None) -> None:
    t0 = time.perf_counter()
    with pytest.raises(hub.WeightsNotFoundError) as err:
        hub.check_hub_weights("org/model", what="SAM2 tracker", flag="--model", without="--tracker classical")
    assert time.perf_counter() - t0 < 2.0
    msg = str(err.value)
    assert "cannot be reached" in msg and "hf download org/model" in msg and "HF_HUB_OFFLINE=1" in msg
    assert "--model" in msg and "--tracker classical" in msg


def test_blackholed_name_lookup_is_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    """A DNS lookup that never answers (a robot on an isolated network) still fails within the limit."""

    def hang(*args: object, **kwargs: object) -> None:
        time.sleep(3)
        raise OSError("name lookup timed out")

    monkeypatch.setattr(socket, "create_connection", hang)
    t0 = time.perf_counter()
    assert hub.hub_reachable(timeout_s=0.3) is False
    assert time.perf_counter() - t0 < 1.0


def test_offline_flag_fails_without_touching_the_network(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(hub, "hub_reachable", lambda timeout_s=2.0: pytest.fail("network probed"))
    with pytest.raises(hub.WeightsNotFoundError, match="HF_HUB_OFFLINE/TRANSFORMERS_OFFLINE is set"):
        hub.check_hub_weights("org/not-cached-model", what="x", flag="--model", without="y")


def test_cached_weights_need_no_network(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(hub, "is_cached", lambda model_id, filename="config.json": True)
    monkeypatch.setattr(hub, "hub_reachable", lambda timeout_s=2.0: pytest.fail("network probed"))
    assert hub.check_hub_weights("org/model", what="x", flag="--model", without="y") is True


@pytest.mark.slow
def test_cli_sam2_without_weights_fails_fast_with_one_line(tmp_path, closed_port: int) -> None:
    """`run --tracker sam2` with an uncached model and no network: one line, well under the 30 s of retries."""
    env = {"HF_ENDPOINT": f"http://127.0.0.1:{closed_port}", "HF_HOME": str(tmp_path / "hf"), "PATH": ""}
    import os

    env = {**os.environ, **env}
    env.pop("HF_HUB_OFFLINE", None)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "stereotrack.cli",
            "run",
            "--source",
            "synth:apple",
            "--frames",
            "1",
            "--tracker",
            "sam2",
            "--model",
            "org/sam2-not-cached",
            "--box",
            "1:250,170,330,240",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    elapsed = time.perf_counter() - t0
    assert proc.returncode != 0
    err_lines = [line for line in proc.stderr.splitlines() if "error" in line.lower()]
    assert len(err_lines) == 1 and "hf download org/sam2-not-cached" in err_lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert elapsed < 25, elapsed  # start-up (torch import, scene) plus the 2 s probe, never the hub's retries
