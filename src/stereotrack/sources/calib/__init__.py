"""Stereo calibration files of every common tool -> ``StereoCalibration`` -> ``Rectifier`` + ``StereoCamera``.

One module per format (``zed``, ``kalibr``, ``opencv``, ``ros``, ``orbslam``), the rig model and
rectification in ``model``, sanity warnings in ``plausibility``, format detection by content in ``load``.
"""

from stereotrack.sources.calib.kalibr import read_kalibr, write_kalibr
from stereotrack.sources.calib.load import FORMATS, load_calibration
from stereotrack.sources.calib.model import MODELS, CalibrationWarning, Rectifier, StereoCalibration
from stereotrack.sources.calib.opencv import read_opencv_yaml, write_opencv_yaml
from stereotrack.sources.calib.plausibility import plausibility_warnings, row_misalignment_px
from stereotrack.sources.calib.ros import read_ros_camera_info, write_ros_camera_info
from stereotrack.sources.calib.zed import ZED_RESOLUTIONS, read_zed_conf, write_zed_conf, zed_resolution_name

__all__ = [
    "FORMATS",
    "MODELS",
    "ZED_RESOLUTIONS",
    "CalibrationWarning",
    "Rectifier",
    "StereoCalibration",
    "load_calibration",
    "plausibility_warnings",
    "read_kalibr",
    "read_opencv_yaml",
    "read_ros_camera_info",
    "read_zed_conf",
    "row_misalignment_px",
    "write_kalibr",
    "write_opencv_yaml",
    "write_ros_camera_info",
    "write_zed_conf",
    "zed_resolution_name",
]
