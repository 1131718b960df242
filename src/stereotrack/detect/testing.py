"""Random-weight GroundingDINO / OWLv2 checkpoints with offline tokenizers, for tests and benchmarks.

No downloads: vocabularies are built in memory. GroundingDINO's BERT vocab keeps the ids the model
splits phrases on ([CLS] 101, [SEP] 102, "." 1012, "?" 1029; DESIGN.md §5). OWLv2's CLIP tokenizer is a
byte-level BPE with every byte plus merges that spell a few words, end-of-text at the highest id (OWL's
text encoder pools at the argmax id). ``size="tiny"`` models run in milliseconds; ``size="full"`` have the
published architectures (grounding-dino-tiny: Swin-T + BERT-base; owlv2-base-patch16 at 960 px).
Import this module explicitly; it needs torch and transformers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

WORDS = ("apple", "single", "banana", "bunch", "cup", "red")
"""Words the offline tokenizers know as whole tokens."""

BERT_IDS = {"[PAD]": 0, "[UNK]": 100, "[CLS]": 101, "[SEP]": 102, "[MASK]": 103, ".": 1012, "?": 1029}
"""BERT-uncased ids the offline vocab keeps."""

Size = Literal["tiny", "full"]


def bert_vocab(
    words: tuple[str, ...] = WORDS, ids: dict[str, int] = BERT_IDS, size: int = 0
) -> dict[str, int]:
    """WordPiece vocab: ``ids`` at fixed positions, ``[unusedN]`` fillers, then ``words``, padded to ``size``."""
    n = max(ids.values()) + 1
    by_id = {i: t for t, i in ids.items()}
    vocab = {by_id.get(i, f"[unused{i}]"): i for i in range(n)}
    for w in words:
        vocab[w] = len(vocab)
    while len(vocab) < size:
        vocab[f"[unused{len(vocab)}]"] = len(vocab)
    return vocab


def grounding_dino_parts(
    size: Size = "tiny", vocab: dict[str, int] | None = None, seed: int = 0
) -> tuple[Any, Any, Any]:
    """(model, tokenizer, image processor) of a random GroundingDINO."""
    import torch
    from transformers import (
        BertConfig,
        BertTokenizer,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        GroundingDinoImageProcessorPil,
        SwinConfig,
    )

    torch.manual_seed(seed)
    if size == "full":
        vocab = vocab or bert_vocab(size=30522)
        cfg = GroundingDinoConfig()  # the defaults are grounding-dino-tiny's architecture
        proc = GroundingDinoImageProcessorPil()
    else:
        vocab = vocab or bert_vocab()
        cfg = GroundingDinoConfig(
            backbone_config=SwinConfig(  # type: ignore[call-arg]  # transformers 5 annotates _out_features/_out_indices; out_features= is the documented kwarg it still accepts
                embed_dim=8,
                depths=[1, 1, 1, 1],
                num_heads=[1, 1, 1, 1],
                window_size=4,
                image_size=64,
                out_features=["stage2", "stage3", "stage4"],
                out_indices=[2, 3, 4],
            ),
            text_config=BertConfig(
                vocab_size=len(vocab),
                hidden_size=32,
                num_hidden_layers=1,
                num_attention_heads=2,
                intermediate_size=37,
                max_position_embeddings=64,
            ),
            d_model=32,
            encoder_layers=1,
            decoder_layers=2,  # 1 breaks transformers' bbox-embed weight tying
            encoder_ffn_dim=32,
            decoder_ffn_dim=32,
            encoder_attention_heads=2,
            decoder_attention_heads=2,
            encoder_n_points=2,
            decoder_n_points=2,
            num_queries=30,
            max_text_len=32,
        )
        proc = GroundingDinoImageProcessorPil(size={"shortest_edge": 64, "longest_edge": 128})
    model = GroundingDinoForObjectDetection(cfg).eval()
    return model, BertTokenizer(vocab=vocab, do_lower_case=True), proc


def bytes_to_unicode() -> dict[int, str]:
    """GPT-2/CLIP byte -> printable character table."""
    bs = [*range(ord("!"), ord("~") + 1), *range(ord("¡"), ord("¬") + 1), *range(ord("®"), ord("ÿ") + 1)]
    cs = bs[:]
    n = 0
    for b in range(256):
        if b not in bs:
            bs.append(b)
            cs.append(256 + n)
            n += 1
    return dict(zip(bs, [chr(c) for c in cs], strict=True))


def clip_vocab_merges(words: tuple[str, ...] = WORDS) -> tuple[dict[str, int], list[tuple[str, str]]]:
    """Byte-level BPE vocab (every byte with and without ``</w>``) and left-to-right merges spelling ``words``."""
    base = list(bytes_to_unicode().values())
    tokens = base + [c + "</w>" for c in base]
    merges: list[tuple[str, str]] = []
    for w in words:
        parts = [*list(w[:-1]), w[-1] + "</w>"]
        while len(parts) > 1:
            if (parts[0], parts[1]) not in merges:
                merges.append((parts[0], parts[1]))
            parts = [parts[0] + parts[1], *parts[2:]]
            if parts[0] not in tokens:
                tokens.append(parts[0])
    tokens += ["<|startoftext|>", "<|endoftext|>"]
    return {t: i for i, t in enumerate(tokens)}, merges


def owlv2_parts(size: Size = "tiny", seed: int = 0) -> tuple[Any, Any, Any]:
    """(model, tokenizer, image processor) of a random OWLv2."""
    import torch
    from transformers import CLIPTokenizer, Owlv2Config, Owlv2ForObjectDetection, Owlv2ImageProcessorPil

    vocab, merges = clip_vocab_merges()
    special = {
        "pad_token_id": vocab["!"],
        "bos_token_id": vocab["<|startoftext|>"],
        "eos_token_id": vocab["<|endoftext|>"],
    }
    torch.manual_seed(seed)
    if size == "full":
        # owlv2-base-patch16: ViT-B/16 at 960 px, CLIP text encoder 512 wide; only the vocab is smaller.
        text = {"vocab_size": len(vocab), "max_position_embeddings": 16, **special}
        vision = {"image_size": 960, "patch_size": 16}
        cfg = Owlv2Config(text_config=text, vision_config=vision)
        proc = Owlv2ImageProcessorPil(size={"height": 960, "width": 960})
    else:
        text = {
            "vocab_size": len(vocab),
            "hidden_size": 32,
            "intermediate_size": 37,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
            "max_position_embeddings": 16,
            **special,
        }
        vision = {
            "image_size": 64,
            "patch_size": 16,
            "hidden_size": 32,
            "intermediate_size": 37,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
        }
        cfg = Owlv2Config(text_config=text, vision_config=vision, projection_dim=32)
        proc = Owlv2ImageProcessorPil(size={"height": 64, "width": 64})
    model = Owlv2ForObjectDetection(cfg).eval()
    # OWLv2's hub tokenizer pads with "!" and caps text at 16 tokens; mirror that.
    tok = CLIPTokenizer(vocab=vocab, merges=merges, pad_token="!", model_max_length=16)  # type: ignore[arg-type]  # the tokenizers backend takes (a, b) merge pairs; the annotation lists only strings
    return model, tok, proc


def save_parts(parts: tuple[Any, Any, Any], folder: Path) -> Path:
    """Write (model, tokenizer, image processor) like a hub folder that ``from_pretrained`` reads."""
    for part in parts:
        part.save_pretrained(folder)
    return folder


def save_grounding_dino(
    folder: Path, size: Size = "tiny", vocab: dict[str, int] | None = None, seed: int = 0
) -> Path:
    return save_parts(grounding_dino_parts(size, vocab, seed), folder)


def save_owlv2(folder: Path, size: Size = "tiny", seed: int = 0) -> Path:
    return save_parts(owlv2_parts(size, seed), folder)
