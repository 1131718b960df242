"""Loading Hugging Face checkpoints for the detector backends, with errors that say how to run offline."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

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
    config_class: type = object

    def __init__(self, config: object | None = None, **options: object) -> None:
        from stereotrack.detect.base import apply_options

        self.config = apply_options(config or self.config_class(), options, self.backend)
        cfg = self.config
        what = f"{self.title} detector ({cfg.model_id})"
        require_models_extra(what)
        self._require(what)
        from transformers import AutoTokenizer

        model_class, processor_class = self._classes()
        common = {"what": what, "local_files_only": cfg.local_files_only}
        # Safetensors only, unless the user opts in: a .bin checkpoint is a pickle, which can run code.
        pickle_ok = bool(getattr(cfg, "allow_pickle_weights", False))
        self._init_parts(
            load_pretrained(
                model_class.from_pretrained,
                cfg.model_id,
                part="model",
                **common,
                **({} if pickle_ok else {"use_safetensors": True}),
            ),
            load_pretrained(AutoTokenizer.from_pretrained, cfg.model_id, part="tokenizer", **common),
            load_pretrained(processor_class.from_pretrained, cfg.model_id, part="image processor", **common),
        )

    @classmethod
    def from_parts(
        cls: type[D],
        model: object,
        tokenizer: object,
        image_processor: object,
        config: object | None = None,
        **options: object,
    ) -> D:
        """Wrap an already-built model, tokenizer and image processor (no loading); options as for __init__."""
        from stereotrack.detect.base import apply_options

        self = cls.__new__(cls)
        self.config = apply_options(config or cls.config_class(), options, cls.backend)
        self._init_parts(model, tokenizer, image_processor)
        return self

    def _init_parts(self, model: object, tokenizer: object, image_processor: object) -> None:
        import torch

        self.model = model.to(self.config.device).eval()  # type: ignore[attr-defined]
        self.tokenizer = tokenizer
        self.image_processor = image_processor
        self._torch = torch
        self._setup()

    def _require(self, what: str) -> None:
        """Extra imports a backend needs beyond the models extra (raise ImportError naming them)."""

    def _classes(self) -> tuple[type, type]:
        raise NotImplementedError

    def _setup(self) -> None:
        raise NotImplementedError
