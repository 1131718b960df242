"""Shared helpers for the SAM2 tests: synthetic frames and transformers' streaming session as the oracle."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from stereotrack.track.sam2.preprocess import mask_to_model, preprocess_frame, scale_points, upsample_logits


@dataclass(frozen=True)
class Shape:
    cx: float
    cy: float
    rx: float
    ry: float
    vx: float
    vy: float
    color: tuple[int, int, int]


@dataclass
class Scene:
    """Moving textured ellipses over a textured background; ground-truth masks per object (1-based ids)."""

    width: int = 160
    height: int = 120
    shapes: list[Shape] = field(default_factory=list)
    seed: int = 0

    def frame(self, t: int, hidden: frozenset[int] = frozenset()) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        rng = np.random.default_rng(self.seed)
        yy, xx = np.mgrid[0 : self.height, 0 : self.width]
        bg = (80 + 40 * np.sin(xx / 7.0) * np.cos(yy / 9.0))[..., None] + rng.integers(0, 20, (1, 1, 3))
        img = np.broadcast_to(bg, (self.height, self.width, 3)).astype(np.float64).copy()
        masks: dict[int, np.ndarray] = {}
        for i, s in enumerate(self.shapes, start=1):
            if i in hidden:
                continue
            cx, cy = s.cx + s.vx * t, s.cy + s.vy * t
            m = ((xx - cx) / s.rx) ** 2 + ((yy - cy) / s.ry) ** 2 <= 1.0
            tex = 30 * np.sin((xx - cx) / 3.0 + i)[..., None]
            img = np.where(m[..., None], np.array(s.color)[None, None] + tex, img)
            masks[i] = m
        noise = np.random.default_rng(self.seed * 1000 + t).normal(0, 3, img.shape)
        return np.clip(img + noise, 0, 255).astype(np.uint8), masks


def default_scene() -> Scene:
    return Scene(
        shapes=[
            Shape(40, 40, 16, 12, 1.0, 0.3, (200, 60, 60)),
            Shape(110, 50, 14, 18, -0.8, 0.5, (60, 200, 80)),
            Shape(70, 90, 20, 10, 0.6, -0.4, (70, 90, 220)),
            Shape(130, 95, 12, 12, -0.5, -0.6, (230, 220, 60)),
        ]
    )


def box_of(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], dtype=np.float64)


def centre_of(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([[xs.mean(), ys.mean()]])


@dataclass
class OracleFrame:
    ids: list[int]
    low_res_logits: torch.Tensor  # (N, 1, h, w)
    score_logits: torch.Tensor  # (N,)
    masks: np.ndarray  # (N, H, W) bool


def keep_full_precision_memories(model: torch.nn.Module) -> None:
    """Patch one token of transformers' ``_encode_new_memory``: store memories in the model dtype, not bf16.

    The method is rebuilt from the installed transformers source with only ``.to(torch.bfloat16)`` replaced,
    so the rest of the oracle stays transformers' own code (and the patch fails loudly if the source changes).
    """
    import inspect
    import textwrap
    import types

    from transformers.models.sam2_video import modeling_sam2_video as mod

    src = textwrap.dedent(inspect.getsource(mod.Sam2VideoModel._encode_new_memory))
    token = "maskmem_features.to(torch.bfloat16)"
    assert src.count(token) == 1, "transformers' _encode_new_memory changed; update the oracle patch"
    src = src.replace(token, "maskmem_features.to(pred_masks_high_res.dtype)")
    namespace: dict[str, object] = {}
    exec(compile(src, "<oracle patch>", "exec"), vars(mod), namespace)
    model._encode_new_memory = types.MethodType(namespace["_encode_new_memory"], model)


class Oracle:
    """transformers' own ``Sam2VideoModel`` streaming session, fed the same pixels and prompts."""

    def __init__(
        self,
        model: torch.nn.Module,
        dtype: torch.dtype,
        full_precision_memories: bool = False,
        device: str = "cpu",
    ) -> None:
        from transformers.models.sam2_video.modeling_sam2_video import Sam2VideoInferenceSession

        if full_precision_memories:
            keep_full_precision_memories(model)
        self.model = model
        self.dtype = dtype
        self.size = int(model.image_size)
        self.device = torch.device(device)
        self.session = Sam2VideoInferenceSession(inference_device=device, dtype=dtype)
        self.t = 0
        self._new: list[int] = []

    def add(
        self,
        obj_id: int,
        hw: tuple[int, int],
        box: np.ndarray | None = None,
        points: np.ndarray | None = None,
        labels: np.ndarray | None = None,
        mask: np.ndarray | None = None,
    ) -> None:
        """Prompt for the next frame. Writes the session's inputs directly (its processor needs torchvision)."""
        s = self.session
        idx = s.obj_id_to_idx(obj_id)
        if mask is not None:
            s.add_mask_inputs(idx, self.t, mask_to_model(mask, self.size, self.device))
            s.remove_point_inputs(idx, self.t)
        else:
            pts, lbs = [], []
            if box is not None:
                pts.append(np.asarray(box, dtype=np.float64).reshape(2, 2))
                lbs.append(np.array([2, 3]))
            if points is not None:
                pts.append(np.asarray(points, dtype=np.float64))
                lbs.append(np.ones(len(points), dtype=np.int64) if labels is None else np.asarray(labels))
            coords = scale_points(np.concatenate(pts), hw[0], hw[1], self.size)
            s.add_point_inputs(
                idx,
                self.t,
                {
                    "point_coords": torch.from_numpy(coords).float()[None, None],
                    "point_labels": torch.from_numpy(np.concatenate(lbs)).to(torch.int32)[None, None],
                },
            )
            s.remove_mask_inputs(idx, self.t)
        # the processor *replaces* obj_with_new_inputs; appending is what prompting several objects means
        self._new.append(obj_id)
        s.obj_with_new_inputs = list(self._new)

    @torch.inference_mode()
    def step(self, rgb: np.ndarray) -> OracleFrame:
        pixels = preprocess_frame(rgb, self.size, self.device, self.dtype)
        out = self.model(inference_session=self.session, frame=pixels, frame_idx=self.t)
        self.t += 1
        self._new = []
        order = np.argsort(out.object_ids)
        ids = [out.object_ids[i] for i in order]
        low = out.pred_masks[torch.from_numpy(order).to(self.device)].cpu()
        score = out.object_score_logits.reshape(-1)[torch.from_numpy(order).to(self.device)].cpu()
        masks = (upsample_logits(low, self.size, rgb.shape[0], rgb.shape[1]) > 0).numpy()
        return OracleFrame(ids, low, score, masks)

    def memory_bytes(self) -> int:
        """Bytes held in the session's per-object outputs (what grows with stream length)."""
        total = 0
        for per_obj in self.session.output_dict_per_obj.values():
            for kind in per_obj.values():
                for out in kind.values():
                    total += sum(
                        v.numel() * v.element_size() for v in out.values() if isinstance(v, torch.Tensor)
                    )
        return total


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)
