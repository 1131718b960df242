"""Aggregation: one table per study (and per ``tables`` entry), grouped by any sweep axes, with the mean
and spread (std, min, max) over the runs of each group, e.g. over seeds.

Layout as ``eval seg --case`` prints it: a row per ``rows`` combination, for each metric a column per
``columns`` value (IoU 1280x720, IoU 1920x1080, BIoU ...), and a mean row. JSON::

    {"study": "table-5.1", "name": "", "rows": ["scenario"], "columns": ["resolution"],
     "metrics": ["iou", "biou"], "column_values": [["1280x720"], ["1920x1080"]],
     "groups": [{"key": {"scenario": "apple", "resolution": "1280x720"}, "runs": 3, "failed": 0,
                 "metrics": {"iou": {"mean": 0.91, "std": 0.01, "min": 0.9, "max": 0.92, "n": 3}}}, ...],
     "mean": {"1280x720": {"iou": ..., ...}, ...}}
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from stereotrack.sweep.spec import Study, TableSpec

SPREAD_AXES = ("seed",)
"""Axes averaged over by default (the table shows mean and spread over them)."""


def label(value: Any) -> str:
    if isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(v, int) for v in value):
        return f"{value[0]}x{value[1]}"
    if isinstance(value, str):
        return value
    return json.dumps(value, sort_keys=True, default=str)


def _stats(values: list[float]) -> dict[str, Any]:
    a = np.asarray(values, np.float64)
    return {
        "mean": float(a.mean()),
        "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
        "min": float(a.min()),
        "max": float(a.max()),
        "n": len(a),
    }


def _numeric(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def build_table(study: Study, table: TableSpec, records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Group ``records`` (this study's run records) and compute the per-group statistics."""
    columns = list(table.columns)
    rows = (
        list(table.rows)
        if table.rows is not None
        else [a for a in study.axes if a not in (*SPREAD_AXES, *columns)]
    )
    ok = [r for r in records if r.get("status") == "ok"]
    metrics = list(table.metrics) if table.metrics is not None else []
    if table.metrics is None:
        for r in ok:
            metrics += [k for k, v in r["metrics"].items() if _numeric(v) and k not in metrics]
    axes = rows + columns

    def key_of(r: dict[str, Any]) -> tuple[str, ...]:
        cfg = {**study.base, **r["overrides"]}
        return tuple(label(cfg.get(a)) for a in axes)

    order: list[tuple[str, ...]] = []
    grouped: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for r in records:
        k = key_of(r)
        if k not in grouped:
            order.append(k)
        grouped.setdefault(k, []).append(r)
    groups: list[dict[str, Any]] = []
    for k in order:
        members = grouped[k]
        good = [r for r in members if r.get("status") == "ok"]
        stats = {}
        for m in metrics:
            vals = [float(r["metrics"][m]) for r in good if _numeric(r["metrics"].get(m))]
            if vals:
                stats[m] = _stats(vals)
        groups.append(
            {
                "key": dict(zip(axes, k, strict=True)),
                "runs": len(members),
                "failed": len(members) - len(good),
                "metrics": stats,
            }
        )
    column_values = list(dict.fromkeys(tuple(g["key"][c] for c in columns) for g in groups))
    mean: dict[str, dict[str, float | None]] = {}
    for cv in column_values:
        sel = [g for g in groups if tuple(g["key"][c] for c in columns) == cv]
        mean[" ".join(cv) or "all"] = {
            m: (
                float(np.mean(v))
                if (v := [g["metrics"][m]["mean"] for g in sel if m in g["metrics"]])
                else None
            )
            for m in metrics
        }
    return {
        "study": study.name,
        "name": table.name,
        "rows": rows,
        "columns": columns,
        "metrics": metrics,
        "column_values": [list(cv) for cv in column_values],
        "groups": groups,
        "mean": mean,
    }


def fmt(v: float | None, std: float | None = None, n: int = 1) -> str:
    if v is None:
        return "-"

    digits = 0 if abs(v) >= 100 else 1 if abs(v) >= 10 else 3
    return f"{v:.{digits}f}" + (f" ± {std:.{digits}f}" if std is not None and n > 1 else "")


def _cells(table: dict[str, Any], digits: bool) -> tuple[list[str], list[list[str]]]:
    rows, columns, metrics = table["rows"], table["columns"], table["metrics"]
    cvs = [tuple(cv) for cv in table["column_values"]]
    head = list(rows) + [f"{m} {' '.join(cv)}".strip() for m in metrics for cv in cvs] + ["runs"]
    index: dict[tuple[str, ...], dict[tuple[str, ...], dict[str, Any]]] = {
        tuple(g["key"][a] for a in rows): {} for g in table["groups"]
    }
    for g in table["groups"]:
        index[tuple(g["key"][a] for a in rows)][tuple(g["key"][c] for c in columns)] = g
    body = []
    for rk, by_col in index.items():
        cells = list(rk)
        for m in metrics:
            for cv in cvs:
                st = (by_col.get(cv) or {}).get("metrics", {}).get(m)
                if st is None:
                    cells.append("-" if digits else "")
                elif digits:
                    cells.append(fmt(st["mean"], st["std"], st["n"]))
                else:
                    cells.append(f"{st['mean']:.6g}")
        runs = sum(g["runs"] for g in by_col.values())
        failed = sum(g["failed"] for g in by_col.values())
        cells.append(f"{runs}" + (f" ({failed} failed)" if failed else ""))
        body.append(cells)
    if rows and len(body) > 1:
        keys = [" ".join(cv) or "all" for cv in cvs]
        cells = ["**mean**" if digits else "mean"] + [""] * (len(rows) - 1)
        for m in metrics:
            for k in keys:
                v = table["mean"][k][m]
                cells.append(fmt(v) if digits else ("" if v is None else f"{v:.6g}"))
        body.append([*cells, ""])
    return head, body


