"""Box -> mask under several GrabCut contexts: the cut whose tight box fits the prompt wins."""

from __future__ import annotations

import cv2
import numpy as np

from stereotrack.eval import iou
from stereotrack.track.classical.box_init import box_iou, choose, segment_box_contexts, tightness


def test_box_iou_and_tightness_by_hand() -> None:
    assert box_iou((0, 0, 10, 10), (0, 0, 10, 10)) == 1.0
    assert box_iou((0, 0, 10, 10), (5, 0, 15, 10)) == 50 / 150
    assert box_iou((0, 0, 2, 2), (5, 5, 6, 6)) == 0.0
    m = np.zeros((20, 20), bool)
    m[2:8, 2:12] = True  # tight box (2, 2, 12, 8)
    assert tightness(m, (2, 2, 12, 8)) == 1.0
    assert tightness(m, (2, 2, 12, 14)) == 60 / 120
    assert tightness(np.zeros((4, 4), bool), (0, 0, 2, 2)) == 0.0


def test_choose_prefers_the_fitting_cut_then_the_smaller() -> None:
    box = (0, 0, 10, 10)
    part = np.zeros((12, 12), bool)
    part[0:5, 0:10] = True  # lost the lower half: falls short of the bottom side
    whole = np.zeros((12, 12), bool)
    whole[0:10, 3:7] = True
    whole[0, 0:10] = whole[9, 0:10] = True  # an I-beam reaching all four sides
    leaky = whole.copy()
    leaky[0:10, 0:10] = True  # same tight box, filled corners
    assert choose([part, whole], box, tie=0.05) == 1
    assert choose([leaky, whole, part], box, tie=0.05) == 1


def test_contexts_keep_the_best_fitting_cut_of_a_two_colour_object() -> None:
    # A two-colour object (red bottom, blue-ish top) in front of a blue strip near the box and green
    # farther out: the kept cut is at least as tight as every single-context cut, and it is the object.
    rng = np.random.default_rng(0)
    h, w = 200, 240
    img = np.zeros((h, w, 3), np.float32)
    img[:] = (40, 160, 60)
    img[40:160, 70:170] = (60, 60, 200)  # blue strip around the object
    obj = np.zeros((h, w), bool)
    obj[70:130, 100:140] = True
    top = obj.copy()
    top[100:, :] = False
    img[obj & ~top] = (200, 40, 40)
    img[top] = (70, 70, 190)  # blue-ish top, close to the strip
    img = np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)
    img = cv2.GaussianBlur(img, (3, 3), 0)
    box = (100, 70, 140, 130)
    cv2.setRNGSeed(0)
    m = segment_box_contexts(img, box, (0.15, 1.0), iterations=5)
    assert tightness(m, box) >= max(
        tightness(segment_box_contexts(img, box, (f,), iterations=5), box) for f in (0.15, 1.0)
    )
    assert iou(m, obj) > 0.8
