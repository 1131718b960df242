"""stereotrack: live object-level stereo vision for robots."""

from stereotrack.camera import StereoCamera
from stereotrack.frame import FrameResult, GroundTruth, ObjectState, StereoFrame

__version__ = "0.1.0"

__all__ = ["FrameResult", "GroundTruth", "ObjectState", "StereoCamera", "StereoFrame", "__version__"]
