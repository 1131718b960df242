"""Property-based bad-input suite (hypothesis): generated camera.yaml files, frames.jsonl / objects.json /
meta.json contents, numeric CLI flags and prompts go through the real entry point
(``stereotrack.cli.main``). Every input either works (checked against what was written) or is refused
with a non-zero exit and one line naming it; nothing raises out of ``main`` (a traceback).

Settings: 30 fixed (derandomized) examples per test in CI, well under a minute in all;
``STEREOTRACK_HYPOTHESIS=slow`` runs 300 random ones per test.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline_helpers import CAM, write_recording
from stereotrack.cli import main
from stereotrack.sources.recording import RecordingSource

# Per-test settings (not a global profile: other modules' hypothesis tests keep theirs).
_SLOW = os.environ.get("STEREOTRACK_HYPOTHESIS", "ci") == "slow"
PROFILE = settings(
    max_examples=300 if _SLOW else 30,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=not _SLOW,  # CI: the same examples every run
)

N_FRAMES = 3
_BASE: Path | None = None


def _base() -> Path:
    global _BASE
    if _BASE is None:
        _BASE = write_recording(Path(tempfile.mkdtemp(prefix="stereotrack-hyp-")) / "rec", N_FRAMES)
    return _BASE


@contextlib.contextmanager
def fresh_recording() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="stereotrack-hyp-") as tmp:
        rec = Path(tmp) / "rec"
        shutil.copytree(_base(), rec)
        yield rec


def run_cli(*argv: str) -> tuple[int, str]:
    """main(argv) -> (exit code, stderr); an exception escaping main fails the test (a traceback)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(list(argv))
        except SystemExit as exit_:  # argparse refusing a flag: usage line + one error line, exit 2
            rc = int(exit_.code or 0)
    text = err.getvalue()
    assert "Traceback" not in text, text
    return rc, text


def assert_refused(rc: int, stderr: str, *names: str) -> None:
    lines = [ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith("usage:")]
    assert rc in (1, 2), (rc, stderr)
    assert len(lines) >= 1 and any(n in lines[-1] for n in names), (names, stderr)


def record_copy(rec: Path, *extra: str) -> tuple[int, str, Path]:
    out = rec.parent / "copy"
    rc, err = run_cli("record", "--source", str(rec), "--out", str(out), *extra)
    return rc, err, out


# ---- camera.yaml --------------------------------------------------------------------------------------
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**6), 10**6),
    st.sampled_from([0, 1, 160, 120, 100.0, 0.1, 0.001, -1.0, 79.5, 59.5]),
)
JUNK = st.one_of(st.none(), st.booleans(), st.text(max_size=5), st.lists(st.integers(), max_size=2))
FIELDS = ("fx", "fy", "cx", "cy", "baseline_m", "width", "height", "doffs", "depth_scale")


def camera_valid(cam: dict[str, Any]) -> bool:
    """Independent statement of what a usable camera.yaml is for a 160x120 recording."""

    def num(k: str) -> float | None:
        v = cam.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            return None
        return float(v)

    vals = {k: num(k) for k in FIELDS}
    if any(vals[k] is None for k in FIELDS if k in cam or k not in ("doffs", "depth_scale")):
        return False
    w, h = vals["width"], vals["height"]
    fx, fy, cx, cy, b = (vals[k] for k in ("fx", "fy", "cx", "cy", "baseline_m"))
    doffs = vals["doffs"] if "doffs" in cam else 0.0
    scale = vals["depth_scale"] if "depth_scale" in cam else 0.001
    assert None not in (w, h, fx, fy, cx, cy, b, doffs, scale)
    return bool(
        (w, h) == (CAM.width, CAM.height)
        and 0 < fx <= 100 * w  # type: ignore[operator]
        and 0 < fy <= 100 * h  # type: ignore[operator]
        and 0 < b <= 10  # type: ignore[operator]
        and -0.5 <= cx <= w - 0.5  # type: ignore[operator]
        and -0.5 <= cy <= h - 0.5  # type: ignore[operator]
        and abs(doffs) < w  # type: ignore[arg-type]
        and 0 < scale <= 1  # type: ignore[operator]
    )


