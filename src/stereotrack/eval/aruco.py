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
from stereotrack.frame import StereoFrame

__all__ = [
    "ArucoConfig",
    "PointSample",
    "bin_errors",
    "detect_targets",
    "evaluate_aruco",
    "evaluate_aruco_frames",
    "fit_error_curves",
    "format_aruco_table",
    "plot_aruco",
    "sample_depth",
]

CORNER_ERROR_PX = 0.42
"""Effective corner noise of the pose-error model Z^2 * px / (fx * size): DESIGN.md §6's ~12 mm at 1 m
for a 50 mm marker at fx = 700 px."""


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


@dataclass(frozen=True)
class _Target:
    name: str
    points: list[str]
    pixels: np.ndarray  # (N, 2) where the depth is sampled
    aruco_xyz: np.ndarray  # (N, 3)


# ---- detection and pose ---------------------------------------------------------------------------------
def _dictionary(name: str) -> cv2.aruco.Dictionary:
    """A predefined dictionary (``DICT_6X6_250``) or a custom one from a file in ``cv2.aruco``'s
    ``readDictionary`` format (``nmarkers``, ``markersize``, ``maxCorrectionBits``, ``marker_0``...)."""
    path = Path(name)
    if not name.startswith("DICT_") and (
        path.suffix.lower() in (".yml", ".yaml", ".json", ".xml") or path.is_file()
    ):
        if not path.is_file():
            raise FileNotFoundError(f"ArUco dictionary file not found: {path}")
        dictionary = cv2.aruco.Dictionary()
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
            ok = fs.isOpened() and dictionary.readDictionary(fs.root())
            fs.release()
        except (cv2.error, SystemError):
            ok = False
        if (
            not ok
            or dictionary.markerSize <= 0
            or dictionary.bytesList is None
            or not len(dictionary.bytesList)
        ):
            raise ValueError(
                f"{path}: not an ArUco dictionary file; expected cv2.aruco's readDictionary format (nmarkers, "
                'markersize, maxCorrectionBits, marker_0: "0101...", ...; write one with Dictionary.writeDictionary)'
            )
        return dictionary
    if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
        known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
        raise ValueError(
            f"unknown ArUco dictionary {name!r}; use one of: {', '.join(known)}, or a dictionary file (FILE.yml)"
        )
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def _detector_parameters() -> cv2.aruco.DetectorParameters:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 4
    params.cornerRefinementMinAccuracy = 0.01
    params.cornerRefinementMaxIterations = 50
    return params


class _Detector:
    """ArucoDetector / CharucoDetector built once per config."""

    def __init__(self, cfg: ArucoConfig) -> None:
        self.cfg = cfg
        dictionary = _dictionary(cfg.dictionary)
        if cfg.charuco is None:
            self.aruco = cv2.aruco.ArucoDetector(dictionary, _detector_parameters())
            s = cfg.marker_size_m / 2
            # IPPE_SQUARE's required order: top-left, top-right, bottom-right, bottom-left (z = 0 plane).
            self.marker_obj = np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]], np.float64)
        else:
            assert cfg.square_m is not None
            self.board = cv2.aruco.CharucoBoard(cfg.charuco, cfg.square_m, cfg.marker_size_m, dictionary)
            charuco_params = cv2.aruco.CharucoParameters()
            self.charuco = cv2.aruco.CharucoDetector(self.board, charuco_params, _detector_parameters())
            self.board_corners = np.asarray(self.board.getChessboardCorners(), np.float64).reshape(-1, 3)

    def targets(self, gray: np.ndarray, camera: StereoCamera) -> list[_Target]:
        K, dist = camera.K.astype(np.float64), np.zeros(5)
        out: list[_Target] = []
        if self.cfg.charuco is not None:
            corners, ids, _, _ = self.charuco.detectBoard(gray)
            if ids is None or len(ids) < self.cfg.min_charuco_corners:
                return out
            img = np.asarray(corners, np.float64).reshape(-1, 2)
            ids = np.asarray(ids).ravel()
            obj = self.board_corners[ids]
            ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_SQPNP)
            if not ok:
                return out
            ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, rvec, tvec, True, cv2.SOLVEPNP_ITERATIVE)
            R, _ = cv2.Rodrigues(rvec)
            xyz = obj @ R.T + tvec.reshape(1, 3)
            out.append(_Target("charuco", [f"k{int(i)}" for i in ids], img, xyz))
            return out
        corners, ids, _ = self.aruco.detectMarkers(gray)
        if ids is None:
            return out
        for c, marker_id in zip(corners, np.asarray(ids).ravel(), strict=True):
            if self.cfg.marker_ids is not None and int(marker_id) not in self.cfg.marker_ids:
                continue
            img = np.asarray(c, np.float64).reshape(4, 2)
            # IPPE gives both planar solutions; keep the one that reprojects best.
            n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
                self.marker_obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE
            )
            if n < 1:
                continue
            best = int(np.argmin(np.asarray(errs).ravel())) if errs is not None else 0
            R, _ = cv2.Rodrigues(rvecs[best])
            t = np.asarray(tvecs[best], np.float64).reshape(1, 3)
            obj = np.vstack([self.marker_obj, np.zeros((1, 3))])
            xyz = obj @ R.T + t
            pixels = np.vstack([img, _diagonal_crossing(img)])
            name = f"{self.cfg.dictionary}:{int(marker_id)}"
            out.append(_Target(name, ["c0", "c1", "c2", "c3", "centre"], pixels, xyz))
        return out


