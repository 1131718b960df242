"""`eval seg --pred R --gt G` with --md/--csv/--plot failed with "argument of type 'float' is not
iterable" (the single-run keys overwrote the per-run mean the tables read) (#13)."""

from __future__ import annotations

import contextlib
import csv
import io
import json
from pathlib import Path

from pipeline_helpers import write_recording
from stereotrack.cli import main


def test_eval_seg_single_run_writes_md_csv_plot_with_the_json_means(tmp_path: Path) -> None:
    rec = write_recording(tmp_path / "rec", 4)
    run = tmp_path / "run"
    quiet = contextlib.redirect_stdout(io.StringIO())
    with quiet:
        assert (
            main(
                [
                    "run",
                    "--source",
                    str(rec),
                    "--box",
                    "1:50,40,80,70",
                    "--depth",
                    "gt",
                    "--out",
                    str(run),
                    "--quiet",
                ]
            )
            == 0
        )
    out = io.StringIO()
    md, table, plot = tmp_path / "t.md", tmp_path / "t.csv", tmp_path / "t.png"
    with contextlib.redirect_stdout(out):
        rc = main(
            [
                "eval",
                "seg",
                "--pred",
                str(run),
                "--gt",
                str(rec),
                "--md",
                str(md),
                "--csv",
                str(table),
                "--plot",
                str(plot),
                "--json",
            ]
        )
    assert rc == 0
    result = json.loads(out.getvalue())
    rows = list(csv.reader(table.read_text().splitlines()))
    mean_row = next(r for r in rows if r[0] == "mean")
    assert float(mean_row[1]) == round(result["mean"]["iou"], 6)
    assert "**mean**" in md.read_text() and plot.stat().st_size > 1000