@st.composite
def camera_dicts(draw: st.DrawFn) -> dict[str, Any]:
    good = {**CAM.to_dict(), "depth_scale": 0.001}
    cam = dict(good)
    for k in draw(st.lists(st.sampled_from(FIELDS), max_size=3, unique=True)):
        choice = draw(st.sampled_from(["number", "junk", "drop"]))
        if choice == "drop":
            cam.pop(k)
        else:
            cam[k] = draw(NUMBERS if choice == "number" else JUNK)
    return cam


@pytest.mark.slow
@PROFILE
@given(camera_dicts())
def test_camera_yaml(cam: dict[str, Any]) -> None:
    with fresh_recording() as rec:
        (rec / "camera.yaml").write_text(yaml.safe_dump(cam))
        rc, err, out = record_copy(rec)
        if camera_valid(cam):
            assert rc == 0, err
            got = yaml.safe_load((out / "camera.yaml").read_text())
            for k in FIELDS:
                if k in cam and k != "depth_scale":  # the copy re-encodes depth in its own (mm) units
                    assert got[k] == pytest.approx(cam[k])
            assert RecordingSource(rec).depth_scale == pytest.approx(cam.get("depth_scale", 0.001))
        else:
            assert_refused(rc, err, "camera.yaml")


def test_camera_yaml_that_is_not_yaml_is_named() -> None:
    with fresh_recording() as rec:
        for text in ("fx: [1, 2", "- 1\n- 2\n", "fx: 1\n\tfy: 2", "\x00\x01"):
            (rec / "camera.yaml").write_text(text)
            rc, err, _ = record_copy(rec)
            assert_refused(rc, err, "camera.yaml")


# ---- frames.jsonl ---------------------------------------------------------------------------------------
INDEX = st.one_of(st.integers(-2, N_FRAMES + 1), st.floats(allow_nan=True), JUNK)
TIMESTAMP = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 5), JUNK)
LINE = st.one_of(
    st.fixed_dictionaries({"index": INDEX}, optional={"timestamp": TIMESTAMP}),
    st.fixed_dictionaries({}, optional={"timestamp": TIMESTAMP, "idx": st.integers(0, 2)}),
    JUNK,
    st.integers(),
)


def lines_valid(lines: list[Any]) -> bool:
    seen = set()
    for rec in lines:
        if not isinstance(rec, dict):
            return False
        i = rec.get("index")
        if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < N_FRAMES or i in seen:
            return False
        seen.add(i)
        ts = rec.get("timestamp", 0.0)
        if isinstance(ts, bool) or not isinstance(ts, (int, float)) or not math.isfinite(ts):
            return False
    return bool(lines)


@pytest.mark.slow
@PROFILE
@given(st.lists(LINE, max_size=5), st.booleans())
def test_frames_jsonl(lines: list[Any], torn_tail: bool) -> None:
    with fresh_recording() as rec:
        text = "".join(json.dumps(x) + "\n" for x in lines)
        if torn_tail:  # what a crash mid-write leaves: tolerated, with a warning
            text += '{"index": 0, "time'
        (rec / "frames.jsonl").write_text(text)
        rc, err, out = record_copy(rec)
        if lines_valid(lines):
            assert rc == 0, err
            assert len(RecordingSource(out)) == len(lines)
        else:
            assert_refused(rc, err, "frames.jsonl", "no frames")


# ---- gt/objects.json and meta.json ---------------------------------------------------------------------
JSON = st.recursive(
    st.one_of(
        st.none(), st.booleans(), st.integers(-70000, 70000), st.floats(allow_nan=False), st.text(max_size=4)
    ),
    lambda children: st.one_of(
        st.lists(children, max_size=3), st.dictionaries(st.text(max_size=6), children, max_size=3)
    ),
    max_leaves=8,
)
OBJECT_KEYS = st.one_of(
    st.integers(-2, 70000).map(str), st.sampled_from(["1", "7", "65535", "65536", "0", "01", "x", " 3"])
)
OBJECTS = st.one_of(
    st.dictionaries(
        OBJECT_KEYS, st.one_of(st.text(max_size=5), st.fixed_dictionaries({"label": JSON})), max_size=3
    ),
    JSON,
)


def objects_valid(data: Any) -> bool:
    if not isinstance(data, dict):
        return False
    for k, v in data.items():
        key = k.strip()
        if not (re.fullmatch(r"[1-9][0-9]*", key) and int(key) <= 65535):
            return False
        label = v.get("label", "") if isinstance(v, dict) else v
        if not isinstance(label, str):
            return False
    return True