def _diagonal_crossing(quad: np.ndarray) -> np.ndarray:
    """Where the diagonals c0-c2 and c1-c3 cross: the image of the square's centre under any homography."""
    p0, p1, p2, p3 = (np.r_[q, 1.0] for q in quad)
    x = np.cross(np.cross(p0, p2), np.cross(p1, p3))
    return (x[:2] / x[2]).reshape(1, 2)


def detect_targets(gray: np.ndarray, camera: StereoCamera, config: ArucoConfig) -> list[dict[str, Any]]:
    """Markers (or the board) found in one grey image: name, point names, pixels, ArUco 3-D points."""
    return [
        {"target": t.name, "points": t.points, "pixels": t.pixels, "aruco_xyz": t.aruco_xyz}
        for t in _Detector(config).targets(gray, camera)
    ]


# ---- depth sampling --------------------------------------------------------------------------------------
def sample_depth(depth: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Bilinear depth at sub-pixel (u, v) (pixel centres at integers), over the valid neighbours only.

    A NaN/0 neighbour is left out and the others' weights renormalised, so a hole next to a corner does
    not poison it; NaN where no neighbour is valid or the pixel is outside the image.
    """
    h, w = depth.shape
    uv = np.asarray(pixels, np.float64).reshape(-1, 2)
    out = np.full(len(uv), np.nan)
    for k, (u, v) in enumerate(uv):
        if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
            continue
        u0, v0 = min(math.floor(u), w - 2), min(math.floor(v), h - 2)
        fu, fv = u - u0, v - v0
        patch = depth[v0 : v0 + 2, u0 : u0 + 2].astype(np.float64)
        weights = np.array([[(1 - fu) * (1 - fv), fu * (1 - fv)], [(1 - fu) * fv, fu * fv]])
        valid = np.isfinite(patch) & (patch > 0)
        total = weights[valid].sum()
        if total > 1e-9:
            out[k] = float((weights[valid] * patch[valid]).sum() / total)
    return out


def _backproject(camera: StereoCamera, pixels: np.ndarray, z: np.ndarray) -> np.ndarray:
    u, v = pixels[:, 0], pixels[:, 1]
    return np.stack([(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z], axis=1)


# ---- binning and fits ------------------------------------------------------------------------------------
def bin_errors(
    z: Sequence[float] | np.ndarray,
    errors: Sequence[float] | np.ndarray,
    bin_m: float,
    z_min: float = 0.0,
    z_max: float | None = None,
) -> list[dict[str, Any]]:
    """Group errors by depth into bins [k*bin_m, (k+1)*bin_m); RMSE, mean, max and count per bin.

    NaN errors (no valid depth) are left out; empty bins are not listed; ``z_m`` is the bin centre.
    """
    z_arr, e_arr = np.asarray(z, np.float64), np.asarray(errors, np.float64)
    keep = np.isfinite(z_arr) & np.isfinite(e_arr) & (z_arr >= z_min)
    if z_max is not None:
        keep &= z_arr <= z_max
    z_arr, e_arr = z_arr[keep], e_arr[keep]
    # A tiny epsilon keeps values like 0.3 (= 15 * 0.02 in decimal) in their own bin despite binary rounding.
    k = np.floor(z_arr / bin_m + 1e-9).astype(np.int64)
    bins = []
    for b in np.unique(k):
        e = e_arr[k == b]
        bins.append(
            {
                "z_m": float((b + 0.5) * bin_m),
                "z_lo_m": float(b * bin_m),
                "z_hi_m": float((b + 1) * bin_m),
                "rmse_m": float(np.sqrt(np.mean(e**2))),
                "n": len(e),
                "mean_m": float(np.mean(e)),
                "max_m": float(np.max(e)),
            }
        )
    return bins


def _r2(y: np.ndarray, fit: np.ndarray) -> float | None:
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    if ss_tot <= 0:
        return None
    return 1.0 - float(np.sum((y - fit) ** 2)) / ss_tot


def fit_error_curves(z: Sequence[float] | np.ndarray, rmse: Sequence[float] | np.ndarray) -> dict[str, Any]:
    """Fit ``a*Z^2 + b*Z + c`` and ``a*exp(b*Z)`` to (z, rmse) with scipy's curve_fit; R^2 of each.

    Returns ``{"poly": {"a", "b", "c", "r2"} | None, "exp": {"a", "b", "r2"} | None}``: poly needs >= 3
    points, exp >= 2 with positive RMSE (it is started from the log-linear least-squares line).
    """
    import warnings

    from scipy.optimize import OptimizeWarning
    from scipy.optimize import curve_fit as _scipy_curve_fit

    def curve_fit(*args: Any, **kwargs: Any) -> Any:
        # With as many points as parameters the fit is exact and scipy warns that the covariance is
        # undefined; only the coefficients are used here.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            return _scipy_curve_fit(*args, **kwargs)

    x, y = np.asarray(z, np.float64), np.asarray(rmse, np.float64)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    out: dict[str, Any] = {"poly": None, "exp": None}
    if len(x) >= 3:

        def poly(zz: np.ndarray, a: float, b: float, c: float) -> np.ndarray:
            return a * zz**2 + b * zz + c

        p0 = np.polyfit(x, y, 2)
        (a, b, c), _ = curve_fit(poly, x, y, p0=p0)
        out["poly"] = {"a": float(a), "b": float(b), "c": float(c), "r2": _r2(y, poly(x, a, b, c))}
    if len(x) >= 2 and np.all(y > 0):

        def expo(zz: np.ndarray, a: float, b: float) -> np.ndarray:
            return a * np.exp(b * zz)

        slope, intercept = np.polyfit(x, np.log(y), 1)
        try:
            (a, b), _ = curve_fit(expo, x, y, p0=(math.exp(intercept), slope), maxfev=10000)
        except RuntimeError:  # no convergence: the log-linear start is the honest fallback
            a, b = math.exp(intercept), slope
        out["exp"] = {"a": float(a), "b": float(b), "r2": _r2(y, expo(x, a, b))}
    return out


def pose_error_model(z: float | np.ndarray, size_m: float, fx: float, points: int = 4) -> float | np.ndarray:
    """Modelled pose error at depth z of a target of ``size_m`` whose pose rests on ``points`` corners:
    Z^2 * CORNER_ERROR_PX / (fx * size) * sqrt(4 / points) (independent corner noise averages out).

    On the synthetic scenes (1280x720) it tracks the pose error measured with GT depth: 60 / 150 mm
    markers within ~25%; the 7x5 ChArUco board (24 corners) within ~1.5x beyond 0.5 m (nearer, the GT
    depth's 1 mm quantisation dominates)."""
    return np.asarray(z) ** 2 * CORNER_ERROR_PX / (fx * size_m) * math.sqrt(4 / points)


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
    detector = _Detector(cfg)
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
            xyz = _backproject(camera, t.pixels, z)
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
                        aruco_xyz=tuple(float(v) for v in t.aruco_xyz[k]),  # type: ignore[arg-type]  # 3 floats (a 3-vector)
                        depth_xyz=None if not np.isfinite(z[k]) else tuple(float(v) for v in xyz[k]),  # type: ignore[arg-type]  # 3 floats (a 3-vector)
                    )
                )
    return _summarise(records, cfg, camera, depth_name, n_frames, n_detected, per_target, samples)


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
    from stereotrack.eval.seg import keyframes, select_frames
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
