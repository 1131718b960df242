"""Loading Hugging Face checkpoints for the detector backends, with errors that say how to run offline."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, TypeVar

from stereotrack.config import Range
from stereotrack.hub import WeightsNotFoundError, check_hub_weights, how_to_get, looks_like_path

T = TypeVar("T")
D = TypeVar("D", bound="TransformersDetector")


DetectorWeightsNotFoundError = WeightsNotFoundError
"""A detector checkpoint is neither a local folder nor available from the Hugging Face cache/hub."""

FLAG = "--detector-model (Python: model_id=)"
WITHOUT = "--detector oracle (recordings with ground truth), or --box / --point prompts"


def _looks_like_path(model_id: str) -> bool:
    return looks_like_path(model_id)


def load_pretrained(
    loader: Callable[..., T], model_id: str, *, what: str, local_files_only: bool, part: str, **kwargs: object
) -> T:
    """Call ``loader(model_id, ...)`` (a ``from_pretrained``), trying the local cache before the network.

    The cache is tried first with ``local_files_only=True`` because an offline machine would otherwise spend
    ~40 s in HTTP retries before failing. ``part`` names what is loaded (model, tokenizer, image processor).
    """
    if _looks_like_path(model_id):
        folder = Path(model_id).expanduser()
        if not folder.is_dir():
            raise DetectorWeightsNotFoundError(
                f"{what}: model folder {str(folder)!r} does not exist. Pass an existing folder saved with "
                f"save_pretrained (config.json, model.safetensors, tokenizer and preprocessor files) or a hub id."
            )
        if kwargs.get("use_safetensors") and not any(folder.glob("*.safetensors")):
            pickles = sorted(p.name for p in folder.glob("*.bin"))
            raise DetectorWeightsNotFoundError(
                f"{what}: folder {str(folder)!r} has no *.safetensors weights"
                + (
                    f" (found {', '.join(pickles)}: pickle files, which can run code when loaded)"
                    if pickles
                    else ""
                )
                + "; convert them with save_pretrained(..., safe_serialization=True), or pass "
                "--allow-pickle-weights (Python: allow_pickle_weights=True) if you trust the file"
            )
        try:
            return loader(str(folder), local_files_only=True, **kwargs)
        except (OSError, ValueError) as e:
            raise DetectorWeightsNotFoundError(
                f"{what}: could not load the {part} from folder {str(folder)!r} ({e}). The folder must hold what "
                f"save_pretrained writes for the model, its tokenizer and its image processor."
            ) from e
    cached = check_hub_weights(
        model_id, what=what, flag=FLAG, without=WITHOUT, local_files_only=True if local_files_only else None
    )
    try:
        return loader(model_id, local_files_only=cached, **kwargs)
    except OSError as e:
        reason = (
            f"the {part} is not in the local cache" if cached else f"the download of the {part} failed ({e})"
        )
        raise DetectorWeightsNotFoundError(
            how_to_get(model_id, what=what, flag=FLAG, without=WITHOUT, reason=reason)
        ) from e


@dataclass(frozen=True)
class TransformersDetectorConfig:
    """Options every transformers-backed detector has; a backend's config adds its thresholds and
    sets its own ``model_id`` (and ``nms_iou``) default."""

    model_id: str = ""
    """Hub id or local folder (saved with save_pretrained) holding model, tokenizer and preprocessor config."""
    nms_iou: Annotated[float, Range(ge=0, le=1)] | None = 0.5
    """Suppress boxes of the same phrase overlapping a better one by more than this IoU (None: off)."""
    max_detections: Annotated[int, Range(ge=1, le=10_000)] = 50
    """Return at most this many boxes (best first)."""
    device: str = "cpu"
    """torch device the model runs on."""
    local_files_only: bool = False
    """Never touch the network: load from a folder or the local Hugging Face cache only."""
    allow_pickle_weights: bool = False
    """Also load pickle-based weights (pytorch_model.bin) when no safetensors exist; pickle runs code."""


def require_models_extra(what: str) -> None:
    """Fail with the pip extra to install when torch/transformers are missing."""
    missing = []
    for mod in ("torch", "transformers"):
        try:
            __import__(mod)
        except ImportError:
            missing.append(mod)
    if missing:
        raise ImportError(
            f"{what} needs {' and '.join(missing)}; install them with `pip install 'stereotrack[models]'` "
            "(or use the 'oracle' detector on recordings with ground truth)"
        )


class TransformersDetector:
    """What the transformers-backed detectors share: loading (or wrapping) model, tokenizer, processor.

    Subclasses set ``backend`` (registry name), ``title`` (for messages) and ``config_class``, implement
    ``_classes()`` (the model and image-processor classes, imported lazily) and ``_setup()`` (their own
    checks once the parts are in place). ``config.model_id``, ``config.device`` and
    ``config.local_files_only`` are read from the config.
    """

    backend: str = ""
    title: str = ""
    config_class: type[TransformersDetectorConfig] = TransformersDetectorConfig
    config: TransformersDetectorConfig
    # transformers objects (no useful static types here): model, tokenizer, image processor
    model: Any
    tokenizer: Any
    image_processor: Any

    def __init__(self, config: TransformersDetectorConfig | None = None, **options: object) -> None:
        from stereotrack.detect.base import apply_options

        self.config = apply_options(config or self.config_class(), options, self.backend)
        cfg = self.config
        what = f"{self.title} detector ({cfg.model_id})"
        require_models_extra(what)
        self._require(what)
        from transformers import AutoTokenizer

        model_class, processor_class = self._classes()
        # Safetensors only, unless the user opts in: a .bin checkpoint is a pickle, which can run code.
        safetensors: dict[str, bool] = {} if cfg.allow_pickle_weights else {"use_safetensors": True}

        def load(loader: Callable[..., Any], part: str, **kwargs: bool) -> Any:
            return load_pretrained(
                loader, cfg.model_id, what=what, local_files_only=cfg.local_files_only, part=part, **kwargs
            )

        self._init_parts(
            load(model_class.from_pretrained, "model", **safetensors),
            load(AutoTokenizer.from_pretrained, "tokenizer"),
            load(processor_class.from_pretrained, "image processor"),
        )

    @classmethod
    def from_parts(
        cls: type[D],
        model: Any,
        tokenizer: Any,
        image_processor: Any,
        config: TransformersDetectorConfig | None = None,
        **options: object,
    ) -> D:
        """Wrap an already-built model, tokenizer and image processor (no loading); options as for __init__."""
        from stereotrack.detect.base import apply_options

        self = cls.__new__(cls)
        self.config = apply_options(config or cls.config_class(), options, cls.backend)
        self._init_parts(model, tokenizer, image_processor)
        return self

    def _init_parts(self, model: Any, tokenizer: Any, image_processor: Any) -> None:
        import torch

        self.model = model.to(self.config.device).eval()
        self.tokenizer = tokenizer
        self.image_processor = image_processor
        self._torch = torch
        self._setup()

    def _require(self, what: str) -> None:
        """Extra imports a backend needs beyond the models extra (raise ImportError naming them)."""

    def _classes(self) -> tuple[Any, Any]:
        raise NotImplementedError

    def _setup(self) -> None:
        raise NotImplementedError