def format_markdown(table: dict[str, Any]) -> str:
    """Markdown: mean ± std over each group's runs (std shown when a group has several runs)."""
    from stereotrack.eval.report import markdown_table

    head, body = _cells(table, digits=True)
    n_rows = len(table["rows"])
    title = f"**{table['study']}{' ' + table['name'] if table['name'] else ''}**"
    return title + "\n\n" + markdown_table(head, body, align=["l"] * n_rows + ["r"] * (len(head) - n_rows))


def to_csv(table: dict[str, Any]) -> str:
    """CSV, one line per group: its axes, runs, failed, and mean/std/min/max/n of every metric."""
    from stereotrack.eval.report import csv_table

    axes = table["rows"] + table["columns"]
    stat_keys = ("mean", "std", "min", "max", "n")
    head = [*axes, "runs", "failed"] + [f"{m}_{s}" for m in table["metrics"] for s in stat_keys]
    body = []
    for g in table["groups"]:
        line: list[Any] = [g["key"][a] for a in axes] + [g["runs"], g["failed"]]
        for m in table["metrics"]:
            st = g["metrics"].get(m)
            line += [("" if st is None else st[s]) for s in stat_keys]
        body.append(line)
    return csv_table(head, body)


def plot(table: dict[str, Any], path: str | Path, max_metrics: int = 3) -> Path:
    """PNG: per metric, bars per row group (one colour per column value), error bars = std."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = table["metrics"][:max_metrics] or ["(none)"]
    rows, columns = table["rows"], table["columns"]
    row_keys = list(dict.fromkeys(tuple(g["key"][a] for a in rows) for g in table["groups"]))
    cvs = [tuple(cv) for cv in table["column_values"]]
    fig, axes = plt.subplots(
        1, len(metrics), figsize=(max(5.0, 0.9 * len(row_keys) * max(1, len(cvs))) * len(metrics) / 1.5, 3.8)
    )
    axes = np.atleast_1d(axes)
    width = 0.8 / max(1, len(cvs))
    x = np.arange(len(row_keys))
    for ax, m in zip(axes, metrics, strict=True):
        for k, cv in enumerate(cvs):
            means, stds = [], []
            for rk in row_keys:
                g = next(
                    (
                        g
                        for g in table["groups"]
                        if tuple(g["key"][a] for a in rows) == rk
                        and tuple(g["key"][c] for c in columns) == cv
                    ),
                    None,
                )
                st = (g or {}).get("metrics", {}).get(m)
                means.append(st["mean"] if st else 0.0)
                stds.append(st["std"] if st else 0.0)
            ax.bar(
                x + (k - (len(cvs) - 1) / 2) * width,
                means,
                width,
                yerr=stds,
                capsize=2,
                label=" ".join(cv) or None,
            )
        ax.set_xticks(x, [" ".join(rk) or "all" for rk in row_keys], rotation=25, ha="right", fontsize=8)
        ax.set_title(m)
        ax.grid(axis="y", alpha=0.3)
    if any(cvs[0]) if cvs else False:
        axes[0].legend(fontsize=8)
    fig.suptitle(f"{table['study']} {table['name']}".strip(), fontsize=10)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def write_tables(study: Study, records: Sequence[dict[str, Any]], folder: Path) -> list[dict[str, Any]]:
    """Build, write (md, csv, json, png) and return every table of ``study``."""
    from stereotrack.eval.report import json_dumps, write_text

    out = []
    for spec in study.tables:
        table = build_table(study, spec, records)
        stem = study.name + (f"-{spec.name}" if spec.name else "")
        files = {ext: folder / f"{stem}.{ext}" for ext in ("md", "csv", "json", "png")}
        write_text(files["md"], format_markdown(table) + "\n")
        write_text(files["csv"], to_csv(table))
        write_text(files["json"], json_dumps(table))
        if table["groups"] and table["metrics"]:
            plot(table, files["png"])
        table["files"] = [str(p) for p in files.values() if p.exists()]
        out.append(table)
    aruco = [(r, r.get("details", {}).get("aruco")) for r in records if r.get("status") == "ok"]
    aruco = [(r, d) for r, d in aruco if d and d.get("bins")]
    if aruco:
        from stereotrack.eval.aruco import plot_aruco

        named = [(" ".join(label(v) for v in r["overrides"].values()) or r["run_id"], d) for r, d in aruco]
        plot_aruco(named, folder / f"{study.name}-aruco.png")
    return out
