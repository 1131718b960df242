"""The SAM2 tracker's user-facing settings, as configs and the CLI carry them (importing this needs no torch)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Literal, get_args

from stereotrack.config import Range

Precision = Literal["fp32", "bf16", "fp16"]
PRECISIONS: tuple[str, ...] = get_args(Precision)
DEFAULT_MODEL = "facebook/sam2.1-hiera-tiny"
"""The SAM2 checkpoint every default names (CLI, bench, demo, pipeline)."""


@dataclass(frozen=True)
class Sam2Settings:
    """Checkpoint, speed and memory settings of the SAM2 tracker (``--tracker sam2``)."""

    model: str = DEFAULT_MODEL
    """SAM2 checkpoint: hub id or local folder in transformers format (safetensors)."""

    image_size: Annotated[int, Range(ge=64, le=4096, multiple_of=32)] | None = None
    """Model input size in pixels, a multiple of 32; None = the checkpoint's own (1024). 512 costs ~4-8x
    less, with coarser masks."""

    precision: Precision = "fp32"
    """``fp32``, or ``bf16`` / ``fp16`` mixed precision (autocast): for CUDA, and bf16 for CPUs with AMX."""

    compile: bool = False
    """``torch.compile`` the image encoder (CUDA only; the first frames are slow while it compiles)."""

    num_recent: Annotated[int, Range(ge=0, le=6)] = 6
    """Recent valid frames each object's memory attends to (at most 6); 2-3 are cheaper."""

    min_iou: Annotated[float, Range(ge=0, le=1)] = 0.5
    """Memory gate: a tracked frame whose predicted mask IoU is below this is not written to memory."""

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise ValueError(f"SAM2 precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        if self.image_size is not None and (self.image_size < 64 or self.image_size % 32):
            raise ValueError(f"SAM2 image size must be a multiple of 32 and >= 64, got {self.image_size}")
        if not 0 <= self.num_recent <= 6:
            raise ValueError(f"SAM2 num_recent must be 0-6, got {self.num_recent}")

    def engine_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``Sam2Tracker(model, ...)`` (``image_size`` is a loading option)."""
        import torch

        from stereotrack.track.sam2 import MemoryConfig

        autocast = {"fp32": None, "bf16": torch.bfloat16, "fp16": torch.float16}[self.precision]
        memory = MemoryConfig(num_recent=self.num_recent, min_iou=self.min_iou)
        return {"memory": memory, "autocast_dtype": autocast, "compile": self.compile}
