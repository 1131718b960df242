"""GroundingDINO and OWLv2 backends on tiny random checkpoints built offline and loaded via from_pretrained.

Expected boxes come from transformers' own processors/post-processing on the same model outputs, so the
pixel conversion, padding convention and phrase mapping are checked against an independent path.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from stereotrack.detect import DetectorWeightsNotFoundError, box_iou, make_detector  # noqa: E402
from stereotrack.detect.testing import BERT_IDS, bert_vocab, save_grounding_dino, save_owlv2  # noqa: E402

torch.set_num_threads(2)
IMG = np.random.default_rng(0).integers(0, 256, (90, 160, 3), dtype=np.uint8)  # non-square on purpose
TEXT = "apple. single banana."


@pytest.fixture(scope="module")
def gdino_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_grounding_dino(tmp_path_factory.mktemp("gdino"))


@pytest.fixture(scope="module")
def owl_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_owlv2(tmp_path_factory.mktemp("owlv2"))


def _temper(model: torch.nn.Module, factor: float = 0.03) -> None:
    """Random weights saturate GroundingDINO's token probabilities at 1.0; scaling the contrastive logits
    spreads them so phrase assignment and thresholds are actually exercised."""
    for head in model.class_embed:
        head.register_forward_hook(lambda _m, _i, out: out * factor)


def _match(ours: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Row of ``ref`` identical to each row of ``ours`` (asserts a one-to-one match).

    Rows may carry the score as a fifth column: clipping can make boxes in the padding identical."""
    d = np.abs(ours[:, None, :] - ref[None, :, :]).max(axis=2)
    rows = d.argmin(axis=1)
    assert np.all(d[np.arange(len(ours)), rows] < 1e-3), "a detection has no identical reference box"
    assert len(set(rows.tolist())) == len(rows), "two detections matched one reference box"
    return rows


# --- GroundingDINO -----------------------------------------------------------------------------------


@pytest.mark.slow
def test_grounding_dino_end_to_end_matches_transformers_postprocessing(gdino_dir: Path) -> None:
    from transformers import AutoTokenizer, GroundingDinoImageProcessorPil, GroundingDinoProcessor

    det = make_detector(
        "grounding-dino", model_id=str(gdino_dir), box_threshold=-1.0, text_threshold=-1.0, nms_iou=None
    )
    _temper(det.model)
    ours = det.detect(IMG, TEXT)

    # Independent path: transformers' processor and post-processing on the same model.
    proc = GroundingDinoProcessor(
        GroundingDinoImageProcessorPil.from_pretrained(gdino_dir), AutoTokenizer.from_pretrained(gdino_dir)
    )
    inputs = proc(images=IMG, text=TEXT, return_tensors="pt")
    v = bert_vocab()
    # [CLS] apple . single banana . [SEP]: the offline vocab keeps BERT's ids for the separators.
    assert inputs["input_ids"][0].tolist() == [101, v["apple"], 1012, v["single"], v["banana"], 1012, 102]
    with torch.no_grad():
        out = det.model(**inputs)
    ref = proc.post_process_grounded_object_detection(
        out, inputs["input_ids"], threshold=-1.0, text_threshold=0.0, target_sizes=[IMG.shape[:2]]
    )[0]
    ref_boxes = np.clip(ref["boxes"].numpy(), 0, [160, 90, 160, 90])
    probs = torch.sigmoid(out.logits[0]).numpy()
    apple, banana = probs[:, 1], probs[:, 3:5].max(axis=1)

    assert len(ours) == det.model.config.num_queries == len(ref_boxes)
    rows = _match(ours.boxes, ref_boxes)
    expect_phrase = np.where(apple >= banana, "apple", "single banana")[rows]
    assert ours.phrases == expect_phrase.tolist()
    assert set(ours.phrases) == {"apple", "single banana"}  # tempering worked: both phrases occur
    np.testing.assert_allclose(ours.scores, np.maximum(apple, banana)[rows], atol=1e-6)
    assert np.all(np.diff(ours.scores) <= 0)  # best first
    assert np.all(ours.boxes[:, 2:] >= ours.boxes[:, :2]) and np.all(
        (ours.boxes >= 0) & (ours.boxes <= [160, 90, 160, 90])
    )

    # Thresholds: a box needs a token above box_threshold and its phrase above text_threshold.
    strict = make_detector(
        "grounding-dino", model_id=str(gdino_dir), box_threshold=0.5, text_threshold=0.5, nms_iou=None
    )
    _temper(strict.model)
    kept = strict.detect(IMG, TEXT)
    expect_kept = np.maximum(apple, banana) > 0.5
    assert 0 < len(kept) == int(expect_kept.sum()) < len(ours)
    assert np.all(kept.scores > 0.5)


