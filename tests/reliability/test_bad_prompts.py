"""Generated prompts (--box / --point, ids and coordinates, NaN included) through ``stereotrack run``:
a valid set tracks (one results line per frame, the prompted ids present), anything else is refused
with exit code 2 and one line naming the prompt; never a traceback, never a wrapped id (#13)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from hypothesis import given
from hypothesis import strategies as st
from test_bad_input_properties import PROFILE, fresh_recording, run_cli

from pipeline_helpers import CAM

COORD = st.one_of(
    st.integers(-5, 170).map(float),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.5, 159.5, 160.0]),
)
OBJ_ID = st.one_of(st.none(), st.integers(-2, 3), st.sampled_from([65535, 65536, 70000]))


@st.composite
def prompt(draw: st.DrawFn) -> tuple[str, int | None, list[float]]:
    kind = draw(st.sampled_from(["box", "point"]))
    n = 4 if kind == "box" else 2
    values = [draw(COORD) for _ in range(draw(st.sampled_from([n, n, n, n - 1, n + 1])))]
    return kind, draw(OBJ_ID), values


def _text(values: list[float]) -> str:
    return ",".join(repr(v) if math.isfinite(v) else str(v) for v in values)


def expected_ids(prompts: list[tuple[str, int | None, list[float]]]) -> list[int] | None:
    """The ids a valid prompt set tracks, or None when stereotrack must refuse it."""
    w, h = CAM.width, CAM.height
    boxes: dict[int, Any] = {}
    used = {i for _, i, _ in prompts if i is not None}
    next_id, ids = 1, []
    for kind, obj_id, v in prompts:
        if not all(math.isfinite(x) for x in v):
            return None
        if kind == "box" and (len(v) != 4 or not (0 <= v[0] < v[2] <= w and 0 <= v[1] < v[3] <= h)):
            return None
        if kind == "point" and (len(v) != 2 or not (0 <= v[0] < w and 0 <= v[1] < h)):
            return None
        if obj_id is None:
            while next_id in used:
                next_id += 1
            obj_id = next_id
            used.add(obj_id)
        if not 1 <= obj_id <= 65535:
            return None
        if kind == "box":
            if obj_id in boxes:  # two boxes for one id: which one? refused, never silently the second
                return None
            boxes[obj_id] = v
        ids.append(obj_id)
    return sorted(set(ids)) if ids else None


@PROFILE
@given(st.lists(prompt(), min_size=1, max_size=3))
def test_prompts(prompts: list[tuple[str, int | None, list[float]]]) -> None:
    argv: list[str] = []
    for kind, obj_id, values in prompts:
        argv += [f"--{kind}", ("" if obj_id is None else f"{obj_id}:") + _text(values)]
    with fresh_recording() as rec:
        out = rec.parent / "run"
        rc, err = run_cli("run", "--source", str(rec), "--depth", "gt", "--out", str(out), "--quiet", *argv)
        want = expected_ids(prompts)
        if want is None:
            lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("usage:")]
            assert rc == 2, (rc, err)
            assert "--box" in lines[-1] or "--point" in lines[-1] or "prompt" in lines[-1], err
        else:
            assert rc == 0, err
            results = [json.loads(x) for x in (Path(out) / "results.jsonl").read_text().splitlines()]
            assert len(results) == 3
            assert sorted(o["id"] for o in results[0]["objects"]) == want
