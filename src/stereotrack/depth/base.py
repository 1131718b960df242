"""The DepthEstimator protocol: a stereo frame in, metric depth (m, NaN unknown) out.

Backends register in their own module: ``register("depth", "sgbm", SGBMDepth, config=SGBMConfig)``.
The factory is called as ``factory(camera, config=<its config>)`` (``config`` only when it has one).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from stereotrack import registry
from stereotrack.camera import StereoCamera
from stereotrack.frame import StereoFrame


@runtime_checkable
class DepthEstimator(Protocol):
    """Turns a frame into (H, W) float32 metric depth of the left camera, NaN where unknown."""

    def estimate(self, frame: StereoFrame) -> np.ndarray: ...


class DisparityDepth:
    """What the stereo matchers (sgbm, bm) share: ``depth`` and ``estimate`` from their ``disparity``."""

    camera: StereoCamera

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """(H, W) float32 disparity of the left image, px, NaN where unknown."""
        raise NotImplementedError

    def depth(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """(H, W) float32 metric depth of the left camera, NaN where unknown."""
        return self.camera.depth_from_disparity(self.disparity(left, right))

    def estimate(self, frame: StereoFrame) -> np.ndarray:
        if frame.camera != self.camera:
            name = type(self).__name__
            raise ValueError(
                f"frame {frame.index} camera {frame.camera.size} differs from this {name}'s camera "
                f"{self.camera.size}; build one {name} per camera"
            )
        return self.depth(frame.left, frame.right)


def make_depth(name: str, camera: StereoCamera, config: Any = None, **options: Any) -> DepthEstimator:
    """Build a registered depth backend; ``options`` are fields of its config (unknown ones are an error)."""
    entry = registry.get("depth", name)
    if entry.config is None:
        if options or config is not None:
            raise ValueError(f"depth backend {name!r} takes no options, got {sorted(options)}")
        return entry.load()(camera)
    from stereotrack.config import options as build

    cfg = build(entry.config, options, f"depth {name}", base=config)
    return entry.load()(camera, config=cfg)
