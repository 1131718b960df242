"""Object-focused SGBM against full-frame SGBMDepth: same depth inside the masks, far fewer pixels."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from stereotrack import StereoCamera, StereoFrame
from stereotrack.depth import SGBMConfig, SGBMDepth
from stereotrack.depth.sgbm_roi import SGBMRoiConfig, SGBMRoiDepth
from stereotrack.frame import FrameResult
from stereotrack.registry import create, names


def _result(index: int, ids: list[int], masks: np.ndarray, present: list[bool] | None = None) -> FrameResult:
    pres = np.asarray(present if present is not None else masks.any(axis=(1, 2)), bool)
    return FrameResult(index=index, timestamp=0.0, ids=np.asarray(ids, np.int64), masks=masks, present=pres)


@pytest.fixture(scope="module")
def fruit_frames() -> list[StereoFrame]:
    from stereotrack.sources.synthetic.source import SyntheticSource

    with SyntheticSource.from_spec("fruit-1", frames=12, resolution=(640, 360)) as src:
        return [src[i] for i in (0, 1, 2, 3)]


def _gt_masks(frame: StereoFrame) -> tuple[list[int], np.ndarray]:
    assert frame.gt is not None and frame.gt.masks is not None
    ids = [int(i) for i in np.unique(frame.gt.masks) if i != 0]
    return ids, np.stack([frame.gt.masks == i for i in ids])


def test_depth_inside_masks_matches_full_frame_sgbm(fruit_frames: list[StereoFrame]) -> None:
    """With the right view on every row (``right_row_step=1``) the crops match full-frame's depth in
    the masks within SGBM's cropping tolerance; the default (every other row) trades a little of that
    and keeps #16's guard: median depth error inside the GT masks within 0.5 mm of full-frame's."""
    cam = fruit_frames[0].camera
    full, roi = SGBMDepth(cam), SGBMRoiDepth(cam, config=SGBMRoiConfig(right_row_step=1))
    fast = SGBMRoiDepth(cam)
    assert fast.config.right_row_step == 2
    partial = 0
    for k, frame in enumerate(fruit_frames):
        z = roi.estimate(frame)
        zf = full.estimate(frame)
        z2 = fast.estimate(frame)
        ids, masks = _gt_masks(frame)
        assert len(ids) >= 3
        inside = masks.any(axis=0)
        if k == 0:
            assert roi.stats.full and roi.stats.reason == "first"
            np.testing.assert_array_equal(z, zf)  # the first frame is the full-frame pass itself
        else:
            assert not roi.stats.full
            partial += 1
            assert roi.stats.computed_fraction < 0.5
            assert roi.computed[inside].all()  # every GT mask pixel lies in a computed box
            assert np.isnan(z[~roi.computed]).all()  # outside the boxes: NaN
            both = np.isfinite(z) & np.isfinite(zf) & inside
            dr, df = cam.disparity_from_depth(z), cam.disparity_from_depth(zf)
            within_1px = np.mean(np.abs(dr[both] - df[both]) <= 1.0)
            valid_differs = np.mean(np.isfinite(z[inside]) != np.isfinite(zf[inside]))
            assert within_1px >= 0.99, within_1px
            assert valid_differs <= 0.04, valid_differs
            assert np.median(np.abs(z[both] - zf[both])) <= 0.5e-3
            gt = frame.gt.depth  # type: ignore[union-attr]
            err_roi = np.nanmedian(np.abs(z - gt)[inside])
            err_full = np.nanmedian(np.abs(zf - gt)[inside])
            assert abs(err_roi - err_full) <= 0.5e-3
            both2 = np.isfinite(z2) & np.isfinite(zf) & inside
            assert np.median(np.abs(z2[both2] - zf[both2])) <= 0.5e-3
            assert abs(np.nanmedian(np.abs(z2 - gt)[inside]) - err_full) <= 0.5e-3
            assert np.mean(np.isfinite(z2[inside]) != np.isfinite(zf[inside])) <= 0.1
        roi.observe(_result(frame.index, ids, masks))
        fast.observe(_result(frame.index, ids, masks))
    assert partial == len(fruit_frames) - 1


