"""The annotated frame: crisp labels (outline = the fill's own raster, dilated), no overlapping labels,
a depth panel whose colour range follows the scene."""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from stereotrack.sinks.overlay import RangeSmoother, draw_text, place_labels, text_size


def _ghost_pixels(img: np.ndarray, colour: tuple[int, int, int], radius: int) -> int:
    """Dark outline pixels farther than ``radius`` px from any fill pixel: a ghosted second glyph."""
    fill = (np.abs(img.astype(int) - np.asarray(colour)).sum(-1) < 60).astype(np.uint8)
    dark = img.sum(-1) < 60
    near = cv2.dilate(fill, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 3, 2 * radius + 3)))
    return int((dark & (near == 0)).sum())


def test_label_outline_hugs_its_text() -> None:
    scale = 0.6
    img = np.full((60, 420, 3), 128, np.uint8)
    colour = (230, 159, 0)
    draw_text(img, "(+0.126,+0.014,0.413) z 0.414 m", (5, 40), colour, scale)
    pad = max(1, round(scale * 2))
    assert (np.abs(img.astype(int) - colour).sum(-1) < 60).sum() > 200  # the text is there
    assert _ghost_pixels(img, colour, pad) == 0
    w, _h, _base = text_size("(+0.126,+0.014,0.413) z 0.414 m", scale)
    dark_cols = np.where((img.sum(-1) < 60).any(0))[0]
    assert dark_cols.min() >= 5 and dark_cols.max() < 5 + w  # drawn inside its measured box


def test_label_clipped_at_image_edges() -> None:
    img = np.full((30, 40, 3), 128, np.uint8)
    draw_text(img, "1 apple", (-10, 5), (255, 255, 255), 0.5)  # partly outside: no error
    draw_text(img, "1 apple", (100, 100), (255, 255, 255), 0.5)  # fully outside: nothing drawn
    assert img.shape == (30, 40, 3)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 300), st.integers(0, 200), st.integers(5, 60), st.integers(5, 60)),
        min_size=1,
        max_size=6,
    )
)
def test_labels_never_overlap_and_stay_inside(objs: list[tuple[int, int, int, int]]) -> None:
    width, height = 640, 360
    anchors = [(x, y, min(width, x + bw), min(height, y + bh)) for x, y, bw, bh in objs]
    sizes = [(120, 45)] * len(anchors)  # three lines of text at the default scale
    boxes = place_labels(anchors, sizes, width, height)
    for i, a in enumerate(boxes):
        assert a[0] >= 0 and a[2] <= width and a[1] >= 0 and a[3] <= height
        assert (a[2] - a[0], a[3] - a[1]) == sizes[i]
        for b in boxes[i + 1 :]:
            assert not (a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]), (a, b)


def test_depth_range_follows_a_scene_that_approaches_fast() -> None:
    """The camera closes in from 0.85 m to 0.22 m in 6 frames (fruit-1 at --frames 6): the display range
    still covers each frame's 2nd-98th percentiles, so the panel never saturates into one colour."""
    rng = np.random.default_rng(0)
    smoother = RangeSmoother()
    for z in np.linspace(0.85, 0.22, 6):
        depth = (z + rng.uniform(0, 0.3 * z, (90, 160))).astype(np.float32)
        lo, hi = smoother.update(depth)
        p2, p98 = np.percentile(depth, [2, 98])
        assert lo <= p2 + 1e-6 and hi >= p98 - 1e-6
        assert ((depth < lo) | (depth > hi)).mean() <= 0.05
