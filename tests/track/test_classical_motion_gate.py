"""ClassicalTracker re-identification gated by the 3-D tracks (``motion_gate``): a lost object is searched
for where its Kalman track puts it now, not around where it was last seen."""

from __future__ import annotations

import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.eval import iou
from stereotrack.motion_gate import MotionGate
from stereotrack.track.classical import ClassicalTracker
from stereotrack.track3d import Tracker3D

W, H, R_PX = 320, 240, 20
CAM = StereoCamera(320.0, 320.0, (W - 1) / 2, (H - 1) / 2, 0.06, W, H)
TABLE_Z, DISC_Z, FPS = 0.6, 0.55, 30.0
START, STEP = 60, 12  # px, px per frame (12 px at 0.55 m: 2 cm per frame, 62 cm/s)
SEEN, HIDDEN = range(4), range(4, 9)  # then frame 9: back, 6 steps on from where it was lost


def _texture(rng: np.random.Generator, base: tuple[int, int, int]) -> np.ndarray:
    import cv2

    noise = cv2.GaussianBlur(rng.normal(0, 1, (H, W, 3)).astype(np.float32), (0, 0), 2.0)
    return np.clip(np.asarray(base, np.float32) + 18 * noise / noise.std(), 0, 255).astype(np.uint8)


def _frame(discs_x: list[int], dim_first: float = 1.0) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Image, depth and masks of identical red discs at ``discs_x`` (row H/2) over a grey-green table; the
    first one's colours scaled by ``dim_first`` (it came back into a shadow)."""
    rng = np.random.default_rng(0)
    img, fg = _texture(rng, (90, 110, 90)), _texture(rng, (200, 50, 40))
    depth = np.full((H, W), TABLE_Z, np.float32)
    yy, xx = np.mgrid[0:H, 0:W]
    masks = []
    for j, x in enumerate(discs_x):
        m = (xx - x) ** 2 + (yy - H // 2) ** 2 <= R_PX**2
        disc = np.roll(fg, x - START, axis=1)[m]  # the same disc: texture moves with it
        img[m] = (disc * (dim_first if j == 0 else 1.0)).astype(np.uint8)
        depth[m] = DISC_Z
        masks.append(m)
    return img, depth, masks


def _centre(x: float) -> np.ndarray:
    return np.array([(x - CAM.cx) * DISC_Z / CAM.fx, (H // 2 - CAM.cy) * DISC_Z / CAM.fy, DISC_Z])


def _run(tracks_offset_m: float | None) -> tuple[bool, np.ndarray, list[np.ndarray]]:
    """Track the disc, hide it, show it again beside a twin at its last-seen place; the 3-D track is fed
    the disc's true centres shifted by ``tracks_offset_m`` in x (None: no motion gate). Returns (present,
    mask) of the last frame and the last frame's GT masks (true disc, twin)."""
    tr = ClassicalTracker(CAM)
    tracks = Tracker3D(CAM)
    for k in range(10):
        t = k / FPS
        x = START + STEP * k
        discs = [x] if k in SEEN else [] if k in HIDDEN else [x, START + STEP * SEEN[-1]]
        img, depth, masks = _frame(discs, 0.85 if k == 9 else 1.0)  # the twin looks more like it
        if k == 0:
            tr.add_object(1, mask=masks[0])
        if tracks_offset_m is not None:
            tr.motion_gate = MotionGate(tracks, t)
        out = tr.step(img, depth)
        if tracks_offset_m is not None:  # what the pipeline's 3-D stage does after the tracker
            seen = k in SEEN
            tracks.update(
                t, np.array([1]), (_centre(x) + np.array([tracks_offset_m, 0, 0]))[None], np.array([seen])
            )
        if k in HIDDEN:
            assert not out.present[0], f"frame {k}: hallucinated a hidden disc"
    return bool(out.present[0]), out.masks[0], masks


def test_reidentified_where_the_3d_track_predicts_not_at_the_last_seen_place() -> None:
    present, mask, (true, twin) = _run(0.0)
    assert present and iou(mask, true) > 0.8 and not (mask & twin).any()
    present, mask, (true, twin) = _run(None)  # the fixed search around the last-seen place takes the twin
    assert present and iou(mask, twin) > 0.8


def test_a_candidate_away_from_the_3d_prediction_is_not_taken() -> None:
    # The track says the disc went 30 cm to the right: neither disc is it.
    present, mask, _ = _run(0.3)
    assert not present and not mask.any()
