"""Sam2Tracker API: prompts, errors, loading, registry, batching with padded memories, speed options."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")

import torch
from _oracle import Scene, Shape, box_of, centre_of, default_scene

from stereotrack import registry
from stereotrack.track import Tracker, TrackOutput
from stereotrack.track.sam2 import MemoryConfig, Sam2Tracker, WeightsNotFoundError
from stereotrack.track.sam2_settings import Sam2Settings


@pytest.fixture(scope="module")
def tracker(tiny_model_dir: Path) -> Sam2Tracker:
    return Sam2Tracker.from_pretrained(tiny_model_dir)


def test_protocol_and_output_shapes(tracker: Sam2Tracker) -> None:
    tracker.reset()
    assert isinstance(tracker, Tracker)
    scene = default_scene()
    rgb, gt = scene.frame(0)
    assert len(tracker.step(rgb)) == 0  # no objects yet: empty output, no error
    tracker.add_object(7, box=box_of(gt[1]))
    tracker.add_object(3, points=centre_of(gt[2]))  # labels default to foreground
    out = tracker.step(rgb)
    assert isinstance(out, TrackOutput)
    assert out.ids.tolist() == [3, 7] and tracker.object_ids == [3, 7]
    assert out.masks.shape == (2, 120, 160) and out.masks.dtype == bool
    assert ((out.scores >= 0) & (out.scores <= 1)).all() and np.isfinite(out.ious).all()
    assert [o.id for o in out] == [3, 7]
    tracker.remove_object(7)
    assert tracker.step(scene.frame(1)[0]).ids.tolist() == [3]
    tracker.reset()
    assert tracker.object_ids == [] and tracker.frame_index == 0


def test_errors_name_the_bad_input(tracker: Sam2Tracker) -> None:
    tracker.reset()
    rgb, gt = default_scene().frame(0)
    tracker.add_object(1, box=box_of(gt[1]))
    tracker.step(rgb)
    with pytest.raises(ValueError, match=r"object 2: box .* lies outside the 160x120 image"):
        tracker.add_object(2, box=[200, 10, 400, 50])
    with pytest.raises(ValueError, match=r"object 2: points must be"):
        tracker.add_object(2, points=np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"object 2: need one label in"):
        tracker.add_object(2, points=[[5, 5], [6, 6]], labels=[1])
    with pytest.raises(ValueError, match=r"object 2: box .* needs x0 < x1"):
        tracker.add_object(2, box=[50, 50, 10, 10])
    with pytest.raises(ValueError, match=r"object 2: mask is 10x10, the image is 160x120"):
        tracker.add_object(2, mask=np.ones((10, 10), bool))
    with pytest.raises(ValueError, match=r"object 2: give a box, points or a mask"):
        tracker.add_object(2)
    with pytest.raises(KeyError, match=r"unknown object id 5; tracked ids: \[1\]"):
        tracker.remove_object(5)
    with pytest.raises(ValueError, match=r"rgb must have shape \(H, W, 3\), got \(120, 160\)"):
        tracker.step(rgb[..., 0])
    with pytest.raises(ValueError, match="rgb must be uint8"):
        tracker.step(rgb.astype(np.float32))
    with pytest.raises(ValueError, match="frame size changed from 160x120 to 80x60"):
        tracker.step(rgb[:60, :80])
    tracker.reset()


def test_prompt_before_first_frame_is_checked_at_step(tracker: Sam2Tracker) -> None:
    tracker.reset()
    tracker.add_object(1, box=[200, 130, 500, 500])  # no frame seen yet: size unknown
    with pytest.raises(ValueError, match="outside the 160x120 image"):
        tracker.step(default_scene().frame(0)[0])
    tracker.reset()


def test_correction_re_anchors_an_object(tracker: Sam2Tracker) -> None:
    tracker.reset()
    scene = default_scene()
    _, gt = scene.frame(0)
    tracker.add_object(1, box=box_of(gt[1]))
    for t in range(4):
        tracker.step(scene.frame(t)[0])
    _, gt4 = scene.frame(4)
    tracker.add_object(1, mask=gt4[3])  # re-prompt the same id with a mask
    out = tracker.step(scene.frame(4)[0])
    d = tracker.last_details
    assert d is not None and d.prompted == [True] and out.ious[0] == 1.0
    assert np.array_equal(out.masks[0], gt4[3]) or (out.masks[0] ^ gt4[3]).mean() < 0.01
    assert [e.frame_idx for e in tracker.memory_of(1).prompts] == [0, 4]
    tracker.reset()


@pytest.mark.slow
def test_batched_padded_memories_equal_objects_run_alone(tiny_model_dir: Path) -> None:
    """Objects with different memory layouts (one added at frame 3, one corrected at 5) are padded into one
    batch; each must come out as if tracked alone (float64, full-precision memories so no bf16 flips)."""
    mem = MemoryConfig(min_iou=0.0, storage_dtype="model")
    scene = default_scene()
    _, gt0 = scene.frame(0)
    _, gt3 = scene.frame(3)
    _, gt5 = scene.frame(5)
    schedule = {
        0: {1: {"box": box_of(gt0[1])}, 2: {"points": centre_of(gt0[2])}},
        3: {3: {"box": box_of(gt3[3])}},
    }
    schedule[5] = {2: {"box": box_of(gt5[2])}}

    def run(ids: set[int]) -> dict[int, list[torch.Tensor]]:
        tr = Sam2Tracker.from_pretrained(tiny_model_dir, dtype=torch.float64, memory=mem)
        calls: list[bool] = []
        inner = tr._memory_attention_fn

        def spy(*args: object, **kwargs: object) -> torch.Tensor:
            calls.append(args[6] is not None)  # key_padding given
            return inner(*args, **kwargs)

        tr._memory_attention_fn = spy
        logits: dict[int, list[torch.Tensor]] = {i: [] for i in ids}
        for t in range(10):
            for obj_id, p in schedule.get(t, {}).items():
                if obj_id in ids:
                    tr.add_object(obj_id, **p)
            tr.step(scene.frame(t)[0])
            d = tr.last_details
            if d is None:  # no object yet
                continue
            for row, obj_id in enumerate(d.ids):
                logits[obj_id].append(
                    torch.cat([d.low_res_logits[row].flatten(), d.score_logits[row : row + 1]])
                )
        run.padded = any(calls)  # type: ignore[attr-defined]
        return logits

    together = run({1, 2, 3})
    assert run.padded, "the test must exercise the padded memory-attention path"  # type: ignore[attr-defined]
    for obj_id in (1, 2, 3):
        alone = run({obj_id})[obj_id]
        for a, b in zip(together[obj_id], alone, strict=True):
            assert torch.allclose(a, b, atol=1e-9, rtol=0), (obj_id, float((a - b).abs().max()))


@pytest.mark.parametrize(
    ("attention", "per_pass"), [("sdpa", None), ("sdpa", 1), ("sdpa", 3), ("eager", None)]
)
def test_batched_memory_attention_equals_transformers_module_per_object(
    attention: str, per_pass: int | None
) -> None:
    """Our batched memory attention (shared first layer, in-place RoPE, padded keys, objects in one pass or
    in chunks) against transformers' ``Sam2VideoMemoryAttention.forward`` run on each object alone; 2 layers
    and 2 heads so the batch split after the first layer and the head reshapes are exercised (float64)."""
    from transformers import Sam2VideoModel
    from transformers.modeling_utils import ALL_ATTENTION_FUNCTIONS
    from transformers.models.sam2_video.modeling_sam2_video import eager_attention_forward

    from stereotrack.track.sam2.engine import _memory_attention
    from stereotrack.track.sam2.testing import randomize_weights, tiny_sam2_video_config

    cfg = tiny_sam2_video_config(memory_attention_num_layers=2, memory_attention_num_attention_heads=2)
    model = Sam2VideoModel(cfg)
    randomize_weights(model, seed=3)
    module = model.memory_attention.double().eval()
    attention_fn = ALL_ATTENTION_FUNCTIONS["sdpa"] if attention == "sdpa" else eager_attention_forward
    # transformers' eager attention takes its softmax in float32 even for float64 inputs: rounding flips there
    atol = 1e-10 if attention == "sdpa" else 1e-5
    hw, c, cm = 64, cfg.memory_attention_hidden_size, model.mem_dim
    g = torch.Generator().manual_seed(0)
    feats, pos = (
        torch.randn(hw, c, generator=g, dtype=torch.float64),
        torch.randn(hw, c, generator=g, dtype=torch.float64),
    )
    layouts = [(3, 8), (3, 8), (1, 4), (2, 0)]  # (memory frames, pointer tokens) per object
    objects = []
    for n, p in layouts:
        mem = torch.randn(n * hw + p, cm, generator=g, dtype=torch.float64)
        objects.append((mem, torch.randn_like(mem), n * hw, p))
    with torch.no_grad():
        expected = [
            module(feats[:, None], mem[:, None], pos[:, None], mpos[:, None], p)[:, 0]
            for mem, mpos, _, p in objects
        ]
        uniform = _memory_attention(
            module,
            feats,
            pos,
            torch.stack([o[0] for o in objects[:2]]),
            torch.stack([o[1] for o in objects[:2]]),
            8,
            None,
            attention_fn,
            objects_per_pass=per_pass,
        )
        for i in range(2):
            assert torch.allclose(uniform[i], expected[i], atol=atol, rtol=0), float(
                (uniform[i] - expected[i]).abs().max()
            )
        s_max, p_max = max(o[2] for o in objects), max(o[3] for o in objects)
        memory = torch.zeros(len(objects), s_max + p_max, cm, dtype=torch.float64)
        memory_pos = torch.zeros_like(memory)
        keep = torch.zeros(len(objects), s_max + p_max, dtype=torch.bool)
        for i, (mem, mpos, n, p) in enumerate(objects):
            memory[i, :n], memory_pos[i, :n] = mem[:n], mpos[:n]
            memory[i, s_max : s_max + p], memory_pos[i, s_max : s_max + p] = mem[n:], mpos[n:]
            keep[i, :n] = keep[i, s_max : s_max + p] = True
        padded = _memory_attention(
            module, feats, pos, memory, memory_pos, p_max, keep, attention_fn, objects_per_pass=per_pass
        )
    for i in range(len(objects)):
        assert torch.allclose(padded[i], expected[i], atol=atol, rtol=0), (
            i,
            float((padded[i] - expected[i]).abs().max()),
        )


def test_image_size_option_runs_smaller(tiny_model_dir: Path) -> None:
    tr = Sam2Tracker.from_pretrained(tiny_model_dir, image_size=64)
    assert tr.image_size == 64
    _, gt = default_scene().frame(0)
    tr.add_object(1, box=box_of(gt[1]))
    for t in range(3):
        out = tr.step(default_scene().frame(t)[0])
    assert out.masks.shape == (1, 120, 160)
    d = tr.last_details
    assert d is not None and d.low_res_logits.shape[-2:] == (16, 16)
    with pytest.raises(ValueError, match="multiple of 32"):
        Sam2Tracker.from_pretrained(tiny_model_dir, image_size=100)


def test_bad_speed_options_refused(tiny_model_dir: Path) -> None:
    with pytest.raises(ValueError, match="CUDA"):
        Sam2Tracker.from_pretrained(tiny_model_dir, compile=True)
    with pytest.raises(ValueError, match="autocast_dtype"):
        Sam2Tracker.from_pretrained(tiny_model_dir, autocast_dtype=torch.float64)


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
def test_autocast_tracks_like_float32(tiny_model_dir: Path, dtype: torch.dtype) -> None:
    """Mixed precision (the CUDA speed option, also valid on CPU) through every path: box and point prompts,
    an object added mid-stream (padded memories), a mask correction; masks stay close to float32's."""
    mem = MemoryConfig(min_iou=0.0)
    fast = Sam2Tracker.from_pretrained(tiny_model_dir, memory=mem, autocast_dtype=dtype)
    ref = Sam2Tracker.from_pretrained(tiny_model_dir, memory=mem)
    scene = default_scene()
    _, gt = scene.frame(0)
    for tr in (fast, ref):
        tr.add_object(1, box=box_of(gt[1]))
        tr.add_object(2, points=centre_of(gt[2]))
    for t in range(16):
        rgb, gt = scene.frame(t)
        if t == 4:
            for tr in (fast, ref):
                tr.add_object(3, box=box_of(gt[3]))
        if t == 8:
            for tr in (fast, ref):
                tr.add_object(2, mask=gt[2])
        a, b = fast.step(rgb), ref.step(rgb)
    assert fast.last_details is not None and fast.last_details.low_res_logits.dtype == dtype
    for i in range(3):
        inter, union = (a.masks[i] & b.masks[i]).sum(), (a.masks[i] | b.masks[i]).sum()
        assert b.masks[i].sum() > 50 and inter / union >= 0.9, (i, inter / union)


