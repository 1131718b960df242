"""Generated prompts (--box / --point, ids and coordinates, NaN included) through ``stereotrack run``:
a valid set tracks (one results line per frame, the prompted ids present), anything else is refused
with exit code 2 and one line naming the prompt; never a traceback, never a wrapped id (#13)."""

from __future__ import annotations

import json
import math
from pathlib import Path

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
    """The ids a valid prompt set tracks, or None when stereotrack must refuse it.

    The rule (stereotrack.prompt): finite numbers; a box has x0 < x1, y0 < y1 and overlaps the image
    (it is clipped to it); a point lies inside the image, its optional label is 0 or 1, and an object
    with points has a foreground one; ids 1..65535; one box per id."""
    w, h = CAM.width, CAM.height
    boxes: set[int] = set()
    labels: dict[int, list[int]] = {}
    used = {i for _, i, _ in prompts if i is not None}
    next_id, ids = 1, []
    ordered = [p for p in prompts if p[0] == "box"] + [p for p in prompts if p[0] == "point"]  # as the CLI
    for kind, obj_id, v in ordered:
        if not all(math.isfinite(x) for x in v):
            return None
        if kind == "box":
            if len(v) != 4 or not (
                v[0] < v[2] and v[1] < v[3] and v[2] > 0 and v[3] > 0 and v[0] < w and v[1] < h
            ):
                return None
        elif (
            len(v) not in (2, 3)
            or not (0 <= v[0] < w and 0 <= v[1] < h)
            or (len(v) == 3 and v[2] not in (0, 1))
        ):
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
            boxes.add(obj_id)
        else:
            labels.setdefault(obj_id, []).append(int(v[2]) if len(v) == 3 else 1)
        ids.append(obj_id)
    if any(1 not in ls for ls in labels.values()):
        return None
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
