"""Refinement and 3-D centroids against ground truth: analytic objects, and SGBM depth of synthetic scenes.

    python benchmarks/refine_scenes.py [--frames 10] [--resolution 640x360] [--json]
    python benchmarks/refine_scenes.py --analytic-only      # table 0 only (no renderer needed, ~5 s)

Table 0 (analytic, 1280x720, fx 700, B 63 mm): a tilted 20 x 15 cm book cover at 0.5 m and a 10 cm
apple-like ellipsoid at 0.45 m, exact depth by ray casting, 0.25 px disparity noise (``+out``: plus 3%
mismatches of 3-10 px), 80% (or 50%) of the mask removed, 40% of it in blobs. Depth RMSE over the filled
holes and over the whole mask, per method, beside the raw valid pixels' RMSE. ``thesis/holes`` is the
thesis' fit written only into holes (``thesis_replace_all=False``).
Table 1 (``bottle``, ``cup-dark``): per object, pooled over frames, inside the GT mask: hole ratio of the
SGBM depth before and after each refinement method, and depth RMSE vs GT before (valid SGBM pixels) and
after (all pixels that have a depth). Also the RMSE over the pixels that were holes (``fill``).
``auto+ro`` is ``auto`` with ``replace_outliers=True``.
Table 2 (``fruit-1``): per apple, the median over frames of |centroid(SGBM depth + GT mask) -
centroid(GT depth + GT mask)|, raw and after ``auto`` refinement (claim: <= 5 mm).
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict

import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.refine import refine_depth
from stereotrack.refine.synth import add_stereo_noise, ellipsoid, planar_patch, punch_holes, rotation_xy
from stereotrack.summaries import objects_3d

METHODS = ("thesis", "plane", "quadric", "auto", "auto+ro")
"""``auto+ro``: auto with ``replace_outliers=True`` (measured pixels > 4 robust sigmas off the fit replaced)."""


def analytic_table() -> list[dict]:
    """Table 0: fill and mask RMSE (mm) per method on the analytic book and apple."""
    cam = StereoCamera.from_fov(1280, 720, 700.0, 0.063)
    objects = {
        "book": planar_patch(
            cam, (0.02, -0.01, 0.5), (0.2, 0.15), rotation_xy(np.deg2rad(30), np.deg2rad(20))
        ),
        "apple": ellipsoid(cam, (-0.03, 0.02, 0.45), (0.05, 0.045, 0.05)),
    }
    variants = {
        "thesis": {"method": "thesis"},
        "thesis/holes": {"method": "thesis", "thesis_replace_all": False},
        "plane": {"method": "plane"},
        "quadric": {"method": "quadric"},
        "auto": {"method": "auto"},
    }
    rows = []
    for name, (gt, mask) in objects.items():
        for ratio in (0.8, 0.5):
            for outliers in (0.0, 0.03):
                holes = punch_holes(mask, ratio, 0.4 * ratio / 0.8, seed=0)
                raw = add_stereo_noise(gt, cam, 0.25, outliers, seed=1)
                raw[holes | ~mask] = np.nan
                h = mask & ~np.isfinite(raw)
                v = mask & np.isfinite(raw)
                row = {
                    "object": name,
                    "hole_ratio": round(float(h.sum() / mask.sum()), 3),
                    "noise": "0.25px" + ("+out" if outliers else ""),
                    "raw_valid_mm": round(1e3 * float(np.sqrt(np.mean((raw[v] - gt[v]) ** 2))), 2),
                }
                for label, opts in variants.items():
                    res = refine_depth(raw, mask[None], cam, **opts)
                    d = res.depth
                    row[f"{label}_fill_mm"] = round(1e3 * float(np.sqrt(np.nanmean((d[h] - gt[h]) ** 2))), 2)
                    row[f"{label}_mask_mm"] = round(
                        1e3 * float(np.sqrt(np.nanmean((d[mask] - gt[mask]) ** 2))), 2
                    )
                    row[f"{label}_fit"] = res.reports[0].method
                rows.append(row)
    return rows


def _frames(scene: str, frames: int, resolution: tuple[int, int]):
    from stereotrack.depth import SGBMDepth  # stages only this table needs
    from stereotrack.sources.synthetic.source import SyntheticSource

    with SyntheticSource.from_spec(scene, frames=frames, resolution=resolution) as src:
        sgbm = SGBMDepth(src.camera)
        for f in src:
            yield f, sgbm.depth(f.left, f.right), src.labels


def depth_table(scene: str, frames: int, resolution: tuple[int, int]) -> list[dict]:
    """Per object: pooled hole ratios and squared errors over all frames (see module docstring)."""
    acc: dict[tuple[int, str], dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for f, depth, labels in _frames(scene, frames, resolution):
        gt, inst = f.gt.depth, f.gt.masks
        ids = [int(i) for i in np.unique(inst) if i]
        outs = {m: refine_depth(depth, inst, f.camera, method=m) for m in METHODS[:-1]}
        outs["auto+ro"] = refine_depth(depth, inst, f.camera, method="auto", replace_outliers=True)
        for k in ids:
            m = (inst == k) & np.isfinite(gt)
            a = acc[(k, labels.get(k, "?"))]
            valid = m & np.isfinite(depth)
            a["n"] += m.sum()
            a["holes"] += (m & ~valid).sum()
            a["se_raw"] += float(np.sum((depth[valid] - gt[valid]) ** 2))
            a["n_raw"] += valid.sum()
            for meth, res in outs.items():
                d = res.depth
                have = m & np.isfinite(d)
                fill = have & ~valid
                a[f"holes_{meth}"] += (m & ~have).sum()
                a[f"se_{meth}"] += float(np.sum((d[have] - gt[have]) ** 2))
                a[f"n_{meth}"] += have.sum()
                a[f"se_fill_{meth}"] += float(np.sum((d[fill] - gt[fill]) ** 2))
                a[f"n_fill_{meth}"] += fill.sum()
                a[f"ms_{meth}"] += res.ms / max(len(ids), 1)
    rows = []
    for (k, label), a in sorted(acc.items()):
        row = {
            "scene": scene,
            "id": k,
            "label": label,
            "px": int(a["n"]),
            "hole_ratio_before": a["holes"] / a["n"],
            "rmse_before_mm": 1e3 * np.sqrt(a["se_raw"] / max(a["n_raw"], 1)),
        }
        for meth in METHODS:
            row[f"hole_ratio_{meth}"] = a[f"holes_{meth}"] / a["n"]
            row[f"rmse_{meth}_mm"] = 1e3 * np.sqrt(a[f"se_{meth}"] / max(a[f"n_{meth}"], 1))
            row[f"rmse_fill_{meth}_mm"] = (
                1e3 * np.sqrt(a[f"se_fill_{meth}"] / a[f"n_fill_{meth}"])
                if a[f"n_fill_{meth}"]
                else float("nan")
            )
        rows.append(
            {k2: (round(float(v), 4) if isinstance(v, float | np.floating) else v) for k2, v in row.items()}
        )
    return rows


def centroid_table(scene: str, frames: int, resolution: tuple[int, int], label: str = "apple") -> list[dict]:
    """Per object with ``label``: median/max over frames of the centroid error, raw SGBM and after auto."""
    err: dict[int, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for f, depth, labels in _frames(scene, frames, resolution):
        inst = f.gt.masks
        ids = np.array([k for k in np.unique(inst) if k and labels.get(int(k)) == label])
        if not len(ids):
            continue
        masks = inst[None] == ids[:, None, None]
        ref = objects_3d(f.gt.depth, masks, f.camera).centroids_m
        for name, d in (("raw", depth), ("auto", refine_depth(depth, masks, f.camera).depth)):
            got = objects_3d(d, masks, f.camera).centroids_m
            for row, k in enumerate(ids):
                e = float(np.linalg.norm(got[row] - ref[row]))
                if np.isfinite(e):
                    err[int(k)][name].append(e)
                err[int(k)]["z"].append(float(ref[row][2]))
    rows = []
    for k, e in sorted(err.items()):
        rows.append(
            {
                "scene": scene,
                "id": k,
                "frames": len(e["raw"]),
                "z_range_m": [round(min(e["z"]), 3), round(max(e["z"]), 3)],
                "median_err_raw_mm": round(1e3 * float(np.median(e["raw"])), 2),
                "max_err_raw_mm": round(1e3 * float(np.max(e["raw"])), 2),
                "median_err_auto_mm": round(1e3 * float(np.median(e["auto"])), 2),
                "max_err_auto_mm": round(1e3 * float(np.max(e["auto"])), 2),
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=10, help="frames per scene (camera ~0.9 m -> ~0.3 m)")
    ap.add_argument("--resolution", default="640x360", help="WxH of the synthetic camera")
    ap.add_argument("--scenes", default="bottle,cup-dark", help="scenes for the depth table")
    ap.add_argument("--centroid-scene", default="fruit-1", help="scene for the centroid table")
    ap.add_argument("--analytic-only", action="store_true", help="only table 0 (analytic objects)")
    ap.add_argument("--json", action="store_true", help="print the tables as JSON")
    args = ap.parse_args()
    w, h = (int(x) for x in args.resolution.lower().split("x"))
    t0 = time.perf_counter()
    ana_rows = analytic_table()
    depth_rows, cen_rows = [], []
    if not args.analytic_only:
        depth_rows = [r for s in args.scenes.split(",") if s for r in depth_table(s, args.frames, (w, h))]
        cen_rows = centroid_table(args.centroid_scene, args.frames, (w, h)) if args.centroid_scene else []
    if args.json:
        print(json.dumps({"analytic": ana_rows, "depth": depth_rows, "centroid": cen_rows}, indent=1))
        return
    labels = ("thesis", "thesis/holes", "plane", "quadric", "auto")
    print("analytic objects, 1280x720: depth RMSE mm over filled holes / whole mask (auto's fit in brackets)")
    print(
        f"{'object':7s} {'holes':>5s} {'noise':>10s} {'raw valid':>9s} | "
        + " | ".join(f"{x:>13s}" for x in labels)
    )
    for r in ana_rows:
        cells = [f"{r[f'{x}_fill_mm']:6.2f}/{r[f'{x}_mask_mm']:6.2f}" for x in labels]
        print(f"{r['object']:7s} {r['hole_ratio']:5.2f} {r['noise']:>10s} {r['raw_valid_mm']:9.2f} | "
              + " | ".join(f"{c:>13s}" for c in cells) + f"   [{r['auto_fit']}]")  # fmt: skip
    if args.analytic_only:
        print(f"\n({time.perf_counter() - t0:.0f} s)")
        return
    print()
    print(f"SGBM depth vs GT inside GT masks, {w}x{h}, {args.frames} frames per scene (pooled)")
    print(f"{'scene/object':24s} {'px':>7s} {'holes':>6s} {'rmse mm':>8s} | " + " | ".join(
        f"{m:>7s} holes/rmse/fill" for m in METHODS))  # fmt: skip
    for r in depth_rows:
        cells = [
            f"{r[f'hole_ratio_{m}']:5.3f} {r[f'rmse_{m}_mm']:6.2f} {r[f'rmse_fill_{m}_mm']:7.2f}"
            for m in METHODS
        ]
        name = f"{r['scene']}/{r['id']} {r['label']}"
        print(f"{name:24s} {r['px']:7d} {r['hole_ratio_before']:6.3f} {r['rmse_before_mm']:8.2f} | " + " | ".join(
            f"{c:>23s}" for c in cells))  # fmt: skip
    if cen_rows:
        print(
            f"\ncentroid error vs GT-depth centroid (GT masks), {args.centroid_scene}, median (max) over frames"
        )
        print(
            f"{'object':10s} {'frames':>6s} {'z range m':>12s} {'raw SGBM mm':>14s} {'auto-refined mm':>16s}"
        )
        for r in cen_rows:
            z = f"{r['z_range_m'][0]:.2f}-{r['z_range_m'][1]:.2f}"
            raw = f"{r['median_err_raw_mm']:.2f} ({r['max_err_raw_mm']:.1f})"
            ref = f"{r['median_err_auto_mm']:.2f} ({r['max_err_auto_mm']:.1f})"
            print(f"{r['id']:<10d} {r['frames']:6d} {z:>12s} {raw:>14s} {ref:>16s}")
    print(f"\n({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
