"""SynthConfig: what to render (scenario, length, size, seed) and how realistic the camera is."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from stereotrack.camera import StereoCamera
from stereotrack.sources.synthetic.catalog import get_scenario
from stereotrack.sources.synthetic.realism import Realism

ZED_MINI_FX_AT_1280 = 700.0
"""Focal length of the simulated ZED-Mini-like camera at 1280x720, pixels (scaled with the width)."""
ZED_MINI_BASELINE_M = 0.063
"""Stereo baseline of the simulated camera, metres."""


MAX_SIDE = 4096
"""Largest synthetic image side, pixels."""


@dataclass(frozen=True)
class SynthConfig:
    """A synthetic stereo sequence. Realism effects are mildly ON by default; ``clean`` turns all off."""

    scenario: str
    """Scenario name (see ``list_scenarios()`` / ``stereotrack synth --list``)."""
    frames: int = 20
    """Number of frames; the camera approaches from ~0.9 m to ~0.3 m over them."""
    resolution: tuple[int, int] = (640, 360)
    """Output (width, height) in pixels; fx = 700 px * width / 1280 (1920x1080 supported)."""
    seed: int = 0
    """Seed for object placement, textures, camera sway and noise: same seed, same images."""
    noise_sigma: float = 2.0
    """Gaussian sensor noise, grey levels (0 = none)."""
    clean: bool = False
    """Turn every realism effect off (pixel-perfect, aliased renders; for tests and debugging)."""
    supersample: int = 2
    """Anti-aliasing: render at this multiple of the resolution and area-average down (1 = off)."""
    blur_sigma: float = 0.5
    """Lens blur (Gaussian sigma) in output pixels (0 = none)."""
    jpeg_quality: int = 92
    """JPEG compression quality of the images, 1..100 (0 = no compression)."""
    exposure_diff: float = 0.04
    """Relative exposure difference between left and right cameras (0.04 = right 4% brighter)."""
    vignette: float = 0.1
    """Relative darkening at the image corners (0 = none)."""
    fps: float = 30.0
    """Frame rate: frame i has timestamp i / fps."""
    shadows: bool = False
    """Cast shadows (TinyRenderer shadow mapping; ~1.7x slower)."""
    renderer: str = "auto"
    """``auto`` (EGL on a GPU, else TinyRenderer; $STEREOTRACK_SYNTH_RENDERER overrides), ``tiny`` or ``egl``."""

    def __post_init__(self) -> None:
        get_scenario(self.scenario)  # raises with the list of known names
        w, h = self.resolution
        if int(w) != w or int(h) != h or w < 16 or h < 16:
            raise ValueError(f"resolution must be two integers >= 16 (width, height), got {self.resolution}")
        object.__setattr__(self, "resolution", (int(w), int(h)))
        if self.frames < 1:
            raise ValueError(f"frames must be >= 1, got {self.frames}")
        if not 1 <= self.supersample <= 4:
            raise ValueError(f"supersample must be 1..4, got {self.supersample}")
        if not 0 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be 0 (off) or 1..100, got {self.jpeg_quality}")
        if w > MAX_SIDE or h > MAX_SIDE:  # pybullet's renderer crashes (segfault) on huge images
            raise ValueError(f"resolution must be at most {MAX_SIDE}x{MAX_SIDE}, got {w}x{h}")
        if not (math.isfinite(self.fps) and self.fps > 0):  # NaN fails every comparison
            raise ValueError(f"fps must be positive, got {self.fps}")
        for name in ("noise_sigma", "blur_sigma", "exposure_diff", "vignette"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {getattr(self, name)}")

    @classmethod
    def from_options(cls, scenario: str, **options: Any) -> SynthConfig:
        """Build from keyword options, naming unknown ones (CLI flags, ``synth:NAME`` specs)."""
        from stereotrack.config import options as build

        if "resolution" in options and isinstance(options["resolution"], str):
            w, _, h = options["resolution"].lower().partition("x")
            options["resolution"] = (int(w), int(h))
        return build(cls, {**options, "scenario": scenario}, "synthetic scene option")

    @property
    def camera(self) -> StereoCamera:
        """The rectified pair at the output resolution."""
        w, h = self.resolution
        return StereoCamera.from_fov(w, h, ZED_MINI_FX_AT_1280 * w / 1280, ZED_MINI_BASELINE_M)

    @property
    def realism(self) -> Realism:
        """Effective camera effects (all neutral when ``clean``)."""
        if self.clean:
            return Realism()
        return Realism(
            supersample=self.supersample,
            blur_sigma=self.blur_sigma,
            noise_sigma=self.noise_sigma,
            jpeg_quality=self.jpeg_quality,
            exposure_diff=self.exposure_diff,
            vignette=self.vignette,
        )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["resolution"] = list(self.resolution)
        return d
