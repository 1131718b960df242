"""Stereo calibration files -> ``StereoCalibration`` -> rectification maps and a ``StereoCamera``.

The readers live in the ``stereotrack.sources.calib`` package (one module per format); this module keeps
the original import path working.
"""

from stereotrack.sources.calib import (
    FORMATS,
    MODELS,
    ZED_RESOLUTIONS,
    CalibrationWarning,
    Rectifier,
    StereoCalibration,
    load_calibration,
    plausibility_warnings,
    read_kalibr,
    read_opencv_yaml,
    read_ros_camera_info,
    read_zed_conf,
    row_misalignment_px,
    write_kalibr,
    write_opencv_yaml,
    write_ros_camera_info,
    write_zed_conf,
    zed_resolution_name,
)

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
