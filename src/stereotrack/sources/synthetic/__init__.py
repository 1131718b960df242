"""Synthetic stereo scenes with ground truth (pybullet, CPU): the thesis test cases as scenarios.

>>> from stereotrack.sources.synthetic import SynthConfig, SyntheticSource, render_recording
>>> with SyntheticSource(SynthConfig("fruit-1", frames=5)) as src:   # doctest: +SKIP
...     for frame in src: frame.gt.masks, frame.gt.depth, frame.pose
>>> render_recording(SynthConfig("apple"), "rec/apple")                # doctest: +SKIP
"""

from stereotrack.sources.synthetic.catalog import SCENARIOS, list_scenarios
from stereotrack.sources.synthetic.config import SynthConfig
from stereotrack.sources.synthetic.realism import Realism
from stereotrack.sources.synthetic.render import RENDERER_ENV, egl_is_hardware, egl_works, resolve_renderer
from stereotrack.sources.synthetic.scenes import Scenario
from stereotrack.sources.synthetic.source import SyntheticSource, render_recording

__all__ = [
    "RENDERER_ENV",
    "SCENARIOS",
    "Realism",
    "Scenario",
    "SynthConfig",
    "SyntheticSource",
    "egl_is_hardware",
    "egl_works",
    "list_scenarios",
    "render_recording",
    "resolve_renderer",
]
