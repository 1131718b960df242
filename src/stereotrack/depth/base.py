"""The DepthEstimator protocol: a stereo frame in, metric depth (m, NaN unknown) out."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.frame import StereoFrame


@runtime_checkable
class DepthEstimator(Protocol):
    """Turns a frame into (H, W) float32 metric depth of the left camera, NaN where unknown."""

    def estimate(self, frame: StereoFrame) -> np.ndarray: ...


DEPTH_ESTIMATORS: dict[str, Callable[[StereoCamera], DepthEstimator]] = {}
"""Backends by CLI name: ``camera`` (the frame's own depth), ``sgbm``, ``gt`` (ground truth, for evaluation)."""


def register_depth(name: str) -> Callable[[Callable[..., DepthEstimator]], Callable[..., DepthEstimator]]:
    def deco(factory: Callable[..., DepthEstimator]) -> Callable[..., DepthEstimator]:
        DEPTH_ESTIMATORS[name] = factory
        return factory

    return deco


def make_depth(name: str, camera: StereoCamera, **options: object) -> DepthEstimator:
    """Build a registered depth backend by name; unknown names list the known ones."""
    if name not in DEPTH_ESTIMATORS:
        raise ValueError(f"unknown depth backend {name!r}; choose one of {sorted(DEPTH_ESTIMATORS)}")
    return DEPTH_ESTIMATORS[name](camera, **options)  # type: ignore[call-arg]
