from __future__ import annotations

import numpy as np
import pytest

from stereotrack import GroundTruth, StereoCamera, StereoFrame
from stereotrack.detect import (
    Detections,
    Detector,
    OracleDetector,
    box_iou,
    format_text_prompt,
    make_detector,
    nms,
    parse_text_prompt,
    phrase_matches_label,
)

# --- text prompts ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "phrases"),
    [
        ("apple.", ["apple"]),
        ("apple", ["apple"]),  # final period optional
        ("apple. single banana.", ["apple", "single banana"]),
        ("  Apple .   Single\tBanana  ", ["apple", "single banana"]),
        ("apple. apple. cup.", ["apple", "cup"]),  # duplicates dropped, order kept
        ("red, shiny apple.", ["red, shiny apple"]),  # commas stay inside a phrase
        (["Apple", "single banana."], ["apple", "single banana"]),
    ],
)
def test_parse_text_prompt(text: str | list[str], phrases: list[str]) -> None:
    assert parse_text_prompt(text) == phrases


@pytest.mark.parametrize(
    ("text", "error"),
    [
        ("", "empty"),
        ("   ", "empty"),
        (".", "phrase 1 is empty"),
        ("apple..banana.", "phrase 2 is empty"),
        (". apple.", "phrase 1 is empty"),
        ("apple? banana.", "'\\?'"),
        ("apple. !!.", "no letters"),
        ([], "empty list"),
        (["apple. banana"], "several phrases"),
    ],
)
def test_parse_text_prompt_errors(text: str | list[str], error: str) -> None:
    with pytest.raises(ValueError, match=error):
        parse_text_prompt(text)


def test_parse_text_prompt_rejects_non_text() -> None:
    with pytest.raises(TypeError, match="must be a str"):
        parse_text_prompt(42)  # type: ignore[arg-type]


def test_format_round_trips() -> None:
    phrases = ["apple", "single banana"]
    assert format_text_prompt(phrases) == "apple. single banana."
    assert parse_text_prompt(format_text_prompt(phrases)) == phrases


# --- Detections and box helpers ------------------------------------------------------------------------


def test_detections_filter_like_numpy() -> None:
    d = Detections([[0, 0, 10, 10], [5, 5, 20, 20], [0, 0, 4, 4]], [0.9, 0.2, 0.5], ["a", "b", "a"])
    assert len(d) == 3
    high = d[d.scores > 0.4]
    assert high.phrases == ["a", "a"] and high.scores.tolist() == [0.9, 0.5]
    assert d[1].phrases == ["b"] and d[1].boxes.shape == (1, 4)
    assert d[[2, 0]].scores.tolist() == [0.5, 0.9]
    assert d[1:].phrases == ["b", "a"]
    assert d.of_phrase("a").boxes.tolist() == [[0, 0, 10, 10], [0, 0, 4, 4]]
    assert d.sorted().scores.tolist() == [0.9, 0.5, 0.2]
    assert d.areas.tolist() == [100, 225, 16]
    assert len(Detections.empty()) == 0 and Detections.empty().boxes.shape == (0, 4)
    assert len(Detections.concatenate([d, d[:1]])) == 4
    with pytest.raises(ValueError, match="same length"):
        Detections([[0, 0, 1, 1]], [0.5, 0.6], ["a", "b"])


def test_box_iou_and_nms() -> None:
    a = np.array([[0, 0, 10, 10]])
    b = np.array([[5, 0, 15, 10], [20, 20, 30, 30], [0, 0, 10, 10], [3, 3, 3, 8]])
    np.testing.assert_allclose(box_iou(a, b), [[50 / 150, 0.0, 1.0, 0.0]])
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [20, 0, 30, 10], [0, 0, 10, 9]])
    keep = nms(boxes, np.array([0.5, 0.9, 0.7, 0.1]), iou_threshold=0.5)
    assert keep.tolist() == [1, 2]  # box 0 and 3 overlap box 1 (IoU 0.82, 0.74)


def test_registry_builds_oracle_and_protocol() -> None:
    det = make_detector("oracle", min_visible_px=5)
    assert isinstance(det, OracleDetector) and isinstance(det, Detector)
    assert det.config.min_visible_px == 5


# --- oracle ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("phrase", "label", "match"),
    [
        ("banana", "single banana", True),
        ("banana", "banana bunch", True),
        ("single banana", "single banana", True),
        ("single banana", "banana bunch", False),
        ("apple", "green apple", True),
        ("apple", "pineapple", False),  # whole words only
        ("Apple", "APPLE", True),
        ("banana single", "single banana", True),  # every word, in any order
        ("apple", "apples", False),
    ],
)
def test_phrase_matches_label(phrase: str, label: str, match: bool) -> None:
    assert phrase_matches_label(phrase, label) is match


CAM = StereoCamera.from_fov(80, 60, 60.0, 0.063)


def _gt_frame() -> StereoFrame:
    masks = np.zeros((60, 80), np.uint16)
    masks[5:15, 5:25] = 3  # single banana
    masks[30:50, 40:70] = 4  # banana bunch
    masks[20:28, 10:20] = 7  # apple
    masks[0:3, 77:80] = 8  # apple sliver at the border: 9 px
    img = np.zeros((60, 80, 3), np.uint8)
    labels = {3: "single banana", 4: "banana bunch", 7: "apple", 8: "apple", 9: "apple"}  # 9: not visible
    return StereoFrame(img, img, CAM, gt=GroundTruth(masks=masks, labels=labels))


def test_oracle_boxes_follow_the_matching_rule() -> None:
    frame = _gt_frame()
    det = OracleDetector(min_visible_px=10)
    bananas = det.detect(frame.left, "banana.", frame=frame)
    assert bananas.phrases == ["banana", "banana"]
    assert bananas.boxes.tolist() == [[5, 5, 25, 15], [40, 30, 70, 50]]  # exclusive ends, like masks
    assert np.all(bananas.scores == 1.0)
    single = det.detect(frame.left, "single banana.", frame=frame)
    assert single.boxes.tolist() == [[5, 5, 25, 15]]
    # Each object once, under its most specific phrase.
    both = det.detect(frame.left, "banana. single banana. apple.", frame=frame)
    assert sorted(zip(both.phrases, both.boxes[:, 0].tolist(), strict=True)) == [
        ("apple", 10.0),
        ("banana", 40.0),
        ("single banana", 5.0),
    ]
    # min_visible_px: the 9-px sliver counts only when the limit allows it; invisible objects never.
    assert len(det.detect(frame.left, "apple.", frame=frame)) == 1
    assert len(OracleDetector(min_visible_px=1).detect(frame.left, "apple.", frame=frame)) == 2
    assert len(det.detect(frame.left, "cup.", frame=frame)) == 0


def test_oracle_needs_ground_truth() -> None:
    img = np.zeros((60, 80, 3), np.uint8)
    with pytest.raises(ValueError, match="needs ground truth"):
        OracleDetector().detect(img, "apple.")
    with pytest.raises(ValueError, match="needs ground truth"):
        OracleDetector().detect(img, "apple.", frame=StereoFrame(img, img, CAM))
