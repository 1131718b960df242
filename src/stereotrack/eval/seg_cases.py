"""Several runs side by side, per test case (the thesis' Table 5.1).

``evaluate_cases`` scores every (case, run) pair with :func:`stereotrack.eval.seg.evaluate_segmentation`
and ``format_cases_markdown`` / ``cases_csv`` / the returned dict give the table::

    {"runs": ["720p", "1080p"],
     "cases": [{"case": "apple", "gt": "data/apple",
                "runs": {"720p": {"iou": 0.91, "biou": 0.88, "j_and_f": ..., "objects": 2, "frames": 10,
                                  "pred": "runs/apple-720"}, "1080p": {...}}}, ...],
     "mean": {"720p": {"iou": ..., "biou": ...}, "1080p": {...}}}

A case's value for a run is ``mean`` of ``evaluate_segmentation`` (objects weigh the same); the
``mean`` row averages over cases.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stereotrack.eval.report import fmt_value
from stereotrack.eval.seg import evaluate_segmentation
from stereotrack.eval.selection import FramesArg

__all__ = ["SegCase", "cases_csv", "evaluate_cases", "format_cases_markdown", "plot_cases"]


@dataclass(frozen=True)
class SegCase:
    """One test case: a GT recording and, per named run, the predicted masks to score against it."""

    name: str
    """Row label (e.g. "apple", "fruit set 1")."""
    gt: str | Path
    """Recording with gt/masks/ (used for every run without its own GT)."""
    preds: dict[str, str | Path]
    """Run name (column, e.g. "720p") -> folder with masks/."""
    gts: dict[str, str | Path] = field(default_factory=dict)
    """Run name -> its own GT recording, when runs differ in resolution (each annotated at its size)."""


def evaluate_cases(
    cases: Sequence[SegCase],
    frames: FramesArg = None,
    runs: Sequence[str] | None = None,
    only: Sequence[int | str] | None = None,
    match: str = "overlap",
) -> dict[str, Any]:
    """IoU / BIoU / J&F mean per (case, run); see the module docstring for the returned dict.

    ``runs`` orders the columns (default: first appearance). A case lacking a run gets null values.
    """
    names: list[str] = list(runs) if runs else []
    for case in cases:
        for run in case.preds:
            if run not in names:
                names.append(run)
    rows = []
    for case in cases:
        entry: dict[str, Any] = {"case": case.name, "gt": str(case.gt), "runs": {}}
        for run in names:
            if run not in case.preds:
                entry["runs"][run] = None
                continue
            gt = case.gts.get(run, case.gt)
            try:
                r = evaluate_segmentation(case.preds[run], gt, frames=frames, only=only, match=match)
            except (FileNotFoundError, ValueError) as err:
                raise type(err)(f"case {case.name!r}, run {run!r}: {err}") from err
            entry["runs"][run] = {
                **{k: r["mean"][k] for k in ("iou", "biou", "j_and_f")},
                "objects": len(r["per_object"]),
                "frames": len(r["frames"]),
                "pred": str(case.preds[run]),
                "gt": str(gt),
                "per_object": r["per_object"],
            }
        rows.append(entry)
    mean: dict[str, dict[str, float | None]] = {}
    for run in names:
        vals = [row["runs"][run] for row in rows if row["runs"].get(run)]
        mean[run] = {
            k: (
                float(np.mean([v[k] for v in vals if v[k] is not None]))
                if any(v[k] is not None for v in vals)
                else None
            )
            for k in ("iou", "biou", "j_and_f")
        }
    # "mean_per_run" repeats "mean" under a key the single-run JSON keys (merged in by `eval seg`
    # with one --pred) do not overwrite; the tables read it.
    return {"runs": names, "cases": rows, "mean": mean, "mean_per_run": mean}


def _table_rows(result: dict[str, Any], digits: int = 3) -> tuple[list[str], list[list[str]]]:
    runs = result["runs"]
    header = ["case"] + [f"IoU {r}" for r in runs] + [f"BIoU {r}" for r in runs] + ["frames"]
    body = []
    for row in [*result["cases"], {"case": "mean", "runs": result.get("mean_per_run", result["mean"])}]:
        cells = [row["case"]]
        for metric in ("iou", "biou"):
            for r in runs:
                v = row["runs"].get(r)
                cells.append(fmt_value(v[metric] if v else None, digits))
        frames = sorted({v["frames"] for v in row["runs"].values() if v and "frames" in v})
        cells.append("/".join(str(f) for f in frames) if frames else "")
        body.append(cells)
    return header, body


def format_cases_markdown(result: dict[str, Any]) -> str:
    """Markdown table like the thesis' Table 5.1: a row per case, IoU then BIoU per run, a mean row."""
    from stereotrack.eval.report import markdown_table

    header, body = _table_rows(result)
    body[-1] = [f"**{body[-1][0]}**", *body[-1][1:]]
    return markdown_table(header, body, align=["l"] + ["r"] * (len(header) - 1))


def cases_csv(result: dict[str, Any]) -> str:
    """The same table as CSV (full precision, empty cells for missing values)."""
    from stereotrack.eval.report import csv_table

    header, body = _table_rows(result, digits=6)
    return csv_table(header, [[("" if c == "-" else c) for c in row] for row in body])


def plot_cases(result: dict[str, Any], path: str | Path) -> Path:
    """PNG: grouped bars of IoU and BIoU per case, one colour per run."""
    from stereotrack.eval.report import pyplot, save_figure

    plt = pyplot()

    runs, cases = result["runs"], result["cases"]
    fig, axes = plt.subplots(1, 2, figsize=(max(6.0, 1.4 * len(cases) * 2), 3.8), sharey=True)
    width = 0.8 / max(1, len(runs))
    x = np.arange(len(cases))
    for ax, metric, title in ((axes[0], "iou", "IoU"), (axes[1], "biou", "Boundary IoU")):
        for k, run in enumerate(runs):
            vals = [(c["runs"].get(run) or {}).get(metric) for c in cases]
            ax.bar(
                x + (k - (len(runs) - 1) / 2) * width,
                [v if v is not None else 0 for v in vals],
                width,
                label=run,
            )
        ax.set_xticks(x, [c["case"] for c in cases], rotation=20, ha="right", fontsize=8)
        ax.set_title(title)
        ax.set_ylim(0, 1)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    return save_figure(fig, path)
