"""sgbm-roi's planning functions against hand-computed boxes and bands."""

from __future__ import annotations

from stereotrack.depth.roi_regions import ObjectTrack, Region, merge_regions, predict, region_of, widen


def test_predict_moves_the_box_by_the_last_velocity_and_keeps_the_last_box() -> None:
    obj = ObjectTrack(
        box=(110.0, 50.0, 130.0, 70.0), previous_box=(100.0, 50.0, 120.0, 70.0), band=(20.0, 30.0)
    )
    box, band = predict(obj, (0.0, 127.0), margin_frac=0.0, margin_px=2.0, band_margin_px=4.0)
    # moved +10 px in x: centre 130, 20 px wide -> 120..140, unioned with the last box 110..130,
    # then the margin: 2 px + half the speed (5 px); y did not move: 2 px margin only
    assert box == (110.0 - 7.0, 48.0, 140.0 + 7.0, 72.0)
    assert band == (16.0, 34.0)  # no depth change: the last band plus 4 px on both sides


def test_region_of_clips_to_the_image_and_rounds_the_band_up_to_16() -> None:
    r = region_of((-5.2, 3.5, 700.1, 40.0), (20.0, 30.0), (1,), (640, 480), 0, 127)
    assert (r.x0, r.y0, r.x1, r.y1) == (0, 3, 640, 40)
    assert (r.low, r.count) == (20, 16)
    top = region_of((0, 0, 10, 10), (120.0, 140.0), (1,), (640, 480), 0, 127)
    assert top.low + top.count - 1 == 127 and top.count == 16  # shifted down to fit the matcher's range


def test_merge_joins_near_boxes_with_the_union_band_and_keeps_far_ones() -> None:
    a, b = Region(0, 0, 10, 10, 0, 16, (1,)), Region(14, 0, 20, 10, 32, 16, (2,))
    far = Region(100, 100, 110, 110, 0, 16, (3,))
    out = merge_regions([a, b, far], gap=5)
    assert out == [Region(0, 0, 20, 10, 0, 48, (1, 2)), far]
    assert merge_regions([a, b], gap=0) == [a, b]


def test_widen_doubles_the_clipped_side_and_falls_back_to_the_full_range() -> None:
    r = Region(0, 0, 10, 10, 32, 16, (1,))
    assert (widen(r, -1, False, 0, 127).low, widen(r, -1, False, 0, 127).count) == (16, 32)
    assert (widen(r, 1, False, 0, 127).low, widen(r, 1, False, 0, 127).count) == (32, 32)
    both = widen(r, 2, False, 0, 127)
    assert (both.low, both.count) == (16, 48)
    full = widen(r, 1, True, 0, 127)
    assert (full.low, full.count, full.obj_ids) == (0, 128, (1,))