def test_grounding_dino_nms_and_prompt_as_list(gdino_dir: Path) -> None:
    det = make_detector(
        "grounding-dino", model_id=str(gdino_dir), box_threshold=-1.0, text_threshold=-1.0, nms_iou=0.5
    )
    dets = det.detect(IMG, ["Apple", "single banana"])
    assert 0 < len(dets) <= det.model.config.num_queries
    for phrase in ("apple", "single banana"):
        b = dets.of_phrase(phrase).boxes
        iou = box_iou(b, b)
        np.fill_diagonal(iou, 0)
        assert iou.max(initial=0) <= 0.5


def test_grounding_dino_postprocess_by_hand(gdino_dir: Path) -> None:
    det = make_detector("grounding-dino", model_id=str(gdino_dir), box_threshold=0.3, text_threshold=0.25)
    # 3 queries x 7 tokens ([CLS] apple . single banana . [SEP]); owner = tokens of each phrase.
    probs = np.zeros((3, 7))
    probs[0, 1] = 0.9  # apple
    probs[1, 4] = 0.6  # "banana" token of "single banana"
    probs[1, 1] = 0.2
    probs[2, 2] = 0.99  # only the "." separator: must not count
    owner = np.zeros((2, 7), dtype=bool)
    owner[0, 1] = True
    owner[1, 3:5] = True
    boxes = np.array([[0.5, 0.5, 0.2, 0.4], [0.1, 0.2, 0.4, 0.2], [0.5, 0.5, 1, 1]])
    dets = det.postprocess(probs, boxes, owner, ["apple", "single banana"], width=200, height=100)
    assert dets.phrases == ["apple", "single banana"]
    np.testing.assert_allclose(dets.scores, [0.9, 0.6])
    # cx,cy,w,h (0.5,0.5,0.2,0.4) on 200x100 -> x 80..120, y 30..70; the second box is clipped at x=0.
    np.testing.assert_allclose(dets.boxes, [[80, 30, 120, 70], [0, 10, 60, 30]])


def test_grounding_dino_rejects_tokenizer_with_wrong_ids(tmp_path: Path) -> None:
    ids = {**BERT_IDS, ".": 1013, "[unused1012]": 1012}  # "." moved: phrases would merge silently
    folder = save_grounding_dino(tmp_path / "bad", vocab=bert_vocab(ids=ids))
    with pytest.raises(ValueError, match=r"tokenizer ids .*'\.': 1013"):
        make_detector("grounding-dino", model_id=str(folder))


# --- OWLv2 ---------------------------------------------------------------------------------------------


def test_owlv2_end_to_end_matches_transformers_postprocessing(owl_dir: Path) -> None:
    from transformers import AutoTokenizer, Owlv2ImageProcessorPil, Owlv2Processor

    det = make_detector("owlv2", model_id=str(owl_dir), score_threshold=0.0, nms_iou=None)
    ours = det.detect(IMG, TEXT)

    proc = Owlv2Processor(
        Owlv2ImageProcessorPil.from_pretrained(owl_dir), AutoTokenizer.from_pretrained(owl_dir)
    )
    queries = ["apple", "single banana"]
    inputs = proc(images=IMG, text=[queries], return_tensors="pt")
    tok = proc.tokenizer
    assert tok.convert_ids_to_tokens(inputs["input_ids"][1][:4].tolist()) == [
        "<|startoftext|>",
        "single</w>",
        "banana</w>",
        "<|endoftext|>",
    ]
    with torch.no_grad():
        out = det.model(**inputs)
    ref = proc.post_process_grounded_object_detection(
        out, threshold=0.0, target_sizes=[IMG.shape[:2]], text_labels=[queries]
    )[0]
    ref_boxes = np.clip(ref["boxes"].numpy(), 0, [160, 90, 160, 90])
    inside = (ref_boxes[:, 2] > ref_boxes[:, 0]) & (ref_boxes[:, 3] > ref_boxes[:, 1])
    assert 0 < len(ours) == int(inside.sum())  # boxes wholly in the square padding are dropped
    ref_scores = ref["scores"].numpy()
    rows = _match(np.c_[ours.boxes, ours.scores * 1e3], np.c_[ref_boxes, ref_scores * 1e3])
    assert ours.phrases == [ref["text_labels"][r] for r in rows]
    np.testing.assert_allclose(ours.scores, ref_scores[rows], atol=1e-6)
    assert set(ours.phrases) == set(queries)

    # The queries matter: swapping their order swaps the labels of the same boxes.
    swapped = det.detect(IMG, "single banana. apple.")
    rows2 = _match(np.c_[swapped.boxes, swapped.scores * 1e3], np.c_[ours.boxes, ours.scores * 1e3])
    assert swapped.phrases == [ours.phrases[r] for r in rows2]


