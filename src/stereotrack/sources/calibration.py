"""Stereo calibration files -> ``StereoCalibration`` -> rectification maps and a ``StereoCamera``.

Formats read (and written, for round-trip tests and for exporting a calibration):

- OpenCV YAML/XML (``cv2.FileStorage``): ``K1 D1 K2 D2 R T`` (aliases ``M1``/``cameraMatrix1``...),
  ``image_width``/``image_height`` or ``size``; ``T`` in metres unless ``T_units: mm``.
- ROS ``camera_info`` YAML, one file per camera (left, right): ``camera_matrix``,
  ``distortion_coefficients``, ``rectification_matrix``, ``projection_matrix``.
- Kalibr ``camchain.yaml``: ``cam0``/``cam1`` with ``intrinsics``, ``distortion_coeffs``,
  ``resolution`` and ``cam1.T_cn_cnm1`` (pinhole radtan or equidistant).
- ZED factory calibration ``SN<serial>.conf`` (INI): ``[LEFT_CAM_<RES>]``, ``[RIGHT_CAM_<RES>]`` and
  ``[STEREO]`` (``Baseline``, ``TY``, ``TZ`` in mm; ``RX_<RES>``, ``CV_<RES>``, ``RZ_<RES>`` Rodrigues, rad).

Extrinsics follow OpenCV's ``stereoCalibrate``: a point X in the left camera frame is
``R @ X + T`` in the right camera frame (so a side-by-side rig has ``T ~ (-baseline, 0, 0)``).
"""

from __future__ import annotations

import configparser
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import yaml

from stereotrack.camera import StereoCamera

MODELS = ("pinhole", "fisheye")

