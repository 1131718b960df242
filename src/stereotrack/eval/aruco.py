"""Depth accuracy against ArUco markers / ChArUco boards (thesis §2.3 and §4.3, Figure 5.2).

Per frame: detect the markers (OpenCV ``ArucoDetector``, sub-pixel corners), estimate each marker's
pose (``solvePnP`` with ``SOLVEPNP_IPPE_SQUARE``; ChArUco boards: the interpolated chessboard corners
and ``SOLVEPNP_SQPNP``), so every reference point (the 4 corners and the centre of a marker, or every
board corner) has an ArUco-derived 3-D position P_hat in the left camera. The depth under test is
sampled (bilinear over valid neighbours) at the point's pixel (the detected sub-pixel corner; a
marker centre is where the detected diagonals cross, the exact projective image of the centre) and
back-projected to P. The error of a point is ||P - P_hat|| (Euclidean, all three axes, eq. 2.4).
Points are grouped by their ArUco depth Z_hat into bins of ``bin_m``; each bin reports the RMSE and
the sample count (eq. 2.5); ``a*Z^2 + b*Z + c`` and ``a*exp(b*Z)`` are fitted to the RMSE curve
(eq. 2.6, ``scipy.optimize.curve_fit``) with their R^2 on the bins.

What it measures: the depth's error *plus* the marker's own pose error, which grows as Z^2/(fx*s)
(about 12 mm at 1 m for a 50 mm marker at fx = 700 px; a board divides it by sqrt(corners / 4)). With ground-truth depth the reported error
is that pose error alone. A single small marker is therefore a poor reference far away; ChArUco
boards (many corners, a large extent) are far better. ``warnings`` says when the modelled pose error
reaches half the measured RMSE in some bin.

JSON (``evaluate_aruco``'s return value, ``stereotrack eval aruco --json``)::

    {"bins": [{"z_m": 0.31, "z_lo_m": 0.30, "z_hi_m": 0.32, "rmse_m": 0.0021, "n": 40,
               "mean_m": 0.0018, "max_m": 0.0049, "pose_model_m": 0.0009}, ...],
     "fits": {"poly": {"a": ..., "b": ..., "c": ..., "r2": 0.97},
              "exp": {"a": ..., "b": ..., "r2": 0.95}},        # a fit is null with too few bins
     "overall": {"rmse_m": ..., "n": ..., "invalid_depth": ...},
     "targets": [{"target": "DICT_6X6_250:0", "detections": 20, "points": 100}, ...],
     "frames": 30, "frames_with_detections": 28, "depth": "sgbm", "recording": "...",
     "config": {...}, "warnings": ["..."], "samples": [...]  (only with samples=True)}

``z_m`` is the bin centre; ``pose_model_m`` the modelled pose error of the target at that depth.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.eval.aruco_detect import MarkerDetector
from stereotrack.eval.aruco_fits import (
    backproject,
    bin_errors,
    fit_error_curves,
    pose_error_model,
    sample_depth,
)
from stereotrack.frame import StereoFrame

__all__ = [
    "ArucoConfig",
    "PointSample",
    "detect_targets",
    "evaluate_aruco",
    "evaluate_aruco_frames",
    "format_aruco_table",
    "plot_aruco",
]


@dataclass(frozen=True)
class ArucoConfig:
    """What to detect and how to bin."""

    dictionary: str = "DICT_6X6_250"
    """OpenCV predefined dictionary of the markers (or of the ChArUco board's markers), or a dictionary file
    (cv2.aruco readDictionary format: nmarkers, markersize, marker_0...)."""
    marker_size_m: float = 0.06
    """Side of a marker's black square, metres (for ChArUco: the marker inside a square)."""
    bin_m: float = 0.02
    """Depth bin width, metres (thesis: 20 mm)."""
    max_depth_m: float | None = 0.855
    """Points whose ArUco depth is beyond this are dropped (thesis: the arm's 855 mm reach); None = all."""
    min_depth_m: float = 0.0
    """Points nearer than this are dropped."""
    marker_ids: tuple[int, ...] | None = None
    """Only these marker ids (single markers); None = every id of the dictionary."""
    charuco: tuple[int, int] | None = None
    """ChArUco board (columns, rows) of squares; None = single markers."""
    square_m: float | None = None
    """ChArUco square side, metres (required with ``charuco``)."""
    min_samples: int = 5
    """Bins with fewer points than one whole marker detection (4 corners + centre) are reported but
    left out of the fits: a bin holding part of one frame's marker carries that pose error, not a trend."""
    min_charuco_corners: int = 6
    """A board pose needs at least this many interpolated corners."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.marker_size_m) and self.marker_size_m > 0):  # NaN fails every comparison
            raise ValueError(f"--marker-size must be positive (metres, e.g. 0.06), got {self.marker_size_m}")
        if not (math.isfinite(self.bin_m) and self.bin_m > 0):
            raise ValueError(f"--bin must be positive (metres, e.g. 0.02), got {self.bin_m}")
        for name in ("max_depth_m", "min_depth_m", "square_m"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0 (metres), got {v}")
        if self.max_depth_m is not None and self.max_depth_m <= self.min_depth_m:
            raise ValueError(
                f"--max-depth {self.max_depth_m} must be above --min-depth {self.min_depth_m} (an empty range)"
            )
        if self.charuco is not None:
            if self.square_m is None or self.square_m <= self.marker_size_m:
                raise ValueError(
                    f"a ChArUco board needs --square S larger than --marker-size ({self.marker_size_m}), "
                    f"got square_m={self.square_m}"
                )
            if min(self.charuco) < 2:
                raise ValueError(f"charuco must be COLSxROWS squares, each >= 2, got {self.charuco}")

    @property
    def target_size_m(self) -> float:
        """Size entering the pose-error model: the marker side, or the board's larger extent."""
        if self.charuco is not None and self.square_m is not None:
            return max(self.charuco) * self.square_m
        return self.marker_size_m

    @property
    def pose_points(self) -> int:
        """Points the pose rests on: a marker's 4 corners, or every inner corner of the board."""
        if self.charuco is not None:
            return (self.charuco[0] - 1) * (self.charuco[1] - 1)
        return 4


@dataclass(frozen=True)
class PointSample:
    """One reference point of one frame."""

    frame: int
    target: str
    """``DICT:id`` for a marker, ``charuco`` for a board."""
    point: str
    """``c0``..``c3`` / ``centre`` for a marker, ``k<id>`` for a board corner."""
    pixel: tuple[float, float]
    aruco_xyz: tuple[float, float, float]
    """P_hat from the pose, left camera frame, metres."""
    depth_xyz: tuple[float, float, float] | None
    """P from the depth under test; None where it had no valid depth at the pixel."""

    @property
    def z(self) -> float:
        return self.aruco_xyz[2]

    @property
    def error(self) -> float:
        if self.depth_xyz is None:
            return math.nan
        return float(np.linalg.norm(np.subtract(self.depth_xyz, self.aruco_xyz)))


def detect_targets(gray: np.ndarray, camera: StereoCamera, config: ArucoConfig) -> list[dict[str, Any]]:
    """Markers (or the board) found in one grey image: name, point names, pixels, ArUco 3-D points."""
    return [
        {"target": t.name, "points": t.points, "pixels": t.pixels, "aruco_xyz": t.aruco_xyz}
        for t in _detector(config).targets(gray, camera)
    ]


def _detector(cfg: ArucoConfig) -> MarkerDetector:
    return MarkerDetector(
        cfg.dictionary, cfg.marker_size_m, cfg.charuco, cfg.square_m, cfg.marker_ids, cfg.min_charuco_corners
    )


# ---- evaluation ------------------------------------------------------------------------------------------
DepthFn = Callable[[StereoFrame], np.ndarray]


def _depth_fn(kind: str, camera: StereoCamera) -> tuple[str, DepthFn | None]:
    """The registered depth backend ``kind`` as a function of the frame ("auto": chosen per frame)."""
    if kind == "auto":
        return "auto", None
    from stereotrack import registry
    from stereotrack.depth import make_depth  # lazy: a stage; eval tools sit above the stages

    if kind not in registry.names("depth"):
        raise ValueError(f"depth must be 'auto' or one of {', '.join(registry.names('depth'))}, got {kind!r}")
    estimator = make_depth(kind, camera)
    return kind, lambda frame: np.asarray(estimator.estimate(frame), np.float32)


def evaluate_aruco_frames(
    frames: Iterable[StereoFrame],
    camera: StereoCamera,
    config: ArucoConfig | None = None,
    depth: str | DepthFn = "auto",
    samples: bool = False,
) -> dict[str, Any]:
    """Run the protocol over frames; ``depth`` is "sgbm" | "camera" | "gt" | "auto" (the frame's camera
    depth when it has one, else SGBM) or a function frame -> depth map (m, NaN unknown)."""
    cfg = config or ArucoConfig()
    detector = _detector(cfg)
    fn: DepthFn | None
    if callable(depth):
        depth_name, fn = "custom", depth
    else:
        depth_name, fn = _depth_fn(depth, camera)
    sgbm_fn: DepthFn | None = None
    records: list[PointSample] = []
    n_frames = n_detected = 0
    per_target: dict[str, list[int]] = {}
    for frame in frames:
        n_frames += 1
        gray = cv2.cvtColor(frame.left, cv2.COLOR_RGB2GRAY)
        targets = detector.targets(gray, camera)
        if not targets:
            continue
        n_detected += 1
        if fn is None:  # auto: decided on the first frame that needs depth
            if frame.depth is not None:
                depth_name, fn = _depth_fn("camera", camera)
            else:
                sgbm_fn = sgbm_fn or _depth_fn("sgbm", camera)[1]
                depth_name, fn = "sgbm", sgbm_fn
        assert fn is not None
        dmap = fn(frame)
        if dmap.shape != (camera.height, camera.width):
            raise ValueError(
                f"frame {frame.index}: depth is {dmap.shape[1]}x{dmap.shape[0]}, the camera {camera.width}x"
                f"{camera.height}; evaluate at the recording's resolution"
            )
        for t in targets:
            z = sample_depth(dmap, t.pixels)
            xyz = backproject(camera, t.pixels, z)
            counts = per_target.setdefault(t.name, [0, 0])
            counts[0] += 1
            for k, name in enumerate(t.points):
                counts[1] += 1
                records.append(
                    PointSample(
                        frame=frame.index,
                        target=t.name,
                        point=name,
                        pixel=(float(t.pixels[k, 0]), float(t.pixels[k, 1])),
                        aruco_xyz=_xyz(t.aruco_xyz[k]),
                        depth_xyz=None if not np.isfinite(z[k]) else _xyz(xyz[k]),
                    )
                )
    return _summarise(records, cfg, camera, depth_name, n_frames, n_detected, per_target, samples)


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def _summarise(
    records: list[PointSample],
    cfg: ArucoConfig,
    camera: StereoCamera,
    depth_name: str,
    n_frames: int,
    n_detected: int,
    per_target: dict[str, list[int]],
    samples: bool,
) -> dict[str, Any]:
    z = np.array([r.z for r in records], np.float64)
    err = np.array([r.error for r in records], np.float64)
    in_range = (z >= cfg.min_depth_m) & ((z <= cfg.max_depth_m) if cfg.max_depth_m is not None else True)
    bins = bin_errors(z, err, cfg.bin_m, cfg.min_depth_m, cfg.max_depth_m)
    for b in bins:
        b["pose_model_m"] = float(pose_error_model(b["z_m"], cfg.target_size_m, camera.fx, cfg.pose_points))
    fitted = [b for b in bins if b["n"] >= cfg.min_samples]
    fits = fit_error_curves([b["z_m"] for b in fitted], [b["rmse_m"] for b in fitted])
    valid = in_range & np.isfinite(err)
    warnings: list[str] = []
    if n_detected == 0:
        warnings.append(
            f"no {'ChArUco board' if cfg.charuco else 'marker'} of {cfg.dictionary} was detected in {n_frames} "
            "frames: check --dict (and --charuco/--square), the image size and focus"
        )
    small = [b for b in bins if b["pose_model_m"] >= 0.5 * b["rmse_m"]]
    if small:
        what = (
            f"the {cfg.target_size_m * 1000:.0f} mm ChArUco board"
            if cfg.charuco
            else f"a {cfg.marker_size_m * 1000:.0f} mm marker"
        )
        zs = small[-1]
        warnings.append(
            f"{what} is small for this range: its own pose error (~{zs['pose_model_m'] * 1000:.1f} mm modelled at "
            f"{zs['z_m']:.2f} m) is at least half the measured RMSE ({zs['rmse_m'] * 1000:.1f} mm) in "
            f"{len(small)} of {len(bins)} bins, so those errors are mostly the marker's, not the depth's; "
            + (
                "use a larger board or finer squares with more corners"
                if cfg.charuco
                else "use a larger marker or a ChArUco board (--charuco COLSxROWS --square S)"
            )
        )
    if len(fitted) < 3:
        warnings.append(
            f"only {len(fitted)} bins with >= {cfg.min_samples} points: too few for both fits "
            "(cover more of the depth range or use a smaller --bin)"
        )
    result: dict[str, Any] = {
        "bins": bins,
        "fits": fits,
        "overall": {
            "rmse_m": float(np.sqrt(np.mean(err[valid] ** 2))) if valid.any() else None,
            "n": int(valid.sum()),
            "invalid_depth": int((in_range & ~np.isfinite(err)).sum()),
            "out_of_range": int((~in_range).sum()),
        },
        "targets": [
            {"target": name, "detections": c[0], "points": c[1]} for name, c in sorted(per_target.items())
        ],
        "frames": n_frames,
        "frames_with_detections": n_detected,
        "depth": depth_name,
        "camera": {
            "fx": camera.fx,
            "width": camera.width,
            "height": camera.height,
            "baseline_m": camera.baseline_m,
        },
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
        "warnings": warnings,
    }
    if samples:
        result["samples"] = [
            {**asdict(r), "error_m": None if math.isnan(r.error) else r.error} for r in records
        ]
    return result


def evaluate_aruco(
    recording: str | Path,
    config: ArucoConfig | None = None,
    depth: str = "auto",
    frames: str | Sequence[int] | None = None,
    samples: bool = False,
) -> dict[str, Any]:
    """The protocol on a recording folder; ``depth``: "auto" (its depth/ when present, else SGBM),
    "sgbm", "camera" or "gt"; ``frames``: every:N, a list, or keyframes[:FLAG] (as in ``eval seg``)."""
    from stereotrack.eval.selection import keyframes, select_frames
    from stereotrack.sources.recording import RecordingSource

    source = RecordingSource(recording)
    if isinstance(frames, str) and frames.strip().startswith("keyframes"):
        frames = keyframes(recording, frames.strip().partition(":")[2] or "keyframe")
    position = {index: i for i, index in enumerate(source.indices)}
    selected, _ = select_frames(position, position, frames, str(recording), str(recording))
    result = evaluate_aruco_frames(
        (source[position[i]] for i in selected), source.camera, config, depth=depth, samples=samples
    )
    result["recording"] = str(recording)
    return result


# ---- output ----------------------------------------------------------------------------------------------
def _mm(v: float | None) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v * 1000:.2f}"


