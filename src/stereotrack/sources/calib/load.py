"""``load_calibration``: any supported file (or pair of files) -> ``StereoCalibration``, format found by content.

The file is read into a tree of keys first (``tree.read_tree``) and each format is asked whether its keys
are there, in order: ZED INI, Kalibr, ORB-SLAM, OpenCV, ROS camera_info. No format is chosen from a
header line or a suffix (``%YAML:1.0`` starts OpenCV, OpenVINS and hand-edited Kalibr files alike). When
nothing matches, the error lists each format tried and the keys it expected.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stereotrack.sources.calib import kalibr, opencv, orbslam, ros
from stereotrack.sources.calib.model import CalibrationWarning, StereoCalibration
from stereotrack.sources.calib.tree import read_tree
from stereotrack.sources.calib.zed import looks_like_zed, read_zed_conf


@dataclass(frozen=True)
class Format:
    """One tree-based calibration format."""

    name: str
    """Shown in errors."""
    expects: str
    """The keys it needs, shown when no format matches."""
    matches: Callable[[dict[str, Any]], bool]
    """True when the tree holds this format's keys."""
    read: Callable[[dict[str, Any], str, tuple[int, int] | None], StereoCalibration]
    """(tree, where, image size of the source's frames or None) -> calibration."""


def _ros_single(tree: dict[str, Any], where: str, _size: tuple[int, int] | None) -> StereoCalibration:
    raise ValueError(
        f"{where} is a ROS camera_info file for one camera; pass the right camera's file too "
        "(--calib left.yaml,right.yaml / calib=left.yaml, calib_right=right.yaml)"
    )


FORMATS: tuple[Format, ...] = (
    Format("Kalibr camchain", kalibr.EXPECTS, kalibr.matches, lambda t, w, s: kalibr.read_kalibr_tree(t, w)),
    Format(
        "ORB-SLAM2/3 settings",
        orbslam.EXPECTS,
        orbslam.matches,
        lambda t, w, s: orbslam.read_orbslam_tree(t, w),
    ),
    Format("OpenCV stereo (FileStorage)", opencv.EXPECTS, opencv.matches, opencv.read_opencv_tree),
    Format("ROS camera_info", ros.EXPECTS, ros.matches, _ros_single),
)
ZED_EXPECTS = "[LEFT_CAM_<RES>], [RIGHT_CAM_<RES>] and [STEREO] with Baseline (INI)"


def detect(tree: dict[str, Any], where: str) -> Format:
    """The first format whose keys ``tree`` holds; ValueError listing every format tried otherwise."""
    for fmt in FORMATS:
        if fmt.matches(tree):
            return fmt
    keys = ", ".join(list(map(str, tree))[:8]) + (", ..." if len(tree) > 8 else "")
    tried = "; ".join(f"{f.name}: {f.expects}" for f in FORMATS)
    raise ValueError(
        f"{where}: not a calibration stereotrack recognises (top-level keys: {keys or 'none'}). Tried: "
        f"ZED .conf: {ZED_EXPECTS}; {tried}"
    )


def load_calibration(
    path: str | Path,
    right: str | Path | None = None,
    image_size: tuple[int, int] | None = None,
    resolution: str | None = None,
    zed_section: str | None = None,
) -> StereoCalibration:
    """Read a calibration file (or two), recognising the format by its keys.

    ``right``: a second file: the right camera's ROS camera_info (``path`` the left one), or OpenCV
    ``stereo_calib``'s ``extrinsics.yml`` next to ``intrinsics.yml`` (either order). ``path`` may also be
    ``"a.yml,b.yml"``.
    ``image_size`` (w, h): the per-eye size of the source's frames; ZED files pick their section for it
    (see ``calib.zed``), other formats are scaled to it (same aspect ratio) and use it when the file has
    no image size. ``zed_section`` (alias ``resolution``): the ZED section by name, overriding the choice.
    """
    if right is None and isinstance(path, str) and "," in path and not Path(path).is_file():
        path, right = (p.strip() for p in path.split(",", 1))
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file not found: {path}")
    try:
        return _load(path, right, image_size, resolution, zed_section)
    except ValueError as err:  # the readers' own messages name the file; a bare one (int(nan)) gets it
        if path.name in str(err):
            raise
        raise ValueError(f"{path}: unreadable calibration ({err}); check the file's numbers") from err
    except (TypeError, OverflowError, KeyError, IndexError, ZeroDivisionError, AttributeError) as err:
        # A damaged file reaching a reader that assumed its shape: one line naming the file (#13).
        where = str(path) if right is None else f"{path} + {right}"
        raise ValueError(
            f"{where}: unreadable calibration ({type(err).__name__}: {err}); check the file's numbers and keys"
        ) from err
    except Exception as err:
        if type(err).__module__.split(".")[0] in ("cv2", "yaml"):  # cv2.error, yaml.YAMLError
            raise ValueError(f"{path}: unreadable calibration ({' '.join(str(err).split())[:200]})") from err
        raise


def _load(
    path: Path,
    right: str | Path | None,
    image_size: tuple[int, int] | None,
    resolution: str | None,
    zed_section: str | None,
) -> StereoCalibration:
    if right is None and (path.suffix.lower() in (".conf", ".ini") or looks_like_zed(path)):
        return read_zed_conf(path, resolution=resolution, image_size=image_size, zed_section=zed_section)
    if right is not None:
        right = Path(right)
        if not right.is_file():
            raise FileNotFoundError(f"calibration file not found: {right}")
        trees = read_tree(path), read_tree(right)
        if all(ros.matches(t) for t in trees):
            calib = ros.read_ros_camera_info(path, right)
        else:
            where = f"{path} + {right}"
            calib = detect({**trees[1], **trees[0]}, where).read({**trees[1], **trees[0]}, where, image_size)
    else:
        calib = detect(tree := read_tree(path), str(path)).read(tree, str(path), image_size)
    if image_size is not None and calib.size != tuple(image_size):
        warnings.warn(
            f"{calib.source}: calibrated at {calib.width}x{calib.height}, frames are {image_size[0]}x{image_size[1]}: "
            "scaled uniformly (right when the camera scales or bins the image, wrong when it crops)",
            CalibrationWarning,
            stacklevel=2,
        )
        calib = calib.scaled(*image_size)
    return calib