def test_owlv2_postprocess_by_hand(owl_dir: Path) -> None:
    det = make_detector("owlv2", model_id=str(owl_dir), score_threshold=0.5, nms_iou=0.3)
    logits = np.array([[3.0, -1.0], [2.5, -2.0], [-3.0, 1.0], [-5.0, -5.0]])
    boxes = np.array(
        [[0.25, 0.25, 0.2, 0.2], [0.26, 0.25, 0.2, 0.2], [0.75, 0.1, 0.1, 0.1], [0.5, 0.5, 1, 1]]
    )
    dets = det.postprocess(logits, boxes, ["cup", "apple"], width=200, height=100)
    # Padded to 200x200: boxes scale by the long side on both axes; query 1 is suppressed by query 0.
    assert dets.phrases == ["cup", "apple"]
    np.testing.assert_allclose(dets.scores, 1 / (1 + np.exp([-3.0, -1.0])))
    np.testing.assert_allclose(dets.boxes, [[30, 30, 70, 70], [140, 10, 160, 30]])


# --- loading errors and laziness ---------------------------------------------------------------------


def test_missing_weights_offline_error_names_id_and_fix(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(DetectorWeightsNotFoundError) as err:
        make_detector("grounding-dino", model_id="no-such-org/no-such-dino", local_files_only=True)
    msg = str(err.value)
    assert "'no-such-org/no-such-dino'" in msg and "hf download no-such-org/no-such-dino" in msg
    assert "HF_HUB_OFFLINE=1" in msg and "folder" in msg
    assert "--detector-model" in msg and "--detector oracle" in msg and "huggingface-cli" not in msg
    # With HF_HUB_OFFLINE set the cache miss is final too (no download attempt, no HTTP retries).
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(
        DetectorWeightsNotFoundError, match=r"'no-such-org/no-such-owl'.*HF_HUB_OFFLINE.* is set"
    ):
        make_detector("owlv2", model_id="no-such-org/no-such-owl")
    with pytest.raises(DetectorWeightsNotFoundError, match=r"owlv2-missing.*does not exist"):
        make_detector("owlv2", model_id="/nonexistent/owlv2-missing")


def test_unknown_detector_lists_choices() -> None:
    with pytest.raises(ValueError, match="grounding-dino, oracle, owlv2"):
        make_detector("yolo")


def test_importing_detect_does_not_import_torch() -> None:
    code = "import sys, stereotrack.detect; assert 'torch' not in sys.modules and 'transformers' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.slow
def test_from_parts_and_input_size_option() -> None:
    from stereotrack.detect.grounding_dino import GroundingDinoDetector
    from stereotrack.detect.owlv2 import Owlv2Detector
    from stereotrack.detect.testing import grounding_dino_parts, owlv2_parts

    parts = grounding_dino_parts()
    shapes: list[tuple[int, ...]] = []
    parts[0].register_forward_pre_hook(
        lambda _m, _a, kw: shapes.append(tuple(kw["pixel_values"].shape)), with_kwargs=True
    )
    GroundingDinoDetector.from_parts(*parts, box_threshold=0.0).detect(IMG, "apple.")
    GroundingDinoDetector.from_parts(*parts, shortest_edge=96, longest_edge=150).detect(IMG, "apple.")
    # 160x90 image: the checkpoint's 64 px short side gives 64x113; the override 96 px short side would
    # give 96x171, capped by the 150 px long side at 84x150.
    assert [s[-2:] for s in shapes] == [(64, 113), (84, 150)]
    dets = Owlv2Detector.from_parts(*owlv2_parts(), score_threshold=0.0).detect(IMG, "cup.")
    assert len(dets) > 0 and set(dets.phrases) == {"cup"}


def test_unknown_option_names_valid_ones() -> None:
    with pytest.raises(TypeError, match=r"unknown option\(s\) \['model'\]; valid options: model_id"):
        make_detector("grounding-dino", model="x")


def test_pickle_weights_refused_unless_allowed(owl_dir: Path, tmp_path: Path) -> None:
    """A checkpoint folder with only pytorch_model.bin (a pickle) is refused by default (#13)."""
    import shutil

    from transformers import Owlv2ForObjectDetection

    folder = tmp_path / "owl-bin"
    shutil.copytree(owl_dir, folder)
    for f in folder.glob("*.safetensors"):
        f.unlink()
    torch.save(Owlv2ForObjectDetection.from_pretrained(owl_dir).state_dict(), folder / "pytorch_model.bin")
    assert (folder / "pytorch_model.bin").is_file() and not list(folder.glob("*.safetensors"))
    with pytest.raises(
        DetectorWeightsNotFoundError, match=r"no \*\.safetensors.*pytorch_model\.bin.*--allow-pickle-weights"
    ):
        make_detector("owlv2", model_id=str(folder))
    det = make_detector("owlv2", model_id=str(folder), allow_pickle_weights=True)
    assert det.detect(IMG, TEXT) is not None
