"""Text prompting over whole sequences: oracle detector -> Prompter -> tracker -> FrameResult, in a loop.

The loop is the pipeline's (prompts before ``step``; the previous frame's result feeds the prompter).
Two trackers: a GT-replaying test double, which proves the prompting logic on its own, and the classical
CPU tracker, which shows it with a real tracker. Tracks are scored against GT by majority overlap.
"""

from __future__ import annotations

import numpy as np
import pytest

from stereotrack import FrameResult, GroundTruth, StereoCamera, StereoFrame
from stereotrack.detect import Prompt, Prompter, PrompterConfig, box_iou, make_detector, mask_box
from stereotrack.track.base import TrackOutput


class GtReplayTracker:
    """Test double that follows ground-truth instances.

    A box prompt binds the id to the GT instance whose box overlaps it most; ``step`` returns that
    instance's GT mask. With ``forget_when_hidden`` an object whose instance disappears is lost until it
    is re-prompted (a tracker without re-identification), so re-anchoring is needed to get it back.
    """

    def __init__(self, forget_when_hidden: bool = False) -> None:
        self.forget_when_hidden = forget_when_hidden
        self.bound: dict[int, int | None] = {}
        self.pending: dict[int, np.ndarray] = {}
        self.resets = 0

    def add_object(self, obj_id: int, *, box: np.ndarray) -> None:
        self.pending[obj_id] = np.asarray(box, dtype=np.float64)

    def reset(self) -> None:
        self.resets += 1
        self.bound.clear()

    def step(self, frame: StereoFrame) -> TrackOutput:
        assert frame.gt is not None and frame.gt.masks is not None
        gt = frame.gt.masks
        gt_ids = [int(i) for i in np.unique(gt) if i]
        gt_boxes = np.array([mask_box(gt == i) for i in gt_ids]).reshape(-1, 4)
        for obj_id, box in self.pending.items():
            iou = box_iou(box, gt_boxes)[0]
            self.bound[obj_id] = gt_ids[int(iou.argmax())] if len(gt_ids) and iou.max() > 0 else None
        self.pending.clear()
        ids = sorted(self.bound)
        masks = np.zeros((len(ids), *gt.shape), dtype=bool)
        for row, obj_id in enumerate(ids):
            inst = self.bound[obj_id]
            if inst is not None:
                masks[row] = gt == inst
                if self.forget_when_hidden and not masks[row].any():
                    self.bound[obj_id] = None
        present = masks.reshape(len(ids), -1).any(axis=1)
        return TrackOutput(
            np.array(ids, dtype=np.int64), masks, present.astype(float), np.full(len(ids), np.nan), present
        )


def run(
    frames: list[StereoFrame], prompter: Prompter, tracker: object, step: object
) -> list[tuple[list[Prompt], FrameResult]]:
    """The pipeline's loop; returns (prompts issued before frame t, result of frame t) per frame."""
    history: list[tuple[list[Prompt], FrameResult]] = []
    previous: FrameResult | None = None
    labels: dict[int, str] = {}
    for frame in frames:
        prompts = prompter.prompts(frame, previous)
        for p in prompts:
            tracker.add_object(p.obj_id, box=p.box)  # type: ignore[attr-defined]
            labels[p.obj_id] = p.label
        out: TrackOutput = step(frame)  # type: ignore[operator]
        previous = FrameResult(
            frame.index,
            frame.timestamp,
            ids=out.ids,
            labels=[labels.get(int(i), "") for i in out.ids],
            masks=out.masks,
            present=out.present,
            frame=frame,
        )
        history.append((prompts, previous))
    return history


def gt_of_tracks(result: FrameResult) -> dict[int, int | None]:
    """Object id -> GT instance covering most of its mask (None: empty mask or mostly background)."""
    assert result.frame is not None and result.frame.gt is not None
    gt = result.frame.gt.masks
    out: dict[int, int | None] = {}
    for obj_id, m in zip(result.ids.tolist(), result.masks, strict=True):
        inst = None
        if m.any():
            vals, counts = np.unique(gt[m], return_counts=True)
            best = int(vals[counts.argmax()])
            inst = best if best and counts.max() > 0.5 * m.sum() else None
        out[obj_id] = inst
    return out


def check_no_duplicates(history: list[tuple[list[Prompt], FrameResult]]) -> None:
    """No GT instance is ever held by two ids, and no id ever switches to another instance."""
    held: dict[int, int] = {}
    for _, res in history:
        cur = {k: v for k, v in gt_of_tracks(res).items() if v is not None}
        assert len(set(cur.values())) == len(cur), f"frame {res.index}: two ids on one object: {cur}"
        for obj_id, inst in cur.items():
            assert held.setdefault(obj_id, inst) == inst, f"frame {res.index}: id {obj_id} jumped to {inst}"


