"""Load SAM2-family video checkpoints (transformers format, safetensors only) with clear offline errors."""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from stereotrack.hub import WeightsNotFoundError, check_hub_weights, how_to_get, offline_from_env

if TYPE_CHECKING:
    from transformers import PreTrainedConfig, PreTrainedModel

# model_type in config.json -> transformers class name. EdgeTAM's memory attention (perceiver-resampled 1D/2D
# memories) needs a different memory path, so it is rejected with an explanation rather than run wrongly.
SUPPORTED_MODEL_TYPES: dict[str, str] = {
    "sam2_video": "Sam2VideoModel",
    "sam2": "Sam2VideoModel",
    "sam3_tracker_video": "Sam3TrackerVideoModel",
    "sam3_video": "Sam3TrackerVideoModel",
}
UNSUPPORTED_MODEL_TYPES: dict[str, str] = {
    "edgetam_video": "EdgeTAM compresses memories with a perceiver resampler and uses a different memory "
    "attention; the stereotrack engine implements SAM2's memory path only",
    "edgetam": "EdgeTAM compresses memories with a perceiver resampler; not supported by this engine",
}


WHAT = "SAM2 tracker"
FLAG = "--model (Python: Sam2Tracker.from_pretrained('/path/to/folder'))"
WITHOUT = "--tracker classical (CPU, no weights)"


def _offline_from_env() -> bool:
    return offline_from_env()


def _how_to_get(id_or_path: str, reason: str) -> str:
    return how_to_get(id_or_path, what=WHAT, flag=FLAG, without=WITHOUT, reason=reason)


def _check_local_folder(path: Path) -> None:
    if not (path / "config.json").is_file():
        raise WeightsNotFoundError(_how_to_get(str(path), f"the folder {path} has no config.json"))
    if not any(path.glob("*.safetensors")):
        bins = [p.name for p in path.glob("*.bin")] + [p.name for p in path.glob("*.pt")]
        extra = f" (found {', '.join(bins)}: only safetensors are loaded, for safety)" if bins else ""
        raise WeightsNotFoundError(
            _how_to_get(str(path), f"the folder {path} has no *.safetensors file{extra}")
        )


def load_config(id_or_path: str | os.PathLike[str], local_files_only: bool | None = None) -> PreTrainedConfig:
    """The checkpoint's config (SAM3 video configs are reduced to their tracker part)."""
    from transformers import AutoConfig

    name = str(id_or_path)
    path = Path(name).expanduser()
    offline = _offline_from_env() if local_files_only is None else local_files_only
    if path.exists():
        if not path.is_dir():
            raise WeightsNotFoundError(
                _how_to_get(name, f"{path} is a file; pass the folder holding config.json")
            )
        _check_local_folder(path)
    elif name.startswith((".", "/", "~")) or name.count("/") > 1:
        raise WeightsNotFoundError(_how_to_get(name, f"the local folder {path} does not exist"))
    else:  # a hub id: the cache first, the network once with a short timeout
        offline = check_hub_weights(name, what=WHAT, flag=FLAG, without=WITHOUT, local_files_only=offline)
    try:
        config = AutoConfig.from_pretrained(str(path) if path.exists() else name, local_files_only=offline)
    except (OSError, ValueError) as e:  # hub/cache misses surface as OSError subclasses
        mode = (
            "offline (HF_HUB_OFFLINE / local_files_only) and not in the cache" if offline else "not reachable"
        )
        raise WeightsNotFoundError(_how_to_get(name, f"{mode}: {type(e).__name__}: {e}")) from e
    model_type = getattr(config, "model_type", None)
    if model_type in UNSUPPORTED_MODEL_TYPES:
        raise NotImplementedError(
            f"{name!r} is a {model_type!r} checkpoint: {UNSUPPORTED_MODEL_TYPES[model_type]}"
        )
    if model_type not in SUPPORTED_MODEL_TYPES:
        raise ValueError(
            f"{name!r} has model_type {model_type!r}; expected one of {sorted(SUPPORTED_MODEL_TYPES)} "
            "(a SAM2 / SAM2.1 / SAM3-tracker video checkpoint in transformers format)"
        )
    if model_type == "sam3_video":
        config = config.tracker_config
    elif model_type == "sam2":
        from transformers import Sam2VideoConfig

        config = Sam2VideoConfig(**{k: v for k, v in config.to_dict().items() if k != "model_type"})
    return config


def resize_config(config: PreTrainedConfig, image_size: int) -> PreTrainedConfig:
    """A copy of ``config`` for a different square input size (all weights are size independent)."""
    cfg = copy.deepcopy(config)
    if cfg.model_type == "sam3_tracker_video":
        patch = cfg.vision_config.backbone_config.patch_size
        if image_size % patch != 0:
            raise ValueError(
                f"image_size must be a multiple of {patch} (the ViT patch) for SAM3, got {image_size}"
            )
        cfg.image_size = image_size  # its setter derives the feature and rope sizes
        return cfg
    if image_size % 32 != 0:
        raise ValueError(
            f"image_size must be a multiple of 32 (Hiera's coarsest stride) for SAM2, got {image_size}"
        )
    old = cfg.image_size if isinstance(cfg.image_size, int) else cfg.image_size[0]
    if old == image_size:
        return cfg
    vision = cfg.vision_config
    vision.backbone_feature_sizes = [[image_size // s, image_size // s] for s in (4, 8, 16)]
    backbone = vision.backbone_config
    backbone.image_size = [image_size, image_size]
    cfg.prompt_encoder_config.image_size = image_size
    cfg.memory_attention_rope_feat_sizes = [image_size // 16, image_size // 16]
    cfg.image_size = image_size
    return cfg


def load_model(
    id_or_path: str | os.PathLike[str],
    *,
    device: str | torch.device = "cpu",
    dtype: torch.dtype = torch.float32,
    image_size: int | None = None,
    local_files_only: bool | None = None,
    **kwargs: Any,
) -> PreTrainedModel:
    """Load the video model (safetensors only) in eval mode on ``device``."""
    import transformers

    config = load_config(id_or_path, local_files_only)
    if image_size is not None:
        config = resize_config(config, image_size)
    cls = getattr(transformers, SUPPORTED_MODEL_TYPES[config.model_type])
    name = str(id_or_path)
    path = Path(name).expanduser()
    offline = _offline_from_env() if local_files_only is None else local_files_only
    if not path.exists() and not offline:
        from stereotrack.hub import is_cached

        offline = is_cached(name)  # load_config checked the cache and the network already
    try:
        model = cls.from_pretrained(
            str(path) if path.exists() else name,
            config=config,
            dtype=dtype,
            use_safetensors=True,
            local_files_only=offline,
            **kwargs,
        )
    except OSError as e:
        raise WeightsNotFoundError(_how_to_get(name, f"{type(e).__name__}: {e}")) from e
    return model.to(device).eval()
