"""3-D tracks, oriented boxes and latency compensation against synthetic GT object poses.

    python benchmarks/track3d_scenes.py [--frames 60] [--resolution 640x360] [--plane ransac|world|none] [--seed 0]

Per scenario (``moving``: a cup sliding at 10 cm/s, fixed camera; ``orbit``: camera circling objects
at rest at 45 deg/s; ``occlusion``: an apple rolling behind a tall box while the camera approaches) and
object, with SGBM depth and GT masks (the 3-D stage alone, not the segmenter), world frame:

- vel err: median |v_est - v_gt| after 0.33 s of warm-up (moving objects; claim <= 2 cm/s);
  |v| rest: median |v_est| (objects at rest; claim <= 1 cm/s);
- hidden max / med: |predicted - true position| while the object is wholly hidden (claim <= 3 cm),
  resumed: the same track took the first measurement after it reappeared (no restart);
- size err: median relative error of the box fused over the track (``box3d_fused``: what a user of a
  rigid object's box gets; claim <= 10 % for box, cup, bottle) in length, width, height vs the GT
  extents, bottom: median height of its bottom above the true table (claim <= 5 mm); "frame": the same
  for the per-frame box (``box3d``, what one view shows);
- lat pred / raw: at each frame, |predict(t + 0.2 s) - p_gt(t + 0.2 s)| vs |measured(t) - p_gt(t + 0.2 s)|
  (a 200 ms-old frame: where the track says the object is now vs its raw centre then); "vs meas": the
  same against the measurement at t + 0.2 s, which shares the box centre's steady offset from the GT
  centre (a cup's hidden handle) and so scores the prediction alone. The closing line checks, on the
  moving objects, that the prediction is the closer one.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from stereotrack.eval.track3d import run_synthetic, summarize
from stereotrack.objects3d import Objects3DConfig

SCENARIOS = ("moving", "orbit", "occlusion")


def _f(x: float, scale: float = 1.0, digits: int = 1) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x * scale:.{digits}f}"


def _closer(pred: float, raw: float) -> str:
    if not (np.isfinite(pred) and np.isfinite(raw)):
        return "- (no measured pairs)"
    return "yes" if pred < raw else "NO"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--resolution", default="640x360")
    ap.add_argument("--plane", default="ransac", choices=("ransac", "world", "none"))
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--seed", type=int, default=0, help="scene seed (placement, textures, noise)")
    args = ap.parse_args()
    w, h = (int(v) for v in args.resolution.lower().split("x"))
    cfg = Objects3DConfig(plane=args.plane)
    print(
        f"frames {args.frames}, {w}x{h}, plane {args.plane}, seed {args.seed}, SGBM depth + GT masks, world frame"
    )
    head = (
        f"{'scenario':10s} {'object':15s} {'|v|gt':>6s} {'vel err':>7s} {'|v|rest':>7s} {'hid max':>7s} "
        f"{'hid med':>7s} {'resumed':>7s} {'size err L/W/H %':>17s} {'bottom':>6s} {'frame L/W/H':>12s} {'lat pred':>8s} {'lat raw':>7s} {'vs meas':>11s}"
    )
    print(head)
    print(
        f"{'':10s} {'':15s} {'cm/s':>6s} {'cm/s':>7s} {'cm/s':>7s} {'cm':>7s} {'cm':>7s} {'':>7s} {'':>17s} {'mm':>6s} {'%':>12s} {'cm':>8s} {'cm':>7s} {'pred/raw cm':>11s}"
    )
    moving_lat = []
    for name in args.scenarios:
        t0 = time.perf_counter()
        run = run_synthetic(name, frames=args.frames, resolution=(w, h), config=cfg, seed=args.seed)
        for r in summarize(run):
            size = "/".join(_f(v, 100, 0) for v in r["size_rel_err"])
            frame = "/".join(_f(v, 100, 0) for v in r["size_rel_err_frame"])
            resumed = "-" if r["resumed"] is None else ("yes" if r["resumed"] else "NO")
            print(
                f"{name:10s} {r['label']:15s} {_f(r['speed_gt_mps'], 100)} {_f(r['velocity_err_mps'], 100, 2):>7s} "
                f"{_f(r['speed_at_rest_mps'], 100, 2):>7s} {_f(r['hidden_err_max_m'], 100):>7s} "
                f"{_f(r['hidden_err_median_m'], 100):>7s} {resumed:>7s} {size:>17s} {_f(r['bottom_m'], 1000):>6s} {frame:>12s} "
                f"{_f(r['latency_pred_err_m'], 100, 2):>8s} {_f(r['latency_raw_err_m'], 100, 2):>7s} "
                f"{_f(r['latency_pred_vs_meas_m'], 100, 2) + '/' + _f(r['latency_raw_vs_meas_m'], 100, 2):>11s}"
            )
            if r["speed_gt_mps"] > 0:
                moving_lat.append((f"{name} {r['label']}", r))
        print(f"  ({name}: {time.perf_counter() - t0:.0f} s)")
    for what, r in moving_lat:
        vs_gt = _closer(r["latency_pred_err_m"], r["latency_raw_err_m"])
        vs_meas = _closer(r["latency_pred_vs_meas_m"], r["latency_raw_vs_meas_m"])
        print(
            f"latency 200 ms, {what}: predict(now) closer than the raw centre: vs GT {vs_gt} "
            f"({_f(r['latency_pred_err_m'], 100, 2)} vs {_f(r['latency_raw_err_m'], 100, 2)} cm), "
            f"vs the later measurement {vs_meas} ({_f(r['latency_pred_vs_meas_m'], 100, 2)} vs "
            f"{_f(r['latency_raw_vs_meas_m'], 100, 2)} cm)"
        )


if __name__ == "__main__":
    main()
