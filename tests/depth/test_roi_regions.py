"""sgbm-roi's planning functions against hand-computed boxes and bands."""

from __future__ import annotations

import numpy as np

from stereotrack.depth.roi_regions import (
    ObjectTrack,
    Region,
    merge_regions,
    plan_regions,
    predict,
    region_of,
    widen,
)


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


def _region_cost(r: Region, context: int, pixel_cost: float) -> float:
    # the cost model as its docstring states it: crop with context on every side x (band + per-pixel work)
    return (r.x1 - r.x0 + 2 * context) * (r.y1 - r.y0 + 2 * context) * (r.count + pixel_cost)


def _check_plan(boxes: list[Region], plan: list[Region]) -> None:
    """Every box pixel lies in exactly one planned region, and that region's band holds the box's band."""
    w = max(b.x1 for b in boxes) + 1
    h = max(b.y1 for b in boxes) + 1
    hits = np.zeros((h, w), int)
    for r in plan:
        hits[r.y0 : r.y1, r.x0 : r.x1] += 1
        assert r.count % 16 == 0 and r.count >= 16
        for b in boxes:
            if b.x0 < r.x1 and r.x0 < b.x1 and b.y0 < r.y1 and r.y0 < b.y1:  # the region holds part of b
                assert r.low <= b.low and b.top <= r.low + r.count - 1, (r, b)
                assert set(b.obj_ids) <= set(r.obj_ids)
    for b in boxes:
        assert (hits[b.y0 : b.y1, b.x0 : b.x1] == 1).all()
    assert hits.max() == 1  # disjoint: no pixel is matched twice


def test_plan_cuts_stacked_boxes_of_different_bands_into_strips() -> None:
    a = Region(0, 0, 100, 60, 10, 16, (1,), 20)  # needs 10..20
    b = Region(0, 50, 100, 110, 60, 16, (2,), 70)  # needs 60..70; rows 50..59 shared
    plan = plan_regions([a, b], gap=8, context=4, pixel_cost=40.0)
    # cost model by hand: merge_regions' rectangle over 10..89 (80 disparities): 108*118*120 = 1529280;
    # three strips (rows 0-50 band 10+16, 50-60 band 10+64, 60-110 band 60+16): 350784+202176+350784
    assert plan == [
        Region(0, 0, 100, 50, 10, 16, (1,), 20),
        Region(0, 50, 100, 60, 10, 64, (1, 2), 70),
        Region(0, 60, 100, 110, 60, 16, (2,), 70),
    ]
    _check_plan([a, b], plan)
    assert sum(_region_cost(r, 4, 40.0) for r in plan) == 903744 < 1529280
    assert _region_cost(merge_regions([a, b], gap=8)[0], 4, 40.0) == 1529280
    # a 41 % saving is below a 50 % threshold: merge_regions' rectangle, unchanged
    assert plan_regions([a, b], gap=8, context=4, pixel_cost=40.0, min_saving=0.5) == merge_regions([a, b], 8)


def test_plan_keeps_one_rectangle_when_the_bands_agree_and_cuts_columns_too() -> None:
    a = Region(0, 0, 100, 100, 30, 32, (1,), 50)
    b = Region(40, 10, 140, 110, 30, 32, (2,), 50)
    plan = plan_regions([a, b], gap=8, context=24, pixel_cost=40.0)
    assert plan == [Region(0, 0, 140, 110, 30, 32, (1, 2))]  # merge_regions' rectangle and band
    # side by side with different bands: the cut runs between columns
    c = Region(0, 0, 100, 100, 10, 16, (1,), 20)
    d = Region(90, 0, 200, 100, 80, 16, (2,), 90)
    plan = plan_regions([c, d], gap=8, context=4, pixel_cost=40.0)
    assert [(r.x0, r.x1) for r in plan] == [(0, 90), (90, 100), (100, 200)]
    assert all((r.y0, r.y1) == (0, 100) for r in plan)
    _check_plan([c, d], plan)


def test_plan_covers_random_boxes_once_with_their_bands_and_never_costs_more_than_merging() -> None:
    rng = np.random.default_rng(7)
    for _ in range(1000):
        boxes = []
        for k in range(int(rng.integers(1, 7))):
            x0, y0 = (int(v) for v in rng.integers(0, 400, 2))
            w, h = (int(v) for v in rng.integers(10, 120, 2))
            lo = int(rng.integers(0, 150))
            top = lo + int(rng.integers(0, 60))
            boxes.append(
                Region(x0, y0, x0 + w, y0 + h, lo, max(16, -(-(top - lo + 1) // 16) * 16), (k,), top)
            )
        plan = plan_regions(boxes, gap=10, context=24, pixel_cost=40.0)
        _check_plan(boxes, plan)
        merged = merge_regions(boxes, gap=10)
        assert sum(_region_cost(r, 24, 40.0) for r in plan) <= sum(_region_cost(r, 24, 40.0) for r in merged)
