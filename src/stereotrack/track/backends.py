"""Registers the two trackers; each loads its package only when built (SAM2 needs torch).

Tracker factories are called as ``factory(camera, config=<its config>, device=...)``.
"""

from __future__ import annotations

from typing import Any

from stereotrack.camera import StereoCamera
from stereotrack.registry import register
from stereotrack.track.classical.config import ClassicalTrackerConfig
from stereotrack.track.sam2_settings import Sam2Settings


def build_classical(
    camera: StereoCamera | None = None, config: ClassicalTrackerConfig | None = None, device: str = "cpu"
) -> Any:
    """The classical CPU tracker (``device`` is ignored: it has no model)."""
    from stereotrack.track.classical.tracker import ClassicalTracker

    return ClassicalTracker(camera, config)


def build_sam2(
    camera: StereoCamera | None = None, config: Sam2Settings | None = None, device: str = "cpu"
) -> Any:
    """SAM2 from ``config.model`` (hub id or local folder) with the speed settings of ``config``."""
    from stereotrack.registry import require_extra

    require_extra("torch", "models", "the sam2 tracker")
    require_extra("transformers", "models", "the sam2 tracker")
    from stereotrack.track.sam2 import Sam2Tracker

    settings = config or Sam2Settings()
    return Sam2Tracker.from_pretrained(
        settings.model, device=device, image_size=settings.image_size, **settings.engine_kwargs()
    )


register(
    "tracker",
    "classical",
    build_classical,
    help="CPU, no weights: DIS flow + GrabCut + appearance re-identification",
    config=ClassicalTrackerConfig,
)
register("tracker", "sam2", build_sam2, help="SAM2 video model (torch)", extra="models", config=Sam2Settings)