# ZED factory sections by image size (ZED, ZED Mini, ZED 2/2i: 2K/FHD/HD/VGA; ZED X: FHD1200/HD1200/SVGA).
ZED_RESOLUTIONS: dict[str, tuple[int, int]] = {
    "2K": (2208, 1242),
    "FHD": (1920, 1080),
    "HD": (1280, 720),
    "VGA": (672, 376),
    "FHD1200": (1920, 1200),
    "HD1200": (1920, 1200),
    "SVGA": (960, 600),
}
_ZED_ALIASES = {
    "HD2K": "2K",
    "2208X1242": "2K",
    "1080P": "FHD",
    "HD1080": "FHD",
    "1920X1080": "FHD",
    "720P": "HD",
    "HD720": "HD",
    "1280X720": "HD",
    "376P": "VGA",
    "672X376": "VGA",
    "1200P": "FHD1200",
    "1920X1200": "FHD1200",
    "600P": "SVGA",
    "960X600": "SVGA",
}


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """Intrinsics and extrinsics of an unrectified stereo pair at one image size."""

    K1: np.ndarray
    """3x3 intrinsic matrix of the left camera, pixels."""
    D1: np.ndarray
    """Left distortion coefficients (OpenCV order k1 k2 p1 p2 [k3 [k4 k5 k6]]; fisheye: k1..k4)."""
    K2: np.ndarray
    """3x3 intrinsic matrix of the right camera, pixels."""
    D2: np.ndarray
    """Right distortion coefficients, same convention as D1."""
    R: np.ndarray
    """3x3 rotation taking left-camera coordinates into the right camera frame."""
    T: np.ndarray
    """(3,) translation, metres: X_right = R @ X_left + T (side-by-side rigs: ~(-baseline, 0, 0))."""
    width: int
    """Image width of each camera, pixels."""
    height: int
    """Image height of each camera, pixels."""
    model: str = "pinhole"
    """Lens model: 'pinhole' (radial-tangential, OpenCV) or 'fisheye' (equidistant, cv2.fisheye)."""
    source: str = field(default="", compare=False)
    """Where the calibration came from (file path and section), for error messages."""

    def __post_init__(self) -> None:
        for name, shape in (("K1", (3, 3)), ("K2", (3, 3)), ("R", (3, 3))):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != shape:
                raise ValueError(f"{self.source or 'calibration'}: {name} must be {shape}, got {arr.shape}")
            object.__setattr__(self, name, arr)
        for name in ("D1", "D2", "T"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=np.float64).reshape(-1))
        if self.T.shape != (3,):
            raise ValueError(f"{self.source or 'calibration'}: T must have 3 values, got {self.T.shape}")
        if self.model not in MODELS:
            raise ValueError(
                f"{self.source or 'calibration'}: model {self.model!r} unknown; use one of {MODELS}"
            )
        if not np.linalg.norm(self.T) > 0:
            raise ValueError(
                f"{self.source or 'calibration'}: the baseline (|T|) is zero; this file describes a single "
                "camera or lacks the stereo extrinsics"
            )
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of each camera image."""
        return self.width, self.height

    @property
    def baseline_m(self) -> float:
        """Distance between the optical centres, metres."""
        return float(np.linalg.norm(self.T))

    def scaled(self, width: int, height: int) -> StereoCalibration:
        """The same rig at another image size (the sensor binned or scaled uniformly; same aspect)."""
        sx, sy = width / self.width, height / self.height
        if abs(sx - sy) > 0.01 * max(sx, sy):
            raise ValueError(
                f"{self.source}: cannot scale a {self.width}x{self.height} calibration to {width}x{height} "
                "(aspect ratio differs: the camera crops at this mode); calibrate at this resolution or pick "
                "the matching section/file"
            )

        def scale_k(K: np.ndarray) -> np.ndarray:
            S = np.diag([sx, sy, 1.0])
            out = S @ K
            out[0, 2], out[1, 2] = (K[0, 2] + 0.5) * sx - 0.5, (K[1, 2] + 0.5) * sy - 0.5
            return out

        return replace(self, K1=scale_k(self.K1), K2=scale_k(self.K2), width=width, height=height)

    def rectify(self, alpha: float = 0.0) -> Rectifier:
        """Rectification maps (``cv2.stereoRectify`` + ``initUndistortRectifyMap``) and the rectified camera.

        ``alpha`` 0 crops to valid pixels only (no black borders, what SGBM wants); 1 keeps every source pixel.
        """
        return Rectifier.from_calibration(self, alpha=alpha)


@dataclass(frozen=True, eq=False)
class Rectifier:
    """Undistort + rectify a raw pair into the row-aligned pair a ``StereoCamera`` describes."""

    camera: StereoCamera
    """The rectified camera (fx, cx, cy from P1; baseline from P2; doffs = cx_right - cx_left)."""
    R1: np.ndarray
    """3x3 rotation from the raw left frame to the rectified left frame."""
    R2: np.ndarray
    """3x3 rotation from the raw right frame to the rectified right frame."""
    P1: np.ndarray
    """3x4 rectified left projection."""
    P2: np.ndarray
    """3x4 rectified right projection (P2[0, 3] = -fx * baseline)."""
    maps: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    """(left_x, left_y, right_x, right_y) float32 remap tables, rectified pixel -> raw pixel."""

    @classmethod
    def from_calibration(cls, calib: StereoCalibration, alpha: float = 0.0) -> Rectifier:
        size = calib.size
        if calib.model == "fisheye":
            R1, R2, P1, P2, _Q = cv2.fisheye.stereoRectify(
                calib.K1,
                calib.D1[:4],
                calib.K2,
                calib.D2[:4],
                size,
                calib.R,
                calib.T.reshape(3, 1),
                flags=cv2.CALIB_ZERO_DISPARITY,
                newImageSize=size,
                balance=float(alpha),
            )
            init = cv2.fisheye.initUndistortRectifyMap
            d1, d2 = calib.D1[:4], calib.D2[:4]
        else:
            R1, R2, P1, P2, _Q, _roi1, _roi2 = cv2.stereoRectify(
                calib.K1,
                calib.D1,
                calib.K2,
                calib.D2,
                size,
                calib.R,
                calib.T.reshape(3, 1),
                flags=cv2.CALIB_ZERO_DISPARITY,
                alpha=float(alpha),
                newImageSize=size,
            )
            init = cv2.initUndistortRectifyMap
            d1, d2 = calib.D1, calib.D2
        if abs(P2[1, 3]) > 1e-6 * abs(P2[0, 3]) + 1e-9:
            raise ValueError(
                f"{calib.source}: the rig is vertical (baseline along y); stereotrack expects a horizontal "
                "pair with the left camera first"
            )
        lx, ly = init(calib.K1, d1, R1, P1, size, cv2.CV_32FC1)
        rx, ry = init(calib.K2, d2, R2, P2, size, cv2.CV_32FC1)
        fx = float(P1[0, 0])
        baseline = -float(P2[0, 3]) / float(P2[0, 0])
        if baseline <= 0:
            raise ValueError(
                f"{calib.source}: the right camera is to the left of the left camera (T[0] = "
                f"{calib.T[0]:+.4f} m, expected negative); swap the left and right inputs"
            )
        camera = StereoCamera(
            fx=fx,
            fy=float(P1[1, 1]),
            cx=float(P1[0, 2]),
            cy=float(P1[1, 2]),
            baseline_m=baseline,
            width=size[0],
            height=size[1],
            doffs=float(P2[0, 2] - P1[0, 2]),
        )
        return cls(camera=camera, R1=R1, R2=R2, P1=P1, P2=P2, maps=(lx, ly, rx, ry))

    def __call__(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rectified (left, right) from raw images at the calibration size."""
        h, w = self.camera.height, self.camera.width
        for name, img in (("left", left), ("right", right)):
            if img.shape[:2] != (h, w):
                raise ValueError(
                    f"rectify: raw {name} image is {img.shape[1]}x{img.shape[0]}, the calibration is {w}x{h}; "
                    "pass a calibration for this resolution (or let the source scale it)"
                )
        lx, ly, rx, ry = self.maps
        return (
            cv2.remap(left, lx, ly, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT),
            cv2.remap(right, rx, ry, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT),
        )