@pytest.mark.slow
@PROFILE
@given(OBJECTS)
def test_objects_json(data: Any) -> None:
    with fresh_recording() as rec:
        (rec / "gt/objects.json").write_text(json.dumps(data))
        rc, err, _ = record_copy(rec, "--frames", "1")
        if objects_valid(data):
            assert rc == 0, err
            want = {
                int(k.strip()): (v.get("label", "") if isinstance(v, dict) else v) for k, v in data.items()
            }
            assert RecordingSource(rec).labels == want
        else:
            assert_refused(rc, err, "objects.json")


POSE = st.one_of(
    st.just(np.eye(4).tolist()),
    st.lists(
        st.lists(st.floats(allow_nan=True, allow_infinity=False), min_size=4, max_size=4),
        min_size=3,
        max_size=5,
    ),
    JSON,
)
META = st.one_of(
    st.fixed_dictionaries(
        {},
        optional={
            "scene": JSON,
            "T_world_cam": st.dictionaries(st.sampled_from(["0", "1", "x", "-1"]), POSE, max_size=2),
        },
    ),
    JSON,
)


def meta_valid(meta: Any) -> bool:
    if not isinstance(meta, dict):
        return False
    poses = meta.get("T_world_cam", {})
    if not isinstance(poses, dict):
        return False
    for k, v in poses.items():
        if not k.isdigit():
            return False
        arr = np.asarray(v, dtype=object)
        if arr.shape != (4, 4) or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in arr.ravel()
        ):
            return False
    return True


@pytest.mark.slow
@PROFILE
@given(META)
def test_meta_json(meta: Any) -> None:
    with fresh_recording() as rec:
        (rec / "meta.json").write_text(json.dumps(meta))
        rc, err, _ = record_copy(rec, "--frames", "1")
        if meta_valid(meta):
            assert rc == 0, err
            src = RecordingSource(rec)
            for k, v in meta.get("T_world_cam", {}).items():
                np.testing.assert_allclose(src.pose(int(k)), v)
        else:
            assert_refused(rc, err, "meta.json")


# ---- numeric CLI flags ---------------------------------------------------------------------------------
FLOAT_TEXT = st.one_of(
    st.sampled_from(["nan", "NaN", "inf", "-inf", "0", "-1", "1e309", "", "x", "1,2", "0.5"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)


@PROFILE
@given(FLOAT_TEXT)
def test_record_seconds_flag(value: str) -> None:
    with fresh_recording() as rec:
        rc, err, _ = record_copy(rec, f"--seconds={value}")
        try:
            ok = math.isfinite(float(value)) and float(value) > 0
        except ValueError:
            ok = False
        if ok:
            assert rc == 0, err
        else:
            assert_refused(rc, err, "seconds")


@PROFILE
@given(st.integers(-5, 5))
def test_record_frames_flag(n: int) -> None:
    with fresh_recording() as rec:
        rc, err, out = record_copy(rec, "--frames", str(n))
        if n >= 1:
            assert rc == 0, err
            assert len(RecordingSource(out)) == min(n, N_FRAMES)
        else:
            assert_refused(rc, err, "frames")


@PROFILE
@given(st.lists(FLOAT_TEXT, min_size=1, max_size=3))
def test_eval_depth_z_range(values: list[str]) -> None:
    z = ",".join(values)
    with fresh_recording() as rec:
        rc, err = run_cli(
            "eval", "depth", "--pred", "sgbm", "--gt", str(rec), f"--z-range={z}", "--frames", "0"
        )
        try:
            nums = [float(v) for v in z.split(",")]  # as the flag is parsed: the joined text
            ok = len(nums) == 2 and all(math.isfinite(v) for v in nums) and 0 <= nums[0] < nums[1]
        except ValueError:
            ok = False
        if ok:
            assert rc == 0, err
        else:
            assert_refused(rc, err, "z-range", "could not convert")


@PROFILE
@given(st.sampled_from(["--marker-size", "--bin"]), FLOAT_TEXT)
def test_eval_aruco_sizes(flag: str, value: str) -> None:
    with fresh_recording() as rec:
        rc, err = run_cli("eval", "aruco", str(rec), f"{flag}={value}", "--frames", "0")
        try:
            ok = math.isfinite(float(value)) and float(value) > 0
        except ValueError:
            ok = False
        if not ok:
            assert_refused(rc, err, flag, "invalid float")
