"""Stereo calibration files -> ``StereoCalibration`` -> rectification maps and a ``StereoCamera``.

The readers live in the ``stereotrack.sources.calib`` package (one module per format); this module keeps
the original import path working with the same public names.
"""

from stereotrack.sources.calib import *  # noqa: F403 - the shim re-exports exactly the package's names
from stereotrack.sources.calib import __all__ as __all__