# ---- format detection -----------------------------------------------------------------------------
def load_calibration(
    path: str | Path,
    right: str | Path | None = None,
    image_size: tuple[int, int] | None = None,
    resolution: str | None = None,
) -> StereoCalibration:
    """Read a calibration file, guessing its format from the suffix and contents.

    ``right``: the right camera's ROS camera_info file (``path`` is then the left one).
    ``image_size`` (w, h): pick the ZED section of that size, or scale other formats to it.
    ``resolution``: ZED section by name (``HD``, ``720p``, ``FHD``, ``2K``, ``VGA``...).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file not found: {path}")
    if right is not None:
        calib = read_ros_camera_info(path, right)
    elif path.suffix.lower() == ".conf" or _looks_like_ini(path):
        return read_zed_conf(path, resolution=resolution, image_size=image_size)
    else:
        calib = _read_yaml_any(path)
    if image_size is not None and calib.size != tuple(image_size):
        calib = calib.scaled(*image_size)
    return calib


def _looks_like_ini(path: Path) -> bool:
    head = path.read_text(errors="replace")[:4096]
    return "[STEREO]" in head or "[LEFT_CAM_" in head


def _read_yaml_any(path: Path) -> StereoCalibration:
    text = path.read_text(errors="replace")
    if text.lstrip().startswith("%YAML") or path.suffix.lower() == ".xml" or "!!opencv-matrix" in text:
        return read_opencv_yaml(path)
    data = yaml.safe_load(text)
    if isinstance(data, dict) and "cam0" in data and "cam1" in data:
        return read_kalibr(path)
    if isinstance(data, dict) and "camera_matrix" in data:
        raise ValueError(
            f"{path} is a ROS camera_info file for one camera; pass the right camera's file too "
            "(calib=left.yaml, calib_right=right.yaml / --calib left.yaml,right.yaml)"
        )
    return read_opencv_yaml(path)


# ---- OpenCV FileStorage -----------------------------------------------------------------------------
_CV_ALIASES = {
    "K1": ("K1", "M1", "cameraMatrix1", "camera_matrix_left", "K_l"),
    "D1": ("D1", "distCoeffs1", "dist_coeffs_left", "D_l"),
    "K2": ("K2", "M2", "cameraMatrix2", "camera_matrix_right", "K_r"),
    "D2": ("D2", "distCoeffs2", "dist_coeffs_right", "D_r"),
    "R": ("R",),
    "T": ("T",),
}


def read_opencv_yaml(path: str | Path) -> StereoCalibration:
    """OpenCV FileStorage YAML/XML with K1 D1 K2 D2 R T and the image size."""
    path = Path(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise ValueError(
            f"{path}: cv2.FileStorage cannot read it (expected OpenCV YAML starting '%YAML:1.0')"
        )
    try:
        mats: dict[str, np.ndarray] = {}
        for key, names in _CV_ALIASES.items():
            for name in names:
                node = fs.getNode(name)
                if not node.empty():
                    mats[key] = node.mat()
                    break
            else:
                raise ValueError(
                    f"{path}: no {key} (tried {list(names)}); an OpenCV stereo calibration needs "
                    "K1 D1 K2 D2 R T and image_width/image_height"
                )
        width = _fs_number(fs, ("image_width", "width"))
        height = _fs_number(fs, ("image_height", "height"))
        size_node = next((fs.getNode(n) for n in ("image_size", "size") if not fs.getNode(n).empty()), None)
        if (width is None or height is None) and size_node is not None:
            if size_node.isSeq():
                vals = [size_node.at(i).real() for i in range(size_node.size())]
            else:
                vals = np.asarray(size_node.mat()).ravel().tolist()
            width, height = int(vals[0]), int(vals[1])
        if width is None or height is None:
            raise ValueError(f"{path}: image size missing; add image_width and image_height")
        units_node = fs.getNode("T_units")
        units = units_node.string() if not units_node.empty() else ""
        model_node = fs.getNode("model")
        model = model_node.string() if not model_node.empty() else "pinhole"
    finally:
        fs.release()
    T = np.asarray(mats["T"], dtype=np.float64).reshape(-1)
    T = _to_metres(T, units, str(path))
    return StereoCalibration(
        mats["K1"],
        mats["D1"],
        mats["K2"],
        mats["D2"],
        mats["R"],
        T,
        int(width),
        int(height),
        model,
        str(path),
    )


def _fs_number(fs: cv2.FileStorage, names: tuple[str, ...]) -> int | None:
    for name in names:
        node = fs.getNode(name)
        if not node.empty():
            return int(node.real())
    return None


def _to_metres(T: np.ndarray, units: str, where: str) -> np.ndarray:
    units = units.strip().lower()
    if units in ("mm", "millimetre", "millimeter", "millimetres", "millimeters"):
        return T / 1000.0
    if units in ("", "m", "metre", "meter", "metres", "meters"):
        if not units and np.linalg.norm(T) > 2.0:
            # Calibration tools take the board square size in whatever unit the user typed; a >2 m
            # baseline on a handheld rig almost always means millimetres.
            warnings.warn(
                f"{where}: |T| = {np.linalg.norm(T):.1f} looks like millimetres; converting to metres "
                "(add T_units: m to the file to keep it as metres)",
                stacklevel=3,
            )
            return T / 1000.0
        return T
    raise ValueError(f"{where}: T_units {units!r} unknown; use 'm' or 'mm'")


def write_opencv_yaml(calib: StereoCalibration, path: str | Path) -> None:
    """Write K1 D1 K2 D2 R T (metres) and the image size with cv2.FileStorage."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        fs.write("image_width", calib.width)
        fs.write("image_height", calib.height)
        fs.write("model", calib.model)
        fs.write("T_units", "m")
        for key in ("K1", "D1", "K2", "D2", "R"):
            arr = getattr(calib, key)
            fs.write(key, arr.reshape(1, -1) if arr.ndim == 1 else arr)
        fs.write("T", calib.T.reshape(3, 1))
    finally:
        fs.release()


