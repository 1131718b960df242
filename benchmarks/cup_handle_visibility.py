"""How much of the cup's handle the ``orbit`` scene's camera sees, from the GT depth and masks.

    python benchmarks/cup_handle_visibility.py [--frames 60] [--seeds 0 1 2 3 4]

The cup's GT length (11 cm) is its body (8 cm) plus the handle. Per seed and frame, the handle's mesh
vertices beyond the body are projected into the left image; a vertex counts as seen when a pixel within
1 px of it belongs to the cup in the GT mask at its depth (within 8 mm: the tube is 11 mm thick, so its
far side is not). A box fitted to what the camera sees cannot have the handle's length in frames where
the handle is not seen. Also prints the minimum-area rectangle of the cup's complete footprint: the
support box's yaw criterion, which for a mug is not the handle's axis.
"""

from __future__ import annotations

import argparse

import numpy as np

from stereotrack.sources.synthetic import SynthConfig, SyntheticSource
from stereotrack.sources.synthetic.scenes import make_cup


def handle_seen(seed: int, frames: int, resolution: tuple[int, int]) -> np.ndarray:
    """(frames,) share of the handle's outer vertices seen in each frame of ``orbit`` with ``seed``."""
    with SyntheticSource(SynthConfig("orbit", frames=frames, resolution=resolution, seed=seed)) as src:
        k = next(i for i, o in enumerate(src.scene.objects) if o.label == "cup")
        obj = src.scene.objects[k]
        body, handle = obj.parts[0].mesh.vertices, obj.parts[1].mesh.vertices
        tip = handle[handle[:, 0] > np.hypot(body[:, 0], body[:, 1]).max() + 0.005]
        c, s = np.cos(obj.yaw), np.sin(obj.yaw)
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        cam = src.camera
        shares = []
        for frame in src:
            assert frame.gt is not None and frame.gt.depth is not None and frame.gt.masks is not None
            assert frame.pose is not None  # synthetic frames carry both
            T = np.linalg.inv(frame.pose)
            pc = (tip @ Rz.T + obj.position_at(frame.index)) @ T[:3, :3].T + T[:3, 3]
            u = np.round(cam.fx * pc[:, 0] / pc[:, 2] + cam.cx).astype(int)
            v = np.round(cam.fy * pc[:, 1] / pc[:, 2] + cam.cy).astype(int)
            seen = 0
            for j in np.flatnonzero((u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)):
                win = (slice(max(v[j] - 1, 0), v[j] + 2), slice(max(u[j] - 1, 0), u[j] + 2))
                near = np.abs(frame.gt.depth[win] - pc[j, 2]) < 0.008
                seen += bool(((frame.gt.masks[win] == k + 1) & near).any())
            shares.append(seen / len(tip))
    return np.array(shares)


def min_area_footprint() -> tuple[float, float, float, np.ndarray]:
    """(angle deg from the handle's axis, length, width, GT extent (2,)) of the cup's min-area rectangle."""
    cup = make_cup(np.random.default_rng(0))
    xy = np.concatenate([p.mesh.vertices for p in cup.parts])[:, :2]
    best = (np.inf, 0.0, 0.0, 0.0)
    for deg in np.arange(0.0, 90.0, 0.5):
        a = np.deg2rad(deg)
        x, y = xy @ [np.cos(a), np.sin(a)], xy @ [-np.sin(a), np.cos(a)]
        area = float(np.ptp(x) * np.ptp(y))
        if area < best[0]:
            best = (area, float(deg), float(max(np.ptp(x), np.ptp(y))), float(min(np.ptp(x), np.ptp(y))))
    return best[1], best[2], best[3], np.ptp(xy, axis=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--resolution", default="640x360")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    args = ap.parse_args()
    w, h = (int(x) for x in args.resolution.lower().split("x"))
    print(f"orbit, {args.frames} frames, {w}x{h}: share of the cup handle's outer vertices seen (GT)")
    print(f"{'seed':>4s} {'median':>6s} {'frames >= 25 %':>14s} {'frames none':>11s}")
    for seed in args.seeds:
        s = handle_seen(seed, args.frames, (w, h))
        print(f"{seed:4d} {np.median(s):6.2f} {np.mean(s >= 0.25):14.2f} {np.mean(s == 0):11.2f}")
    deg, length, width, ext = min_area_footprint()
    print(
        f"cup footprint (complete, GT mesh): extent {ext[0] * 100:.1f} x {ext[1] * 100:.1f} cm; its "
        f"minimum-area rectangle {length * 100:.1f} x {width * 100:.1f} cm at {deg:.1f} deg to the handle "
        f"(length {length / ext[0] - 1:+.0%} vs the GT length)"
    )


if __name__ == "__main__":
    main()