def _plane_frame(cam: StereoCamera, d_obj: int, index: int, box: tuple[int, int, int, int]) -> StereoFrame:
    """Random-textured background at disparity 12 and a fronto-parallel square at ``d_obj`` inside
    ``box`` (left-image pixels), rendered into both views (x_right = x_left - d, the square in front)."""
    h, w = cam.height, cam.width
    rng = np.random.default_rng(index)
    bg = rng.integers(0, 256, (h, w + 64), dtype=np.uint8)
    obj = rng.integers(0, 256, (h, w + 128), dtype=np.uint8)
    x0, y0, x1, y1 = box
    xs = np.arange(w)
    left = bg[:, xs].copy()
    left[y0:y1, x0:x1] = obj[y0:y1, x0:x1]
    right = bg[:, xs + 12].copy()  # right pixel x_r sees what the left sees at x_r + d
    hit = (xs + d_obj >= x0) & (xs + d_obj < x1)
    right[y0:y1, hit] = obj[y0:y1][:, xs[hit] + d_obj]
    rgb = [np.ascontiguousarray(np.repeat(im[..., None], 3, axis=2)) for im in (left, right)]
    return StereoFrame(rgb[0], rgb[1], cam, index=index)


def test_band_clipping_widens_and_recovers_the_object_depth() -> None:
    cam = StereoCamera.from_fov(320, 200, 100.0, 0.1)  # fx*B = 10 px*m: d=20 -> 0.5 m, d=60 -> 0.167 m
    roi = SGBMRoiDepth(cam, z_min_m=0.15, z_max_m=2.0, config=SGBMRoiConfig(full_every=0))
    box = (150, 60, 230, 140)
    mask = np.zeros((1, cam.height, cam.width), bool)
    mask[0, box[1] : box[3], box[0] : box[2]] = True
    roi.estimate(_plane_frame(cam, 20, 0, box))  # full pass: learns d ~ 12..20 in the box
    roi.observe(_result(0, [1], mask))
    z = roi.estimate(_plane_frame(cam, 56, 1, box))  # the object jumped towards the camera
    assert not roi.stats.full and roi.stats.retries >= 1
    d = cam.disparity_from_depth(z)[box[1] + 8 : box[3] - 8, box[0] + 8 : box[2] - 8]
    assert np.mean(np.abs(d - 56) <= 1.0) > 0.9
    region = roi.stats.regions[0]
    assert region.low <= 56 < region.low + region.count


def test_full_passes_on_new_lost_and_periodic_frames() -> None:
    cam = StereoCamera.from_fov(320, 200, 100.0, 0.1)
    box = (150, 60, 230, 140)
    mask = np.zeros((1, cam.height, cam.width), bool)
    mask[0, box[1] : box[3], box[0] : box[2]] = True
    roi = SGBMRoiDepth(cam, config=SGBMRoiConfig(full_every=3, max_area_fraction=1.0))
    frames = [_plane_frame(cam, 20, i, box) for i in range(8)]
    two = np.concatenate([mask, np.roll(mask, -100, axis=2)])
    reasons = []
    for i, frame in enumerate(frames):
        roi.estimate(frame)
        reasons.append(roi.stats.reason)
        if i == 3:  # a second object appears
            roi.observe(_result(i, [1, 2], two))
        elif i == 5:  # the second one is lost
            roi.observe(_result(i, [1, 2], two, present=[True, False]))
        else:
            roi.observe(_result(i, [1, 2] if i > 3 else [1], two if i > 3 else mask))
    # 0 first; 1-3 boxes; 4 the set of objects changed (periodic would also be due); 5 boxes;
    # 6 lost; 7 boxes.
    assert reasons == ["first", "none", "none", "none", "objects", "none", "lost", "none"]