def format_aruco_table(result: dict[str, Any]) -> str:
    """Markdown: one row per depth bin (mm), the two fits, the warnings."""
    cfg = result["config"]
    target = (
        f"ChArUco {cfg['charuco'][0]}x{cfg['charuco'][1]} ({cfg['square_m'] * 1000:g} mm squares)"
        if cfg.get("charuco")
        else f"{cfg['marker_size_m'] * 1000:g} mm markers"
    )
    lines = [
        f"ArUco depth accuracy: {cfg['dictionary']} {target}, depth {result['depth']}, "
        f"{result['frames_with_detections']}/{result['frames']} frames with detections, "
        f"{result['overall']['n']} points ({result['overall']['invalid_depth']} without valid depth)",
        "",
        "| Z bin m | n | RMSE mm | mean mm | max mm | pose model mm |",
        "|--------:|--:|--------:|--------:|-------:|--------------:|",
    ]
    for b in result["bins"]:
        lines.append(
            f"| {b['z_m']:.3f} | {b['n']} | {_mm(b['rmse_m'])} | {_mm(b['mean_m'])} | {_mm(b['max_m'])} | "
            f"{_mm(b.get('pose_model_m'))} |"
        )
    lines.append(f"| **all** | {result['overall']['n']} | {_mm(result['overall']['rmse_m'])} | | | |")
    fits = result["fits"]
    lines.append("")
    p, e = fits.get("poly"), fits.get("exp")
    lines.append(
        "poly  E(Z) = a Z^2 + b Z + c: "
        + (f"a={p['a']:.5g}, b={p['b']:.5g}, c={p['c']:.5g} (m), R^2={_r2s(p['r2'])}" if p else "not fitted")
    )
    lines.append(
        "exp   E(Z) = a exp(b Z):      "
        + (f"a={e['a']:.5g} m, b={e['b']:.5g} 1/m, R^2={_r2s(e['r2'])}" if e else "not fitted")
    )
    for w in result.get("warnings", []):
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def _r2s(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def plot_aruco(results: dict[str, Any] | Sequence[tuple[str, dict[str, Any]]], path: str | Path) -> Path:
    """PNG like the thesis' Figure 5.2: RMSE per bin (red points), poly fit (blue), exp fit (green dashed).

    ``results``: one result, or (name, result) pairs drawn side by side (e.g. 720p and 1080p).
    """
    from stereotrack.eval.report import pyplot, save_figure

    plt = pyplot()

    items = [("", results)] if isinstance(results, dict) else list(results)
    fig, axes = plt.subplots(1, len(items), figsize=(5.2 * len(items), 3.8), squeeze=False)
    for ax, (name, res) in zip(axes[0], items, strict=True):
        z = np.array([b["z_m"] for b in res["bins"]])
        r = np.array([b["rmse_m"] for b in res["bins"]]) * 1000
        ax.scatter(z, r, color="red", s=18, label="RMSE per bin", zorder=3)
        if len(z):
            zz = np.linspace(z.min(), z.max(), 200)
            p, e = res["fits"].get("poly"), res["fits"].get("exp")
            if p:
                ax.plot(
                    zz,
                    (p["a"] * zz**2 + p["b"] * zz + p["c"]) * 1000,
                    "b-",
                    label=f"poly (R²={_r2s(p['r2'])})",
                )
            if e:
                ax.plot(zz, e["a"] * np.exp(e["b"] * zz) * 1000, "g--", label=f"exp (R²={_r2s(e['r2'])})")
        cfg = res["config"]
        title = name or f"{cfg['dictionary']}, depth {res['depth']}"
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("ArUco depth Z (m)")
        ax.set_ylabel("RMSE of 3-D error (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(fig, path)
