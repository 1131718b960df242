"""ArUco markers and ChArUco boards in one grey image, with each reference point's 3-D position.

Markers: OpenCV ``ArucoDetector`` (sub-pixel corners), pose by ``solvePnP`` ``SOLVEPNP_IPPE_SQUARE``
(the better-reprojecting of its two planar solutions); the 4 corners and the centre (where the detected
diagonals cross) are the reference points. ChArUco boards: the interpolated chessboard corners and
``SOLVEPNP_SQPNP`` refined iteratively. The depth accuracy protocol is :mod:`stereotrack.eval.aruco`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from stereotrack.camera import StereoCamera

__all__ = ["MarkerDetector", "Target", "diagonal_crossing", "load_dictionary"]


@dataclass(frozen=True)
class Target:
    """One detected marker (or board) with its reference points."""

    name: str
    """``DICT:id`` for a marker, ``charuco`` for a board."""
    points: list[str]
    """Point names: ``c0``..``c3`` and ``centre`` for a marker, ``k<id>`` for a board corner."""
    pixels: np.ndarray  # (N, 2) where the depth is sampled
    aruco_xyz: np.ndarray  # (N, 3)


def load_dictionary(name: str) -> cv2.aruco.Dictionary:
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


class MarkerDetector:
    """ArucoDetector / CharucoDetector built once per config."""

    def __init__(
        self,
        dictionary: str = "DICT_6X6_250",
        marker_size_m: float = 0.06,
        charuco: tuple[int, int] | None = None,
        square_m: float | None = None,
        marker_ids: tuple[int, ...] | None = None,
        min_charuco_corners: int = 6,
    ) -> None:
        self.name, self.charuco_size, self.marker_ids = dictionary, charuco, marker_ids
        self.min_charuco_corners = min_charuco_corners
        cv_dictionary = load_dictionary(dictionary)
        if charuco is None:
            self.aruco = cv2.aruco.ArucoDetector(cv_dictionary, _detector_parameters())
            s = marker_size_m / 2
            # IPPE_SQUARE's required order: top-left, top-right, bottom-right, bottom-left (z = 0 plane).
            self.marker_obj = np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]], np.float64)
        else:
            if square_m is None:
                raise ValueError("a ChArUco board needs its square size (square_m)")
            self.board = cv2.aruco.CharucoBoard(charuco, square_m, marker_size_m, cv_dictionary)
            charuco_params = cv2.aruco.CharucoParameters()
            self.charuco = cv2.aruco.CharucoDetector(self.board, charuco_params, _detector_parameters())
            self.board_corners = np.asarray(self.board.getChessboardCorners(), np.float64).reshape(-1, 3)

    def targets(self, gray: np.ndarray, camera: StereoCamera) -> list[Target]:
        K, dist = camera.K.astype(np.float64), np.zeros(5)
        out: list[Target] = []
        if self.charuco_size is not None:
            corners, found, _, _ = self.charuco.detectBoard(gray)
            if found is None or len(found) < self.min_charuco_corners:
                return out
            img = np.asarray(corners, np.float64).reshape(-1, 2)
            ids = np.asarray(found).ravel()
            obj = self.board_corners[ids]
            ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_SQPNP)
            if not ok:
                return out
            ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, rvec, tvec, True, cv2.SOLVEPNP_ITERATIVE)
            R, _ = cv2.Rodrigues(rvec)
            xyz = obj @ R.T + tvec.reshape(1, 3)
            out.append(Target("charuco", [f"k{int(i)}" for i in ids], img, xyz))
            return out
        quads, quad_ids, _ = self.aruco.detectMarkers(gray)
        if quad_ids is None:
            return out
        for c, marker_id in zip(quads, np.asarray(quad_ids).ravel(), strict=True):
            if self.marker_ids is not None and int(marker_id) not in self.marker_ids:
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
            pixels = np.vstack([img, diagonal_crossing(img)])
            name = f"{self.name}:{int(marker_id)}"
            out.append(Target(name, ["c0", "c1", "c2", "c3", "centre"], pixels, xyz))
        return out


def diagonal_crossing(quad: np.ndarray) -> np.ndarray:
    """Where the diagonals c0-c2 and c1-c3 cross: the image of the square's centre under any homography."""
    p0, p1, p2, p3 = (np.r_[q, 1.0] for q in quad)
    x = np.cross(np.cross(p0, p2), np.cross(p1, p3))
    return (x[:2] / x[2]).reshape(1, 2)