# ---- ROS camera_info ------------------------------------------------------------------------------------
def _ros_matrix(data: dict, key: str, shape: tuple[int, int], where: Path) -> np.ndarray:
    node = data.get(key)
    if node is None:
        raise ValueError(f"{where}: missing {key} (a ROS camera_info YAML needs {key}: {{rows, cols, data}})")
    values = node["data"] if isinstance(node, dict) else node
    arr = np.asarray(values, dtype=np.float64)
    if shape[0] == 1:
        return arr.reshape(-1)
    return arr.reshape(shape)


def read_ros_camera_info(left: str | Path, right: str | Path) -> StereoCalibration:
    """Left + right ROS camera_info YAML files (as written by camera_calibration / camera_info_manager).

    The extrinsics come from the rectification: X_rect_r = X_rect_l + (Tx, 0, 0) with
    Tx = P2[0, 3] / P2[0, 0], so R = R2^T R1 and T = R2^T (Tx, 0, 0).
    """
    cams = []
    for p in (Path(left), Path(right)):
        if not p.is_file():
            raise FileNotFoundError(f"ROS camera_info file not found: {p}")
        data = yaml.safe_load(p.read_text())
        if not isinstance(data, dict) or "camera_matrix" not in data:
            raise ValueError(f"{p}: not a ROS camera_info YAML (no camera_matrix)")
        model = str(data.get("distortion_model", "plumb_bob")).lower()
        if model not in ("plumb_bob", "rational_polynomial", "equidistant"):
            raise ValueError(f"{p}: distortion_model {model!r} unsupported; use plumb_bob or equidistant")
        cams.append(
            {
                "K": _ros_matrix(data, "camera_matrix", (3, 3), p),
                "D": _ros_matrix(data, "distortion_coefficients", (1, 0), p),
                "R": _ros_matrix(data, "rectification_matrix", (3, 3), p),
                "P": _ros_matrix(data, "projection_matrix", (3, 4), p),
                "size": (int(data["image_width"]), int(data["image_height"])),
                "model": "fisheye" if model == "equidistant" else "pinhole",
            }
        )
    lc, rc = cams
    if lc["size"] != rc["size"]:
        raise ValueError(f"{left} is {lc['size']} but {right} is {rc['size']}; both cameras must match")
    tx = rc["P"][0, 3] / rc["P"][0, 0]
    if tx == 0:
        raise ValueError(
            f"{right}: projection_matrix has P[0,3] = 0, so it carries no baseline; "
            "is this the right camera of a stereo calibration?"
        )
    R = rc["R"].T @ lc["R"]
    T = rc["R"].T @ np.array([tx, 0.0, 0.0])
    return StereoCalibration(
        lc["K"], lc["D"], rc["K"], rc["D"], R, T, *lc["size"], model=lc["model"], source=f"{left} + {right}"
    )


