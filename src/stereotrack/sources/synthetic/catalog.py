"""Every synthetic scenario by name: the object scenes (scenes.py) and the fiducial sheets (aruco_scene.py).

Its own module so neither scene module imports the other (aruco_scene builds on scenes' types).
"""

from __future__ import annotations

from stereotrack.sources.synthetic.aruco_scene import SCENARIOS as FIDUCIAL_SCENARIOS
from stereotrack.sources.synthetic.scenes import SCENARIOS as OBJECT_SCENARIOS
from stereotrack.sources.synthetic.scenes import Scenario

SCENARIOS: dict[str, Scenario] = {**OBJECT_SCENARIOS, **FIDUCIAL_SCENARIOS}
"""All scenarios by name."""


def list_scenarios() -> list[tuple[str, str]]:
    """(name, one-line description) of every scenario."""
    return [(s.name, s.description) for s in SCENARIOS.values()]


def get_scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown synthetic scenario {name!r}; known: {', '.join(SCENARIOS)}") from None
