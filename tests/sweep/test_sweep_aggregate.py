"""Aggregation tables: grouping by axes, mean and spread over the other axes, the file formats."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from stereotrack.sweep.aggregate import build_table, format_markdown, to_csv, write_tables
from stereotrack.sweep.spec import parse_spec


def _records(study) -> list[dict]:
    rng = np.random.default_rng(3)
    out = []
    for run in parse_spec_runs(study):
        ok = not (run.overrides["scenario"] == "bottle" and run.overrides["seed"] == 2)
        out.append(
            {
                "run_id": run.run_id,
                "study": run.study,
                "overrides": run.overrides,
                "status": "ok" if ok else "failed",
                "metrics": {"iou": float(rng.uniform(0.5, 1.0)), "fps": float(rng.uniform(5, 30))}
                if ok
                else {},
            }
        )
    return out


SPEC = {
    "name": "agg",
    "base": {"frames": 3, "prompts": "gt"},
    "grid": {"scenario": ["apple", "bottle"], "resolution": ["320x180", "640x360"], "seed": [0, 1, 2]},
    "eval": ["seg", "timing"],
    "table": {"rows": ["scenario"], "columns": ["resolution"]},
}


def parse_spec_runs(study):
    from stereotrack.sweep.spec import expand_study

    return expand_study(study)


@pytest.mark.slow
def test_groups_average_over_seeds_with_spread(tmp_path: Path) -> None:
    spec = parse_spec(SPEC)
    study = spec.studies[0]
    records = _records(study)
    table = build_table(study, study.tables[0], records)
    assert table["rows"] == ["scenario"] and table["columns"] == ["resolution"]
    assert table["metrics"] == ["iou", "fps"]
    assert len(table["groups"]) == 4
    for g in table["groups"]:
        members = [
            r
            for r in records
            if r["overrides"]["scenario"] == g["key"]["scenario"]
            and r["overrides"]["resolution"] == g["key"]["resolution"]
        ]
        good = [r["metrics"]["iou"] for r in members if r["status"] == "ok"]
        assert g["runs"] == 3 and g["failed"] == 3 - len(good)
        st = g["metrics"]["iou"]
        assert st["n"] == len(good)
        assert np.isclose(st["mean"], np.mean(good)) and np.isclose(st["std"], np.std(good, ddof=1))
        assert np.isclose(st["min"], min(good)) and np.isclose(st["max"], max(good))
    # the mean row: per column, the mean of the group means
    col = "320x180"
    means = [g["metrics"]["fps"]["mean"] for g in table["groups"] if g["key"]["resolution"] == col]
    assert np.isclose(table["mean"][col]["fps"], np.mean(means))

    md = format_markdown(table)
    apple = next(g for g in table["groups"] if g["key"] == {"scenario": "apple", "resolution": "640x360"})
    st = apple["metrics"]["iou"]
    assert f"{st['mean']:.3f} ± {st['std']:.3f}" in md
    assert "| iou 320x180 | iou 640x360 | fps 320x180 | fps 640x360 |" in md.replace("scenario | ", "")
    assert "| 6 (2 failed) |" in md  # bottle lost one seed in each of its two resolution columns

    rows = list(csv.DictReader(io.StringIO(to_csv(table))))
    assert len(rows) == 4
    first = rows[0]
    g0 = table["groups"][0]
    assert first["scenario"] == g0["key"]["scenario"]
    assert np.isclose(float(first["iou_mean"]), g0["metrics"]["iou"]["mean"])

    [written] = write_tables(study, records, tmp_path)
    for f in written["files"]:
        assert Path(f).stat().st_size > 0
    assert json.loads((tmp_path / "agg.json").read_text())["groups"][0]["runs"] == 3
    assert {Path(f).suffix for f in written["files"]} == {".md", ".csv", ".json", ".png"}


def test_default_rows_are_every_axis_but_seed() -> None:
    raw = dict(SPEC, table={})
    study = parse_spec(raw).studies[0]
    table = build_table(study, study.tables[0], _records(study))
    assert table["rows"] == ["scenario", "resolution"] and table["columns"] == []
    assert all(g["runs"] == 3 for g in table["groups"])


def test_progress_counts_running_done_and_failed() -> None:
    from stereotrack.sweep.driver import Progress

    runs = parse_spec_runs(parse_spec(SPEC).studies[0])[:3]
    bar = Progress(total=5, done=2, enabled=False)
    bar.event("start", runs[0])
    bar.event("start", runs[1])
    assert (len(bar.started), bar.failed, bar.done) == (2, 0, 2)
    bar.finished({"run_id": runs[0].run_id, "status": "ok"})
    bar.finished({"run_id": runs[2].run_id, "status": "failed"})  # refused: never started
    assert (len(bar.started), bar.failed, bar.done) == (1, 1, 4)
    bar.close()