def test_periodic_pass_is_coarse_outside_the_boxes_and_full_resolution_inside() -> None:
    cam = StereoCamera.from_fov(320, 200, 100.0, 0.1)
    box = (150, 60, 230, 140)
    mask = np.zeros((1, cam.height, cam.width), bool)
    mask[0, box[1] : box[3], box[0] : box[2]] = True
    roi = SGBMRoiDepth(cam, config=SGBMRoiConfig(full_every=2, max_area_fraction=1.0))
    reasons = []
    for i in range(6):
        frame = _plane_frame(cam, 20, i, box)
        z = roi.estimate(frame)
        reasons.append(roi.stats.reason)
        if roi.stats.reason == "periodic":
            assert roi.computed.all() and roi.stats.regions  # the whole frame, the box matched on its own
            d = cam.disparity_from_depth(z)
            inner = d[box[1] + 8 : box[3] - 8, box[0] + 8 : box[2] - 8]
            assert np.mean(np.abs(inner - 20) <= 0.5) > 0.9
            region = roi.stats.regions[0]
            outside = np.ones(d.shape, bool)
            outside[region.y0 : region.y1, region.x0 : region.x1] = False
            outside[:, :40] = False  # x < d: no match in the right image
            assert np.mean(np.abs(d[outside] - 12) <= 1.0) > 0.8  # the half-resolution pass
        roi.observe(_result(i, [1], mask))
    assert reasons == ["first", "none", "none", "periodic", "none", "none"]


def test_coarse_pass_beside_the_boxes_gives_the_same_depth() -> None:
    cam = StereoCamera.from_fov(320, 200, 100.0, 0.1)
    box = (150, 60, 230, 140)
    mask = np.zeros((1, cam.height, cam.width), bool)
    mask[0, box[1] : box[3], box[0] : box[2]] = True
    cfg = SGBMRoiConfig(full_every=2, max_area_fraction=1.0)
    rois = [SGBMRoiDepth(cam, config=replace(cfg, workers=w)) for w in (1, 2)]  # (coarse on a worker)
    reasons = []
    for i in range(4):
        frame = _plane_frame(cam, 20, i, box)
        z = [roi.estimate(frame) for roi in rois]
        np.testing.assert_array_equal(z[0], z[1])
        np.testing.assert_array_equal(rois[0]._scene_disp, rois[1]._scene_disp)
        reasons.append(rois[1].stats.reason)
        for roi in rois:
            roi.observe(_result(i, [1], mask))
    assert reasons == ["first", "none", "none", "periodic"]


def test_complete_fills_mask_pixels_outside_the_boxes(fruit_frames: list[StereoFrame]) -> None:
    cam = fruit_frames[0].camera
    full, roi = SGBMDepth(cam), SGBMRoiDepth(cam)
    ids, masks = _gt_masks(fruit_frames[0])
    roi.estimate(fruit_frames[0])
    roi.observe(_result(0, ids[:1], masks[:1]))  # only the first object is known to the depth stage
    z = roi.estimate(fruit_frames[1])
    _, masks1 = _gt_masks(fruit_frames[1])
    assert not roi.computed[masks1[1:].any(axis=0)].all()  # the others were not predicted
    z = roi.complete(fruit_frames[1], z, masks1)
    inside = masks1.any(axis=0)
    assert roi.computed[inside].all()
    zf = full.estimate(fruit_frames[1])
    both = np.isfinite(z) & np.isfinite(zf) & inside
    assert both.sum() > 0.8 * inside.sum()
    assert np.median(np.abs(z[both] - zf[both])) <= 0.5e-3


def test_registered_and_rejects_wls() -> None:
    assert "sgbm-roi" in names("depth")
    cam = StereoCamera.from_fov(320, 200, 100.0, 0.1)
    assert isinstance(create("depth", "sgbm-roi", cam), SGBMRoiDepth)
    with pytest.raises(ValueError, match="sgbm-roi"):
        SGBMRoiDepth(cam, config=SGBMRoiConfig(sgbm=SGBMConfig(post_filter="wls")))


