"""Tiny random GroundingDINO / OWLv2 checkpoints with offline tokenizers, saved like hub folders."""

from __future__ import annotations

from pathlib import Path

import torch

WORDS = ["apple", "single", "banana", "bunch", "cup", "red"]

# GroundingDINO splits phrases on these BERT-uncased ids, so the offline vocab must keep them in place.
BERT_IDS = {"[PAD]": 0, "[UNK]": 100, "[CLS]": 101, "[SEP]": 102, "[MASK]": 103, ".": 1012, "?": 1029}


def bert_vocab(words: list[str] = WORDS, ids: dict[str, int] = BERT_IDS) -> dict[str, int]:
    """A WordPiece vocab with the given tokens at fixed ids, fillers in between, then ``words``."""
    size = max(ids.values()) + 1
    by_id = {i: t for t, i in ids.items()}
    vocab = {by_id.get(i, f"[unused{i}]"): i for i in range(size)}
    for w in words:
        vocab[w] = len(vocab)
    return vocab


def save_grounding_dino(folder: Path, vocab: dict[str, int] | None = None, seed: int = 0) -> Path:
    from transformers import (
        BertConfig,
        BertTokenizer,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        GroundingDinoImageProcessorPil,
        SwinConfig,
    )

    vocab = vocab or bert_vocab()
    torch.manual_seed(seed)
    cfg = GroundingDinoConfig(
        backbone_config=SwinConfig(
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
    model = GroundingDinoForObjectDetection(cfg).eval()
    model.save_pretrained(folder)
    BertTokenizer(vocab=vocab, do_lower_case=True).save_pretrained(folder)
    GroundingDinoImageProcessorPil(size={"shortest_edge": 64, "longest_edge": 128}).save_pretrained(folder)
    return folder


def bytes_to_unicode() -> dict[int, str]:
    """GPT-2/CLIP byte -> printable character table."""
    bs = (
        list(range(ord("!"), ord("~") + 1))
        + list(range(ord("¡"), ord("¬") + 1))
        + list(range(ord("®"), ord("ÿ") + 1))
    )
    cs = bs[:]
    n = 0
    for b in range(256):
        if b not in bs:
            bs.append(b)
            cs.append(256 + n)
            n += 1
    return dict(zip(bs, [chr(c) for c in cs], strict=True))


def clip_vocab_merges(words: list[str] = WORDS) -> tuple[dict[str, int], list[tuple[str, str]]]:
    """A byte-level BPE vocab (all bytes, with and without </w>) plus left-to-right merges spelling ``words``;
    start/end-of-text last, so end-of-text has the highest id (OWL's text encoder pools at argmax id)."""
    base = list(bytes_to_unicode().values())
    tokens = base + [c + "</w>" for c in base]
    merges: list[tuple[str, str]] = []
    for w in words:
        parts = [*list(w[:-1]), w[-1] + "</w>"]
        while len(parts) > 1:
            merge = (parts[0], parts[1])
            if merge not in merges:
                merges.append(merge)
            parts = [parts[0] + parts[1], *parts[2:]]
            if parts[0] not in tokens:
                tokens.append(parts[0])
    tokens += ["<|startoftext|>", "<|endoftext|>"]
    return {t: i for i, t in enumerate(tokens)}, merges


def save_owlv2(folder: Path, seed: int = 0) -> Path:
    from transformers import CLIPTokenizer, Owlv2Config, Owlv2ForObjectDetection, Owlv2ImageProcessorPil

    vocab, merges = clip_vocab_merges()
    torch.manual_seed(seed)
    cfg = Owlv2Config(
        text_config={
            "vocab_size": len(vocab),
            "hidden_size": 32,
            "intermediate_size": 37,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
            "max_position_embeddings": 16,
            "pad_token_id": vocab["!"],
            "bos_token_id": vocab["<|startoftext|>"],
            "eos_token_id": vocab["<|endoftext|>"],
        },
        vision_config={
            "image_size": 64,
            "patch_size": 16,
            "hidden_size": 32,
            "intermediate_size": 37,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
        },
        projection_dim=32,
    )
    model = Owlv2ForObjectDetection(cfg).eval()
    model.save_pretrained(folder)
    # OWLv2's hub tokenizer pads with "!" and caps text at 16 tokens; mirror that.
    CLIPTokenizer(vocab=vocab, merges=merges, pad_token="!", model_max_length=16).save_pretrained(folder)
    Owlv2ImageProcessorPil(size={"height": 64, "width": 64}).save_pretrained(folder)
    return folder
