"""Render speed of the synthetic scenarios (issue 2 target: 20 frames at 640x360 in < 20 s).

    python benchmarks/synth_speed.py [--frames 20] [--resolution 640x360] [--renderer auto|tiny|egl]
        [--scenarios apple fruit-1 ...] [--write]

Prints: scenario, renderer, resolution, frames, seconds, s/frame, cpu_s. ``--write`` times render_recording
(PNG writing included) into a temporary folder instead of iterating the source.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from stereotrack.sources.synthetic import (
    SynthConfig,
    SyntheticSource,
    list_scenarios,
    render_recording,
    resolve_renderer,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--resolution", default="640x360")
    ap.add_argument("--renderer", default="auto", choices=["auto", "tiny", "egl"])
    ap.add_argument("--scenarios", nargs="*", default=None)
    ap.add_argument("--write", action="store_true", help="time render_recording (with PNG writing)")
    args = ap.parse_args()
    names = args.scenarios or [n for n, _ in list_scenarios()]
    # cpu_s (this process, all threads) next to wall seconds: on a shared machine wall time includes waiting.
    print(
        f"{'scenario':<16} {'renderer':<8} {'resolution':<10} {'frames':>6} {'seconds':>8} {'s/frame':>8} {'cpu_s':>7}"
    )
    for name in names:
        cfg = SynthConfig.from_options(
            name, frames=args.frames, resolution=args.resolution, renderer=args.renderer
        )
        t0, c0 = time.perf_counter(), time.process_time()
        if args.write:
            renderer = resolve_renderer(cfg.renderer)
            with tempfile.TemporaryDirectory() as tmp:
                render_recording(cfg, Path(tmp) / "rec", progress=False)
        else:
            with SyntheticSource(cfg) as src:
                renderer = src.renderer_name
                for _ in src:
                    pass
        dt, cpu = time.perf_counter() - t0, time.process_time() - c0
        print(
            f"{name:<16} {renderer:<8} {args.resolution:<10} {args.frames:>6} {dt:>8.2f} "
            f"{dt / args.frames:>8.3f} {cpu:>7.2f}"
        )


if __name__ == "__main__":
    main()
