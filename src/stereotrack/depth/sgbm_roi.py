"""Object-focused stereo: SGBM only where tracked objects will be, over a narrow disparity band.

Full-frame SGBM spends almost all its time on pixels nobody asked about and on disparities no object
has. This backend computes, for each tracked object, the box its last mask moves to (constant
velocity and scale from the last two frames, plus a margin) and searches only a band around the
disparities that box held last frame. Each box is matched with SGBM's context: ``context_px`` rows and
columns of real image around it (SGBM's paths, its block and speckle filter read beyond the pixel),
the right image shifted by the band's low end (so minDisparity is 0 and numDisparities a multiple of
16 covers only the band) and ``numDisparities`` extra columns on the left (the matcher leaves its
leftmost numDisparities columns empty), all cut from the same mirror-padded images full-frame SGBM
uses. Pixels whose match sits on the band's edge may truly lie outside it: they are dropped, and an
object whose predicted mask has many of them is matched again with the band widened.

Depth inside the masks then matches full-frame SGBM's within a tolerance, not bit for bit: SGBM's
path costs carry information along whole scanlines and columns, so cropping changes some pixels
however much context is kept (apple scene, 720p: 24 px context 89 % of mask pixels bit-equal, 99.5 %
within 1 px, median |dz| 0; 400 px 99 % bit-equal). tests/depth/test_sgbm_roi.py pins the tolerance
against full-frame ``SGBMDepth`` (with the confidence checks' right view on every row,
``right_row_step=1``): >= 99 % of mask pixels within 1 px where both are valid, the valid sets differ
on <= 4 % of them, median |dz| inside the masks <= 0.5 mm. The default matches that right view on
every other row (a fifth less depth CPU at 720p), which keeps #16's guard instead: median depth error
inside the masks within 0.5 mm of full-frame's.

A full-frame pass runs on the first frame and when the set of objects changes (full resolution), and
while an object is lost and every ``full_every`` frames (at ``coarse_scale``, default half
resolution, outside the boxes: re-identification gates and the tracker's support plane need no more;
the boxes are still matched at full resolution). Depth outside the computed boxes is NaN and
:attr:`SGBMRoiDepth.computed` says which pixels were computed.

The pipeline tells it where objects are with :meth:`SGBMRoiDepth.observe` after each frame and may
call :meth:`SGBMRoiDepth.complete` after tracking so that every pixel of the final masks has depth.
Boxes that overlap are matched as one rectangle over the union of their bands, or, where SGBM's cost
(crop with context x band) is clearly lower, cut into row or column strips each over the bands of the
boxes it crosses (a pixel always searches the whole band of every box holding it).
Planning lives in :mod:`stereotrack.depth.roi_regions`, one region's SGBM passes in
:mod:`stereotrack.depth.roi_match`; the regions of a frame can be matched side by side on ``workers``
threads (the same depth for any count) and only the rows they read are converted to grey.
"""

from __future__ import annotations

import math
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Annotated

import cv2
import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.config import Range
from stereotrack.depth.quantiles import median_inplace, percentile_inplace, percentiles_inplace
from stereotrack.depth.roi_match import GreyRows, RoiMatcher, grey_rows
from stereotrack.depth.roi_regions import (
    ObjectTrack,
    Region,
    merge_regions,
    plan_regions,
    predict,
    region_of,
    widen,
)
from stereotrack.depth.sgbm import SGBMConfig, SGBMDepth
from stereotrack.frame import FrameResult, StereoFrame
from stereotrack.registry import register