def test_registered_as_sam2_backend(tiny_model_dir: Path) -> None:
    tr = registry.create(
        "tracker", "sam2", None, config=Sam2Settings(model=str(tiny_model_dir), num_recent=3)
    )
    assert isinstance(tr, Sam2Tracker) and tr.rule.num_recent == 3


@pytest.mark.slow
def test_importing_track_does_not_import_torch() -> None:
    code = (
        "import sys, stereotrack.track as t; assert 'torch' not in sys.modules; print(t.Sam2Tracker.__name__)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "Sam2Tracker"


# -- loading -----------------------------------------------------------------------------------------------


def test_missing_hub_weights_offline_explain_how_to_get_them(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(WeightsNotFoundError) as e:
        Sam2Tracker.from_pretrained("facebook/sam2.1-hiera-tiny-not-cached")
    msg = str(e.value)
    assert "'facebook/sam2.1-hiera-tiny-not-cached'" in msg
    assert "hf download facebook/sam2.1-hiera-tiny-not-cached" in msg and "huggingface-cli" not in msg
    assert "HF_HUB_OFFLINE" in msg and "local folder" in msg
    assert "--model" in msg and "--tracker classical" in msg


def test_local_folder_errors(tmp_path: Path, tiny_model_dir: Path) -> None:
    with pytest.raises(WeightsNotFoundError, match="does not exist"):
        Sam2Tracker.from_pretrained(tmp_path / "nope")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(WeightsNotFoundError, match=r"no config\.json"):
        Sam2Tracker.from_pretrained(empty)
    pickled = tmp_path / "pickled"
    pickled.mkdir()
    (pickled / "config.json").write_text((tiny_model_dir / "config.json").read_text())
    (pickled / "pytorch_model.bin").write_bytes(b"not loaded")
    with pytest.raises(WeightsNotFoundError, match=r"no \*\.safetensors file \(found pytorch_model.bin"):
        Sam2Tracker.from_pretrained(pickled)


def test_edgetam_is_rejected_with_a_reason(tmp_path: Path) -> None:
    (tmp_path / "config.json").write_text(json.dumps({"model_type": "edgetam_video"}))
    (tmp_path / "model.safetensors").write_bytes(b"")
    with pytest.raises((NotImplementedError, WeightsNotFoundError), match=r"(?i)edgetam|perceiver"):
        Sam2Tracker.from_pretrained(tmp_path)


def test_sam3_tracker_checkpoint_family_runs(tmp_path: Path) -> None:
    """SAM3-tracker video models share SAM2's memory path: a tiny random one loads and tracks."""
    transformers = pytest.importorskip("transformers")
    if not hasattr(transformers, "Sam3TrackerVideoModel"):
        pytest.skip("transformers has no Sam3TrackerVideoModel")
    from stereotrack.track.sam2.testing import tiny_sam3_tracker_video_config

    model = transformers.Sam3TrackerVideoModel(tiny_sam3_tracker_video_config())
    model.save_pretrained(tmp_path)
    tr = Sam2Tracker.from_pretrained(tmp_path)
    scene = Scene(shapes=[Shape(50, 60, 18, 14, 1.0, 0.0, (210, 70, 50))])
    _, gt = scene.frame(0)
    tr.add_object(1, box=box_of(gt[1]))
    for t in range(4):
        out = tr.step(scene.frame(t)[0])
    assert out.masks.shape == (1, 120, 160)
