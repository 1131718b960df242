"""FrameResult: validated on construction, indexable like Detections."""

from __future__ import annotations

import numpy as np
import pytest

from stereotrack.camera import StereoCamera
from stereotrack.frame import FrameResult, StereoFrame, mask_box


def _result(n: int = 3) -> FrameResult:
    masks = np.zeros((n, 20, 30), bool)
    for i in range(n):
        masks[i, 2 + i : 6 + i, 3 * i : 3 * i + 5] = True
    return FrameResult(
        7,
        0.5,
        ids=np.arange(1, n + 1),
        labels=[f"o{i}" for i in range(n)],
        masks=masks,
        scores=np.linspace(0.2, 0.9, n),
        present=np.array([True, False, True][:n]),
        centroids_m=np.arange(3 * n, dtype=float).reshape(n, 3),
        depth=np.ones((20, 30), np.float32),
    )


def test_indexing_selects_rows() -> None:
    r = _result()
    sub = r[r.present]
    assert sub.ids.tolist() == [1, 3] and sub.labels == ["o0", "o2"]
    np.testing.assert_array_equal(sub.masks, r.masks[[0, 2]])
    np.testing.assert_array_equal(sub.centroids_m, r.centroids_m[[0, 2]])
    assert sub.depth is r.depth and sub.index == 7
    assert r[1].ids.tolist() == [2] and r[1:].labels == ["o1", "o2"] and len(r[[]]) == 0
    assert [o.id for o in sub.objects()] == [1, 3]


def test_inconsistent_shapes_are_refused() -> None:
    r = _result()
    with pytest.raises(ValueError, match="2 labels for 3 ids"):
        FrameResult(0, 0.0, ids=r.ids, labels=["a", "b"])
    with pytest.raises(ValueError, match=r"masks must be \(N=3, H, W\) bool"):
        FrameResult(0, 0.0, ids=r.ids, masks=r.masks[:2])
    with pytest.raises(ValueError, match=r"centroids_m is \(3, 2\), expected \(3, 3\)"):
        FrameResult(0, 0.0, ids=r.ids, centroids_m=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="depth is"):
        FrameResult(0, 0.0, ids=r.ids, masks=r.masks, depth=np.zeros((5, 5)))
    assert FrameResult(0, 0.0, ids=r.ids).labels == ["", "", ""]  # labels may be left out


def test_mask_box_is_pixel_edges() -> None:
    m = np.zeros((10, 10), bool)
    m[2:5, 3:8] = True
    np.testing.assert_array_equal(mask_box(m), [3, 2, 8, 5])
    assert mask_box(np.zeros((4, 4), bool)) is None
    r = _result()
    for row, box in enumerate(r.bboxes_xyxy()):
        np.testing.assert_array_equal(box, mask_box(r.masks[row]))


def test_a_pose_that_is_not_a_finite_4x4_is_refused_when_the_frame_is_built() -> None:
    # Before, a 3x3 pose built a frame and failed frames later with an IndexError in the 3-D stage.
    cam = StereoCamera(fx=100.0, fy=100.0, cx=16.0, cy=12.0, baseline_m=0.06, width=32, height=24)
    img = np.zeros((24, 32, 3), np.uint8)
    good = np.eye(4)
    assert StereoFrame(img, img, cam, pose=good).pose is good
    bad_nan = np.eye(4)
    bad_nan[0, 3] = np.nan
    for bad in (np.eye(3), np.eye(4)[:3], bad_nan, np.array([["a"] * 4] * 4)):
        with pytest.raises(ValueError, match=r"StereoFrame 7: pose is .* expected a 4x4 T_world_cam"):
            StereoFrame(img, img, cam, index=7, pose=bad)