def test_wrong_camera_is_one_clear_error(fruit_frames: list[StereoFrame]) -> None:
    roi = SGBMRoiDepth(StereoCamera.from_fov(320, 200, 100.0, 0.1))
    with pytest.raises(ValueError, match="camera"):
        roi.estimate(fruit_frames[0])


def test_without_left_padding_a_box_at_the_left_border(fruit_frames: list[StereoFrame]) -> None:
    """pad_left=False: columns whose band lies left of the right image stay NaN, the rest matches."""
    cam = StereoCamera.from_fov(320, 200, 100.0, 0.1)
    box = (4, 60, 90, 140)
    mask = np.zeros((1, cam.height, cam.width), bool)
    mask[0, box[1] : box[3], box[0] : box[2]] = True
    cfg = SGBMRoiConfig(sgbm=SGBMConfig(pad_left=False), full_every=0, max_area_fraction=1.0)
    roi = SGBMRoiDepth(cam, config=cfg)
    roi.estimate(_plane_frame(cam, 20, 0, box))
    roi.observe(_result(0, [1], mask))
    z = roi.estimate(_plane_frame(cam, 20, 1, box))
    assert not roi.stats.full
    d = cam.disparity_from_depth(z)
    assert np.isnan(d[:, :20]).all()  # x < d: nothing to match in the right image
    inner = d[box[1] + 8 : box[3] - 8, 40 : box[2] - 8]
    assert np.mean(np.abs(inner - 20) <= 0.5) > 0.9


def _run(
    depth: str,
    frames: list[StereoFrame],
    boxes: dict[int, tuple[float, ...]],
    late: int | None = None,
    backends: dict[str, dict[str, Any]] | None = None,
) -> Any:
    """Classical tracker through the Pipeline on in-memory frames; the last box is prompted at ``late``."""
    from stereotrack.pipeline import Pipeline, PipelineConfig
    from stereotrack.prompt import Prompt

    class Memory:
        is_live = False

        def __init__(self) -> None:
            self.camera = frames[0].camera

        def __iter__(self) -> Any:
            return iter(frames)

        def close(self) -> None:
            pass

    items = list(boxes.items())
    first = items if late is None else items[:-1]
    cfg = PipelineConfig(  # no overlap: the late prompt applies to the next frame, stats are this frame's
        source="memory",
        depth=depth,
        prompts=tuple(Prompt.make(i, box=b) for i, b in first),
        overlap=False,
        backends=backends or {},
    )
    out = []
    with Pipeline(cfg, source=Memory()) as pipe:  # type: ignore[arg-type]
        for k, result in enumerate(pipe):
            stats = getattr(pipe.depth, "stats", None)
            out.append((result, None if stats is None else (stats.full, stats.reason)))
            if late is not None and k == late - 1:
                obj, box = items[-1]
                pipe.add_prompt(obj, box=box)
    return out


@pytest.mark.slow
def test_pipeline_feeds_sgbm_roi_and_depth_in_masks_matches_full_frame(
    fruit_frames: list[StereoFrame],
) -> None:
    ids, masks = _gt_masks(fruit_frames[0])
    boxes = {}
    for i, m in zip(ids[:3], masks[:3], strict=True):
        ys, xs = np.nonzero(m)
        boxes[i] = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
    roi = _run("sgbm-roi", fruit_frames, boxes, late=2, backends={"sgbm-roi": {"right_row_step": 1}})
    full = _run("sgbm", fruit_frames, boxes, late=2)
    # frame 0: first pass; 1: boxes; 2: a prompt arrived before this frame's depth -> full pass; 3: boxes
    assert [s for _, s in roi] == [(True, "first"), (False, "none"), (True, "objects"), (False, "none")]
    for (r, _), (f, _) in zip(roi, full, strict=True):
        assert r.ids.tolist() == f.ids.tolist()
        inside = r.masks.any(axis=0)
        assert np.isfinite(r.depth[inside]).mean() >= np.isfinite(f.depth[inside]).mean() - 0.04
        np.testing.assert_allclose(r.depth_median_m, f.depth_median_m, atol=1e-3)
    last, _ = roi[-1]
    assert np.isnan(last.depth).mean() > 0.5  # most of the frame was never matched


