"""Sweeps on Ray: same metrics as serial, a crashed worker retried, a two-node cluster on this machine."""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sweep_helpers import quality, small_spec, worker_env

from stereotrack.sweep.driver import run_sweep
from stereotrack.sweep.spec import parse_spec

ray = pytest.importorskip("ray", reason="Ray is not installed: pip install 'stereotrack[ray]'")

pytestmark = pytest.mark.slow


@pytest.fixture
def ray_env(monkeypatch: pytest.MonkeyPatch) -> None:
    """Workers inherit the driver's environment: this worktree's src and the test hooks on PYTHONPATH."""
    for k, v in worker_env().items():
        if os.environ.get(k) != v:
            monkeypatch.setenv(k, v)


def _with_slow_study(spec: dict) -> dict:
    """The spec as study "main", plus a study "slow" of one run with a 3 s timeout."""
    main = {k: spec.pop(k) for k in ("grid", "table")}
    spec["studies"] = {
        "main": main,
        "slow": {"grid": {"scenario": ["apple"]}, "resources": {"timeout_s": 3, "retries": 1}},
    }
    return spec


def test_local_ray_matches_serial_and_survives_a_killed_worker(tmp_path: Path, ray_env: None) -> None:
    serial = run_sweep(
        parse_spec(_with_slow_study(small_spec())), tmp_path / "serial", ray="none", progress=False
    )
    # The same runs on a local Ray. The apple/seed-1 run kills its own worker process on its first
    # attempt; the run of study "slow" hangs until its 3 s timeout kills it.
    spec = parse_spec(_with_slow_study(small_spec(hook="sweep_hooks:hang_in_slow_study")))
    t0 = time.monotonic()
    local = run_sweep(spec, tmp_path / "ray", ray="local", progress=False, num_cpus=2)
    assert time.monotonic() - t0 < 300
    assert (tmp_path / "ray" / "crashed-once").is_file()  # the crash happened
    [hung] = [r for r in local["runs"] if r["study"] == "slow"]
    assert hung["status"] == "failed" and "timeout of 3 s" in hung["error"]
    assert [f["run_id"] for f in local["failed"]] == [hung["run_id"]]
    main_serial = [r for r in serial["runs"] if r["study"] == "main"]
    main_local = [r for r in local["runs"] if r["study"] == "main"]
    assert [r["status"] for r in main_local] == ["ok"] * 4, local["failed"]
    assert [r["run_id"] for r in main_local] == [r["run_id"] for r in main_serial]
    for a, b in zip(main_serial, main_local, strict=True):
        assert quality(a["metrics"]) == quality(b["metrics"]), a["overrides"]
        assert set(a["metrics"]) == set(b["metrics"])
        crashed = b["overrides"] == {"scenario": "apple", "seed": 1}
        assert b["attempt"] == (2 if crashed else 1), b["overrides"]
        assert b["threads"] == 1 and a["threads"] == (os.cpu_count() or 1)
    assert local["timing"]["ray_start_s"] > 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def _ray_node(args: list[str], env: dict[str, str]) -> Iterator[subprocess.Popen]:
    """`ray start ... --block` in its own process group; stopped (that group only) on exit."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "ray.scripts.scripts", "start", "--block", *args],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


_PROBE = """
import sys, time, ray
address, count, deadline = sys.argv[1], int(sys.argv[2]), time.monotonic() + float(sys.argv[3])
alive = 0
while time.monotonic() < deadline:
    try:
        if not ray.is_initialized():
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        alive = sum(n["Alive"] for n in ray.nodes())
        if alive == count:
            break
    except ConnectionError:
        pass
    time.sleep(0.5)
print(alive)
"""


def _wait_for_nodes(address: str, env: dict[str, str], count: int, timeout: float = 120) -> None:
    """Wait until the cluster shows ``count`` live nodes (a subprocess: Ray reads its auth token once
    per process, and this one must not stay connected)."""
    r = subprocess.run(
        [sys.executable, "-c", _PROBE, address, str(count), str(timeout)],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout + 60,
    )
    alive = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else "?"
    assert alive == str(count), f"the Ray cluster at {address} showed {alive} live nodes: {r.stderr[-1500:]}"


def test_two_node_cluster_on_this_machine(tmp_path: Path) -> None:
    port = _free_port()
    address = f"127.0.0.1:{port}"
    temp = Path("/tmp") / f"st-ray-{secrets.token_hex(3)}"  # short: Ray's socket paths have a length limit
    env = {
        **worker_env(),
        "RAY_AUTH_MODE": "token",
        "RAY_AUTH_TOKEN": secrets.token_hex(32),  # this cluster's own token, for its nodes and the driver
        "SWEEP_TEST_SLEEP": "2.0",
    }
    head = [
        "--head",
        "--node-ip-address",
        "127.0.0.1",
        "--port",
        str(port),
        "--num-cpus",
        "1",
        "--include-dashboard",
        "false",
        "--disable-usage-stats",
        "--temp-dir",
        str(temp),
    ]
    worker = ["--address", address, "--node-ip-address", "127.0.0.1", "--num-cpus", "1"]
    spec = small_spec(hook="sweep_hooks:slow")
    spec["base"]["frames"] = 2
    spec["eval"] = ["seg"]
    spec_path = tmp_path / "spec.yaml"
    spec_path.write_text(json.dumps(spec))
    with _ray_node(head, env), _ray_node(worker, env):  # the worker node retries until the head is up
        _wait_for_nodes(address, env, 2)
        cmd = [
            sys.executable,
            "-m",
            "stereotrack.sweep",
            str(spec_path),
            "--out",
            str(tmp_path / "s"),
            "--ray",
            address,
            "--json",
            "--quiet",
        ]
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    data = json.loads(r.stdout)
    assert [x["status"] for x in data["runs"]] == ["ok"] * 4
    assert data["timing"]["nodes"] == 2
    nodes = {x["node"] for x in data["runs"]}
    assert len(nodes) == 2, f"runs ran on {nodes}"


def _pid() -> int:
    time.sleep(0.5)  # both tasks at once: two workers
    return os.getpid()


def _listeners(pids: list[int]) -> list[tuple[int, str, str, int]]:
    import psutil

    out = []
    for pid in pids:
        with contextlib.suppress(psutil.Error):
            proc = psutil.Process(pid)
            out += [
                (pid, proc.name(), c.laddr.ip, c.laddr.port)
                for c in proc.net_connections(kind="inet")
                if c.status == psutil.CONN_LISTEN
            ]
    return out


def test_local_ray_listens_on_loopback_only(ray_env: None) -> None:
    """--ray local: the GCS, the raylet (node and object manager), the runtime-env agent, the driver's
    and every worker's gRPC server listen on 127.0.0.1, none on 0.0.0.0 / :: / the machine's address."""
    import ipaddress

    import psutil

    from stereotrack.sweep.backends import RaySession

    session = RaySession("local", num_cpus=2)
    try:
        pids = ray.get([ray.remote(num_cpus=1)(_pid).remote() for _ in range(2)])  # two live workers
        me = psutil.Process()
        found = _listeners([me.pid, *(p.pid for p in me.children(recursive=True))])
    finally:
        session.close()
    names = {name for _, name, _, _ in found}
    assert {"gcs_server", "raylet"} <= names and len(found) >= 5, found
    assert set(pids) <= {pid for pid, *_ in found}, (pids, found)  # the workers' own servers were seen
    for _, name, ip, port in found:
        addr = ipaddress.ip_address(ip)
        mapped = getattr(addr, "ipv4_mapped", None)
        assert (mapped or addr).is_loopback, f"{name} listens on {ip}:{port}, not on loopback"