# --- a hand-made GT sequence: late entry, occlusion, a distractor -------------------------------------

W, H = 160, 120
CAM = StereoCamera.from_fov(W, H, 120.0, 0.063)


def _disc(cx: float, cy: float, r: float) -> np.ndarray:
    yy, xx = np.mgrid[:H, :W]
    return (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r


def handmade_sequence(n: int = 20) -> list[StereoFrame]:
    """Apple 1 static; apple 2 hidden in frames 6-10; a banana bunch; apple 3 slides in from the right at frame 8."""
    labels = {1: "apple", 2: "apple", 3: "apple", 4: "banana bunch"}
    frames = []
    for t in range(n):
        masks = np.zeros((H, W), np.uint16)
        masks[_disc(60, 80, 14)] = 4  # bunch (drawn first: apples in front)
        masks[_disc(30, 30, 12)] = 1
        if not 6 <= t <= 10:
            masks[_disc(70 + t, 35, 12)] = 2
        if t >= 8:
            masks[_disc(W + 10 - 6 * (t - 8), 60, 12)] = 3
        img = np.zeros((H, W, 3), np.uint8)
        frames.append(StereoFrame(img, img, CAM, index=t, gt=GroundTruth(masks=masks, labels=labels)))
    return frames


class RecordingDetector:
    """Wraps a detector and records the frames it ran on."""

    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.frames: list[int] = []

    def detect(self, rgb: np.ndarray, text: object, frame: StereoFrame | None = None) -> object:
        assert frame is not None
        self.frames.append(frame.index)
        return self.inner.detect(rgb, text, frame=frame)  # type: ignore[attr-defined]


def test_handmade_sequence_late_apple_added_hidden_apple_reanchored() -> None:
    frames = handmade_sequence()
    tracker = GtReplayTracker(forget_when_hidden=True)
    det = RecordingDetector(make_detector("oracle", min_visible_px=50))
    prompter = Prompter(det, "apple.", PrompterConfig(redetect_every=5, lost_after=2))
    history = run(frames, prompter, tracker, tracker.step)

    prompts = [(res.index, p.obj_id, p.kind) for ps, res in history for p in ps]
    by_id = gt_of_tracks(history[-1][1])
    assert sorted(v for v in by_id.values() if v) == [1, 2, 3]  # every apple tracked at the end
    assert 4 not in {v for _, r in history for v in gt_of_tracks(r).values()}  # bunch never
    check_no_duplicates(history)
    assert prompter.objects == {i: "apple" for i in by_id} and len(by_id) == 3
    assert tracker.resets == 0
    # Detector runs: start-up at 0, periodic at 5, "lost" at 8 (apple 2 empty in frames 6 and 7), then
    # periodic again 5 frames after the last run.
    assert det.frames == [0, 5, 8, 13, 18]
    hidden_id = next(k for k, v in gt_of_tracks(history[0][1]).items() if v == 2)
    assert [(f, k) for f, i, k in prompts if i == hidden_id] == [(0, "new"), (13, "reanchor")]
    assert [(f, k) for f, i, k in prompts if f > 0 and k == "new"] == [(13, "new")]  # apple 3


def test_handmade_sequence_without_redetection_misses_the_late_apple() -> None:
    """The thesis behaviour (detect at start-up only) for contrast: the same test conditions fail."""
    frames = handmade_sequence()
    tracker = GtReplayTracker(forget_when_hidden=True)
    prompter = Prompter(
        make_detector("oracle", min_visible_px=50), "apple.", PrompterConfig(redetect_every=0, lost_after=0)
    )
    history = run(frames, prompter, tracker, tracker.step)
    assert sorted(v for v in gt_of_tracks(history[-1][1]).values() if v) == [
        1
    ]  # apple 2 lost, apple 3 never found


# --- synthetic scenes ---------------------------------------------------------------------------------

FRUIT3_FRAMES = 12


@pytest.fixture(scope="module")
def fruit3() -> list[StereoFrame]:
    synthetic = pytest.importorskip(
        "stereotrack.sources.synthetic",
        reason="synthetic scenes (stereotrack.sources.synthetic) not available",
    )
    if not hasattr(synthetic, "SyntheticSource"):
        pytest.skip("stereotrack.sources.synthetic has no SyntheticSource yet")
    pytest.importorskip("pybullet", reason="synthetic scenes need pybullet")
    return list(synthetic.SyntheticSource.from_spec("fruit-3", frames=FRUIT3_FRAMES, resolution=(640, 360)))


@pytest.fixture(scope="module")
def fruit2() -> list[StereoFrame]:
    synthetic = pytest.importorskip("stereotrack.sources.synthetic", reason="synthetic scenes not available")
    if not hasattr(synthetic, "SyntheticSource"):
        pytest.skip("stereotrack.sources.synthetic has no SyntheticSource yet")
    pytest.importorskip("pybullet", reason="synthetic scenes need pybullet")
    return list(synthetic.SyntheticSource.from_spec("fruit-2", frames=4, resolution=(640, 360)))


def _classical_step(frames: list[StereoFrame]) -> tuple[object, object]:
    classical = pytest.importorskip(
        "stereotrack.track.classical",
        reason="the classical CPU tracker (stereotrack.track.classical) is not available",
    )
    tracker = classical.ClassicalTracker(frames[0].camera)
    return tracker, lambda f: tracker.step(f.left, f.depth)


def _ids_of_label(frames: list[StereoFrame], words: str) -> set[int]:
    gt = frames[-1].gt
    assert gt is not None
    return {i for i, label in gt.labels.items() if label == words}


def _check_fruit3(
    frames: list[StereoFrame], history: list[tuple[list[Prompt], FrameResult]], prompter: Prompter
) -> None:
    gt0 = frames[0].gt
    assert gt0 is not None and gt0.masks is not None
    apples = _ids_of_label(frames, "apple")
    late = {i for i in apples if not (gt0.masks == i).any()}
    (bunch,) = _ids_of_label(frames, "banana bunch")
    assert len(apples) == 4 and len(late) == 1  # scene facts the test relies on
    final = gt_of_tracks(history[-1][1])
    assert {v for v in final.values() if v} == apples, f"final tracks {final}"
    check_no_duplicates(history)
    assert len(prompter.objects) == len(apples)  # one id per apple, ever
    assert all(bunch not in gt_of_tracks(r).values() for _, r in history)
    kinds = [p.kind for ps, _ in history for p in ps]
    assert kinds.count("new") == 4
    # No reset: the objects found at start-up keep their ids and masks to the end.
    first_ids = {p.obj_id for p in history[0][0]}
    assert len(first_ids) == 3 and all(final[i] for i in first_ids)
    (late_id,) = {i for i, v in final.items() if v in late}
    assert late_id not in first_ids


def test_fruit3_oracle_apples_with_gt_replay_tracker(fruit3: list[StereoFrame]) -> None:
    tracker = GtReplayTracker()
    prompter = Prompter(make_detector("oracle"), "apple.", PrompterConfig(redetect_every=3, lost_after=2))
    history = run(fruit3, prompter, tracker, tracker.step)
    _check_fruit3(fruit3, history, prompter)


def test_fruit3_oracle_apples_with_classical_tracker(fruit3: list[StereoFrame]) -> None:
    tracker, step = _classical_step(fruit3)
    prompter = Prompter(make_detector("oracle"), "apple.", PrompterConfig(redetect_every=3, lost_after=2))
    history = run(fruit3, prompter, tracker, step)
    _check_fruit3(fruit3, history, prompter)


def _check_single_banana(frames: list[StereoFrame], history: list[tuple[list[Prompt], FrameResult]]) -> None:
    (single,) = _ids_of_label(frames, "single banana")
    for _, res in history:
        assert list(gt_of_tracks(res).values()) == [single], f"frame {res.index}: {gt_of_tracks(res)}"
    assert [(p.label, p.kind) for ps, _ in history for p in ps] == [("single banana", "new")]


def test_fruit2_single_banana_only(fruit2: list[StereoFrame]) -> None:
    tracker = GtReplayTracker()
    history = run(
        fruit2,
        Prompter(make_detector("oracle"), "single banana.", PrompterConfig(redetect_every=2)),
        tracker,
        tracker.step,
    )
    _check_single_banana(fruit2, history)
    # The rule matters: "banana." takes the bunch as well.
    tracker = GtReplayTracker()
    history = run(fruit2, Prompter(make_detector("oracle"), "banana."), tracker, tracker.step)
    assert len({v for v in gt_of_tracks(history[-1][1]).values() if v}) == 2


def test_fruit2_single_banana_with_classical_tracker(fruit2: list[StereoFrame]) -> None:
    tracker, step = _classical_step(fruit2)
    history = run(
        fruit2,
        Prompter(make_detector("oracle"), "single banana.", PrompterConfig(redetect_every=2)),
        tracker,
        step,
    )
    _check_single_banana(fruit2, history)