def test_auto_depth_is_object_focused_for_live_cameras_only(fruit_frames: list[StereoFrame]) -> None:
    from stereotrack.depth import SGBMDepth
    from stereotrack.pipeline import Pipeline, PipelineConfig

    class Source:
        def __init__(self, live: bool) -> None:
            self.is_live, self.camera = live, fruit_frames[0].camera

        def __iter__(self) -> Any:
            return iter(fruit_frames)

        def close(self) -> None:
            pass

    assert PipelineConfig().depth == "auto"
    cfg = PipelineConfig(source="memory").override({"sgbm.z_max_m": 1.5})
    with Pipeline(cfg, source=Source(live=True)) as live:  # type: ignore[arg-type]
        assert isinstance(live.depth, SGBMRoiDepth)
        assert live.depth.full.config.z_max_m == 1.5  # the run's sgbm section
    with Pipeline(cfg, source=Source(live=False)) as recorded:  # type: ignore[arg-type]
        assert type(recorded.depth) is SGBMDepth


def test_idle_without_objects_until_a_prompt_requests_a_full_pass() -> None:
    cam = StereoCamera.from_fov(320, 200, 100.0, 0.1)
    box = (150, 60, 230, 140)
    roi = SGBMRoiDepth(cam)
    frames = [_plane_frame(cam, 20, i, box) for i in range(4)]
    assert roi.stats.reason == "" and np.isfinite(roi.estimate(frames[0])).any()  # first: full
    roi.observe(_result(0, [], np.zeros((0, cam.height, cam.width), bool)))
    z = roi.estimate(frames[1])
    assert roi.stats.reason == "idle" and np.isnan(z).all() and not roi.computed.any()
    roi.request_full("objects")  # what the pipeline does when a prompt arrives
    z = roi.estimate(frames[2])
    assert roi.stats.reason == "objects" and np.isfinite(z).mean() > 0.8
    standalone = SGBMRoiDepth(cam)  # never observed: every frame is a full pass, like SGBMDepth
    for f in frames[:2]:
        assert np.isfinite(standalone.estimate(f)).mean() > 0.8


@pytest.mark.slow
def test_boxes_keep_full_frame_confident_pixels() -> None:
    """The crops (right view on every row) run full-frame SGBM's confidence checks (right-view pass,
    texture, full-range limits, connected support), so inside the masks they keep the pixels full-frame keeps (unchecked crops
    kept wrong matches that full-frame drops: up to 11 % of the mask pixels here); and each band still
    covers its box's background as the last full pass saw it (matched beyond the band that is NaN, so
    a band of only what was matched crept onto the object: 5 px here by frame 7)."""
    from stereotrack.sources.synthetic.source import SyntheticSource

    with SyntheticSource.from_spec("fruit-1", frames=8, resolution=(640, 360)) as src:
        frames = [src[i] for i in range(8)]
    cam = frames[0].camera
    full, roi = SGBMDepth(cam), SGBMRoiDepth(cam, config=SGBMRoiConfig(right_row_step=1))
    partial = 0
    for k, frame in enumerate(frames):
        z, zf = roi.estimate(frame), full.estimate(frame)
        ids, masks = _gt_masks(frame)
        inside = masks.any(axis=0)
        if not roi.stats.full:  # (frames whose boxes cover half the frame get a full pass)
            partial += 1
            valid_differs = np.mean(np.isfinite(z[inside]) != np.isfinite(zf[inside]))
            assert valid_differs <= 0.015, (k, valid_differs)
        roi.observe(_result(frame.index, ids, masks))
        for obj_id, m in zip(ids, masks, strict=True):
            x0, x1 = np.flatnonzero(m.any(axis=0))[[0, -1]]
            y0, y1 = np.flatnonzero(m.any(axis=1))[[0, -1]]
            low = np.nanpercentile(cam.disparity_from_depth(zf[y0 : y1 + 1, x0 : x1 + 1]), 1.0)
            band = roi._objects[obj_id].band
            assert band is not None
            # the background of these static-camera boxes barely moves: the band's low end stays within
            # 1 px of full-frame's 1st percentile of the box
            assert band[0] <= low + 1.0, (k, obj_id, band, low)
    assert partial >= 4


