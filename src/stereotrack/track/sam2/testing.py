"""Tiny random-weight SAM2 video models for tests and benchmarks (no downloads).

DESIGN.md §5: transformers' default random init makes outputs nearly independent of prompts and memory,
so oracle tests could not fail. ``randomize_weights`` re-initialises every weight matrix with a
fan-in-scaled normal and small random biases, which makes masks and object scores depend on memory.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn


def tiny_sam2_video_config(
    image_size: int = 128, hidden: int = 128, **overrides: object
):  # -> Sam2VideoConfig
    """A SAM2.1-style video config that runs in ~25 ms/frame on CPU (Hiera hidden 12, 1 memory-attention layer)."""
    from transformers import Sam2VideoConfig

    stride = 4  # Hiera patch stride: feature maps at 1/4, 1/8, 1/16 of the input
    sizes = [[image_size // stride // (2**i)] * 2 for i in range(3)]
    backbone = {
        "model_type": "sam2_hiera_det_model",
        "hidden_size": 12,
        "num_attention_heads": 1,
        "blocks_per_stage": [1, 1, 2, 1],
        "embed_dim_per_stage": [12, 24, 48, 96],
        "num_attention_heads_per_stage": [1, 1, 1, 1],
        "window_size_per_stage": [8, 4, 2, 1],
        "global_attention_blocks": [3],
        "window_positional_embedding_background_size": [4, 4],
        "image_size": [image_size, image_size],
    }
    vision = {
        "model_type": "sam2_vision_model",
        "backbone_config": backbone,
        "backbone_channel_list": [96, 48, 24, 12],
        "backbone_feature_sizes": sizes,
        "fpn_hidden_size": hidden,
    }
    kwargs: dict[str, Any] = {
        "vision_config": vision,
        "prompt_encoder_config": {"hidden_size": hidden, "image_size": image_size, "patch_size": 16},
        "mask_decoder_config": {
            "hidden_size": hidden,
            "mlp_dim": 256,
            "num_attention_heads": 4,
            "iou_head_hidden_dim": hidden,
        },
        "image_size": image_size,
        "memory_attention_hidden_size": hidden,
        "memory_attention_num_layers": 1,
        "memory_attention_feed_forward_hidden_size": 256,
        "memory_attention_rope_feat_sizes": sizes[-1],
        "memory_encoder_hidden_size": hidden,
        "mask_downsampler_embed_dim": hidden,
        "memory_fuser_embed_dim": hidden,
        "memory_fuser_intermediate_dim": 256,
    }
    kwargs.update(overrides)
    return Sam2VideoConfig(**kwargs)


@torch.no_grad()
def randomize_weights(model: nn.Module, seed: int = 0, gain: float = 1.25, score_bias: float = 2.0) -> None:
    """Re-initialise so outputs depend on prompts and memory (see module docstring).

    ``score_bias`` is added to the object-score head's output bias: with random weights the object score sits
    just below 0 and every mask would be empty.
    """
    gen = torch.Generator().manual_seed(seed)
    for name, p in model.named_parameters():
        if p.ndim >= 2:
            fan_in = math.prod(p.shape[1:])
            p.copy_(torch.randn(p.shape, generator=gen, dtype=torch.float64) * (gain / math.sqrt(fan_in)))
        elif name.endswith("bias"):
            p.copy_(torch.randn(p.shape, generator=gen, dtype=torch.float64) * 0.05)
        elif "layer_norm" in name or name.endswith("norm.weight"):
            p.copy_(1.0 + 0.1 * torch.randn(p.shape, generator=gen, dtype=torch.float64))
        else:  # layer scales, temporal encodings, no-memory / no-pointer embeddings: make them matter
            p.copy_(torch.randn(p.shape, generator=gen, dtype=torch.float64) * 0.5)
    for name, b in model.named_buffers():
        if name.endswith("positional_embedding"):  # random Fourier features of the prompt encoder
            b.copy_(torch.randn(b.shape, generator=gen, dtype=torch.float64))
    head = getattr(getattr(model, "mask_decoder", None), "pred_obj_score_head", None)
    if head is not None:
        head.proj_out.bias.add_(score_bias)


def tiny_sam3_tracker_video_config(image_size: int = 112, hidden: int = 128):  # -> Sam3TrackerVideoConfig
    """A tiny SAM3-tracker video config (ViT backbone, patch 14): same memory path as SAM2."""
    from transformers import Sam3TrackerVideoConfig

    tokens = image_size // 14
    vision = {
        "model_type": "sam3_vision_model",
        "backbone_config": {
            "model_type": "sam3_vit_model",
            "hidden_size": 32,
            "intermediate_size": 64,
            "num_hidden_layers": 2,
            "num_attention_heads": 2,
            "image_size": image_size,
            "patch_size": 14,
            "window_size": 4,
            "global_attn_indexes": [1],
            "pretrain_image_size": image_size,
        },
        "fpn_hidden_size": hidden,
        "backbone_feature_sizes": [[4 * tokens] * 2, [2 * tokens] * 2, [tokens] * 2],
    }
    return Sam3TrackerVideoConfig(
        vision_config=vision,
        prompt_encoder_config={"hidden_size": hidden, "image_size": image_size, "patch_size": 14},
        mask_decoder_config={
            "hidden_size": hidden,
            "mlp_dim": 256,
            "num_attention_heads": 4,
            "iou_head_hidden_dim": hidden,
        },
        image_size=image_size,  # type: ignore[call-arg]  # a config attribute transformers 5 accepts at runtime but leaves out of the typed __init__
        memory_attention_hidden_size=hidden,
        memory_attention_num_layers=1,
        memory_attention_feed_forward_hidden_size=256,
        memory_attention_rope_feat_sizes=[tokens, tokens],
        memory_encoder_hidden_size=hidden,
        mask_downsampler_embed_dim=hidden,
        memory_fuser_embed_dim=hidden,
        memory_fuser_intermediate_dim=256,
    )
