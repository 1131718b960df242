"""Serial sweeps (--ray none, no Ray needed): results per run, --json, failures, resume after a killed driver."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from sweep_helpers import small_spec, worker_env

from stereotrack.eval.seg import evaluate_segmentation
from stereotrack.sweep.cli import main
from stereotrack.sweep.driver import run_sweep
from stereotrack.sweep.spec import fix_keys, parse_spec


def _write(tmp_path: Path, spec: dict) -> Path:
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


@pytest.mark.slow
def test_serial_sweep_writes_results_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec_path = _write(tmp_path, small_spec(hook="sweep_hooks:fail_bottle", seeds=(0,)))
    out = tmp_path / "sweep"
    code = main([str(spec_path), "--out", str(out), "--ray", "none", "--json", "--quiet"])
    captured = capsys.readouterr()
    assert code == 1  # the bottle run failed
    data = json.loads(captured.out)
    assert [r["overrides"] for r in data["runs"]] == [
        {"scenario": "apple", "seed": 0},
        {"scenario": "bottle", "seed": 0},
    ]
    ok, bad = data["runs"]
    assert ok["status"] == "ok" and bad["status"] == "failed"
    assert "bottle runs fail on purpose" in bad["error"] and bad["metrics"] == {}
    assert "FAILED" in captured.err and "bottle runs fail on purpose" in captured.err
    # the ok run's metrics are what eval seg says of its run folder against its recording
    record = json.loads((out / "runs" / ok["run_id"] / "result.json").read_text())
    expect = evaluate_segmentation(out / "runs" / ok["run_id"], record["recording"])["mean"]
    assert ok["metrics"]["iou"] == expect["iou"] and ok["metrics"]["biou"] == expect["biou"]
    assert ok["metrics"]["frames"] == 3 and ok["metrics"]["fps"] > 0
    table = data["table"][0]
    [apple] = [g for g in table["groups"] if g["key"] == {"scenario": "apple"}]
    assert apple["metrics"]["iou"]["mean"] == ok["metrics"]["iou"]
    assert (out / "tables" / "small.md").is_file() and (out / "summary.json").is_file()
    # each scene was rendered once into the sweep folder (before the runs, so the failed one's too)
    assert sorted(
        p.name.split("-")[0] for p in (out / "recordings").iterdir() if not p.name.startswith(".")
    ) == [
        "apple",
        "bottle",
    ]
    # an existing sweep folder is not silently reused
    code = main([str(spec_path), "--out", str(out), "--ray", "none", "--quiet"])
    assert code == 2 and "--resume" in capsys.readouterr().err  # bad input: exit 2


@pytest.mark.slow
def test_recordings_are_shared_between_runs(tmp_path: Path) -> None:
    raw = small_spec(seeds=(0,))
    raw["grid"] = {"scenario": ["apple"], "refine": ["none", "plane"]}
    raw["base"]["frames"] = 2
    raw["eval"] = ["seg"]
    result = run_sweep(parse_spec(raw), tmp_path / "s", ray="none", progress=False)
    assert [r["status"] for r in result["runs"]] == ["ok", "ok"]
    recs = [p for p in (tmp_path / "s" / "recordings").iterdir() if not p.name.startswith(".")]
    assert len(recs) == 1 and len(list((recs[0] / "left").iterdir())) == 2
    records = [json.loads(p.read_text()) for p in (tmp_path / "s" / "runs").glob("*/result.json")]
    assert {r["recording"] for r in records} == {str(recs[0])}


@pytest.mark.slow
def test_resume_after_killing_the_driver(tmp_path: Path) -> None:
    spec_path = _write(tmp_path, small_spec(hook="sweep_hooks:slow", seeds=(0, 1)))
    out = tmp_path / "sweep"
    env = {**worker_env(), "SWEEP_TEST_SLEEP": "1.5"}
    cmd = [
        sys.executable,
        "-m",
        "stereotrack.sweep",
        str(spec_path),
        "--out",
        str(out),
        "--ray",
        "none",
        "--quiet",
    ]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(out.glob("runs/*/result.json"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)  # the driver dies mid-sweep: no cleanup, no summary
    proc.wait()
    done = {p.parent.name: p.read_bytes() for p in out.glob("runs/*/result.json")}
    assert 2 <= len(done) < 4, f"the driver finished {len(done)} of 4 runs before it was killed"
    assert not (out / "summary.json").exists()

    os.environ["SWEEP_TEST_SLEEP"] = "0"
    try:
        spec = parse_spec(yaml.safe_load(spec_path.read_text()) | {"hook": None})
        result = run_sweep(spec, out, ray="none", resume=True, progress=False)
    finally:
        os.environ.pop("SWEEP_TEST_SLEEP")
    assert result["timing"]["skipped"] == len(done)
    assert [r["status"] for r in result["runs"]] == ["ok"] * 4
    for run_id, content in done.items():  # finished runs were not redone
        assert (out / "runs" / run_id / "result.json").read_bytes() == content
        assert len((out / "runs" / run_id / "attempts.log").read_text().splitlines()) == 1
    assert len(list(out.glob("runs/*/result.json"))) == 4


@pytest.mark.slow
def test_serial_path_never_imports_ray(tmp_path: Path) -> None:
    spec_path = _write(tmp_path, small_spec(seeds=(0,)) | {"eval": ["seg"]})
    code = (
        "import sys; from stereotrack.sweep.cli import main; "
        f"rc = main([{str(spec_path)!r}, '--out', {str(tmp_path / 's')!r}, '--ray', 'none', '--quiet']); "
        "print('RAY_IMPORTED' if 'ray' in sys.modules else 'NO_RAY'); sys.exit(rc)"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], env=worker_env(), capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "NO_RAY"


def test_ray_backend_without_ray_names_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # as if ray were not installed
    spec_path = _write(tmp_path, small_spec(seeds=(0,)))
    assert main([str(spec_path), "--out", str(tmp_path / "s"), "--ray", "local", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'stereotrack[ray]'" in err[0], err


@pytest.mark.slow
def test_serial_timeout_fails_only_that_run(tmp_path: Path) -> None:
    raw = small_spec(hook="sweep_hooks:hang_in_slow_study", seeds=(0,))
    raw["base"]["frames"] = 2
    raw["eval"] = ["seg"]
    raw["studies"] = {"slow": {"grid": {"scenario": ["apple"]}, "resources": {"timeout_s": 1}}, "main": {}}
    t0 = time.monotonic()
    result = run_sweep(parse_spec(raw), tmp_path / "s", ray="none", progress=False)
    assert time.monotonic() - t0 < 120
    status = {(r["study"], r["overrides"]["scenario"]): r["status"] for r in result["runs"]}
    assert status == {("slow", "apple"): "failed", ("main", "apple"): "ok", ("main", "bottle"): "ok"}
    assert "timeout of 1 s" in result["failed"][0]["error"]


def test_bad_spec_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    raw = small_spec()
    raw["base"]["refine"] = 3
    raw["grid"]["trackr"] = ["sam2"]
    path = _write(tmp_path, raw)
    assert main([str(path), "--out", str(tmp_path / "s"), "--ray", "none"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown run key 'trackr'" in err[0] and str(path) in err[0], err
    assert not (tmp_path / "s").exists()  # nothing ran


def test_out_in_a_missing_folder_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(tmp_path, small_spec(seeds=(0,)))
    assert main([str(path), "--out", str(tmp_path / "no" / "such" / "s"), "--ray", "none", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0] and "no" in err[0], err
    assert not (tmp_path / "no").exists()  # nothing created


def test_stereotrack_sweep_subcommand(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from stereotrack.cli import main as stereotrack_main

    raw = small_spec()
    path = _write(tmp_path, raw)
    assert stereotrack_main(["sweep", str(path), "--dry-run", "--set", "frames=2"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    expected = parse_spec(fix_keys(raw, {"frames": 2})).expand()
    assert [line.split()[1] for line in lines] == [r.run_id for r in expected]
    assert stereotrack_main(["sweep", str(tmp_path / "missing.yaml")]) == 2
    assert "sweep spec not found" in capsys.readouterr().err