def _apart_masks(cam: StereoCamera) -> np.ndarray:
    """Three box-shaped masks far enough apart that each gets its own region."""
    masks = np.zeros((3, cam.height, cam.width), bool)
    for k, (x, y) in enumerate(((40, 40), (cam.width // 2 - 20, cam.height - 100), (cam.width - 100, 60))):
        masks[k, y : y + 40, x : x + 50] = True
    return masks


@pytest.mark.slow
def test_regions_side_by_side_equal_one_after_another_and_each_alone(fruit_frames: list[StereoFrame]) -> None:
    """Regions on worker threads give the same depth as one after another, bit for bit (NaN where
    NaN), and each region's pixels as when its object is the only one (the regions are independent)."""
    cam = fruit_frames[0].camera
    masks = _apart_masks(cam)
    ids = [1, 2, 3]
    runs: dict[str, SGBMRoiDepth] = {
        "seq": SGBMRoiDepth(cam, config=SGBMRoiConfig(workers=1)),
        "par": SGBMRoiDepth(cam, config=SGBMRoiConfig(workers=3)),
        **{f"alone{i}": SGBMRoiDepth(cam, config=SGBMRoiConfig(workers=1)) for i in range(3)},
    }
    for frame in fruit_frames:
        z = {}
        for name, roi in runs.items():
            z[name] = roi.estimate(frame)
            sel = [int(name[-1])] if name.startswith("alone") else [0, 1, 2]
            roi.observe(_result(frame.index, [ids[i] for i in sel], masks[sel]))
        seq, par = runs["seq"], runs["par"]
        np.testing.assert_array_equal(z["par"], z["seq"])  # (assert_array_equal: NaN positions equal)
        np.testing.assert_array_equal(par.computed, seq.computed)
        assert par.stats.regions == seq.stats.regions and par.stats.retries == seq.stats.retries
        if frame.index == 0:
            continue
        assert len(seq.stats.regions) == 3
        assert np.isfinite(z["seq"][masks.any(axis=0)]).mean() > 0.5
        for i in range(3):
            alone = runs[f"alone{i}"]
            (region,) = alone.stats.regions
            assert region in seq.stats.regions
            sl = np.s_[region.y0 : region.y1, region.x0 : region.x1]
            np.testing.assert_array_equal(z["seq"][sl], z[f"alone{i}"][sl])


def _squares_frame(
    cam: StereoCamera, squares: list[tuple[int, tuple[int, int, int, int]]], index: int
) -> StereoFrame:
    """Random-textured background at disparity 12 and fronto-parallel squares (disparity, box) in front
    of it, each with its own texture, rendered into both views (x_right = x_left - d)."""
    h, w = cam.height, cam.width
    rng = np.random.default_rng(index)
    bg = rng.integers(0, 256, (h, w + 64), dtype=np.uint8)
    xs = np.arange(w)
    left, right = bg[:, xs].copy(), bg[:, xs + 12].copy()
    for d_obj, (x0, y0, x1, y1) in squares:
        obj = rng.integers(0, 256, (h, w + 128), dtype=np.uint8)
        left[y0:y1, x0:x1] = obj[y0:y1, x0:x1]
        hit = (xs + d_obj >= x0) & (xs + d_obj < x1)
        right[y0:y1, hit] = obj[y0:y1][:, xs[hit] + d_obj]
    rgb = [np.ascontiguousarray(np.repeat(im[..., None], 3, axis=2)) for im in (left, right)]
    return StereoFrame(rgb[0], rgb[1], cam, index=index)


def test_overlapping_boxes_of_different_depths_are_cut_and_keep_each_objects_depth() -> None:
    """Two objects one above the other whose predicted boxes overlap, far apart in disparity: the
    planner cuts them into strips (the far one's strip searches a narrow band) and each object keeps
    its true disparity, as full-frame SGBM and the one-rectangle merge find it."""
    cam = StereoCamera.from_fov(320, 240, 100.0, 0.1)
    squares = [(20, (110, 20, 200, 90)), (56, (110, 120, 200, 200))]
    masks = np.zeros((2, cam.height, cam.width), bool)
    for k, (_, (x0, y0, x1, y1)) in enumerate(squares):
        masks[k, y0:y1, x0:x1] = True
    full = SGBMDepth(cam, z_min_m=0.15, z_max_m=2.0)
    rois = {
        split: SGBMRoiDepth(
            cam, 0.15, 2.0, SGBMRoiConfig(full_every=0, split_regions=split, max_area_fraction=1.0)
        )
        for split in (True, False)
    }
    for i in range(3):
        frame = _squares_frame(cam, squares, i)
        zf = full.estimate(frame)
        z = {split: roi.estimate(frame) for split, roi in rois.items()}
        if i > 0:
            regions = rois[True].stats.regions
            assert len(regions) >= 2 and len(rois[False].stats.regions) == 1
            for roi in rois.values():  # disjoint regions: their areas are the computed map's pixels
                assert roi.stats.computed_fraction == roi.computed.mean()
            assert sum(r.area * r.count for r in regions) < rois[False].stats.regions[0].area * (
                rois[False].stats.regions[0].count
            )
            for d_obj, (x0, y0, x1, y1) in squares:
                inner = np.s_[y0 + 6 : y1 - 6, x0 + 6 : x1 - 6]
                for zz in (z[True], zf):
                    assert np.mean(np.abs(cam.disparity_from_depth(zz)[inner] - d_obj) <= 1.0) > 0.9
                # every region holding part of this object searches its whole band
                for r in regions:
                    if r.y0 < y1 and y0 < r.y1 and r.x0 < x1 and x0 < r.x1:
                        assert r.low <= d_obj - 4 and d_obj + 4 <= r.low + r.count - 1
            inside = masks.any(axis=0)
            both = np.isfinite(z[True]) & np.isfinite(zf) & inside
            dr, df = cam.disparity_from_depth(z[True]), cam.disparity_from_depth(zf)
            assert np.mean(np.abs(dr[both] - df[both]) <= 1.0) >= 0.99
            assert np.mean(np.isfinite(z[True][inside]) != np.isfinite(zf[inside])) <= 0.04
        for roi in rois.values():
            roi.observe(_result(i, [1, 2], masks))


def test_depth_into_equals_depth_from_disparity() -> None:
    """The in-place conversion gives camera.depth_from_disparity's bits (NaN, zero, negative, offset)."""
    from stereotrack.depth.sgbm_roi import depth_into

    rng = np.random.default_rng(3)
    for doffs in (0.0, 3.25, -7.5):
        cam = StereoCamera(
            fx=700.0, fy=700.0, cx=64.0, cy=48.0, baseline_m=0.12, width=128, height=96, doffs=doffs
        )
        d = (rng.integers(-200, 3000, (40, 50)) / 16).astype(np.float32)
        d[rng.random(d.shape) < 0.2] = np.nan
        d[0, :3] = (-doffs, 0.0, -doffs - 0.0625)
        out = np.full(d.shape, np.nan, np.float32)
        depth_into(cam, d, out)
        want = cam.depth_from_disparity(d)
        assert out.dtype == want.dtype and out.tobytes() == want.tobytes()