@dataclass(frozen=True)
class SGBMRoiConfig:
    """Where and how widely to search, and the matcher's settings (``sgbm``, as for ``--depth sgbm``)."""

    sgbm: SGBMConfig = field(default_factory=SGBMConfig)
    """Matcher settings and working depth range, shared with the full-frame passes."""

    margin_frac: Annotated[float, Range(ge=0, le=10)] = 0.3
    """Margin added around each predicted box, as a fraction of the box's size (prediction error).
    0.2: 720p fruit-1 depth CPU -14 %, but cup-dark's depth error +0.58 mm and occlusion's IoU -0.020
    (``realtime_cpu.py --accuracy``): the background around an object feeds the tracker's cues."""
    margin_px: Annotated[int, Range(ge=0, le=1000)] = 12
    """Margin added around each predicted box, px (small objects, sub-pixel flow error)."""
    context_px: Annotated[int, Range(ge=0, le=1000)] = 24
    """Image matched around each box and then discarded: SGBM's paths, block and speckle filter read
    beyond a pixel (apple, 720p: 24 px 89 % bit-equal mask pixels, 99.5 % within 1 px; 128 px 93 %)."""
    band_margin_px: Annotated[float, Range(ge=0, le=1000)] = 4.0
    """Disparity margin (px) added on both sides of the band the box held last frame."""
    band_percentile: Annotated[float, Range(ge=0, lt=50)] = 1.0
    """The band spans these percentiles (p, 100 - p) of the box's last valid disparities (outliers)."""
    confidence: bool = True
    """With ``sgbm.confidence`` on, the boxes run full-frame SGBM's confidence checks too (a right-view
    pass per box: depth inside the masks then matches full-frame's, cup-dark 2.9 mm closer; 720p, 3
    objects: depth CPU 22 -> 61 ms before ``right_band_margin_px`` and ``right_row_step``); false
    matches each box once and keeps every unchecked match."""
    right_band_margin_px: Annotated[float, Range(ge=0, le=1000)] = 4.0
    """The confidence pass's right view searches the box's valid left disparities widened by this (px),
    not the whole band (``depth/roi_confidence.py``: 720p, 3 objects, its CPU about halves)."""
    right_row_step: Annotated[int, Range(ge=1, le=8)] = 2
    """The confidence pass's right view is matched on every Nth row (each row reads the matched row
    above; columns and disparities stay full resolution, ``depth/roi_confidence.py``): it only vetoes
    left matches it disagrees with, and the left pass keeps every row. 720p fruit-1, 3 objects, box
    frames: depth CPU 75 -> 59 ms; ``realtime_cpu.py --accuracy``: IoU within 0.002 of full-frame
    SGBM's, depth error within 0.5 mm (cup-dark +0.43, every row -0.18). 1: every row. Both views at
    half resolution (1 / 8 of the pass) cost controller-dark 0.04 IoU."""
    right_row_lr_diff_px: Annotated[float, Range(ge=0, le=100)] = 0.75
    """With ``right_row_step`` > 1, the left-right test's tolerance (px) in place of
    ``DepthConfidenceConfig.lr_max_diff_px`` (1.0): a right disparity read from the row above agrees
    more loosely (cup-dark's depth error at 1.0: +0.74 mm over full-frame's; at 0.75: +0.43)."""
    background_reach_px: Annotated[float, Range(ge=0, le=1000)] = 16.0
    """The band's low end reaches down (by at most this, px) to the disparities the box's background had
    in the last full pass, so the background around an object keeps full-frame SGBM's depth (the
    tracker's depth cues read it; occlusion: IoU 0.896 without, 0.935 with, full-frame 0.935)."""
    clip_fraction: Annotated[float, Range(ge=0, le=1)] = 0.03
    """Widen and retry when more than this fraction of an object's predicted mask matched on the
    band's edge (the object moved in depth faster than predicted) ..."""
    valid_drop: Annotated[float, Range(ge=0, le=1)] = 0.25
    """... or when its valid fraction fell this much below last frame's (no match inside the band)."""
    retries: Annotated[int, Range(ge=0, le=20)] = 2
    """Band widenings (each doubles the clipped side) before falling back to the full range."""
    full_every: Annotated[int, Range(ge=0, le=1_000_000)] = 30
    """Full-frame pass every N frames (scene statistics: the tracker's support plane); 0 = never."""
    full_while_lost: bool = True
    """Full-frame pass while any object is lost (re-identification searches the whole frame)."""
    coarse_scale: Annotated[float, Range(gt=0, le=1)] = 0.5
    """Periodic and while-lost full passes match the frame at this scale (scene statistics and
    re-identification gates need no full resolution) and the object boxes at full resolution, so
    depth inside the masks stays full-frame SGBM's; 1.0 = full resolution everywhere. The first
    frame and frames whose set of objects changed always get a full-resolution pass."""
    split_regions: bool = True
    """Overlapping boxes (3 fruit-1 objects always overlap) are matched as the cheapest cut into row or
    column strips, each over the band of the boxes it crosses (``roi_regions.plan_regions``), not as
    one rectangle over the union band; every pixel still searches the whole band of each box holding
    it. 720p fruit-1, 3 objects, box frames, under load: depth CPU 59.7 -> 55.7 ms (``depth_stage.py
    --ab split_regions=false``), end to end 135 -> 127 ms CPU per frame; ``realtime_cpu.py --accuracy``
    unchanged (640x360 cuts are rare). False: :func:`~stereotrack.depth.roi_regions.merge_regions`."""
    split_min_saving: Annotated[float, Range(ge=0, lt=1)] = 0.1
    """A rectangle is cut only where the cut costs at least this fraction less (each cut moves some
    pixels' depth within SGBM's cropping tolerance, and the classical tracker can answer a tiny change
    with another decision a frame later: occlusion's IoU 0.934 -> 0.915 with every small cut)."""
    pixel_cost_px: Annotated[float, Range(ge=0, le=10_000)] = 40.0
    """The cost model's per-pixel SGBM work that does not grow with the band, in disparities' worth
    (OpenCV 3-way on this machine: ~47 ns per pixel plus ~1.15 ns per pixel and disparity)."""
    max_area_fraction: Annotated[float, Range(gt=0, le=1)] = 0.5
    """When the boxes cover more than this fraction of the frame, one full-frame pass is cheaper."""
    workers: Annotated[int, Range(ge=1, le=32)] = 1
    """Regions of one frame matched at once (threads; OpenCV's matching releases the GIL), each with
    its left pass, right view and retries, and a coarse full pass beside the boxes; the depth is the
    same for any count. 1 (one after another): each compute already splits into 4 stripes on OpenCV's
    pool, which serves one compute at a time (see ``SGBMConfig.side_by_side``): 3 regions far apart
    at 720p, 2 workers, under load: CPU +3-6 %, no wall gain measurable."""