def write_ros_camera_info(
    calib: StereoCalibration, left: str | Path, right: str | Path, names: tuple[str, str] = ("left", "right")
) -> None:
    """Write the two ROS camera_info YAMLs (rectification from ``calib.rectify()``)."""
    rect = calib.rectify()
    dist_model = "equidistant" if calib.model == "fisheye" else "plumb_bob"
    for path, name, K, D, Rr, P in (
        (left, names[0], calib.K1, calib.D1, rect.R1, rect.P1),
        (right, names[1], calib.K2, calib.D2, rect.R2, rect.P2),
    ):
        data = {
            "image_width": calib.width,
            "image_height": calib.height,
            "camera_name": name,
            "camera_matrix": {"rows": 3, "cols": 3, "data": K.ravel().tolist()},
            "distortion_model": dist_model,
            "distortion_coefficients": {"rows": 1, "cols": len(D), "data": D.tolist()},
            "rectification_matrix": {"rows": 3, "cols": 3, "data": Rr.ravel().tolist()},
            "projection_matrix": {"rows": 3, "cols": 4, "data": P.ravel().tolist()},
        }
        Path(path).write_text(yaml.safe_dump(data, sort_keys=False))


# ---- Kalibr -----------------------------------------------------------------------------------------------
def read_kalibr(path: str | Path) -> StereoCalibration:
    """Kalibr camchain.yaml: cam0 (left), cam1 (right) with T_cn_cnm1 = T_cam1_cam0 (metres)."""
    path = Path(path)
    data = yaml.safe_load(path.read_text())
    if not isinstance(data, dict) or "cam0" not in data or "cam1" not in data:
        raise ValueError(f"{path}: a Kalibr camchain needs cam0 and cam1")
    cams = []
    for key in ("cam0", "cam1"):
        c = data[key]
        if c.get("camera_model", "pinhole") != "pinhole":
            raise ValueError(f"{path}: {key}.camera_model {c.get('camera_model')!r} unsupported; use pinhole")
        dm = c.get("distortion_model", "radtan")
        if dm not in ("radtan", "equidistant", "none"):
            raise ValueError(f"{path}: {key}.distortion_model {dm!r} unsupported; use radtan or equidistant")
        fu, fv, pu, pv = (float(v) for v in c["intrinsics"])
        K = np.array([[fu, 0, pu], [0, fv, pv], [0, 0, 1]])
        D = np.asarray(c.get("distortion_coeffs", [0, 0, 0, 0]), dtype=np.float64)
        cams.append(
            (K, D, tuple(int(v) for v in c["resolution"]), "fisheye" if dm == "equidistant" else "pinhole")
        )
    if "T_cn_cnm1" not in data["cam1"]:
        raise ValueError(f"{path}: cam1.T_cn_cnm1 (the cam0 -> cam1 transform) is missing")
    T44 = np.asarray(data["cam1"]["T_cn_cnm1"], dtype=np.float64).reshape(4, 4)
    (K1, D1, s1, m1), (K2, D2, s2, m2) = cams
    if s1 != s2 or m1 != m2:
        raise ValueError(f"{path}: cam0 and cam1 differ in resolution or distortion model; both must match")
    return StereoCalibration(K1, D1, K2, D2, T44[:3, :3], T44[:3, 3], *s1, model=m1, source=str(path))


