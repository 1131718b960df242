"""Streaming SAM2 engine: owns the loop and the memory bank, runs all objects of a frame as one batch.

Built on transformers' SAM2 video modules (vision encoder, prompt encoder, mask decoder, memory attention,
memory encoder and the model's learned embeddings); what transformers ties to its session object and to
batch 1 (memory gathering, pointer handling, output selection, memory-attention forward) is rewritten here
for batch B with padded memories. See DESIGN.md §5.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.nn.functional as F

from stereotrack.prompt import Prompt as UserPrompt
from stereotrack.track.base import TrackOutput
from stereotrack.track.sam2.loading import load_model
from stereotrack.track.sam2.memory import MemoryConfig, MemoryEntry, ObjectMemory, ResolvedMemoryRule
from stereotrack.track.sam2.preprocess import (
    check_rgb,
    mask_to_model,
    preprocess_frame,
    scale_points,
    upsample_logits,
)

if TYPE_CHECKING:
    from transformers import PreTrainedModel

NO_OBJ_SCORE = -1024.0  # SAM2's mask logit for frames where the object is judged absent


@dataclass(frozen=True)
class Prompt:
    """A pending prompt, in full-resolution pixel coordinates; applies to the next ``step``."""

    points: np.ndarray | None  # (K, 2) float, box corners first (labels 2, 3)
    labels: np.ndarray | None  # (K,) int32
    mask: np.ndarray | None  # (H, W) bool


@dataclass(eq=False)
class _Object:
    obj_id: int
    memory: ObjectMemory
    pending: Prompt | None = None
    unchecked: UserPrompt | None = None  # prompted before the frame size was known: validated on step


@dataclass(frozen=True)
class StepDetails:
    """Raw outputs of the last step (for tests and diagnostics), rows in ``ids`` order (by id)."""

    frame_idx: int
    ids: list[int]
    low_res_logits: torch.Tensor  # (N, 1, h, w) mask logits at 1/4 of the model input (absent: -1024)
    score_logits: torch.Tensor  # (N,) object-score logits
    ious: torch.Tensor  # (N,) predicted IoU of the chosen mask
    prompted: list[bool]
    written: list[bool]  # whether the frame was written to the object's memory


@dataclass(frozen=True)
class _Decoded:
    """Decoder outputs for a group of objects (rows follow the group's order)."""

    low_res: torch.Tensor  # (B, 1, h, w)
    high_res: torch.Tensor  # (B, 1, S, S) model dtype, for the memory encoder
    pointer: torch.Tensor  # (B, hidden)
    score: torch.Tensor  # (B,) logits
    iou: torch.Tensor  # (B,)


def _rope_tables(cos: torch.Tensor, sin: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """SAM2's per-pair tables: cos and sin are repeat-interleaved (equal within each pair); keep one of each."""
    return cos[..., 0::2].contiguous(), sin[..., 0::2].contiguous()


def _rope(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """SAM2's pairwise RoPE, ``x * cos + rotate_pairwise(x) * sin``, in place on a float32 ``x``.

    Per pair (even e, odd o): ``e' = e*c - o*s`` and ``o' = o*c + e*s``; transformers computes
    ``e*c + (-o)*s``, which is the same IEEE value, so the result is bit-identical. In place because the keys
    are tens of MB per object, and fresh buffers that large cost page faults on every call (glibc serves
    them by mmap). Other dtypes (float64, autocast) are rotated in float32, as SAM2 does, then written back.
    ``cos``/``sin``: (..., N, d / 2) from ``_rope_tables``.
    """
    if x.dtype != torch.float32:
        return x.copy_(_rope(x.float(), cos, sin))
    even, odd = x[..., 0::2], x[..., 1::2]
    odd_sin, even_sin = odd * sin, even * sin
    even.mul_(cos).sub_(odd_sin)
    odd.mul_(cos).add_(even_sin)
    return x


def _heads(x: torch.Tensor, attn: Any) -> torch.Tensor:
    """(B, N, heads * head_dim) -> (B, heads, N, head_dim)."""
    return x.unflatten(-1, (attn.num_attention_heads, attn.head_dim)).transpose(1, 2)


def _attend(
    attn: Any,
    q: torch.Tensor,
    k: torch.Tensor,
    v: torch.Tensor,
    attention_mask: torch.Tensor | None,
    attention_fn: Callable[..., tuple[torch.Tensor, Any]],
) -> torch.Tensor:
    """Attention over (B, heads, N, d) projected inputs, then the output projection: (B, Nq, C)."""
    if attention_mask is not None:
        attention_mask = attention_mask.to(q.dtype)
    out, _ = attention_fn(
        attn, q, k, v, attention_mask=attention_mask, dropout=0.0, scaling=attn.scaling, is_causal=False
    )
    return attn.o_proj(out.reshape(q.shape[0], q.shape[2], -1))


def _self_attention(
    layer: Any, out: torch.Tensor, rope: tuple[torch.Tensor, torch.Tensor], fn: Any
) -> torch.Tensor:
    sa = layer.self_attn
    x = layer.layer_norm1(out)
    q = _rope(_heads(sa.q_proj(x), sa), *rope)
    k = _rope(_heads(sa.k_proj(x), sa), *rope)
    return out + _attend(sa, q, k, _heads(sa.v_proj(x), sa), None, fn)


def _memory_attention(
    module: Any,
    feats: torch.Tensor,
    feats_pos: torch.Tensor,
    memory: torch.Tensor,
    memory_pos: torch.Tensor,
    num_pointer_tokens: int,
    key_padding: torch.Tensor | None,
    attention_fn: Callable[..., tuple[torch.Tensor, Any]],
    objects_per_pass: int | None = None,
) -> torch.Tensor:
    """``Sam2VideoMemoryAttention.forward`` for B objects of one frame, with a key-padding mask.

    feats, feats_pos (HW, C): the frame's features, shared by all objects; memory, memory_pos (B, M, Cm),
    the last ``num_pointer_tokens`` of M being object-pointer tokens (no RoPE). Returns (B, HW, C).
    Same arithmetic as transformers' per-object forward, restructured: the first layer's self-attention
    sees the same features for every object, so it runs once; RoPE tables are built once per frame, not per
    layer; keys are rotated in place instead of rotated, split and concatenated. ``objects_per_pass`` splits
    the batch after the shared part (CPU: 1, since batching saves nothing there and B-fold tensors cost
    page faults; CUDA: all at once, where batching is what pays).
    """
    b = memory.shape[0]
    out = (feats + 0.1 * feats_pos)[None]  # (1, HW, C): identical for all objects until memory enters
    rope = _rope_tables(*module.rotary_emb(out, module.position_ids))  # (1, HW, d / 2) each
    n_rot = memory.shape[1] - num_pointer_tokens
    repeat = n_rot // rope[0].shape[1]
    rope_k = (rope[0].repeat(1, repeat, 1), rope[1].repeat(1, repeat, 1))
    mask = None
    if key_padding is not None:  # additive, works for eager and sdpa alike
        mask = torch.zeros(key_padding.shape, dtype=out.dtype, device=out.device)
        mask = mask.masked_fill(~key_padding, torch.finfo(out.dtype).min)[:, None, None, :]
    first = _self_attention(module.layers[0], out, rope, attention_fn)
    step = b if objects_per_pass is None else max(1, objects_per_pass)
    results = []
    for i in range(0, b, step):
        rows = slice(i, i + step)
        mem = memory[rows]
        keys_in = mem + memory_pos[rows]
        out = first
        for j, layer in enumerate(module.layers):
            if j:
                out = _self_attention(layer, out, rope, attention_fn)
            ca = layer.cross_attn_image
            q = _rope(_heads(ca.q_proj(layer.layer_norm2(out)), ca), *rope).expand(mem.shape[0], -1, -1, -1)
            k = _heads(ca.k_proj(keys_in), ca)  # (B, heads, M, d): spatial tokens rotated, pointers pass
            _rope(k[:, :, :n_rot], *rope_k)
            out = out + _attend(
                ca, q, k, _heads(ca.v_proj(mem), ca), None if mask is None else mask[rows], attention_fn
            )
            out = out + layer.linear2(layer.activation(layer.linear1(layer.layer_norm3(out))))
        results.append(module.layer_norm(out))
    return results[0] if len(results) == 1 else torch.cat(results)


class Sam2Tracker:
    """Streaming multi-object SAM2 tracker with bounded, validity-gated memory.

    Prompts (``add_object``) apply to the next ``step``; objects can be added, corrected and removed at any
    frame. All objects of a frame share one image encoding and are decoded, memory-attended and memory-
    encoded as one batch. Coordinates are pixels of the full-resolution frame.
    """

    def __init__(
        self,
        model: PreTrainedModel,
        memory: MemoryConfig | None = None,
        *,
        autocast_dtype: torch.dtype | None = None,
        compile: bool = False,
    ) -> None:
        from transformers.modeling_utils import ALL_ATTENTION_FUNCTIONS
        from transformers.models.sam2_video.modeling_sam2_video import eager_attention_forward

        # transformers submodules and Sam2VideoModel's own attributes are not on PreTrainedModel's type
        sam: Any = model
        self.model = sam.eval()
        self.config = sam.config
        self.memory_config = memory or MemoryConfig()
        self.rule = ResolvedMemoryRule.from_config(
            self.memory_config,
            num_maskmem=sam.num_maskmem,
            max_object_pointers=self.config.max_object_pointers_in_encoder,
            max_cond_frame_num=getattr(self.config, "max_cond_frame_num", -1),
        )
        if sam.num_maskmem < 1:
            raise ValueError("the model has no memory (num_maskmem = 0): it cannot track")
        p = next(sam.parameters())
        self.device, self.dtype = p.device, p.dtype
        self.image_size: int = int(sam.image_size if isinstance(sam.image_size, int) else sam.image_size[0])
        self.autocast_dtype = autocast_dtype
        if autocast_dtype not in (None, torch.bfloat16, torch.float16):
            raise ValueError(
                f"autocast_dtype must be torch.bfloat16, torch.float16 or None, got {autocast_dtype}"
            )
        self._attention_fn = ALL_ATTENTION_FUNCTIONS.get_interface(
            self.config._attn_implementation, eager_attention_forward
        )
        self._memory_attention_fn: Callable[..., torch.Tensor] = _memory_attention
        # CPU: compute-bound, batching saves nothing and B-fold tensors cost page faults; GPU: batch all
        self._objects_per_pass: int | None = 1 if self.device.type == "cpu" else None
        self._vision: Callable[[torch.Tensor], Any] = lambda x: sam.get_image_features(x, return_dict=True)
        if compile:
            if self.device.type != "cuda":
                raise ValueError("compile=True is only supported on CUDA")
            # static shapes per frame: the image encoder is the big fixed-shape win; memory layouts vary
            self._vision = torch.compile(self._vision, dynamic=False)
        with torch.no_grad():
            self._image_pe = sam.get_image_wide_positional_embeddings()  # (1, C, h, w)
        self._mem_pos: torch.Tensor | None = (
            None  # (HW, mem_dim) memory position encoding (frame-independent)
        )
        self._objects: dict[int, _Object] = {}
        self._frame_idx = 0
        self._hw: tuple[int, int] | None = None
        self._last_written: dict[int, bool] = {}
        self.last_details: StepDetails | None = None

    # -- construction ------------------------------------------------------------------------------------

    @classmethod
    def from_pretrained(
        cls,
        id_or_path: str | os.PathLike[str],
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
        image_size: int | None = None,
        memory: MemoryConfig | None = None,
        *,
        autocast_dtype: torch.dtype | None = None,
        compile: bool = False,
        local_files_only: bool | None = None,
    ) -> Sam2Tracker:
        """Load a SAM2 / SAM2.1 / SAM3-tracker video checkpoint (hub id or local folder, safetensors only).

        ``image_size`` (e.g. 512) runs the model at a smaller square input: ~4-8x cheaper, coarser masks.
        ``autocast_dtype`` (torch.bfloat16 / float16) runs the model in mixed precision (CUDA; on CPUs with
        AMX, bf16 is also much faster); ``compile`` (CUDA only) compiles the image encoder.
        ``local_files_only`` defaults to the HF_HUB_OFFLINE environment variable.
        """
        model = load_model(
            id_or_path, device=device, dtype=dtype, image_size=image_size, local_files_only=local_files_only
        )
        return cls(model, memory, autocast_dtype=autocast_dtype, compile=compile)

    # -- Tracker protocol --------------------------------------------------------------------------------

    @property
    def object_ids(self) -> list[int]:
        return sorted(self._objects)

    @property
    def frame_index(self) -> int:
        """Index the next ``step`` will get (frames processed since construction or ``reset``)."""
        return self._frame_idx

    def memory_of(self, obj_id: int) -> ObjectMemory:
        """The memory bank of one object (for inspection)."""
        return self._get(obj_id).memory

    def add_object(
        self,
        obj_id: int,
        *,
        box: np.ndarray | None = None,
        points: np.ndarray | None = None,
        labels: np.ndarray | None = None,
        mask: np.ndarray | None = None,
    ) -> None:
        """Add an object, or correct (re-anchor) an existing one, from the next ``step`` on."""
        obj_id = int(obj_id)
        checked = UserPrompt.make(obj_id, box=box, points=points, labels=labels, mask=mask)  # the one rule
        if self._hw is not None:
            checked = checked.validate(self._hw[1], self._hw[0])
        obj = self._objects.get(obj_id)
        if obj is None:
            obj = _Object(obj_id, ObjectMemory(self.rule))
            self._objects[obj_id] = obj
        obj.pending = self._encode(checked)
        obj.unchecked = checked if self._hw is None else None

    def remove_object(self, obj_id: int) -> None:
        self._get(int(obj_id))
        del self._objects[int(obj_id)]

    def reset(self) -> None:
        """Forget all objects and memory; the model stays loaded."""
        self._objects.clear()
        self._frame_idx = 0
        self._hw = None
        self.last_details = None

    @torch.inference_mode()
    def step(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> TrackOutput:
        """Process one (H, W, 3) uint8 RGB frame (``depth`` is ignored: SAM2 is image-only)."""
        check_rgb(rgb)
        height, width = rgb.shape[:2]
        if self._hw is not None and self._hw != (height, width) and self._objects:
            raise ValueError(
                f"frame size changed from {self._hw[1]}x{self._hw[0]} to {width}x{height} while tracking; "
                "call reset() first"
            )
        self._hw = (height, width)
        for obj in self._objects.values():
            if obj.unchecked is not None:  # prompted before the frame size was known
                obj.pending = self._encode(obj.unchecked.validate(width, height))
                obj.unchecked = None
        t = self._frame_idx
        self._frame_idx += 1
        # objects that have never been prompted cannot exist (add_object always sets a prompt)
        objs = list(self._objects.values())
        if not objs:
            self.last_details = None
            return TrackOutput.empty(height, width)
        ctx = (
            torch.autocast(self.device.type, dtype=self.autocast_dtype)
            if self.autocast_dtype is not None
            else torch.autocast(self.device.type, enabled=False)
        )
        with ctx:
            return self._step(rgb, t, objs, height, width)

    # -- internals -----------------------------------------------------------------------------------------

    def _get(self, obj_id: int) -> _Object:
        try:
            return self._objects[obj_id]
        except KeyError:
            raise KeyError(f"unknown object id {obj_id}; tracked ids: {self.object_ids}") from None

    @staticmethod
    def _encode(prompt: UserPrompt) -> Prompt:
        """SAM2's prompt encoding: a box is two corner points labelled 2 and 3, before the clicks."""
        if prompt.mask is not None:
            return Prompt(None, None, prompt.mask)
        pts: list[np.ndarray] = []
        lbs: list[np.ndarray] = []
        if prompt.box is not None:
            pts.append(prompt.box_array.reshape(2, 2))  # type: ignore[union-attr]  # box is set
            lbs.append(np.array([2, 3], dtype=np.int32))
        if prompt.points:
            pts.append(prompt.points_array)
            lbs.append(prompt.labels_array.astype(np.int32))
        return Prompt(np.concatenate(pts), np.concatenate(lbs), None)

    def _vision_features(self, rgb: np.ndarray) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        pixels = preprocess_frame(rgb, self.image_size, self.device, self.dtype)
        out = self._vision(pixels)
        return list(out.fpn_hidden_states), list(out.fpn_position_encoding)

    def _step(self, rgb: np.ndarray, t: int, objs: list[_Object], height: int, width: int) -> TrackOutput:
        model = self.model
        feats, pos = self._vision_features(rgb)
        sizes = model.backbone_feature_sizes
        # (HW, 1, C) -> (1, C, h, w) for the decoder's high-resolution skip connections
        high_res = [
            x.permute(1, 2, 0).view(1, x.size(2), *s) for x, s in zip(feats[:-1], sizes[:-1], strict=True)
        ]
        top = feats[-1]  # (HW, 1, C)
        h, w = sizes[-1]

        decoded: dict[int, _Decoded] = {}
        prompted = [o for o in objs if o.pending is not None]
        tracked = [o for o in objs if o.pending is None]

        # prompted frames: no memory attention, SAM2's "no memory" embedding instead
        mask_prompted = [o for o in prompted if o.pending is not None and o.pending.mask is not None]
        point_prompted = [o for o in prompted if o.pending is not None and o.pending.mask is None]
        for o in mask_prompted:  # rare (prompt frames only); transformers' own batch-1 path is exact
            assert o.pending is not None and o.pending.mask is not None
            m = mask_to_model(o.pending.mask, self.image_size, self.device).to(self.dtype)
            pix = top.permute(1, 2, 0).view(1, -1, h, w)
            out = model._use_mask_as_output(pix, high_res, m)
            decoded[o.obj_id] = _Decoded(
                out.pred_masks,
                out.high_res_masks,
                out.object_pointer.reshape(1, -1),
                out.object_score_logits.reshape(1),
                out.iou_scores.reshape(1).to(self.dtype),
            )
        # the decoder batches only objects with the same prompt-token count (padding clicks is not equivalent)
        groups: dict[int, list[_Object]] = {}
        for o in point_prompted:
            assert o.pending is not None and o.pending.points is not None
            groups.setdefault(len(o.pending.points), []).append(o)
        for k, group in groups.items():
            pts = np.stack(
                [
                    scale_points(o.pending.points, height, width, self.image_size)
                    for o in group
                    if o.pending and o.pending.points is not None
                ]
            )
            lbs = np.stack([o.pending.labels for o in group if o.pending and o.pending.labels is not None])
            pix = (
                (top + model.no_memory_embedding)
                .permute(1, 2, 0)
                .view(1, -1, h, w)
                .expand(len(group), -1, -1, -1)
            )
            multimask = self._use_multimask(prompted=True, num_points=k)
            res = self._decode(pix, high_res, pts, lbs, multimask)
            for i, o in enumerate(group):
                decoded[o.obj_id] = self._rows(res, i)

        if tracked:
            pix = self._condition_on_memory(tracked, t, top, pos[-1], h, w)
            multimask = self._use_multimask(prompted=False, num_points=0)
            res = self._decode(pix, high_res, None, None, multimask)
            for i, o in enumerate(tracked):
                decoded[o.obj_id] = self._rows(res, i)

        self._write_memories(objs, decoded, top, t, h, w)

        order = sorted(objs, key=lambda o: o.obj_id)
        low = torch.cat([decoded[o.obj_id].low_res for o in order])
        score = torch.cat([decoded[o.obj_id].score for o in order])
        iou = torch.cat([decoded[o.obj_id].iou for o in order])
        written = [self._last_written.get(o.obj_id, False) for o in order]
        self.last_details = StepDetails(
            t, [o.obj_id for o in order], low, score, iou, [o in prompted for o in order], written
        )
        for o in prompted:
            o.pending = None
        masks = (upsample_logits(low, self.image_size, height, width) > 0).cpu().numpy()
        score_f = score.float()
        return TrackOutput(
            ids=np.array([o.obj_id for o in order], dtype=np.int64),
            masks=masks,
            scores=torch.sigmoid(score_f).cpu().numpy().astype(np.float64),
            ious=iou.float().cpu().numpy().astype(np.float64),
            present=(score_f > 0).cpu().numpy(),
        )

    def _use_multimask(self, prompted: bool, num_points: int) -> bool:
        cfg = self.config
        return bool(
            cfg.multimask_output_in_sam
            and (prompted or cfg.multimask_output_for_tracking)
            and (cfg.multimask_min_pt_num <= num_points <= cfg.multimask_max_pt_num)
        )

    def _decode(
        self,
        pix: torch.Tensor,
        high_res: list[torch.Tensor],
        points: np.ndarray | None,
        labels: np.ndarray | None,
        multimask: bool,
    ) -> _Decoded:
        """Prompt encoder + mask decoder + SAM2's output selection for B objects. pix (B, C, h, w)."""
        model = self.model
        b = pix.shape[0]
        if points is None:  # tracking frame: SAM2 feeds one "not a point" (label -1)
            pts_t = torch.zeros(b, 1, 1, 2, dtype=self.dtype, device=self.device)
            lbs_t = -torch.ones(b, 1, 1, dtype=torch.int32, device=self.device)
        else:
            # float32 like the processor's coordinates; the prompt encoder casts after normalising
            pts_t = torch.from_numpy(points).to(self.device, torch.float32)[:, None]
            lbs_t = torch.from_numpy(np.asarray(labels)).to(self.device, torch.int32)[:, None]
        sparse, dense = model.prompt_encoder(
            input_points=pts_t, input_labels=lbs_t, input_boxes=None, input_masks=None
        )
        masks, iou_pred, tokens, score = model.mask_decoder(
            image_embeddings=pix,
            image_positional_embeddings=self._image_pe.expand(b, -1, -1, -1),
            sparse_prompt_embeddings=sparse,
            dense_prompt_embeddings=dense,
            multimask_output=multimask,
            high_resolution_features=[x.expand(b, -1, -1, -1) for x in high_res],
        )
        # masks (B, 1, k, h4, w4), iou_pred (B, 1, k), tokens (B, 1, k, C), score (B, 1, 1)
        appearing = score > 0
        masks = torch.where(appearing[:, :, :, None, None], masks, NO_OBJ_SCORE)
        rows = torch.arange(b, device=self.device)
        if multimask:
            best = iou_pred[:, 0].argmax(dim=-1)  # per object: the best of the 3 masks
            low = masks[rows, 0, best][:, None]
            iou = iou_pred[rows, 0, best]
            token = tokens[rows, 0, best]
        else:  # single mask (decoder applied the stability fallback); SAM2 takes the pointer from token 0
            low = masks[:, 0, :1]
            iou = iou_pred[:, 0, 0]
            token = tokens[:, 0, 0]
        s = self.image_size
        high = F.interpolate(low.float(), size=(s, s), mode="bilinear", align_corners=False).to(low.dtype)
        pointer = model.object_pointer_proj(token)
        lam = appearing[:, 0].to(pointer.dtype)  # (B, 1)
        pointer = lam * pointer + (1 - lam) * model.no_object_pointer
        return _Decoded(low, high, pointer, score[:, 0, 0], iou)

    @staticmethod
    def _rows(res: _Decoded, i: int) -> _Decoded:
        return _Decoded(
            res.low_res[i : i + 1],
            res.high_res[i : i + 1],
            res.pointer[i : i + 1],
            res.score[i : i + 1],
            res.iou[i : i + 1],
        )

    def _pointer_tokens(self, pointers: list[tuple[int, torch.Tensor]]) -> tuple[torch.Tensor, torch.Tensor]:
        """(P, hidden) pointers -> (P * splits, mem_dim) tokens and their temporal position encodings."""
        from transformers.models.sam2_video.modeling_sam2_video import get_1d_sine_pe

        model = self.model
        hidden, mem_dim = model.hidden_dim, model.mem_dim
        ptr = torch.stack([p.reshape(-1).to(self.dtype) for _, p in pointers])  # (P, hidden)
        if self.config.enable_temporal_pos_encoding_for_object_pointers:
            # SAM2 divides offsets by (max pointers - 1) and does not clamp
            denom = float(self.config.max_object_pointers_in_encoder - 1)
            offsets = torch.tensor([o for o, _ in pointers], device=self.device, dtype=torch.float32) / denom
            pe = get_1d_sine_pe(offsets, dim=hidden).to(ptr.dtype)
            pe = model.temporal_positional_encoding_projection_layer(pe)
        else:
            pe = ptr.new_zeros(len(pointers), mem_dim)
        if mem_dim < hidden:
            splits = hidden // mem_dim
            ptr = ptr.reshape(-1, splits, mem_dim).flatten(0, 1)
            pe = pe.repeat_interleave(splits, dim=0)
        return ptr, pe

    def _condition_on_memory(
        self, objs: list[_Object], t: int, top: torch.Tensor, top_pos: torch.Tensor, h: int, w: int
    ) -> torch.Tensor:
        """Memory attention for B tracked objects, padded to the largest memory layout. Returns (B, C, h, w)."""
        model = self.model
        assert self._mem_pos is not None, "a tracked object must have a prompted memory"
        temporal = model.memory_temporal_positional_encoding  # (num_maskmem, 1, 1, mem_dim)
        spatial: list[tuple[torch.Tensor, torch.Tensor]] = []
        ptrs: list[tuple[torch.Tensor, torch.Tensor]] = []
        for o in objs:
            read = o.memory.read(t)
            if not read.spatial:
                raise RuntimeError(f"object {o.obj_id} has no spatial memory at frame {t}")
            # slot 0 (prompted frames) picks the last temporal encoding, as SAM2's [offset - 1] indexing does
            # stored in bf16: back to the model dtype first (autocast cannot mix bf16 into an fp16 region)
            feats = torch.cat([f.to(self.dtype) for _, f in read.spatial])
            fpos = torch.cat([self._mem_pos + temporal[slot - 1, 0] for slot, _ in read.spatial])
            spatial.append((feats, fpos))
            ptrs.append(self._pointer_tokens(read.pointers) if read.pointers else (feats[:0], fpos[:0]))
        s_max = max(f.shape[0] for f, _ in spatial)
        p_max = max(p.shape[0] for p, _ in ptrs)
        b = len(objs)
        mem_dim = model.mem_dim
        uniform = all(f.shape[0] == s_max for f, _ in spatial) and all(p.shape[0] == p_max for p, _ in ptrs)
        # (B, M, mem_dim), batch first and contiguous so the key/value projections are single GEMMs
        if uniform:  # the steady state: no padding, exactly transformers' computation
            memory = torch.stack([torch.cat([f, p]) for (f, _), (p, _) in zip(spatial, ptrs, strict=True)])
            memory_pos = torch.stack(
                [torch.cat([fp, pp]) for (_, fp), (_, pp) in zip(spatial, ptrs, strict=True)]
            )
            key_padding = None
        else:
            memory = torch.zeros(b, s_max + p_max, mem_dim, dtype=self.dtype, device=self.device)
            memory_pos = torch.zeros_like(memory)
            key_padding = torch.zeros(b, s_max + p_max, dtype=torch.bool, device=self.device)
            for i, ((f, fp), (p, pp)) in enumerate(zip(spatial, ptrs, strict=True)):
                n, m = f.shape[0], p.shape[0]
                memory[i, :n], memory_pos[i, :n] = f, fp
                memory[i, s_max : s_max + m], memory_pos[i, s_max : s_max + m] = p, pp
                key_padding[i, :n] = True
                key_padding[i, s_max : s_max + m] = True
        out = self._memory_attention_fn(
            model.memory_attention,
            top[:, 0],
            top_pos[:, 0],
            memory,
            memory_pos,
            p_max,
            key_padding,
            self._attention_fn,
            objects_per_pass=self._objects_per_pass,
        )  # (B, HW, C)
        return out.transpose(1, 2).reshape(b, -1, h, w)

    def _write_memories(
        self, objs: list[_Object], decoded: dict[int, _Decoded], top: torch.Tensor, t: int, h: int, w: int
    ) -> None:
        """Memory encoder, batched over the objects whose frame is written (gated: prompted or valid)."""
        model = self.model
        self._last_written = {}
        to_write: list[_Object] = []
        for o in objs:
            d = decoded[o.obj_id]
            ok = o.pending is not None or o.memory.is_valid(float(d.score), float(d.iou))
            self._last_written[o.obj_id] = ok
            if ok:
                to_write.append(o)
        if not to_write:
            return
        any_prompt = any(o.pending is not None for o in objs)
        binarize = [any_prompt if self.rule.batch_binarize_quirk else o.pending is not None for o in to_write]
        masks = torch.cat([decoded[o.obj_id].high_res for o in to_write])  # (B, 1, S, S)
        score = torch.cat([decoded[o.obj_id].score for o in to_write])
        b = len(to_write)
        mh, mw = model.prompt_encoder.mask_input_size
        if masks.shape[2:] != (mh * 4, mw * 4):
            masks = F.interpolate(
                masks.float(), size=(mh * 4, mw * 4), mode="bilinear", align_corners=False, antialias=True
            ).to(masks.dtype)
        bin_t = torch.tensor(binarize, device=self.device)[:, None, None, None]
        # prompted frames: the hard mask (the user's intent); tracked frames: sigmoid probabilities
        for_mem = torch.where(bin_t, (masks > 0).to(masks.dtype), torch.sigmoid(masks))
        for_mem = for_mem * self.config.sigmoid_scale_for_mem_enc + self.config.sigmoid_bias_for_mem_enc
        pix = top.permute(1, 2, 0).view(1, -1, h, w).expand(b, -1, -1, -1)
        feats, pos_enc = model.memory_encoder(pix, for_mem)
        if model.occlusion_spatial_embedding_parameter is not None:
            absent = (score <= 0).to(feats.dtype)[:, None, None, None]
            feats = feats + absent * model.occlusion_spatial_embedding_parameter[..., None, None]
        # SAM2 stores memories in bfloat16 (halves the bank; transformers' session rounds the same way)
        store = torch.bfloat16 if self.memory_config.storage_dtype == "bfloat16" else self.dtype
        feats = feats.to(store).flatten(2).permute(0, 2, 1)  # (B, HW, mem_dim)
        if self._mem_pos is None:
            self._mem_pos = pos_enc[0].to(self.dtype).flatten(1).permute(1, 0).contiguous()  # (HW, mem_dim)
        for i, o in enumerate(to_write):
            d = decoded[o.obj_id]
            o.memory.write(
                MemoryEntry(
                    frame_idx=t,
                    features=feats[i].clone(),  # own storage: a view would pin the whole batch tensor
                    pointer=d.pointer.reshape(-1).clone(),
                    object_score=float(d.score),
                    iou=float(d.iou),
                    prompted=o.pending is not None,
                )
            )
