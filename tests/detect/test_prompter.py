"""Prompter logic against a scripted detector and hand-built tracker states (FrameResults)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from stereotrack import FrameResult, StereoCamera, StereoFrame
from stereotrack.detect import Detections, Prompt, Prompter, PrompterConfig

W, H = 200, 100
CAM = StereoCamera.from_fov(W, H, 150.0, 0.063)
IMG = np.zeros((H, W, 3), np.uint8)
Box = tuple[int, int, int, int]


class ScriptedDetector:
    """Returns canned detections per frame index and records when it was called."""

    def __init__(self, script: dict[int, list[tuple[str, Box, float]]]) -> None:
        self.script = script
        self.calls: list[int] = []

    def detect(
        self, rgb: np.ndarray, text: str | Sequence[str], frame: StereoFrame | None = None
    ) -> Detections:
        assert frame is not None
        self.calls.append(frame.index)
        rows = self.script.get(frame.index, [])
        return Detections(
            np.array([r[1] for r in rows]).reshape(-1, 4), [r[2] for r in rows], [r[0] for r in rows]
        )


def frame(i: int) -> StereoFrame:
    return StereoFrame(IMG, IMG, CAM, index=i)


def state(i: int, objects: dict[int, Box | None]) -> FrameResult:
    """Tracker output for frame i: id -> box its mask fills, or None when the object is absent."""
    masks = np.zeros((len(objects), H, W), dtype=bool)
    for row, box in enumerate(objects.values()):
        if box is not None:
            x0, y0, x1, y1 = box
            masks[row, y0:y1, x0:x1] = True
    return FrameResult(
        i,
        i / 30,
        ids=np.array(list(objects), dtype=np.int64),
        labels=["?"] * len(objects),
        masks=masks,
        present=np.array([b is not None for b in objects.values()]),
    )


def summary(prompts: list[Prompt]) -> list[tuple[int, str, str]]:
    return [(p.obj_id, p.label, p.kind) for p in prompts]


A1, A2, A3 = (10, 10, 40, 40), (60, 10, 90, 40), (150, 50, 190, 90)


def test_startup_detects_every_frame_until_found_then_only_periodically() -> None:
    det = ScriptedDetector({3: [("apple", A1, 0.9), ("apple", A2, 0.8)], 5: [("apple", A1, 0.9)]})
    p = Prompter(det, "apple.", PrompterConfig(redetect_every=4, lost_after=0))
    prev = None
    for i in range(3):
        assert p.prompts(frame(i), prev) == []
        assert not p.started
    out = p.prompts(frame(3), prev)
    assert summary(out) == [(1, "apple", "new"), (2, "apple", "new")]
    np.testing.assert_array_equal(out[0].box, A1)
    assert p.started and p.objects == {1: "apple", 2: "apple"}
    assert p.last_round is not None and p.last_round.reason == "startup" and p.last_round.frame_index == 3
    for i in range(4, 9):
        assert p.prompts(frame(i), state(i - 1, {1: A1, 2: A2})) == []
    assert det.calls == [0, 1, 2, 3, 7]  # every frame at start-up, then every 4th frame
    assert p.last_round.reason == "periodic"


def test_new_object_mid_stream_keeps_the_others() -> None:
    shifted = (12, 11, 42, 41)  # tracked A1 moved a little: IoU 0.85 -> same object
    det = ScriptedDetector({0: [("apple", A1, 0.9)], 3: [("apple", shifted, 0.95), ("apple", A3, 0.7)]})
    p = Prompter(det, "apple.", PrompterConfig(redetect_every=3, lost_after=0))
    assert summary(p.prompts(frame(0), None)) == [(1, "apple", "new")]
    for i in (1, 2):
        assert p.prompts(frame(i), state(i - 1, {1: A1})) == []
    out = p.prompts(frame(3), state(2, {1: A1}))
    # Only the untracked apple is prompted; object 1 gets no prompt at all (no reset, no re-prompt).
    assert summary(out) == [(2, "apple", "new")]
    np.testing.assert_array_equal(out[0].box, A3)
    assert p.last_round is not None and p.last_round.skipped == {"tracked": 1}


def test_overlap_threshold_decides_new_or_tracked() -> None:
    # Against tracked A1 = (10,10,40,40): (25,10,55,40) has IoU 1/3, (30,10,60,40) has IoU 0.2.
    det = ScriptedDetector(
        {
            0: [("apple", A1, 0.9)],
            1: [("apple", (25, 10, 55, 40), 0.9)],
            2: [("apple", (30, 10, 60, 40), 0.9)],
        }
    )
    p = Prompter(det, "apple.", PrompterConfig(redetect_every=1, lost_after=0, new_object_iou=0.3))
    p.prompts(frame(0), None)
    assert p.prompts(frame(1), state(0, {1: A1})) == []
    assert summary(p.prompts(frame(2), state(1, {1: A1}))) == [(2, "apple", "new")]


def test_lost_object_triggers_detection_and_is_reanchored_not_duplicated() -> None:
    back = (14, 12, 44, 42)  # reappears near where it was last seen
    det = ScriptedDetector(
        {0: [("apple", A1, 0.9), ("apple", A2, 0.9)], 13: [("apple", back, 0.3), ("apple", A2, 0.9)]}
    )
    p = Prompter(det, "apple.", PrompterConfig(redetect_every=10, lost_after=2, new_object_score=0.5))
    p.prompts(frame(0), None)
    both, one_gone = {1: A1, 2: A2}, {1: None, 2: A2}
    assert p.prompts(frame(1), state(0, both)) == []
    assert p.prompts(frame(2), state(1, one_gone)) == []  # absent for 1 frame: no trigger yet
    assert p.prompts(frame(3), state(2, one_gone)) == []  # absent for 2: detector runs now, finds nothing
    assert det.calls == [0, 3] and p.last_round is not None and p.last_round.reason == "lost"
    assert p.lost_ids == [1]
    for i in range(4, 13):  # one trigger per loss; the next run is the periodic one, 10 frames on
        p.prompts(frame(i), state(i - 1, one_gone))
    assert det.calls == [0, 3]
    out = p.prompts(frame(13), state(12, one_gone))
    assert det.calls == [0, 3, 13] and p.last_round.reason == "periodic"
    # Re-anchoring takes a score below new_object_score (it only corrects an object we have); A2 is tracked.
    assert summary(out) == [(1, "apple", "reanchor")]
    np.testing.assert_array_equal(out[0].box, back)
    assert p.objects == {1: "apple", 2: "apple"}
    assert p.prompts(frame(14), state(13, {1: back, 2: A2})) == []
    assert p.lost_ids == []
    # The trigger re-arms once the object was seen again.
    p.prompts(frame(15), state(14, one_gone))
    p.prompts(frame(16), state(15, one_gone))
    assert det.calls == [0, 3, 13, 16]


def test_far_detection_while_lost_is_a_new_object() -> None:
    far = (160, 60, 190, 90)  # beyond 0.25 * diagonal (56 px) from A1's last centre
    det = ScriptedDetector({0: [("apple", A1, 0.9)], 2: [("apple", far, 0.9)]})
    p = Prompter(det, "apple.", PrompterConfig(redetect_every=2, lost_after=0))
    p.prompts(frame(0), None)
    p.prompts(frame(1), state(0, {1: A1}))
    out = p.prompts(frame(2), state(1, {1: None}))
    assert summary(out) == [(2, "apple", "new")]


def test_reanchor_picks_the_nearest_lost_object_of_the_same_phrase() -> None:
    det = ScriptedDetector(
        {
            0: [("apple", A1, 0.9), ("apple", A2, 0.9), ("cup", (100, 10, 130, 40), 0.9)],
            2: [("apple", (62, 12, 92, 42), 0.9), ("cup", (100, 60, 130, 90), 0.9)],
        }
    )
    p = Prompter(det, "apple. cup.", PrompterConfig(redetect_every=2, lost_after=0))
    assert summary(p.prompts(frame(0), None)) == [(1, "apple", "new"), (2, "apple", "new"), (3, "cup", "new")]
    p.prompts(frame(1), state(0, {1: A1, 2: A2, 3: (100, 10, 130, 40)}))
    out = p.prompts(frame(2), state(1, {1: None, 2: None, 3: None}))
    assert summary(out) == [(2, "apple", "reanchor"), (3, "cup", "reanchor")]


def test_duplicate_boxes_in_one_round_add_one_object_and_ids_are_never_reused() -> None:
    det = ScriptedDetector(
        {0: [("apple", A1, 0.9), ("apple", (11, 10, 41, 40), 0.8)], 1: [("apple", A3, 0.9)]}
    )
    p = Prompter(det, "apple.", PrompterConfig(redetect_every=1, lost_after=0))
    assert summary(p.prompts(frame(0), None)) == [(1, "apple", "new")]
    p.reset()  # e.g. the user reset tracking
    assert not p.started and p.objects == {}
    out = p.prompts(frame(1), None)
    assert summary(out) == [(2, "apple", "new")]  # id 1 is not handed out again


def test_ids_skip_objects_the_user_prompted() -> None:
    det = ScriptedDetector({1: [("apple", A1, 0.9), ("apple", A2, 0.9)]})
    p = Prompter(det, "apple.")
    # The tracker already has a user object with id 7 sitting on A1.
    out = p.prompts(frame(1), state(0, {7: A1}))
    assert summary(out) == [(8, "apple", "new")]
    np.testing.assert_array_equal(out[0].box, A2)


def test_cap_per_phrase_and_score_threshold() -> None:
    boxes = [(10 + 40 * k, 10, 40 + 40 * k, 40) for k in range(4)]
    det = ScriptedDetector(
        {
            0: [
                ("apple", boxes[0], 0.6),
                ("apple", boxes[1], 0.9),
                ("apple", boxes[2], 0.7),
                ("cup", boxes[3], 0.8),
            ],
            1: [("apple", A3, 0.95), ("cup", (150, 60, 180, 90), 0.2)],
        }
    )
    p = Prompter(
        det,
        "apple. cup.",
        PrompterConfig(redetect_every=1, lost_after=0, max_objects=2, new_object_score=0.3),
    )
    out = p.prompts(frame(0), None)
    # Best two apples by score; the cap does not limit the other phrase.
    assert summary(out) == [(1, "apple", "new"), (2, "cup", "new"), (3, "apple", "new")]
    assert [tuple(p.box) for p in out if p.label == "apple"] == [boxes[1], boxes[2]]
    tracked = state(0, {1: boxes[1], 2: boxes[3], 3: boxes[2]})
    assert p.prompts(frame(1), tracked) == []  # new apple capped; cup below new_object_score
    assert p.last_round is not None and p.last_round.skipped == {"cap": 1, "low_score": 1}


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="redetect_every"):
        PrompterConfig(redetect_every=-1)
    with pytest.raises(ValueError, match="new_object_iou"):
        PrompterConfig(new_object_iou=0.0)
    with pytest.raises(ValueError, match="max_objects"):
        PrompterConfig(max_objects=0)
    with pytest.raises(ValueError, match="empty"):
        Prompter(ScriptedDetector({}), "  ")


def test_startup_ends_when_the_text_is_found_even_if_already_tracked() -> None:
    det = ScriptedDetector({0: [("apple", A1, 0.2)], 1: [("apple", A1, 0.9)]})
    p = Prompter(det, "apple.", PrompterConfig(redetect_every=10, lost_after=0, new_object_score=0.5))
    user = {5: A1}  # the user already prompted this apple
    assert p.prompts(frame(0), state(0, user)) == [] and not p.started  # only a weak detection
    assert p.prompts(frame(1), state(0, user)) == [] and p.started  # found, and it is tracked already
    p.prompts(frame(2), state(1, user))
    assert det.calls == [0, 1]  # no more per-frame detection
