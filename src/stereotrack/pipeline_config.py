"""PipelineConfig: the one config tree of a run (every stage's settings nested, one place for defaults).

Backend names (``tracker``, ``depth``, ``detector``, ``refine``) are plain strings checked against
``stereotrack.registry`` when the pipeline builds them, so a new backend needs no edit here. A backend
registered with ``config=SomeConfig`` gets its options from the field of the same name when there is
one (``sgbm``, ``classical``, ``sam2``) and from ``backends[NAME]`` otherwise (``--set bm.num_disparities=64``
on the CLI). run.json stores ``to_dict(config)``; ``PipelineConfig.from_dict`` reads it back.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Annotated, Any

from stereotrack import registry
from stereotrack.config import ConfigError, Range, field_type, from_dict, set_path, to_dict
from stereotrack.depth.sgbm import SGBMConfig
from stereotrack.detect.prompter import PrompterConfig
from stereotrack.objects3d import Objects3DConfig
from stereotrack.prompt import Prompt
from stereotrack.refine.base import RefineConfig
from stereotrack.track.classical.config import ClassicalTrackerConfig
from stereotrack.track.sam2_settings import Sam2Settings


@dataclass(frozen=True)
class PipelineConfig:
    """Everything a run needs; the CLI fills it from flags, run.json stores it."""

    source: str = "synth:apple"
    """Recording folder, ``synth:SCENARIO``, or a camera spec (see README 'Sources')."""
    source_options: dict[str, Any] = field(default_factory=dict)
    """Extra keyword arguments for the source (e.g. frames, resolution, calib, stream)."""
    tracker: str = "classical"
    """Tracker backend (registry kind ``tracker``): ``classical`` (CPU, no weights) or ``sam2``."""
    device: str = "cpu"
    """Torch device for model backends: cpu or cuda."""
    depth: str = "auto"
    """Depth backend (registry kind ``depth``): ``sgbm`` (from the pair), ``sgbm-roi`` (from the pair,
    only where tracked objects are), ``camera``, ``gt`` ...; ``auto``: sgbm-roi for live cameras, sgbm
    for recordings (README 'Real time on the CPU' has the accuracy and speed comparison)."""
    refine: str = "none"
    """Depth refinement inside masks: none, or a registered refiner (thesis, plane, quadric, auto)."""
    prompts: tuple[Prompt, ...] = ()
    """Spatial prompts applied on the first frame."""
    text: str | None = None
    """Text prompt ("apple. single banana."): objects found by the detector, also later in the stream."""
    detector: str = "grounding-dino"
    """Detector for text prompts (registry kind ``detector``): grounding-dino, owlv2, oracle."""
    detector_model: str | None = None
    """Detector checkpoint (hub id or folder); None = the backend's default."""
    max_frames: Annotated[int, Range(ge=1)] | None = None
    """Stop after this many frames (None = until the source ends)."""
    queue_size: Annotated[int, Range(ge=1, le=1000)] = 2
    """Capture queue length for recordings (live sources always keep only the newest frame)."""
    overlap: bool = True
    """While iterating, run a frame's 3-D stage (summaries, boxes, tracks) on a worker beside the next
    frame's depth and tracking: same results, more frames per second on 2+ cores; a result then comes
    out after the next frame's tracking, and commands apply from the first frame not yet started."""
    overlap_nice: Annotated[int, Range(ge=0, le=19)] = 5
    """How many nice levels below the process the 3-D worker thread runs (Linux): the cores go first to
    depth and tracking, the critical path; 0 = the same priority."""
    sgbm: SGBMConfig = field(default_factory=SGBMConfig)
    """SGBM matcher settings and working depth range (depth=sgbm)."""
    classical: ClassicalTrackerConfig = field(default_factory=ClassicalTrackerConfig)
    """Classical tracker settings (tracker=classical)."""
    sam2: Sam2Settings = field(default_factory=Sam2Settings)
    """SAM2 checkpoint, speed and memory settings (tracker=sam2)."""
    refinement: RefineConfig = field(default_factory=RefineConfig)
    """Options of every refinement method (refine != none)."""
    prompter: PrompterConfig = field(default_factory=PrompterConfig)
    """How text-prompt detections become tracker prompts (re-detection cadence, caps)."""
    objects3d: Objects3DConfig = field(default_factory=Objects3DConfig)
    """3-D tracks (filtered position, velocity), oriented boxes and grasp frames per object."""
    backends: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Options of backends without a section above, by backend name (fields of their registered config)."""

    def __post_init__(self) -> None:
        if self.queue_size < 1:
            raise ConfigError(f"queue_size must be >= 1, got {self.queue_size}")
        if self.max_frames is not None and self.max_frames < 1:
            raise ConfigError(f"max_frames must be >= 1 or None, got {self.max_frames}")

    # ---- plain data ------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = to_dict(self)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "config") -> PipelineConfig:
        return from_dict(cls, data, where)

    def override(self, assignments: dict[str, Any]) -> PipelineConfig:
        """A copy with dotted fields set: ``{"sgbm.block_size": 5, "bm.num_disparities": 64}``.

        A first part that is not a field of this config names a registered backend with a config
        dataclass; its values go to ``backends[NAME]`` and are checked against that dataclass.
        """
        data = self.to_dict()
        fields = {f.name for f in dataclasses.fields(self)}
        for path, value in assignments.items():
            head, _, rest = path.partition(".")
            if head in fields:
                try:
                    field_type(PipelineConfig, path)
                except KeyError:
                    raise ConfigError(f"--set {path}: no such field; {_sections_hint()}") from None
                set_path(data, path, value)
                continue
            entry = _backend_entry(head)
            if entry is None or not rest:
                raise ConfigError(
                    f"--set {path}: {head!r} is no config section or backend; {_sections_hint()}"
                )
            set_path(data.setdefault("backends", {}), f"{head}.{rest}", value)
        out = from_dict(PipelineConfig, data, "config")
        for name, opts in out.backends.items():  # fail now, naming the field, not when the stage is built
            entry = _backend_entry(name)
            if entry is None or entry.config is None:
                raise ConfigError(f"backends.{name}: no registered backend {name!r} with a config")
            if entry.kind == "source":  # sources take their options from the source spec, never from here
                from_dict(entry.config, opts, f"backends.{name}", check_only=True)  # a bad value named first
                given = " ".join(f"--source-option {k}=VALUE" for k in opts)
                raise ConfigError(
                    f"backends.{name}: a source's options are not --set options (they would be ignored); "
                    f"give them as {given} (source_options in a config file)"
                )
            from_dict(entry.config, opts, f"backends.{name}")
        return out

    def backend_config(self, kind: registry.Kind, name: str) -> Any:
        """The config instance of backend ``name`` (None when it registered none)."""
        entry = registry.get(kind, name)
        if entry.config is None:
            return None
        section = getattr(self, name, None) if name in {f.name for f in dataclasses.fields(self)} else None
        if isinstance(section, entry.config):
            return section
        return from_dict(entry.config, self.backends.get(name, {}), f"backends.{name}")


def _backend_entry(name: str) -> registry.Entry | None:
    for kind in registry.KINDS:
        if name in registry.names(kind):
            entry = registry.get(kind, name)
            if entry.config is not None:
                return entry
    return None


def _sections_hint() -> str:
    sections = [
        f.name
        for f in dataclasses.fields(PipelineConfig)
        if dataclasses.is_dataclass(f.type)
        or f.name in ("sgbm", "classical", "sam2", "refinement", "prompter", "objects3d")
    ]
    extra = sorted(
        {e.name for k in registry.KINDS for e in registry.entries(k) if e.config is not None} - set(sections)
    )
    return f"sections: {', '.join(sections)}; backends: {', '.join(extra)}"
