"""Run keys -> what a run builds: the PipelineConfig, the source (rendered synthetic recordings), the
prompts and the evaluation options.

Run keys (``base``, ``grid`` and ``runs`` of a spec), flat or dotted:

- PipelineConfig fields (``tracker``, ``refine``, ``depth``, ``text``, ``detector``, ``device``, ...;
  nested ones dotted: ``sgbm.block_size``, ``sam2.image_size``, ``prompter.redetect_every``; a backend's
  options by its name: ``bm.num_disparities``), as ``stereotrack run --set`` takes them. ``device: auto``
  = cuda where the worker has it, else cpu.
- the source: ``scenario: NAME`` (= ``source: synth:NAME``) or ``source: FOLDER|synth:NAME``; for
  synthetic sources every SynthConfig field (``frames``, ``resolution: 1280x720``, ``seed``,
  ``noise_sigma``, ``clean`` ...); for recordings ``frames`` caps the frames read.
- ``prompts``: ``gt`` (a box per ground-truth object in the first frame, largest first, ids = GT ids),
  or a list of boxes ``[x0, y0, x1, y1]`` / PromptSpec mappings; ``objects``: how many GT objects
  ``prompts: gt`` takes (default all).
- ``eval.seg.*`` (``frames``, ``only``, ``match``: overlap or id), ``eval.depth.*`` (``z_range``, ``frames``), ``eval.aruco.*``
  (ArucoConfig fields, ``frames``), ``eval.timing.warmup`` (untimed first frames, default 1).

:func:`pipeline_config` is the only place that knows the PipelineConfig layout.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from stereotrack.sweep.spec import RunSpec

SWEEP_KEYS = ("scenario", "source", "prompts", "objects")
EVAL_OPTIONS: dict[str, tuple[str, ...]] = {
    "seg": ("frames", "only", "dilation_ratio", "match"),
    "depth": ("z_range", "frames"),
    "aruco": ("frames", "depth"),  # + every ArucoConfig field
    "timing": ("warmup",),
}


def _synth_fields() -> set[str]:
    from stereotrack.sources.synthetic import SynthConfig

    return {f.name for f in fields(SynthConfig)} - {"scenario"}


def _pipeline_fields() -> set[str]:
    from stereotrack.pipeline import PipelineConfig

    return {f.name for f in fields(PipelineConfig)} - {"source", "prompts"}


def _backend_sections() -> set[str]:
    """Registered backends with a config dataclass: their options are ``NAME.field`` run keys."""
    from stereotrack import registry

    return {e.name for k in registry.KINDS for e in registry.entries(k) if e.config is not None}


def _aruco_fields() -> set[str]:
    from stereotrack.eval.aruco import ArucoConfig

    return {f.name for f in fields(ArucoConfig)}


def parse_resolution(value: Any) -> tuple[int, int]:
    if isinstance(value, str):
        w, sep, h = value.lower().partition("x")
        if sep and w.strip().isdigit() and h.strip().isdigit():
            return int(w), int(h)
    elif isinstance(value, (list, tuple)) and len(value) == 2:
        return int(value[0]), int(value[1])
    raise ValueError(f"resolution {value!r}: expected WIDTHxHEIGHT, e.g. 1280x720")


@dataclass(frozen=True)
class RunPlan:
    """A run's keys sorted by who consumes them."""

    pipeline: dict[str, Any]
    """PipelineConfig overrides (dotted keys for nested fields)."""
    source: str
    """``synth:NAME`` or a recording folder / camera spec."""
    synth: dict[str, Any] | None
    """SynthConfig options (with ``scenario``) when the source is synthetic."""
    source_options: dict[str, Any]
    """Options of a non-synthetic source."""
    max_frames: int | None
    prompts: Any
    objects: int | None
    evals: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Per evaluation: its options."""


def split_run(config: dict[str, Any], evals: tuple[str, ...] = ()) -> RunPlan:
    """Sort the run keys; unknown keys raise ValueError naming them and the known ones."""
    synth_keys, pipe_keys = _synth_fields(), _pipeline_fields()
    pipeline: dict[str, Any] = {}
    synth: dict[str, Any] = {}
    other: dict[str, Any] = {}
    ev: dict[str, dict[str, Any]] = {e: {} for e in evals}
    source = config.get("source")
    if "scenario" in config:
        if source is not None and source != f"synth:{config['scenario']}":
            raise ValueError(
                f"give either scenario ({config['scenario']!r}) or source ({source!r}), not both"
            )
        source = f"synth:{config['scenario']}"
    if not source:
        raise ValueError("no source: set scenario: NAME (synthetic) or source: FOLDER in base, grid or runs")
    for key, value in config.items():
        head = key.split(".", 1)[0]
        if key in SWEEP_KEYS:
            continue
        if key.startswith("eval."):
            _, name, *rest = key.split(".")
            if name not in EVAL_OPTIONS or len(rest) != 1:
                raise ValueError(f"{key}: expected eval.<{'|'.join(EVAL_OPTIONS)}>.<option>")
            known = set(EVAL_OPTIONS[name]) | (_aruco_fields() if name == "aruco" else set())
            if rest[0] not in known:
                raise ValueError(f"{key}: unknown option {rest[0]!r} of eval {name}; known: {sorted(known)}")
            ev.setdefault(name, {})[rest[0]] = value
        elif head in pipe_keys or ("." in key and head in _backend_sections()):
            pipeline[key] = value
        elif key in synth_keys or key == "calib":
            (synth if source.startswith("synth:") and key != "calib" else other)[key] = value
        else:
            names = sorted({*SWEEP_KEYS, *pipe_keys, *synth_keys, "eval.<name>.<option>"})
            raise ValueError(f"unknown run key {key!r}; known: {names}")
    max_frames = None
    if source.startswith("synth:"):
        synth["scenario"] = source[len("synth:") :]
        if "resolution" in synth:
            synth["resolution"] = parse_resolution(synth["resolution"])
        synth_opts: dict[str, Any] | None = synth
    else:
        synth_opts = None
        max_frames = other.pop("frames", None)
        bad = sorted(set(other) - {"calib"})
        if bad:
            raise ValueError(f"{bad} apply to synthetic sources only (source is {source!r})")
    objects = config.get("objects")
    if objects is not None and objects != "all" and (not isinstance(objects, int) or objects < 1):
        raise ValueError(f"objects: expected a count >= 1 or 'all', got {objects!r}")
    prompts = config.get("prompts")
    if prompts is not None and prompts != "gt" and not isinstance(prompts, list):
        raise ValueError(f"prompts: expected 'gt' or a list of boxes / prompt mappings, got {prompts!r}")
    return RunPlan(
        pipeline,
        source,
        synth_opts,
        other,
        max_frames,
        prompts,
        None if objects in (None, "all") else int(objects),
        ev,
    )


def pipeline_config(overrides: dict[str, Any], base: Any = None) -> Any:
    """``base`` (default PipelineConfig()) with ``overrides`` (dotted keys for nested fields and backend
    sections: ``sgbm.block_size``, ``bm.num_disparities``) applied.

    The one function that knows how a run key maps onto the PipelineConfig tree.
    """
    from stereotrack.pipeline import PipelineConfig

    return (base if base is not None else PipelineConfig()).override(dict(overrides))


def prompt_specs(prompts: Any, objects: int | None, first_frame: Any) -> tuple[Any, ...]:
    """PromptSpecs of a run's ``prompts`` key (``gt`` needs the first frame's ground truth)."""
    from stereotrack.pipeline import PromptSpec

    if prompts is None:
        return ()
    if prompts == "gt":
        from stereotrack.eval.bench import prompt_boxes

        masks = first_frame.gt.masks if first_frame is not None and first_frame.gt is not None else None
        if masks is None:
            raise ValueError("prompts: gt needs a source with ground-truth masks (synthetic or annotated)")
        visible = len({int(v) for v in masks[masks > 0].ravel()})
        count = visible if objects is None else objects
        label = first_frame.gt.labels
        return tuple(
            PromptSpec(obj_id=i, box=b, label=label.get(i, "")) for i, b in prompt_boxes(first_frame, count)
        )
    out = []
    for k, p in enumerate(prompts):
        if isinstance(p, dict):
            p = dict(p)
            p.setdefault("obj_id", k + 1)
            if "point_labels" in p:  # the older name of Prompt.labels
                p["labels"] = p.pop("point_labels")
            for key in ("box", "points", "labels"):
                if p.get(key) is not None:
                    p[key] = tuple(tuple(v) if isinstance(v, list) else v for v in p[key])
            out.append(PromptSpec(**p))
        elif isinstance(p, (list, tuple)) and len(p) == 4:
            x0, y0, x1, y1 = (float(v) for v in p)
            out.append(PromptSpec(obj_id=k + 1, box=(x0, y0, x1, y1)))
        else:
            raise ValueError(f"prompts[{k}]: expected [x0, y0, x1, y1] or a prompt mapping, got {p!r}")
    return tuple(out)


def resolve_device(value: str) -> str:
    if value != "auto":
        return value
    try:
        import torch

        return "cuda" if torch.cuda.is_available() else "cpu"
    except ImportError:
        return "cpu"


def uses_model(config: Any) -> bool:
    """Whether a run needs a GPU to be fast: the SAM2 tracker, or text prompts through a model detector."""
    return config.tracker == "sam2" or (config.text is not None and config.detector != "oracle")


def check_run(run: RunSpec) -> RunPlan:
    """Validate a run's keys without rendering or running anything; returns its plan."""
    from stereotrack.sources.synthetic import SynthConfig

    plan = split_run(run.config, run.eval)
    pipe = dict(plan.pipeline)
    if pipe.get("device") == "auto":
        pipe["device"] = "cpu"
    pipeline_config(pipe)
    if plan.synth is not None:
        SynthConfig(**plan.synth)
    if isinstance(plan.prompts, list):
        prompt_specs(plan.prompts, plan.objects, None)
    if "aruco" in run.eval:
        opts = {k: v for k, v in plan.evals.get("aruco", {}).items() if k not in EVAL_OPTIONS["aruco"]}
        aruco_config(opts)
    needs_pipeline = any(e in run.eval for e in ("seg", "depth", "timing"))
    if needs_pipeline and plan.prompts is None and "text" not in plan.pipeline:
        raise ValueError(
            f"evaluations {list(run.eval)} run the pipeline, which needs prompts: gt (or a list) or text"
        )
    return plan


def aruco_config(options: dict[str, Any]) -> Any:
    from stereotrack.config import from_dict
    from stereotrack.eval.aruco import ArucoConfig

    return from_dict(ArucoConfig, options, where="eval.aruco")