@dataclass
class RoiStats:
    """What the last :meth:`SGBMRoiDepth.estimate` did (benchmarks and tests read it)."""

    full: bool = False
    """A full-frame pass ran."""
    reason: str = ""
    """Why a full pass ran: first, objects, lost, periodic, area, no objects; none (boxes only); idle
    (the pipeline reported no objects: nothing matched until one is prompted)."""
    regions: list[Region] = field(default_factory=list)
    """Boxes matched (after merging and widening)."""
    retries: int = 0
    """Band widenings this frame."""
    computed_fraction: float = 0.0
    """Fraction of the frame's pixels matched."""


class SGBMRoiDepth:
    """Object-focused SGBM for one camera (see the module docstring); reuse the instance.

    ``estimate(frame)`` returns (H, W) float32 depth, NaN outside the computed boxes; ``computed``
    is the (H, W) bool map of matched pixels of that frame and ``stats`` what was done.
    """

    def __init__(
        self,
        camera: StereoCamera,
        z_min_m: float | None = None,
        z_max_m: float | None = None,
        config: SGBMRoiConfig | None = None,
    ) -> None:
        cfg = config or SGBMRoiConfig()
        if cfg.context_px < 0 or cfg.margin_px < 0 or cfg.full_every < 0:
            raise ValueError("sgbm-roi: context_px, margin_px and full_every must be >= 0")
        sg = cfg.sgbm
        sg = replace(
            sg,
            z_min_m=sg.z_min_m if z_min_m is None else z_min_m,
            z_max_m=sg.z_max_m if z_max_m is None else z_max_m,
        )
        cfg = replace(cfg, sgbm=sg)
        self.config = cfg
        self.full = SGBMDepth(camera, z_min_m=sg.z_min_m, z_max_m=sg.z_max_m, config=sg)
        if self.full.config.post_filter != "none":
            raise ValueError(
                "sgbm-roi matches boxes, which the WLS post-filter cannot: use post_filter='none' "
                "or --depth sgbm"
            )
        self.camera = camera
        self._roi = RoiMatcher(
            self.full,
            cfg.context_px,
            cfg.confidence,
            cfg.right_band_margin_px,
            cfg.right_row_step,
            cfg.right_row_lr_diff_px,
        )
        self._pool: ThreadPoolExecutor | None = None
        self._objects: dict[int, ObjectTrack] = {}
        self._masks: dict[int, np.ndarray] = {}
        self._force_full: str | None = "first"
        self._seen_ids: set[int] | None = None
        self._full_res_pass = False
        self._since_full = 0
        self._last_disp: np.ndarray | None = None
        self._scene_disp: np.ndarray | None = None  # the last full-frame pass's disparity (any scale)
        self.computed = np.zeros((camera.height, camera.width), bool)
        self._last_regions: list[Region] = []
        self._coarse: SGBMDepth | None = None
        self.stats = RoiStats()

    # ---- what the pipeline tells it -------------------------------------------------------------
    def request_full(self, reason: str = "requested") -> None:
        """Make the next ``estimate`` a full-frame pass (objects were prompted, the scene changed)."""
        self._force_full = self._force_full or reason

    def reset(self) -> None:
        self._objects.clear()
        self._masks.clear()
        self._seen_ids = None
        self._scene_disp = None
        self._force_full = "first"

    def observe(self, result: FrameResult) -> None:
        """Learn where each object is from a frame's result (masks at full resolution)."""
        masks = result.masks if result.masks is not None else np.zeros((0, 1, 1), bool)
        present = np.asarray(result.present if result.present is not None else masks.any(axis=(1, 2)), bool)
        ids = [int(i) for i in result.ids]
        if self._seen_ids is not None and set(ids) != self._seen_ids and not self._full_res_pass:
            self.request_full("objects")  # (a prompt the pipeline announced got its full pass already)
        self._seen_ids = set(ids)
        if self.config.full_while_lost and not all(bool(p) for p in present):
            self.request_full("lost")
        disp = self._last_disp
        new: dict[int, ObjectTrack] = {}
        self._masks = {}
        for obj_id, m, p in zip(ids, masks, present, strict=True):
            if not p:
                continue
            bx, by, bw, bh = cv2.boundingRect(m.view(np.uint8))
            if bw == 0:  # an empty mask
                continue
            box = (float(bx), float(by), float(bx + bw), float(by + bh))
            old = self._objects.get(obj_id)
            band, median_d, d_change, valid = None, float("nan"), 0.0, 0.0
            if disp is not None:
                crop = disp[by : by + bh, bx : bx + bw]
                finite = np.isfinite(crop)
                vals = crop[finite]
                inside = crop[m[by : by + bh, bx : bx + bw]]
                fin = np.isfinite(inside)
                valid = float(fin.mean())
                inside = inside[fin]
                if len(vals) >= 20:
                    q = self.config.band_percentile
                    # (np.percentile's and np.median's bits, one partition each: depth/quantiles.py)
                    lo, hi = percentiles_inplace(vals, [q, 100 - q])
                    band = (float(lo), float(hi))
                    reach = self.config.background_reach_px
                    if self._scene_disp is not None and reach > 0 and not finite.all():
                        # With the confidence checks, background beyond the band is NaN (not a wrong
                        # in-band match), so a band of only what was matched creeps onto the object and
                        # leaves the tracker without the background depth full-frame SGBM gives it: the
                        # low end reaches down to the box's background as the last full pass saw it.
                        scene = self._scene_disp[by : by + bh, bx : bx + bw][~finite]
                        both = np.concatenate([vals, scene[np.isfinite(scene)]])
                        band = (max(percentile_inplace(both, q), band[0] - reach), band[1])
                if len(inside) >= 20:
                    median_d = median_inplace(inside)
                if old is not None and math.isfinite(old.median_d) and math.isfinite(median_d):
                    d_change = median_d - old.median_d
            if band is None and old is not None:
                band = old.band
            new[obj_id] = ObjectTrack(box, old.box if old else None, band, d_change, median_d, valid)
            self._masks[obj_id] = m
        self._objects = new

    # ---- planning (stereotrack.depth.roi_regions) ------------------------------------------------
    def _d_max(self) -> int:
        return self.full.min_disparity + self.full.num_disparities - 1

    def _plan(self, obj_id: int, obj: ObjectTrack) -> Region:
        """The region one object is matched in this frame: its predicted box and band."""
        cfg = self.config
        full_band = (float(self.full.min_disparity), float(self._d_max()))
        box, band = predict(obj, full_band, cfg.margin_frac, cfg.margin_px, cfg.band_margin_px)
        size = (self.camera.width, self.camera.height)
        return region_of(box, band, (obj_id,), size, self.full.min_disparity, self._d_max())

    def _layout(self, gap: int) -> list[Region]:
        """This frame's regions: the objects' planned boxes merged (or cut) where they lie within ``gap``."""
        cfg = self.config
        boxes = [self._plan(obj_id, obj) for obj_id, obj in self._objects.items()]
        if cfg.split_regions:
            return plan_regions(boxes, gap, cfg.context_px, cfg.pixel_cost_px, cfg.split_min_saving)
        return merge_regions(boxes, gap)

    def _full_reason(self) -> str | None:
        cfg = self.config
        if self._force_full:
            return self._force_full
        if not self._objects and self._seen_ids != set():
            return "no objects"  # never observed (used without a pipeline) or every object lost
        if cfg.full_every and self._since_full >= cfg.full_every:
            return "periodic"
        return None

    def estimate(self, frame: StereoFrame) -> np.ndarray:
        if frame.camera != self.camera:
            raise ValueError(
                f"frame {frame.index} camera {frame.camera.size} differs from this SGBMRoiDepth's camera "
                f"{self.camera.size}; build one per camera"
            )
        H, W = self.camera.height, self.camera.width
        reason = self._full_reason()
        regions: list[Region] = []
        if reason is None:
            regions = self._layout(2 * self.config.context_px)
            if sum(r.area for r in regions) > self.config.max_area_fraction * W * H:
                reason = "area"
        coarse = reason in ("periodic", "lost") and self.config.coarse_scale < 1.0
        self._full_res_pass = reason is not None and not coarse
        if reason is None and not regions:  # nothing tracked: nothing to match until a prompt arrives
            self.computed = np.zeros((H, W), bool)
            self.stats = RoiStats(full=False, reason="idle")
            self._last_disp = np.full((H, W), np.nan, np.float32)
            return self._last_disp.copy()
        if reason is not None and not coarse:
            disp = self.full.disparity(frame.left, frame.right)
            depth = self.camera.depth_from_disparity(disp)
            self.computed = np.ones((H, W), bool)
            self.stats = RoiStats(full=True, reason=reason, computed_fraction=1.0)
        else:
            scene: Future[np.ndarray] | None = None
            if coarse:
                regions = self._layout(0)
                scene = self._coarse_pass(frame)  # (beside the boxes: it does not read them)
            disp, depth, retries = self._match_regions(frame, regions)
            if scene is not None:
                self._fill_coarse(scene.result(), disp, depth)
            self.stats = RoiStats(
                full=coarse,
                reason=reason or "none",
                regions=self._last_regions,
                retries=retries,
                # (the regions are disjoint: their areas count the computed pixels, without a pass)
                computed_fraction=1.0 if coarse else sum(r.area for r in self._last_regions) / (H * W),
            )
        if reason is not None:
            self._force_full, self._since_full = None, 0
            if not coarse:
                self._scene_disp = disp
        else:
            self._since_full += 1
        self._last_disp = disp
        return depth

    def _coarse_pass(self, frame: StereoFrame) -> Future[np.ndarray]:
        """The reduced-resolution full-frame disparity, scaled up to full size (on a worker thread
        when ``workers`` > 1)."""
        H, W = self.camera.height, self.camera.width
        sc = self.config.coarse_scale
        size = (max(16, round(W * sc)), max(16, round(H * sc)))
        if self._coarse is None or self._coarse.camera.size != size:
            sg = self.config.sgbm
            self._coarse = SGBMDepth(
                self.camera.resized(*size), z_min_m=sg.z_min_m, z_max_m=sg.z_max_m, config=sg
            )
        coarse = self._coarse

        def run() -> np.ndarray:
            small = [cv2.resize(im, size, interpolation=cv2.INTER_AREA) for im in (frame.left, frame.right)]
            d_small = coarse.disparity(small[0], small[1])
            return cv2.resize(d_small, (W, H), interpolation=cv2.INTER_NEAREST) * np.float32(W / size[0])

        if self.config.workers > 1:
            return self._workers().submit(run)
        done: Future[np.ndarray] = Future()
        done.set_result(run())
        return done

    def _fill_coarse(self, d_full: np.ndarray, disp: np.ndarray, depth: np.ndarray) -> None:
        """Fill the pixels outside the boxes from the reduced-resolution pass ``d_full``."""
        outside = ~self.computed
        disp[outside] = d_full[outside]
        depth[outside] = self.camera.depth_from_disparity(d_full)[outside]
        self.computed[:] = True
        # the scene as a full pass sees it, the boxes' background beyond their bands included
        self._scene_disp = np.where(np.isfinite(disp), disp, d_full)

    def _workers(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.config.workers, thread_name_prefix="sgbm-roi")
        return self._pool

    def _match_regions(self, frame: StereoFrame, regions: list[Region]) -> tuple[np.ndarray, np.ndarray, int]:
        H, W = self.camera.height, self.camera.width
        disp = np.full((H, W), np.nan, np.float32)
        depth = np.full((H, W), np.nan, np.float32)
        computed = np.zeros((H, W), bool)
        retries = 0
        done: list[Region] = []
        if regions:
            grey = grey_rows(self.full, frame, (min(r.y0 for r in regions), max(r.y1 for r in regions)),
                             self.config.context_px)  # fmt: skip
            workers = min(self.config.workers, len(regions))
            if workers > 1:  # independent regions side by side, assembled in region order below
                matched = list(self._workers().map(lambda r: self._match_one(grey, r), regions))
            else:
                matched = [self._match_one(grey, r) for r in regions]
            for region, d, tries in matched:
                sl = np.s_[region.y0 : region.y1, region.x0 : region.x1]
                disp[sl] = d
                depth_into(self.camera, d, depth[sl])
                computed[sl] = True
                done.append(region)
                retries += tries
        self.computed = computed
        self._last_regions = done
        return disp, depth, retries

    def _match_one(self, grey: GreyRows, region: Region) -> tuple[Region, np.ndarray, int]:
        """One region's finished disparities, its band widened while the objects' pixels clip it: the
        region as matched last, its (h, w) disparity and the widenings."""
        retries = 0
        for attempt in range(self.config.retries + 2):
            d, low_edge, high_edge = self._roi.match(grey, region)
            side = self._clipped_side(region, d, low_edge, high_edge)
            if side == 0 or region.count >= self.full.num_disparities:
                break
            retries += 1
            region = widen(
                region, side, attempt >= self.config.retries, self.full.min_disparity, self._d_max()
            )
        return region, self.full.finish(d, region.x0), retries

    def _clipped_side(
        self, region: Region, disp: np.ndarray, low_edge: np.ndarray, high_edge: np.ndarray
    ) -> int:
        """-1 / +1 when the objects' predicted masks matched on the band's low / high edge, 2 when
        they lost their matches (widen both sides), else 0."""
        pred = np.zeros(low_edge.shape, bool)
        valid_before = 0.0
        sl = np.s_[region.y0 : region.y1, region.x0 : region.x1]
        for obj_id in region.obj_ids:
            m = self._masks.get(obj_id)
            if m is not None:
                crop = m[sl]
                pred |= crop
                obj = self._objects[obj_id]
                valid = obj.valid
                x0, y0, x1, y1 = obj.box  # (the last mask's bounding box)
                cut = x0 < region.x0 or y0 < region.y0 or x1 > region.x1 or y1 > region.y1
                if self._last_disp is not None and cut:
                    # a strip of the object (plan_regions): last frame's valid share of that part, as
                    # the parts where objects overlap hold less valid depth than the whole mask
                    valid = float(np.isfinite(self._last_disp[sl][crop]).mean()) if crop.any() else 0.0
                valid_before = max(valid_before, valid)
        n = int(pred.sum())
        if n == 0:
            return 0
        lim = self.config.clip_fraction * n
        n_low, n_high = int((low_edge & pred).sum()), int((high_edge & pred).sum())
        if n_low > lim and n_low >= n_high:
            return -1
        if n_high > lim:
            return 1
        if np.isfinite(disp[pred]).mean() < valid_before - self.config.valid_drop:
            return 2
        return 0

    # ---- after tracking -------------------------------------------------------------------------
    def complete(self, frame: StereoFrame, depth: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """Match the parts of ``masks`` that this frame's boxes missed (a mask that outgrew its
        prediction) at the full disparity range; returns ``depth`` filled in place."""
        if not len(masks):
            return depth
        missing = np.any(masks, axis=0) & ~self.computed
        if not missing.any():
            return depth
        ys = np.nonzero(missing.any(axis=1))[0]  # every mask's missing rows lie in these
        grey = grey_rows(self.full, frame, (int(ys[0]), int(ys[-1]) + 1), self.config.context_px)
        for m in masks:
            miss = m & ~self.computed
            if not miss.any():
                continue
            ys, xs = np.nonzero(miss.any(axis=1))[0], np.nonzero(miss.any(axis=0))[0]
            x, y, x1, y1 = int(xs[0]), int(ys[0]), int(xs[-1]) + 1, int(ys[-1]) + 1
            region = Region(x, y, x1, y1, self.full.min_disparity, self.full.num_disparities)
            d = self.full.finish(self._roi.match(grey, region)[0], x)
            sl = np.s_[y:y1, x:x1]
            fill = ~self.computed[sl]
            depth[sl][fill] = self.camera.depth_from_disparity(d)[fill]
            if self._last_disp is not None:
                self._last_disp[sl][fill] = d[fill]
            self.computed[sl] = True
        return depth


def depth_into(camera: StereoCamera, disp: np.ndarray, out: np.ndarray) -> None:
    """``out[:] = camera.depth_from_disparity(disp)`` where ``out`` is already NaN: the same float32
    division, written in place of its three temporaries."""
    d = disp + np.float32(camera.doffs) if camera.doffs else disp  # (+0 changes no sign test)
    np.divide(np.float32(camera.focal_baseline), d, out=out, where=d > 0)


register(
    "depth",
    "sgbm-roi",
    SGBMRoiDepth,
    help="SGBM only in tracked objects' predicted boxes over a narrow disparity band (CPU real time)",
    config=SGBMRoiConfig,
)


def _auto(camera: StereoCamera) -> SGBMDepth:
    """Outside a Pipeline, which knows whether the source is live, ``auto`` is full-frame SGBM."""
    return SGBMDepth(camera)


register(
    "depth",
    "auto",
    _auto,
    help="sgbm-roi for live cameras, sgbm for recordings (chosen by the pipeline)",
)
