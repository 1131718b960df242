"""The classical tracker on DAVIS-format real video: J, F, J&F per sequence and their mean, FPS.

Every object of the first annotated frame is prompted there with its ground-truth mask (``--prompt
mask``) or the tight box of that mask (``--prompt box``) and tracked through the sequence. Scores
follow the DAVIS evaluation (davis2017-evaluation): per object, J (IoU) and F (boundary F-measure,
``stereotrack.eval.metrics``) averaged over the annotated frames except the first (the prompt) and the
last; J&F = (J + F) / 2; an object's scores are averaged into its sequence, sequences into the mean.
``--depth none`` tracks on colour and flow alone (mono video); ``--depth sgbm`` feeds SGBM on the pair
the mono source delivers (right = left: the "untrustworthy depth" case). ``ms/frame`` is the
tracker's ``step`` alone, wall clock; ``CPU ms`` its process CPU time (steadier under load);
``trk CPU`` the same over the frames after the prompt frame (propagation without the one-off prompt cut).

    python benchmarks/vos_davis.py --davis ../shared/davis-dev --prompt mask
    python benchmarks/vos_davis.py --davis ../shared/davis-dev --prompt box camel cows --frames 20
    python benchmarks/vos_davis.py --davis ROOT --set work_long_side=480 --json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stereotrack.eval.metrics import j_and_f_scores
from stereotrack.sources.davis import DavisSequence, find_sequences, mono_camera
from stereotrack.track.classical import ClassicalTracker, ClassicalTrackerConfig


@dataclass
class SeqResult:
    name: str
    frames: int
    objects: int
    j: float
    f: float
    jf: float
    ms: float
    cpu_ms: float
    cpu_track_ms: float
    """CPU ms per frame after the prompt frame (propagation alone, without the one-off prompt cut)."""
    per_frame_j: list[float]


def tight_box(mask: np.ndarray) -> np.ndarray:
    """[x0, y0, x1, y1] pixel extents of a mask (DAVIS box prompts are the mask's tight box)."""
    ys, xs = np.nonzero(mask)
    return np.array([xs.min(), ys.min(), xs.max(), ys.max()], float)


def parse_sets(items: list[str]) -> dict[str, object]:
    """``key=value`` overrides of ClassicalTrackerConfig fields, typed like the field's default."""
    fields = {f.name: f for f in dataclasses.fields(ClassicalTrackerConfig)}
    defaults = ClassicalTrackerConfig()
    out: dict[str, object] = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or key not in fields:
            raise SystemExit(f"--set {item!r}: expected FIELD=VALUE with FIELD one of {sorted(fields)}")
        cur = getattr(defaults, key)
        if isinstance(cur, bool):
            out[key] = val.lower() in ("1", "true", "yes", "on")
        elif isinstance(cur, int):
            out[key] = int(val)
        elif isinstance(cur, float):
            out[key] = float(val)
        elif isinstance(cur, tuple):
            out[key] = tuple(float(v) for v in val.split(","))
        else:
            out[key] = val
    return out


def run_sequence(
    seq: DavisSequence,
    prompt: str,
    depth: str,
    frames: int | None,
    config: ClassicalTrackerConfig,
) -> SeqResult:
    n = len(seq.frames) if frames is None else min(frames, len(seq.frames))
    images = [seq.image(k) for k in range(n)]
    gts = {k: a for k in range(n) if (a := seq.annotation(k)) is not None}
    first = min(gts) if gts else None
    if first is None:
        raise SystemExit(f"{seq.name}: no annotated frame, nothing to prompt or score")
    h, w = images[0].shape[:2]
    cam = mono_camera(w, h)
    sgbm = None
    if depth == "sgbm":
        from stereotrack.depth import SGBMDepth

        sgbm = SGBMDepth(cam)
    tracker = ClassicalTracker(cam, config)
    ids = [int(i) for i in np.unique(gts[first]) if i != 0]
    scores: dict[int, list[tuple[float, float]]] = {i: [] for i in ids}
    t_step = c_step = c_first = 0.0
    last_scored = max(gts)
    for k in range(first, n):
        if k == first:
            for i in ids:
                m = gts[first] == i
                if prompt == "mask":
                    tracker.add_object(i, mask=m)
                else:
                    tracker.add_object(i, box=tight_box(m))
        z = None if sgbm is None else sgbm.depth(images[k], images[k])
        t0, c0 = time.perf_counter(), time.process_time()
        out = tracker.step(images[k], z)
        t_step += time.perf_counter() - t0
        c_step += time.process_time() - c0
        if k == first:
            c_first = c_step
        if k in (first, last_scored) or k not in gts:
            continue
        rows = {int(j): r for r, j in enumerate(out.ids)}
        for i in ids:
            g = gts[k] == i
            p = out.masks[rows[i]] if i in rows else np.zeros_like(g)
            s = j_and_f_scores(p, g)
            scores[i].append((s.j, s.f))
    per_obj = [np.mean(np.asarray(v), axis=0) for v in scores.values() if v]
    j, f = np.mean(per_obj, axis=0).tolist() if per_obj else [float("nan")] * 2
    per_frame = [float(np.mean([scores[i][t][0] for i in ids])) for t in range(len(scores[ids[0]]))]
    steps = n - first
    c_track = 1000 * (c_step - c_first) / max(steps - 1, 1)
    return SeqResult(
        seq.name,
        n,
        len(ids),
        j,
        f,
        (j + f) / 2,
        1000 * t_step / steps,
        1000 * c_step / steps,
        c_track,
        per_frame,
    )


def format_table(results: list[SeqResult], title: str) -> str:
    head = f"{'sequence':<16} {'frames':>6} {'obj':>3} {'J':>6} {'F':>6} {'J&F':>6} {'ms/frame':>8} {'CPU ms':>6} {'trk CPU':>7} {'FPS':>6}"
    lines = [title, head, "-" * len(head)]
    for r in results:
        lines.append(
            f"{r.name:<16} {r.frames:>6} {r.objects:>3} {r.j:>6.3f} {r.f:>6.3f} {r.jf:>6.3f} "
            f"{r.ms:>8.1f} {r.cpu_ms:>6.1f} {r.cpu_track_ms:>7.1f} {1000 / r.ms:>6.1f}"
        )
    lines.append("-" * len(head))
    mj, mf = np.mean([r.j for r in results]), np.mean([r.f for r in results])
    ms = np.mean([r.ms for r in results])
    lines.append(
        f"{'mean':<16} {'':>6} {'':>3} {mj:>6.3f} {mf:>6.3f} {(mj + mf) / 2:>6.3f} {ms:>8.1f} "
        f"{np.mean([r.cpu_ms for r in results]):>6.1f} {np.mean([r.cpu_track_ms for r in results]):>7.1f} "
        f"{1000 / ms:>6.1f}"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequences", nargs="*", help="sequence names (default: every sequence under --davis)")
    ap.add_argument("--davis", type=Path, required=True, help="DAVIS-format root or sequence folder")
    ap.add_argument("--prompt", choices=("mask", "box"), default="mask", help="first-frame prompt")
    ap.add_argument("--depth", choices=("none", "sgbm"), default="none", help="depth fed to the tracker")
    ap.add_argument("--frames", type=int, default=None, help="use only the first N frames of each sequence")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="tracker config field")
    ap.add_argument("--json", action="store_true", help="print JSON instead of the table")
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if not args.davis.exists():
        print(f"--davis {args.davis}: no such folder (give a DAVIS-format root)", file=sys.stderr)
        return 2
    seqs = find_sequences(args.davis)
    if args.sequences:
        by_name = {s.name: s for s in seqs}
        missing = [n for n in args.sequences if n not in by_name]
        if missing:
            print(f"unknown sequence(s) {missing}; {args.davis} has {sorted(by_name)}", file=sys.stderr)
            return 2
        seqs = [by_name[n] for n in args.sequences]
    if not seqs:
        print(
            f"{args.davis}: no DAVIS sequence (expected <seq>/JPEGImages/ or JPEGImages/480p/<seq>/)",
            file=sys.stderr,
        )
        return 2
    config = ClassicalTrackerConfig(**parse_sets(args.set))  # type: ignore[arg-type]
    results = []
    for s in seqs:
        results.append(run_sequence(DavisSequence.load(s), args.prompt, args.depth, args.frames, config))
    if args.json:
        print(json.dumps([dataclasses.asdict(r) for r in results], indent=1))
    else:
        title = f"DAVIS {args.davis} prompt={args.prompt} depth={args.depth} {' '.join(args.set)}".rstrip()
        print(format_table(results, title))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