def write_kalibr(calib: StereoCalibration, path: str | Path) -> None:
    """Write a Kalibr camchain.yaml (radtan for pinhole, equidistant for fisheye)."""
    dm = "equidistant" if calib.model == "fisheye" else "radtan"

    def cam(K: np.ndarray, D: np.ndarray, topic: str) -> dict:
        return {
            "camera_model": "pinhole",
            "intrinsics": [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])],
            "distortion_model": dm,
            "distortion_coeffs": [float(v) for v in D[:4]],
            "resolution": [calib.width, calib.height],
            "rostopic": topic,
        }

    T44 = np.eye(4)
    T44[:3, :3], T44[:3, 3] = calib.R, calib.T
    cam1 = cam(calib.K2, calib.D2, "/cam1/image_raw")
    cam1["T_cn_cnm1"] = T44.tolist()
    data = {"cam0": cam(calib.K1, calib.D1, "/cam0/image_raw"), "cam1": cam1}
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))


# ---- ZED factory .conf ---------------------------------------------------------------------------------
def zed_resolution_name(resolution: str | None = None, image_size: tuple[int, int] | None = None) -> str:
    """Canonical ZED section suffix (HD, FHD, 2K, VGA, ...) from a name or a per-eye image size."""
    if resolution:
        key = resolution.strip().upper().replace(" ", "")
        key = _ZED_ALIASES.get(key, key)
        if key not in ZED_RESOLUTIONS:
            raise ValueError(
                f"ZED resolution {resolution!r} unknown; use one of {sorted(ZED_RESOLUTIONS)} or 720p/1080p/2K"
            )
        return key
    if image_size is not None:
        for name, size in ZED_RESOLUTIONS.items():
            if size == tuple(image_size):
                return name
        raise ValueError(
            f"no ZED calibration section for {image_size[0]}x{image_size[1]} per eye; ZED modes are "
            f"{ {k: f'{w}x{h}' for k, (w, h) in ZED_RESOLUTIONS.items()} }"
        )
    return "HD"


