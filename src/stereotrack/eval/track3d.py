"""Score 3-D tracks, boxes and latency compensation against a synthetic scene's GT object poses.

``run_synthetic`` renders a scenario, computes SGBM depth, takes the GT masks as the 2-D tracker's
output (so the score is that of the 3-D stage alone, not of a segmenter), runs ``Objects3DStage``
frame by frame and records, per frame and object, the estimate beside the truth (world frame);
``summarize`` reduces the records to the numbers the issue asks for:

- ``velocity_err_mps``: median |v_est - v_gt| over the frames after ``warmup_s`` (moving objects), and
  ``speed_at_rest_mps``: median |v_est| (objects at rest);
- ``hidden_err_m``: max and median |p_est - p_gt| over the frames the object is wholly hidden, and
  ``resumed``: the same track took the first measurement after it came back (no restart);
- box ``size_rel_err``: median relative error per axis (length, width, height vs the GT extents sorted
  the same way) and ``bottom_m``: median |height of the box bottom above the table|, of the box fused
  over the track (``Frame3D.fused_boxes``: the one a user of a rigid object's size reads); the same for
  the per-frame box (what one view shows) in ``size_rel_err_frame`` / ``bottom_frame_m``;
- latency: median |predict(t + latency) - p_gt(t + latency)| against |raw measurement(t) - p_gt(t +
  latency)| (what a planner would use without prediction); and the same two against the measurement
  taken at t + latency instead of the truth (``latency_*_vs_meas_m``, frames whose measurements the
  track took): the box centre of a partly seen object is off its GT centre by a steady offset (a cup
  whose handle is out of view: ~1 cm), which both sides share, so this pair scores the prediction alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stereotrack.objects3d import Objects3DConfig, Objects3DStage

__all__ = ["Inputs", "Record", "Run", "render_inputs", "run_synthetic", "score_inputs", "summarize"]


@dataclass
class Record:
    """One object in one frame (world frame, metres)."""

    frame: int
    obj_id: int
    label: str
    gt_pixels: int
    gt_position: np.ndarray
    gt_velocity: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    predicted: bool
    measured: np.ndarray
    box_size: np.ndarray | None
    box_bottom_m: float
    fused_size: np.ndarray | None
    fused_bottom_m: float
    latency_position: np.ndarray
    gt_latency_position: np.ndarray
    track_updates: int


@dataclass
class Run:
    scenario: str
    frames: int
    fps: float
    gt_sizes: dict[int, np.ndarray]
    records: list[Record] = field(default_factory=list)
    latency_s: float = 0.2


@dataclass
class Inputs:
    """What the 3-D stage sees of one rendered scenario (SGBM depth, GT masks, poses) and its truth:
    rendering and SGBM dominate the cost, so a sweep of 3-D settings renders once and scores many times."""

    scenario: str
    fps: float
    labels: dict[int, str]
    gt_sizes: dict[int, np.ndarray]
    gt_poses: dict[str, dict[str, dict[str, Any]]]
    camera: Any
    ids: np.ndarray
    frames: list[tuple[int, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = field(
        default_factory=list
    )
    """(index, timestamp, T_world_cam, depth, masks, left image) per frame."""


def render_inputs(
    scenario: str,
    frames: int = 30,
    resolution: tuple[int, int] = (640, 360),
    seed: int = 0,
    clean: bool = False,
) -> Inputs:
    """Render ``scenario`` and compute its SGBM depth and GT masks per frame."""
    from stereotrack.depth.sgbm import SGBMDepth
    from stereotrack.sources.synthetic import SynthConfig, SyntheticSource

    with SyntheticSource(
        SynthConfig(scenario, frames=frames, resolution=resolution, seed=seed, clean=clean)
    ) as src:
        sizes = {}
        for k, obj in enumerate(src.scene.objects):
            e = obj.extent
            sizes[k + 1] = np.r_[sorted(e[:2])[::-1], e[2]]
        labels = dict(src.labels)
        ids = np.array(sorted(labels), dtype=np.int64)
        out = Inputs(scenario, src.config.fps, labels, sizes, src.object_poses(), src.camera, ids)
        sgbm = SGBMDepth(src.camera, 0.2, 2.0)
        for frame in src:
            assert frame.gt is not None and frame.gt.masks is not None and frame.pose is not None  # synthetic
            masks = np.stack([frame.gt.masks == i for i in ids])
            depth = sgbm.estimate(frame)
            out.frames.append((frame.index, frame.timestamp, frame.pose, depth, masks, frame.left))
    return out


def run_synthetic(
    scenario: str,
    frames: int = 30,
    resolution: tuple[int, int] = (640, 360),
    config: Objects3DConfig | None = None,
    latency_s: float = 0.2,
    seed: int = 0,
    clean: bool = False,
) -> Run:
    """Render ``scenario`` and run the 3-D stage on SGBM depth with GT masks (see the module docstring)."""
    return score_inputs(render_inputs(scenario, frames, resolution, seed, clean), config, latency_s)


def score_inputs(inputs: Inputs, config: Objects3DConfig | None = None, latency_s: float = 0.2) -> Run:
    """Run the 3-D stage over rendered ``inputs`` and record estimate beside truth per frame and object."""
    stage = Objects3DStage(inputs.camera, config)
    ids, labels, gt = inputs.ids, inputs.labels, inputs.gt_poses
    run = Run(inputs.scenario, len(inputs.frames), inputs.fps, inputs.gt_sizes, latency_s=latency_s)
    for index, timestamp, pose, depth, masks, left in inputs.frames:
        pixels = masks.sum(axis=(1, 2))
        out = stage.step(timestamp, ids, masks, pixels > 0, depth, pose, left)
        R, t = pose[:3, :3], pose[:3, 3]
        poses = gt.get(str(index), {})
        for row, obj_id in enumerate(ids):
            truth = poses.get(str(obj_id))
            if truth is None:  # out of the scene this frame
                continue
            gp, gv = np.array(truth["position_m"]), np.array(truth["velocity_mps"])
            box = out.boxes[row]
            bottom = np.nan
            size = None
            if box is not None:
                bw = box.transformed(pose)
                size = box.size_m.copy()
                if box.on_plane:
                    bottom = float(bw.center_m[2] - box.size_m[2] / 2)
            fused = None if out.fused_boxes is None else out.fused_boxes[row]
            fused_size, fused_bottom = None, np.nan
            if fused is not None:
                fused_size = fused.size_m.copy()
                if fused.on_plane:
                    fused_bottom = float(fused.transformed(pose).center_m[2] - fused.size_m[2] / 2)
            track = stage.tracker.tracks.get(int(obj_id))
            lat = np.full(3, np.nan)
            if track is not None:
                lat = stage.predict_world(int(obj_id), timestamp + latency_s).position_m
            run.records.append(
                Record(
                    frame=index,
                    obj_id=int(obj_id),
                    label=labels[int(obj_id)],
                    gt_pixels=int(pixels[row]),
                    gt_position=gp,
                    gt_velocity=gv,
                    position=np.asarray(out.states.position_world_m)[row].copy(),
                    velocity=np.asarray(out.states.velocity_world_mps)[row].copy(),
                    predicted=bool(out.states.predicted[row]),
                    measured=R @ out.measured_m[row] + t,
                    box_size=size,
                    box_bottom_m=bottom,
                    fused_size=fused_size,
                    fused_bottom_m=fused_bottom,
                    latency_position=lat,
                    gt_latency_position=gp + gv * latency_s,
                    track_updates=0 if track is None else track.updates,
                )
            )
    return run


def summarize(run: Run, warmup_s: float = 0.33) -> list[dict[str, Any]]:
    """One row per object with the scores described in the module docstring (NaN where not defined)."""
    rows = []
    for obj_id in sorted({r.obj_id for r in run.records}):
        recs = [r for r in run.records if r.obj_id == obj_id]
        t0 = recs[0].frame
        late = [r for r in recs if (r.frame - t0) / run.fps >= warmup_s and r.gt_pixels > 0]
        speed_gt = float(np.median([np.linalg.norm(r.gt_velocity) for r in recs]))
        moving = speed_gt > 1e-6
        verr = [np.linalg.norm(r.velocity - r.gt_velocity) for r in late]
        speed = [np.linalg.norm(r.velocity) for r in late]
        hidden = [r for r in recs if r.gt_pixels == 0]
        herr = [np.linalg.norm(r.position - r.gt_position) for r in hidden]
        resumed = None
        if hidden:
            last_hidden = max(r.frame for r in hidden)
            before = max((r.track_updates for r in recs if r.frame < min(h.frame for h in hidden)), default=0)
            after = [r for r in recs if r.frame > last_hidden and not r.predicted]
            # the track went on (its update count kept growing) rather than restarting at 1
            resumed = bool(after) and after[0].track_updates > before
        gt_size = run.gt_sizes[obj_id]
        rel, bottoms = _size_errors(
            [(r.fused_size, r.fused_bottom_m) for r in recs if r.gt_pixels > 0], gt_size
        )
        rel_frame, bottoms_frame = _size_errors(
            [(r.box_size, r.box_bottom_m) for r in recs if r.gt_pixels > 0], gt_size
        )
        lat = [r for r in late if np.isfinite(r.latency_position).all() and np.isfinite(r.measured).all()]
        by_frame = {r.frame: r for r in recs}
        ahead = round(run.latency_s * run.fps)
        pairs = [  # both measurements taken by the track (a partly hidden object's is off by centimetres)
            (r, by_frame[r.frame + ahead])
            for r in lat
            if r.frame + ahead in by_frame
            and not r.predicted
            and not by_frame[r.frame + ahead].predicted
            and np.isfinite(by_frame[r.frame + ahead].measured).all()
        ]
        rows.append(
            {
                "latency_pred_vs_meas_m": _median(
                    [np.linalg.norm(a.latency_position - b.measured) for a, b in pairs]
                ),
                "latency_raw_vs_meas_m": _median([np.linalg.norm(a.measured - b.measured) for a, b in pairs]),
                "scenario": run.scenario,
                "id": obj_id,
                "label": recs[0].label,
                "speed_gt_mps": speed_gt,
                "velocity_err_mps": float(np.median(verr)) if moving and verr else np.nan,
                "speed_at_rest_mps": float(np.median(speed)) if not moving and speed else np.nan,
                "hidden_frames": len(hidden),
                "hidden_err_max_m": float(np.max(herr)) if herr else np.nan,
                "hidden_err_median_m": float(np.median(herr)) if herr else np.nan,
                "resumed": resumed,
                "size_rel_err": np.median(rel, axis=0),
                "size_rel_err_max": np.max(np.abs(rel), axis=0),
                "bottom_m": float(np.median(bottoms)) if bottoms else np.nan,
                "size_rel_err_frame": np.median(rel_frame, axis=0),
                "bottom_frame_m": float(np.median(bottoms_frame)) if bottoms_frame else np.nan,
                "latency_pred_err_m": float(
                    np.median([np.linalg.norm(r.latency_position - r.gt_latency_position) for r in lat])
                )
                if lat
                else np.nan,
                "latency_raw_err_m": float(
                    np.median([np.linalg.norm(r.measured - r.gt_latency_position) for r in lat])
                )
                if lat
                else np.nan,
                "position_err_m": float(np.median([np.linalg.norm(r.position - r.gt_position) for r in late]))
                if late
                else np.nan,
            }
        )
    return rows


def _size_errors(
    boxes: list[tuple[np.ndarray | None, float]], gt_size: np.ndarray
) -> tuple[np.ndarray, list[float]]:
    """(frames, 3) relative size errors and |bottom heights| of the frames with a box."""
    sized = [(s, b) for s, b in boxes if s is not None]
    rel = np.array([s / gt_size - 1 for s, _ in sized]) if sized else np.full((1, 3), np.nan)
    return rel, [abs(b) for _, b in sized if np.isfinite(b)]


def _median(values: list[Any]) -> float:
    return float(np.median(values)) if values else float("nan")
