"""``StereoCalibration`` (a raw rig at one image size) and ``Rectifier`` (maps + the rectified camera).

Extrinsics follow OpenCV's ``stereoCalibrate``: a point X in the left camera frame is
``R @ X + T`` in the right camera frame (so a side-by-side rig has ``T ~ (-baseline, 0, 0)``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from stereotrack.camera import StereoCamera

MODELS = ("pinhole", "fisheye")


class CalibrationWarning(UserWarning):
    """A calibration that loads but looks wrong (units, sizes, an inconsistent stored rectification)."""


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
        where = self.source or "calibration"
        # Own C-contiguous float64 copies: OpenCV refuses strided views ("matrix is not continuous"),
        # which slicing a 4x4 transform (T_cn_cnm1[:3, 3]) produces.
        for name, shape in (("K1", (3, 3)), ("K2", (3, 3)), ("R", (3, 3))):
            arr = np.array(getattr(self, name), dtype=np.float64, order="C")
            if arr.shape != shape:
                raise ValueError(f"{where}: {name} must be {shape}, got {arr.shape}")
            object.__setattr__(self, name, arr)
        for name in ("D1", "D2", "T"):
            arr = np.array(getattr(self, name), dtype=np.float64, order="C").reshape(-1)
            object.__setattr__(self, name, arr)
        if self.T.shape != (3,):
            raise ValueError(f"{where}: T must have 3 values, got {self.T.shape}")
        if self.model not in MODELS:
            raise ValueError(f"{where}: model {self.model!r} unknown; use one of {MODELS}")
        if not np.all(
            np.isfinite(
                np.concatenate([self.K1.ravel(), self.K2.ravel(), self.R.ravel(), self.T, self.D1, self.D2])
            )
        ):
            raise ValueError(f"{where}: the calibration holds NaN or infinite values")
        for name in ("K1", "K2"):  # a negative focal length would mirror the rectified image silently
            k = getattr(self, name)
            if not (k[0, 0] > 0 and k[1, 1] > 0):
                raise ValueError(
                    f"{where}: {name} focal lengths fx={k[0, 0]:g}, fy={k[1, 1]:g} must be positive (a negative "
                    "one mirrors the image); fix the calibration"
                )
        if not np.linalg.norm(self.T) > 0:
            raise ValueError(
                f"{where}: the baseline (|T|) is zero; this file describes a single "
                "camera or lacks the stereo extrinsics"
            )
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"{where}: image size {self.width}x{self.height} is not positive")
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

    @property
    def right_centre(self) -> np.ndarray:
        """Optical centre of the right camera in the left camera frame, metres (x > 0: to the right)."""
        return -self.R.T @ self.T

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
            out = np.diag([sx, sy, 1.0]) @ K
            out[0, 2], out[1, 2] = (K[0, 2] + 0.5) * sx - 0.5, (K[1, 2] + 0.5) * sy - 0.5
            return out

        return replace(self, K1=scale_k(self.K1), K2=scale_k(self.K2), width=width, height=height)

    def swapped(self) -> StereoCalibration:
        """The rig with its two cameras exchanged (for files whose first camera is the right imager)."""
        return replace(self, K1=self.K2, D1=self.D2, K2=self.K1, D2=self.D1, R=self.R.T, T=-self.R.T @ self.T)

    def rectify(self, alpha: float = 0.0) -> Rectifier:
        """Rectification maps (``cv2.stereoRectify`` + ``initUndistortRectifyMap``) and the rectified camera.

        ``alpha`` 0 crops to valid pixels only (no black borders, what SGBM wants); 1 keeps every source pixel.
        """
        try:
            return Rectifier.from_calibration(self, alpha=alpha)
        except ValueError as err:  # name the file: "StereoCamera: fx must be finite" alone says not which
            where = self.source or "calibration"
            if where in str(err):
                raise
            raise ValueError(f"{where}: {err}") from err
        except Exception as err:
            if type(err).__module__.split(".")[0] == "cv2":
                raise ValueError(f"{self.source or 'calibration'}: rectification failed ({err})") from err
            raise


def check_left_right(
    calib: StereoCalibration, first: str = "the first camera", second: str = "the second"
) -> None:
    """Refuse a rig whose first camera is the right imager (it would give a negative / mirrored baseline)."""
    dx = float(calib.right_centre[0])
    if dx < 0:
        raise ValueError(
            f"{calib.source}: {first} is the RIGHT imager ({second} sits {-dx * 100:.1f} cm to its left, "
            f"e.g. a RealSense IR pair with cam0 = infra2); stereotrack needs the left camera first: swap "
            f"{first} and {second} in the file and swap the two image streams to match"
        )


def derive_extrinsics(
    R1: np.ndarray, R2: np.ndarray, P2: np.ndarray, where: str
) -> tuple[np.ndarray, np.ndarray]:
    """R, T from a stored rectification (ROS camera_info, OpenCV R1/R2/P2, ORB-SLAM2 LEFT/RIGHT).

    Rectified frames differ by a pure x shift: X_rect_r = X_rect_l + (Tx, 0, 0), Tx = P2[0, 3] / P2[0, 0];
    with X_rect = R_i X_i this gives R = R2^T R1 and T = R2^T (Tx, 0, 0).
    """
    if abs(P2[0, 0]) == 0 or P2[0, 3] == 0:
        raise ValueError(
            f"{where}: the right projection P2 has P2[0,3] = 0, so it carries no baseline; is this the right "
            "camera of a stereo calibration?"
        )
    tx = float(P2[0, 3] / P2[0, 0])
    return R2.T @ R1, R2.T @ np.array([tx, 0.0, 0.0])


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
        T = calib.T.reshape(3, 1).copy()
        init: Callable[..., Any]
        if calib.model == "fisheye":
            d1, d2 = calib.D1[:4].copy(), calib.D2[:4].copy()
            R1, R2, _P1, _P2, _Q = cv2.fisheye.stereoRectify(
                calib.K1, d1, calib.K2, d2, size, calib.R, T, flags=cv2.CALIB_ZERO_DISPARITY
            )
            # fisheye.stereoRectify's own P1/P2 squeeze a >120 deg field into the image (fx ~60 px for a
            # T265): keep its rotations, and give both views the lenses' mean focal length at the image
            # centre (native resolution in the middle); alpha widens the view (0: native, 1: half the fx).
            f = float(np.mean([calib.K1[0, 0], calib.K1[1, 1], calib.K2[0, 0], calib.K2[1, 1]])) / (
                1.0 + alpha
            )
            P1 = np.array([[f, 0, (size[0] - 1) / 2, 0], [0, f, (size[1] - 1) / 2, 0], [0, 0, 1, 0]])
            P2 = P1.copy()
            P2[0, 3] = f * float((R2 @ T).ravel()[0])
            init = cv2.fisheye.initUndistortRectifyMap
        else:
            d1, d2 = calib.D1, calib.D2
            R1, R2, P1, P2, _Q, _roi1, _roi2 = cv2.stereoRectify(
                calib.K1,
                d1,
                calib.K2,
                d2,
                size,
                calib.R,
                T,
                flags=cv2.CALIB_ZERO_DISPARITY,
                alpha=float(alpha),
                newImageSize=size,
            )
            init = cv2.initUndistortRectifyMap
        if abs(P2[1, 3]) > 1e-6 * abs(P2[0, 3]) + 1e-9:
            raise ValueError(
                f"{calib.source}: the rig is vertical (baseline along y); stereotrack expects a horizontal "
                "pair with the left camera first"
            )
        baseline = -float(P2[0, 3]) / float(P2[0, 0])
        if baseline <= 0:
            raise ValueError(
                f"{calib.source}: the right camera is to the left of the left camera (T[0] = "
                f"{calib.T[0]:+.4f} m, expected negative); swap the left and right inputs"
            )
        lx, ly = init(calib.K1, d1, R1, P1, size, cv2.CV_32FC1)
        rx, ry = init(calib.K2, d2, R2, P2, size, cv2.CV_32FC1)
        camera = StereoCamera(
            fx=float(P1[0, 0]),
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
