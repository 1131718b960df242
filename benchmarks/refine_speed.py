"""Refinement speed: ms per 1280x720 frame with 1, 2, 3 objects of ~50k px and 80% holes.

    python benchmarks/refine_speed.py [--reps 30] [--json]

Targets (issue 5): ``auto`` <= 5 ms per object and <= 12 ms for three objects. Objects: a tilted
book cover (plane), an apple-like ellipsoid and a tilted box face, exact depth by ray casting, 0.25 px
disparity noise, 80% of each mask removed (half in blobs, half at random). Masks go in as an (N, H, W)
bool stack; the ``auto (instance map)`` row passes the same objects as one uint16 map.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.refine import refine_depth
from stereotrack.refine.synth import add_stereo_noise, ellipsoid, planar_patch, punch_holes, rotation_xy

METHODS = ("thesis", "plane", "quadric", "auto")


def scene(camera: StereoCamera) -> tuple[np.ndarray, np.ndarray]:
    """Noisy depth with 80% holes in each of three ~50k px objects, and their (3, H, W) masks."""
    objs = [
        planar_patch(camera, (-0.21, 0.0, 0.5), (0.2, 0.15), rotation_xy(np.deg2rad(30), np.deg2rad(20))),
        ellipsoid(camera, (0.0, 0.0, 0.36), (0.065, 0.06, 0.065)),
        planar_patch(camera, (0.21, 0.02, 0.5), (0.17, 0.17), rotation_xy(np.deg2rad(-25), np.deg2rad(-15))),
    ]
    depth = np.full((camera.height, camera.width), np.nan, dtype=np.float32)
    masks = np.zeros((3, camera.height, camera.width), dtype=bool)
    for i, (z, m) in enumerate(objs):
        m = m & ~masks[:i].any(axis=0)  # no overlaps, so the instance map equals the stack
        masks[i] = m
        depth[m] = z[m]
    depth = add_stereo_noise(depth, camera, sigma_px=0.25)
    for i in range(3):
        depth[punch_holes(masks[i], 0.8, 0.4, seed=10 + i)] = np.nan
    return depth, masks


def time_ms(fn, reps: int) -> tuple[float, float, float]:
    """(median wall, min wall, median CPU) ms. CPU time (all threads of this process) is what a call
    costs without contention; on a shared machine it is the steadier number."""
    fn()  # warm-up
    wall, cpu = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return float(np.median(wall)), float(np.min(wall)), float(np.median(cpu))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=30, help="timed repetitions per cell (median reported)")
    ap.add_argument("--json", action="store_true", help="print the table as JSON")
    args = ap.parse_args()
    cam = StereoCamera.from_fov(1280, 720, 700.0, 0.063)
    depth, masks = scene(cam)
    sizes = masks.reshape(3, -1).sum(axis=1)
    rows = []
    for method in (*METHODS, "auto (instance map)"):
        row: dict[str, float | str] = {"method": method}
        for n in (1, 2, 3):
            if method.startswith("auto ("):
                inst = np.zeros(depth.shape, dtype=np.uint16)
                for i in range(n):
                    inst[masks[i]] = i + 1
                t = time_ms(lambda inst=inst: refine_depth(depth, inst, cam, method="auto"), args.reps)
            else:
                m = masks[:n]
                t = time_ms(lambda m=m, method=method: refine_depth(depth, m, cam, method=method), args.reps)
            row[f"{n}_obj_ms"], row[f"{n}_obj_min_ms"], row[f"{n}_obj_cpu_ms"] = (round(x, 2) for x in t)
        row["ms_per_obj_at_3"] = round(float(row["3_obj_ms"]) / 3, 2)
        rows.append(row)
    if args.json:
        print(json.dumps({"object_px": sizes.tolist(), "hole_ratio": 0.8, "rows": rows}, indent=1))
        return
    print(
        f"1280x720, objects of {', '.join(str(s) for s in sizes)} px, 80% holes; ms per frame over {args.reps} "
        "runs: wall median / wall min / CPU median"
    )
    print(f"{'method':20s} {'1 object':>20s} {'2 objects':>20s} {'3 objects':>20s} {'wall ms/obj @3':>15s}")
    for r in rows:
        cells = [
            f"{r[f'{n}_obj_ms']:.2f}/{r[f'{n}_obj_min_ms']:.2f}/{r[f'{n}_obj_cpu_ms']:.2f}" for n in (1, 2, 3)
        ]
        print(
            f"{r['method']:20s} {cells[0]:>20s} {cells[1]:>20s} {cells[2]:>20s} {r['ms_per_obj_at_3']:15.2f}"
        )


if __name__ == "__main__":
    main()
