"""Registers the synthetic scenes (``synth:SCENARIO``); the renderer subpackage loads when one is opened."""

from stereotrack.registry import register

register(
    "source",
    "synth",
    "stereotrack.sources.synthetic:SyntheticSource.from_spec",
    help="rendered scene with ground truth: synth:SCENARIO (options: SynthConfig fields)",
)