def read_zed_conf(
    path: str | Path, resolution: str | None = None, image_size: tuple[int, int] | None = None
) -> StereoCalibration:
    """A ZED factory calibration file (``SN<serial>.conf``) for one resolution (default HD = 720p).

    Translation values are millimetres in the file; returned in metres. The rotation is the Rodrigues
    vector (RX_<res>, CV_<res>, RZ_<res>), as in Stereolabs' OpenCV sample.
    """
    path = Path(path)
    ini = configparser.ConfigParser()
    ini.optionxform = str  # keys like "Baseline" are case-sensitive in the file
    try:
        ini.read_string(path.read_text(errors="replace"))
    except configparser.Error as err:
        raise ValueError(f"{path}: not a ZED calibration INI file ({err})") from err
    available = [s.split("_CAM_", 1)[1] for s in ini.sections() if s.startswith("LEFT_CAM_")]
    if resolution is None and image_size is not None and tuple(image_size) not in ZED_RESOLUTIONS.values():
        # A stream scaled from a ZED mode (e.g. HD halved to 640x360): scale the largest section of that aspect.
        w, h = image_size
        same_aspect = [
            r
            for r in available
            if r in ZED_RESOLUTIONS
            and abs(ZED_RESOLUTIONS[r][0] / ZED_RESOLUTIONS[r][1] - w / h) < 0.01 * w / h
        ]
        if not same_aspect:
            raise ValueError(
                f"{path}: no section matches {w}x{h} per eye (have {available}); record at a ZED resolution"
            )
        best = max(same_aspect, key=lambda r: ZED_RESOLUTIONS[r][0])
        return replace(
            read_zed_conf(path, resolution=best).scaled(w, h), source=f"{path} [{best} scaled to {w}x{h}]"
        )
    res = zed_resolution_name(resolution, image_size)
    cams = []
    for side in ("LEFT", "RIGHT"):
        sec = f"{side}_CAM_{res}"
        if sec not in ini:
            raise ValueError(f"{path}: no [{sec}] section; this file has resolutions {sorted(available)}")
        s = {k.lower(): float(v) for k, v in ini[sec].items()}
        try:
            K = np.array([[s["fx"], 0, s["cx"]], [0, s["fy"], s["cy"]], [0, 0, 1]])
        except KeyError as err:
            raise ValueError(f"{path}: [{sec}] lacks {err.args[0]}") from err
        D = [s.get(k, 0.0) for k in ("k1", "k2", "p1", "p2", "k3")]
        extra = [s.get(k, 0.0) for k in ("k4", "k5", "k6")]
        cams.append((K, np.array(D + extra if any(extra) else D)))
    if "STEREO" not in ini:
        raise ValueError(f"{path}: no [STEREO] section (Baseline, TY, TZ, RX/CV/RZ)")
    st = ini["STEREO"]

    def val(*names: str) -> float:
        for n in names:
            if n in st:
                return float(st[n])
        return 0.0

    if "Baseline" not in st:
        raise ValueError(f"{path}: [STEREO] has no Baseline (mm)")
    T = np.array([-val("Baseline"), val(f"TY_{res}", "TY"), val(f"TZ_{res}", "TZ")]) / 1000.0
    rvec = np.array([val(f"RX_{res}", "RX"), val(f"CV_{res}", "CV"), val(f"RZ_{res}", "RZ")])
    R, _ = cv2.Rodrigues(rvec)
    (K1, D1), (K2, D2) = cams
    w, h = ZED_RESOLUTIONS[res]
    return StereoCalibration(K1, D1, K2, D2, R, T, w, h, source=f"{path} [{res}]")


def write_zed_conf(calibs: dict[str, StereoCalibration], path: str | Path) -> None:
    """Write a ZED-style .conf; ``calibs`` maps resolution name (HD, FHD, ...) -> calibration.

    The baseline/TY/TZ are taken from the first entry (ZED files share them across resolutions).
    """
    if not calibs:
        raise ValueError("write_zed_conf: give at least one resolution")
    ini = configparser.ConfigParser()
    ini.optionxform = str
    first = next(iter(calibs.values()))
    stereo = {
        "Baseline": f"{-first.T[0] * 1000.0:.6f}",
        "TY": f"{first.T[1] * 1000.0:.6f}",
        "TZ": f"{first.T[2] * 1000.0:.6f}",
    }
    for name, calib in calibs.items():
        res = zed_resolution_name(name)
        if calib.model != "pinhole":
            raise ValueError("write_zed_conf: ZED files hold pinhole (radial-tangential) models only")
        for side, K, D in (("LEFT", calib.K1, calib.D1), ("RIGHT", calib.K2, calib.D2)):
            d = list(D) + [0.0] * (5 - len(D))
            sec = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}
            sec.update(dict(zip(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"), d, strict=False)))
            ini[f"{side}_CAM_{res}"] = {k: repr(float(v)) for k, v in sec.items()}
        rvec = cv2.Rodrigues(calib.R)[0].ravel()
        stereo.update({f"{k}_{res}": repr(float(v)) for k, v in zip(("RX", "CV", "RZ"), rvec, strict=True)})
    ini["STEREO"] = stereo
    ini["MISC"] = {"Sensor_ID": "0"}
    with Path(path).open("w") as fh:
        ini.write(fh)
