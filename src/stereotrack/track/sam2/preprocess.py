"""Frame and prompt preprocessing in plain torch (transformers' SAM2 processors need torchvision)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def check_rgb(rgb: np.ndarray) -> None:
    """Raise a ValueError naming the problem if ``rgb`` is not an (H, W, 3) uint8 image."""
    if not isinstance(rgb, np.ndarray):
        raise TypeError(f"rgb must be a numpy array, got {type(rgb).__name__}")
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must have shape (H, W, 3), got {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got {rgb.dtype}")
    if rgb.shape[0] < 2 or rgb.shape[1] < 2:
        raise ValueError(f"rgb is too small: {rgb.shape}")


def preprocess_frame(rgb: np.ndarray, size: int, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """(H, W, 3) uint8 -> (1, 3, size, size) normalised pixels, as SAM2's processor (resize, /255, ImageNet norm)."""
    check_rgb(rgb)
    x = torch.from_numpy(np.ascontiguousarray(rgb)).to(device)
    x = x.permute(2, 0, 1)[None].float().div_(255.0)
    # antialias matters when shrinking 720p/1080p frames to the model's square input
    x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
    mean = torch.tensor(IMAGENET_MEAN, device=device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=device).view(1, 3, 1, 1)
    return ((x - mean) / std).to(dtype)


def scale_points(points: np.ndarray, height: int, width: int, size: int) -> np.ndarray:
    """Pixel (x, y) of the input frame -> coordinates of the model's size x size input (as the processor)."""
    out = np.asarray(points, dtype=np.float64).copy()
    out[..., 0] *= size / width
    out[..., 1] *= size / height
    return out


def mask_to_model(mask: np.ndarray, size: int, device: torch.device) -> torch.Tensor:
    """(H, W) bool -> (1, 1, size, size) float {0, 1}, as the processor's mask prompt path."""
    m = torch.from_numpy(np.ascontiguousarray(mask.astype(np.float32))).to(device)[None, None]
    if m.shape[-2:] != (size, size):
        m = F.interpolate(m, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
        m = (m >= 0.5).float()
    return m


def upsample_logits(low_res: torch.Tensor, size: int, height: int, width: int) -> torch.Tensor:
    """(N, 1, h, w) mask logits -> (N, H, W) float32 logits at the frame's resolution.

    Two steps (to the model's input size, then to the frame) exactly like transformers' ``post_process_masks``,
    so masks agree with its session at the pixel level.
    """
    x = F.interpolate(low_res.float(), size=(size, size), mode="bilinear", align_corners=False)
    x = F.interpolate(x, size=(height, width), mode="bilinear", align_corners=False)
    return x[:, 0]
