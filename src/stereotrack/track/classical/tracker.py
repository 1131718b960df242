"""ClassicalTracker: CPU tracking without learned weights (DESIGN.md §5b).

Per frame, at a working resolution (long side ``work_long_side``):

1. one dense DIS optical flow (current -> previous frame) shared by all objects;
2. each tracked object's previous mask is warped by the flow and re-segmented with colour GrabCut
   in a band around it; other objects are sure background there, so objects do not steal pixels;
   depth is only a soft cue (pixels far from the object in 3-D are demoted, never the mask's core);
3. overlaps left between objects are resolved (previous owner, then the nearer object);
4. a loss test (area collapse, colour mismatch with memory, 3-D jump) marks objects lost: they are
   reported present=False with an empty mask instead of following whatever covered them;
5. lost objects are searched for by back-projecting their remembered colour histogram over pixels
   above the support plane (RANSAC on stereo depth) and near their last 3-D position, verified by
   size and colour similarity, then re-segmented with GrabCut and reported under their original id.

The appearance memory (colour histogram, background histogram, area, 3-D position and radius) follows
only confident frames, like SAM2's memory bank keeps only valid frames.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, TypeVar

import cv2
import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.geometry import column_median
from stereotrack.motion_gate import MotionGate
from stereotrack.prompt import Prompt
from stereotrack.track.base import TrackOutput
from stereotrack.track.classical.appearance import (
    back_project,
    bin_index,
    colour_histogram,
    histogram_of_counts,
    ratio_table,
    similarity,
)
from stereotrack.track.classical.box_init import segment_box_contexts
from stereotrack.track.classical.coherent import background_motion, coherent_pixels, slid_onto_background
from stereotrack.track.classical.config import ClassicalTrackerConfig
from stereotrack.track.classical.fuse import fuse_prior
from stereotrack.track.classical.plane import Plane, fit_plane, point_map
from stereotrack.track.classical.propagate import (
    ColourSamples,
    anchored_cut,
    fit_models,
    sample_pixels,
    surroundings,
)
from stereotrack.track.classical.recover import Trusted, share_on
from stereotrack.track.classical.segment import (
    BGD,
    FGD,
    PR_BGD,
    PR_FGD,
    ColourModels,
    bbox,
    dilate,
    erode,
    expand_box,
    grow_from_points,
    keep_components,
    prior_labels,
    refine_mask,
    run_grabcut,
)

_FLOW_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}
_MIN_AREA_PX = 20  # below this (working resolution) a mask carries no usable appearance
_MIN_DEPTH_POINTS = 20  # valid depth pixels needed for a 3-D position
_T = TypeVar("_T")
Box = tuple[int, int, int, int]
"""(x0, y0, x1, y1), inclusive-exclusive (``segment.bbox``)."""
_Distance = tuple[Box, np.ndarray]
"""A box (x0, y0, x1, y1) and the 3-D distance of its points to an object (``_distance``)."""
DepthArg = np.ndarray | Callable[[], np.ndarray | None] | None
"""``step``'s depth: an array, None, or a callable that returns it (called after the flow has started,
so that depth computed on another thread overlaps the tracker's colour-only work)."""


@dataclass
class _Memory:
    """Last valid appearance of an object (updated only on confident frames)."""

    hist: np.ndarray
    bg_hist: np.ndarray
    area: float
    position: np.ndarray | None
    radius_m: float
    colour: ColourSamples | None = None
    """Colour samples (prompt frame + last confident frame) of the anchored propagation."""

    def expected_area(self, z: float | None) -> float:
        """Remembered pixel area rescaled to depth ``z`` (area ~ 1/z^2), as remembered without depth."""
        if z is None or not np.isfinite(z) or self.position is None or z <= 0:
            return self.area
        return self.area * float(self.position[2] / z) ** 2


@dataclass
class _Track:
    id: int
    mask: np.ndarray
    memory: _Memory
    lost: bool = False
    frames_lost: int = 0
    score: float = 1.0
    quality: float = float("nan")
    position: np.ndarray | None = None
    age: int = 0
    """Confident frames seen (the motion model is trusted from the third)."""
    centre: np.ndarray | None = None
    """Centroid (x, y) of the last mask, working px."""
    velocity_px: np.ndarray = field(default_factory=lambda: np.zeros(2, np.float32))
    """Image motion (px/frame) over confident frames: where a hidden object is searched for."""
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    """3-D step per frame (m), EMA: the motion model's prediction."""
    jitter_m: float = 0.0
    """EMA of the 3-D step's deviation from that prediction: the model's uncertainty."""
    shift: tuple[float, float] = (0.0, 0.0)
    """Last image motion of the object (working px/frame): widens its flow region when it moves fast."""
    anchors: dict[int, np.ndarray] = field(default_factory=dict)
    """3-D positions of the other visible objects when this one was lost: their shift since then
    estimates the camera's own motion, which moves a hidden object in the camera frame too."""
    trusted: Trusted | None = None
    """Last confident mask and image velocity: the 2-D motion prediction of recovery (``recover.py``)."""
    vouched: np.ndarray | None = None
    """Prior fusion: this frame's warped mask where the flow moves with the object (``coherent.py``),
    the pixels the fusion may defend; None: all of it."""
    probation: int = 0
    """Frames a re-found object still has to agree with that prediction before memory follows it."""
    slid: int = 0
    """Prior fusion: consecutive frames on which the mask moved with the background (``coherent.py``)."""
    gc_models: ColourModels = field(default_factory=ColourModels)
    """GrabCut path: colour models of the object's last cut, the next cut's warm start."""
    gc_step: int = -1
    """Step of that cut: models older than the previous frame are dropped (fresh fit)."""


@dataclass
class _Frame:
    """Per-frame data shared by all objects, at working resolution."""

    image: np.ndarray
    gray: np.ndarray
    index: np.ndarray
    points: np.ndarray | None = None
    height: np.ndarray | None = None
    plane: Plane | None = None
    claimed: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    bin_counts: list[np.ndarray] = field(default_factory=list)
    """The whole frame's colour-bin counts once computed (``_surround_histogram``)."""


def _norm3(d: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(d, axis=-1)`` of (..., 3) float32 offsets (consumed), bit for bit: the same
    squares summed in the same order, without the slow reduction over a 3-long axis."""
    np.multiply(d, d, out=d)
    out = d[..., 0] + d[..., 1]
    out += d[..., 2]
    return np.sqrt(out, out=out)


def _robust_position(
    points: np.ndarray | None, mask: np.ndarray, box: Box | None = None
) -> tuple[np.ndarray | None, float]:
    """Median 3-D point of a mask and its radius (80th percentile distance), or (None, 0). ``box``:
    ``bbox(mask)`` when the caller has it."""
    if points is None:
        return None, 0.0
    box = box or bbox(mask)  # gathered on the mask's box: the same points in the same order
    if box is None:
        return None, 0.0
    x0, y0, x1, y1 = box
    crop = points[y0:y1, x0:x1]
    p = crop[mask[y0:y1, x0:x1] & np.isfinite(crop[..., 2])]  # one gather: mask pixels with depth
    if len(p) < _MIN_DEPTH_POINTS:
        return None, 0.0
    c = column_median(p)  # np.median(p, axis=0), faster
    r = float(np.percentile(_norm3(p - c), 80))
    return c.astype(np.float32), min(r, 0.5)


def _centre(m: np.ndarray, box: Box | None = None) -> np.ndarray | None:
    box = box or bbox(m)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    ys, xs = np.nonzero(m[y0:y1, x0:x1])
    return np.array([xs.mean() + x0, ys.mean() + y0], np.float32)


def _enough_depth(depth: np.ndarray, fraction: float) -> bool:
    """``np.count_nonzero(np.isfinite(depth)) > fraction * depth.size``, counted in blocks of rows that
    stop once the count is reached (the same answer: the count only grows); a dense map reads 1/8."""
    need = fraction * depth.size
    step = max(1, -(-len(depth) // 8))
    seen = 0
    for y in range(0, len(depth), step):
        seen += int(np.count_nonzero(np.isfinite(depth[y : y + step])))
        if seen > need:
            return True
    return False


def _box_histogram(index: np.ndarray, m: np.ndarray, bins: int, box: Box | None) -> np.ndarray:
    """``colour_histogram(index, m, bins)`` counted on the mask's ``box`` (``bbox(m)``): the same bins."""
    if box is None:
        return colour_histogram(index, m, bins)
    x0, y0, x1, y1 = box
    return colour_histogram(index[y0:y1, x0:x1], m[y0:y1, x0:x1], bins)


def _frame_counts(index: np.ndarray, bins: int) -> np.ndarray:
    """``np.bincount(index.ravel(), minlength=bins**3)``: OpenCV's histogram of the 16-bit index is ~2x
    faster and exact (float32 counts are integers below 2^24)."""
    if bins**3 <= 2**16 and index.size < 2**24:
        hist = cv2.calcHist([index.astype(np.uint16)], [0], None, [bins**3], [0, bins**3])
        return hist.ravel().astype(np.int64)
    return np.bincount(index.ravel(), minlength=bins**3)


def _surround_histogram(
    index: np.ndarray, m: np.ndarray, bins: int, counts: list[np.ndarray], box: Box | None = None
) -> np.ndarray:
    """``colour_histogram(index, ~dilate(m, 3), bins)``: the frame's bin counts (computed once, kept in
    ``counts``) minus the dilated mask's, which are counted on its box only (``box``: ``bbox(m)``
    when the caller has it)."""
    if not counts:
        counts.append(_frame_counts(index, bins))
    h, w = m.shape
    box = box or bbox(m)
    if box is None:
        return histogram_of_counts(counts[0], bins)
    x0, y0, x1, y1 = expand_box(box, 4, w, h)  # dilate(m, 3) changes nothing beyond radius + 1
    inside = dilate(m[y0:y1, x0:x1], 3)
    own = np.bincount(index[y0:y1, x0:x1][inside], minlength=bins**3)
    return histogram_of_counts(counts[0] - own, bins)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    u = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / u if u else float("nan")


class ClassicalTracker:
    """Colour + stereo-depth tracker for the CPU: DIS flow warp, GrabCut, histogram re-identification.

    ``camera`` gives the intrinsics used to turn depth into 3-D points (support plane, 3-D gates); it
    may be at another resolution than the frames (same field of view is assumed). Without it a
    pinhole with fx = fy = image width is assumed, which keeps the depth cues roughly right.
    Depth is optional in ``step``; without it the tracker runs on colour and flow alone.
    """

    uses_depth = True
    """The pipeline computes this frame's depth before ``step`` (instead of beside it) and passes it in."""
    depth_later = True
    """``step`` also takes depth as a callable, resolved after the flow started (``DepthArg``)."""

    def __init__(self, camera: StereoCamera | None = None, config: ClassicalTrackerConfig | None = None):
        self.camera = camera
        self.config = config or ClassicalTrackerConfig()
        # Any: calc(I0, I1, None) is OpenCV's way to allocate the flow, which the cv2 stubs do not allow
        self._dis: Any = cv2.DISOpticalFlow.create(_FLOW_PRESETS[self.config.flow_preset])
        self._rng = np.random.default_rng(self.config.sample_seed)
        self._tracks: dict[int, _Track] = {}
        self._pending: dict[int, Prompt] = {}
        self._prev_gray: np.ndarray | None = None
        self._work_size: tuple[int, int] | None = None
        self._steps = 0
        self._pool: ThreadPoolExecutor | None = None
        self.last_plane: Plane | None = None
        """Support plane found in the last frame (working-resolution camera frame), None if none."""
        self.motion_gate: MotionGate | None = None
        """The 3-D tracks' prediction for this frame, set by the pipeline before ``step``: lost objects are
        searched for where it puts them, within its uncertainty (None: the fixed ``reid_gate_m``)."""

    # ---- prompts --------------------------------------------------------------------------------
    def add_object(
        self,
        obj_id: int,
        *,
        box: np.ndarray | None = None,
        points: np.ndarray | None = None,
        labels: np.ndarray | None = None,
        mask: np.ndarray | None = None,
    ) -> None:
        """Prompt a new object or correct an existing one; applied on the next ``step``.

        ``box`` ([x0, y0, x1, y1] px) and/or ``points`` (K, 2) (x, y) with ``labels`` (K,) (1 foreground,
        0 background; all foreground when omitted), or ``mask`` (H, W) bool: checked by
        :class:`stereotrack.prompt.Prompt` (the one rule of every tracker). With a box and points the
        box is segmented and the clicks correct it.
        """
        checked = Prompt.make(obj_id, box=box, points=points, labels=labels, mask=mask)
        if self.camera is not None:  # frame size known now: fail at the call, not a frame later
            checked = checked.validate(self.camera.width, self.camera.height)
        self._pending[int(obj_id)] = checked

    def remove_object(self, obj_id: int) -> None:
        if obj_id not in self._tracks and obj_id not in self._pending:
            raise KeyError(f"remove_object({obj_id}): unknown id; tracked ids are {self.object_ids}")
        self._tracks.pop(obj_id, None)
        self._pending.pop(obj_id, None)

    def reset(self) -> None:
        """Forget all objects, prompts and memory (the flow engine stays built)."""
        self._tracks.clear()
        self._pending.clear()
        self._prev_gray = None
        self._work_size = None
        self._steps = 0
        self._rng = np.random.default_rng(self.config.sample_seed)
        self.last_plane = None

    @property
    def object_ids(self) -> list[int]:
        return sorted(set(self._tracks) | set(self._pending))

    # ---- frame ------------------------------------------------------------------------------------
    def step(self, rgb: np.ndarray, depth: DepthArg = None) -> TrackOutput:
        """Track every object into this (H, W, 3) uint8 RGB frame (depth in m, NaN unknown, optional;
        or a callable returning it, see ``DepthArg``)."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"step: expected an (H, W, 3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
        H, W = rgb.shape[:2]
        if depth is not None and not callable(depth):
            self._check_depth(depth, H, W)
        self._pending = {i: p.validate(W, H) for i, p in self._pending.items()}
        # GrabCut's k-means draws from OpenCV's thread RNG: seed it per frame so that a run repeats
        # exactly (same frames, same masks) whatever ran before in this thread.
        cv2.setRNGSeed(self._steps)
        self._steps += 1
        cfg = self.config
        for t in self._tracks.values():
            t.frames_lost += int(t.lost)
            if t.trusted is not None:
                t.trusted.age += 1
        s = min(1.0, cfg.work_long_side / max(H, W))
        w, h = max(round(W * s), 1), max(round(H * s), 1)
        if self._work_size != (w, h):
            self._resize_state(w, h)
        frame = self._prepare_image(rgb, w, h)

        # Flow once for all objects: calc(cur, prev) gives cur(x) ~ prev(x + f(x)), the map remap needs.
        # It runs on a worker beside the colour preparation, this frame's depth (when the caller computes
        # it on another thread) and the point map.
        tracked = [t for i, t in self._tracks.items() if not t.lost and i not in self._pending]
        flow_job: Future[np.ndarray] | None = None
        if tracked and self._prev_gray is not None and self._expects_grabcut(depth):
            flow_job = self._submit(self._flow, frame.gray, self._prev_gray)
        self._prepare_colour(frame)
        if callable(depth):
            depth = depth()
            if depth is not None:
                self._check_depth(depth, H, W)
        self._prepare_depth(frame, depth, W, H, w, h)
        anchored = self._use_anchored(frame)
        flow = None if flow_job is None else flow_job.result()  # also before the anchored warp: one DIS
        if anchored:
            flow = None
        elif tracked and self._prev_gray is not None and flow is None:
            flow = self._flow(frame.gray, self._prev_gray)
        grid = None
        if flow is not None:
            gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
            grid = (gx + flow[..., 0], gy + flow[..., 1])

        # 1. Warp tracked objects' previous masks into this frame.
        warped: dict[int, np.ndarray] = {}
        for t in tracked:
            if anchored and self._prev_gray is not None:
                warped[t.id] = self._warp_roi(t, frame.gray, self._prev_gray)
            elif grid is None:
                warped[t.id] = t.mask.copy()
            else:
                m = cv2.remap(t.mask.astype(np.float32), grid[0], grid[1], cv2.INTER_LINEAR, borderValue=0)
                warped[t.id] = m > 0.5
        cores = {i: erode(m, self._core_px(m)) for i, m in warped.items()}

        # 2. Prompts (new objects and corrections) segment this frame from scratch: colour first, then
        # a depth-aware pass for boxes in which every other object is sure background.
        prompted: dict[int, np.ndarray] = {}
        boxes: dict[int, tuple[int, int, int, int]] = {}
        for obj_id, p in self._pending.items():
            prompted[obj_id], box = self._segment_prompt(p, frame, s, W, H)
            if box is not None:
                boxes[obj_id] = box
        self._pending.clear()
        if boxes and frame.points is not None and cfg.box_depth_refine:
            first = dict(prompted)
            for obj_id, box in boxes.items():
                others = np.zeros((h, w), bool)
                for j, m in first.items():
                    if j != obj_id:
                        others |= erode(m, 1)
                for c in cores.values():
                    others |= c
                prompted[obj_id] = self._depth_refine_box(first[obj_id] & ~others, box, frame, others)

        # 3. Propagate tracked objects: GrabCut in a band around the warped mask, others sure background.
        prompt_union = np.zeros((h, w), bool)
        for m in prompted.values():
            prompt_union |= m
        # GrabCut objects run on the worker threads, each with its own seed (the same masks whatever
        # the thread count); the anchored cut draws from the shared numpy RNG and stays sequential.
        found: dict[int, np.ndarray | Future[np.ndarray]] = {}
        inline: tuple[Any, ...] | None = None  # the latest cut, held back: the last one runs here
        for t in tracked:
            prior = warped[t.id] & ~prompt_union
            if np.count_nonzero(prior) < _MIN_AREA_PX:
                found[t.id] = np.zeros((h, w), bool)
                continue
            others = prompt_union.copy()
            for j, c in cores.items():
                if j != t.id:
                    others |= c
            core = cores[t.id] & ~prompt_union
            if self._use_anchored(frame) and t.memory.colour is not None:
                here = self._current_position(t, core, frame)
                band = self._band_px(prior, t.memory.expected_area(None if here is None else float(here[2])))
                far = self._far(frame, here, t.memory.radius_m, prior, 3 * band + 2)
                found[t.id] = self._anchored(t, prior, others, far, here, frame, t.vouched)
                continue
            seed = (self._steps * 1_000_003 + t.id * 7919) % 2**31
            if t.gc_step != self._steps - 1:  # no cut last frame (new, anchored, lost): fit afresh
                t.gc_models.reset()
            t.gc_step = self._steps
            if inline is not None:
                found[inline[0].id] = self._submit(self._propose, *inline)
            inline = (t, prior, others, core, frame, seed)
            found[t.id] = np.zeros(0, bool)  # placeholder: keeps the objects' order
        if inline is not None:
            # The last object's cut runs here rather than queueing behind the workers, where this thread
            # would only wait (3 objects on 2 workers: two rounds of cuts, now about 1.5). Each cut seeds
            # its own thread's RNG, so the masks do not depend on where it ran.
            done: Future[np.ndarray] = Future()
            done.set_result(self._propose(*inline))
            found[inline[0].id] = done
        proposals = {i: m if isinstance(m, np.ndarray) else m.result() for i, m in found.items()}
        if any(isinstance(m, Future) for m in found.values()):  # re-identification's GrabCut below:
            cv2.setRNGSeed(self._steps + 2**30)  # the same draws whether the cuts ran here or on workers

        # 4. Resolve overlaps: prompts win, then the previous owner, then the nearer object.
        self._resolve_overlaps(proposals, warped, frame)

        # 5. Loss test and memory update; prompted objects get a fresh memory.
        frame.claimed = prompt_union.copy()
        for obj_id, m in prompted.items():
            self._start_track(obj_id, m, frame)
        for t in tracked:
            self._update_track(t, proposals[t.id], warped[t.id], frame)
            if not t.lost:
                frame.claimed |= t.mask

        # 6. Re-identify lost objects among the pixels nobody holds.
        for t in self._tracks.values():
            if t.lost and t.id not in prompted:
                self._reidentify(t, frame)

        self._prev_gray = frame.gray
        self.last_plane = frame.plane
        return self._output(W, H, s)

    def _propose(
        self, t: _Track, prior: np.ndarray, others: np.ndarray, core: np.ndarray, frame: _Frame, seed: int
    ) -> np.ndarray:
        """One tracked object's GrabCut in a band around its warped mask (any thread: reads only)."""
        cv2.setRNGSeed(seed)  # OpenCV's RNG is per thread
        here = self._current_position(t, core, frame)
        band = self._band_px(prior, t.memory.expected_area(None if here is None else float(here[2])))
        pad = 3 * band + 2
        dist = self._distance(frame, here, prior, pad)  # shared by both cues: one pass over the points
        return refine_mask(
            frame.image,
            prior,
            core_px=self._core_px(prior),
            band_px=band,
            iterations=self.config.track_iterations,
            sure_bg=others,
            far=self._far(frame, here, t.memory.radius_m, prior, pad, dist),
            near=self._near(frame, here, t.memory.radius_m, prior, pad, dist),
            target_px=self.config.grabcut_target_px,
            models=t.gc_models,
            max_warm=self.config.grabcut_warm_runs,
        )

    def _submit(self, fn: Callable[..., _T], *args: Any) -> Future[_T]:
        """``fn(*args)`` on the worker pool, or right here with ``workers=1``."""
        if self.config.workers > 1:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.config.workers, thread_name_prefix="classical")
            return self._pool.submit(fn, *args)
        done: Future[_T] = Future()
        done.set_result(fn(*args))
        return done

    @staticmethod
    def _check_depth(depth: np.ndarray, H: int, W: int) -> None:
        if np.asarray(depth).shape != (H, W):
            raise ValueError(f"step: depth is {np.asarray(depth).shape}, the image is {(H, W)}")

    def _expects_grabcut(self, depth: DepthArg) -> bool:
        """Whether this frame will propagate with GrabCut (which needs the dense flow), known before
        the depth: a callable is assumed to bring usable depth, an array is judged on a 1/16 grid (a
        wrong guess only wastes the flow or computes it later; ``_prepare_depth`` decides)."""
        mode = self.config.propagation
        if mode != "auto":
            return mode == "grabcut"
        if depth is None or callable(depth):
            return depth is not None
        grid = np.asarray(depth)[::4, ::4]
        return bool(np.count_nonzero(np.isfinite(grid)) > self.config.min_depth_fraction * grid.size)

    def _flow(self, cur: np.ndarray, prev: np.ndarray) -> np.ndarray:
        """Dense flow cur -> prev at ``flow_scale`` of the working size, returned at working size."""
        f = self.config.flow_scale
        if f >= 1.0:
            return self._dis.calc(cur, prev, None)
        h, w = cur.shape
        return self._flow_at(cur, prev, (max(round(w * f), 8), max(round(h * f), 8)))

    def _flow_at(self, cur: np.ndarray, prev: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """Dense flow cur -> prev computed at ``size`` (w, h), returned at the images' size in their px."""
        h, w = cur.shape
        small = self._dis.calc(
            cv2.resize(cur, size, interpolation=cv2.INTER_AREA),
            cv2.resize(prev, size, interpolation=cv2.INTER_AREA),
            None,
        )
        flow = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
        flow[..., 0] *= w / size[0]
        flow[..., 1] *= h / size[1]
        return flow

    def _warp_roi(self, t: _Track, cur: np.ndarray, prev: np.ndarray) -> np.ndarray:
        """The object's mask warped by flow computed on its own region only, at a resolution chosen by
        its size (small or fast objects at full working resolution, large ones coarser)."""
        cfg = self.config
        box = bbox(t.mask)
        if box is None:
            return t.mask.copy()
        h, w = cur.shape
        a = float(np.sqrt(np.count_nonzero(t.mask)))
        margin = int(cfg.roi_margin_frac * a + 8 + np.hypot(*t.shift))
        x0, y0, x1, y1 = expand_box(box, margin, w, h)
        fs = min(1.0, max(cfg.flow_scale, cfg.flow_target_px / max(a, 1.0)))
        c, p = cur[y0:y1, x0:x1], prev[y0:y1, x0:x1]
        cw, ch = x1 - x0, y1 - y0
        size = (max(round(cw * fs), 16), max(round(ch * fs), 16))
        if size != (cw, ch):
            flow = self._flow_at(c, p, size)
        else:
            flow = self._dis.calc(np.ascontiguousarray(c), np.ascontiguousarray(p), None)
        gx, gy = np.meshgrid(np.arange(cw, dtype=np.float32), np.arange(ch, dtype=np.float32))
        m = cv2.remap(
            t.mask[y0:y1, x0:x1].astype(np.float32),
            gx + flow[..., 0],
            gy + flow[..., 1],
            cv2.INTER_LINEAR,
            borderValue=0,
        )
        out = np.zeros_like(t.mask)
        out[y0:y1, x0:x1] = m > 0.5
        inside = out[y0:y1, x0:x1]
        t.vouched = None
        if not inside.any():
            return out
        slid = False
        if cfg.prior_fusion and cfg.prior_flow_dev_frac > 0:
            tol = cfg.prior_flow_dev_frac * a + 1.0
            # Against a background that moves apart from the object's own recent motion, pixels moving
            # with the background are not vouched for, and a mask that mostly does has slid onto it
            # (``coherent.py``): coast it on the model below, as past an occluder.
            model = -t.velocity_px if t.age >= 3 else None  # as a flow (this frame -> last): -motion
            back = background_motion(flow, inside, model, tol)
            t.vouched = np.zeros_like(t.mask)
            t.vouched[y0:y1, x0:x1] = coherent_pixels(
                flow, inside, tol, back, model if back is not None else None
            )
            fired = model is not None and back is not None and slid_onto_background(flow, inside, model, back)
            t.slid = t.slid + 1 if fired else 0
            if fired and model is not None and back is not None:
                # An occluder as wide as the object (its remembered size: an occluded mask shrinks)
                # passes it within 2 sqrt(area) / |relative motion| frames; sliding longer than that,
                # the object itself moves with the background now: the flow is followed again.
                slid = t.slid <= 2.0 * np.sqrt(t.memory.area) / float(np.hypot(*(back - model)))
        # The object's own image motion (flow maps this frame to the previous one) ...
        shift = np.array([-flow[..., 0][inside].mean(), -flow[..., 1][inside].mean()], np.float32)
        dev = float(np.hypot(*(shift - t.velocity_px)))
        if slid or (cfg.max_shift_frac > 0 and t.age >= 3 and dev > cfg.max_shift_frac * a + 8.0):
            # ... departing abruptly from its constant-velocity model: the flow in its region is an
            # occluder's or the background's (a biker passing behind a tree). Coast: move the last
            # mask rigidly by the model and let the cut keep what is visible.
            t.shift = (float(t.velocity_px[0]), float(t.velocity_px[1]))
            t.vouched = None  # coasting rigidly: the whole mask moves with the model
            mat = np.array([[1, 0, t.velocity_px[0]], [0, 1, t.velocity_px[1]]], np.float32)
            return cv2.warpAffine(t.mask.astype(np.uint8), mat, (w, h), flags=cv2.INTER_NEAREST) > 0
        t.shift = (float(shift[0]), float(shift[1]))
        return out

    # ---- per-frame preparation ------------------------------------------------------------------
    def _resize_state(self, w: int, h: int) -> None:
        """A new working size (first frame or a resolution change): rescale masks, restart flow."""
        for t in self._tracks.values():
            t.mask = cv2.resize(t.mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
            t.trusted, t.probation = None, 0  # a prediction in the old pixels
        self._prev_gray = None
        self._work_size = (w, h)

    def _prepare_image(self, rgb: np.ndarray, w: int, h: int) -> _Frame:
        """The working-size image and its grey (all the flow needs); colour and depth follow."""
        H, W = rgb.shape[:2]
        img = rgb if (w, h) == (W, H) else cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
        img = np.ascontiguousarray(img)
        return _Frame(image=img, gray=cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), index=np.zeros(0, np.int32))

    def _prepare_colour(self, frame: _Frame) -> None:
        cfg = self.config
        img = frame.image
        frame.index = bin_index(img, cfg.hist_bins)
        if cfg.smooth_sigma > 0:
            frame.image = cv2.GaussianBlur(img, (0, 0), cfg.smooth_sigma)

    def _prepare_depth(
        self, frame: _Frame, depth: np.ndarray | None, W: int, H: int, w: int, h: int
    ) -> _Frame:
        cfg = self.config
        if depth is not None and not _enough_depth(depth, cfg.min_depth_fraction):
            # (next to) no confident pixel (``--depth none``, a blind sensor, stereo without signal):
            # no depth cues rather than a few stray ones, and the no-depth propagation
            depth = None
        if depth is not None:
            z = np.asarray(depth, dtype=np.float32)
            if (2 * w, 2 * h) == (W, H):  # OpenCV's nearest at half size reads (2x, 2y): a view, no pass
                z = z[::2, ::2]
            elif (w, h) != (W, H):
                z = np.asarray(cv2.resize(z, (w, h), interpolation=cv2.INTER_NEAREST))
            z = np.where(np.isfinite(z) & (z > 0), z, np.nan).astype(np.float32, copy=False)
            cam = self.camera.resized(w, h) if self.camera is not None else None
            fx, fy, cx, cy = (
                (cam.fx, cam.fy, cam.cx, cam.cy) if cam else (float(w), float(w), (w - 1) / 2, (h - 1) / 2)
            )
            frame.points = point_map(z, fx, fy, cx, cy)
            step = 4  # a grid subsample is plenty for a plane and keeps RANSAC at ~1-2 ms
            frame.plane = fit_plane(
                frame.points[::step, ::step].reshape(-1, 3),
                self._rng,
                inlier_m=cfg.plane_inlier_m,
                hypotheses=128 if self.last_plane is None else 32,
                samples=2000,
                previous=self.last_plane,
            )
            if frame.plane is not None:
                frame.height = frame.plane.height(frame.points)
        return frame

    def _use_anchored(self, frame: _Frame) -> bool:
        """Anchored graph cut (frozen colour models) or plain GrabCut in a band (with depth cues)."""
        mode = self.config.propagation
        return mode == "anchored" or (mode == "auto" and frame.points is None)

    def _anchored(
        self,
        t: _Track,
        prior: np.ndarray,
        others: np.ndarray,
        far: np.ndarray | None,
        here: np.ndarray | None,
        frame: _Frame,
        vouched: np.ndarray | None = None,
    ) -> np.ndarray:
        """One frozen-model graph cut around the warped mask (see ``propagate.py``); the prior fusion
        defends only the ``vouched`` pixels of it (all when None)."""
        cfg = self.config
        assert t.memory.colour is not None
        a = np.sqrt(np.count_nonzero(prior))
        band = max(cfg.band_min_px, int(cfg.anchored_band_frac * a))
        pad = 3 * band + 2
        labels = prior_labels(
            prior,
            self._core_px(prior),
            band,
            sure_bg=others,
            far=far,
            near=self._near(frame, here, t.memory.radius_m, prior, pad),
        )
        ring = surroundings(prior, cfg.ring_frac)
        bg = sample_pixels(frame.image, ring, cfg.colour_samples, self._rng)
        fg = t.memory.colour.object_samples(cfg.anchor_weight)
        p_obj = None
        if cfg.leak_guard:
            table = ratio_table(t.memory.colour.hist, colour_histogram(frame.index, ring, cfg.hist_bins))
            p_obj = cv2.blur(back_project(frame.index, table), (3, 3))
        models = fit_models(fg, bg)
        cut = (
            None
            if models is None
            else anchored_cut(frame.image, labels, fg, bg, cfg.target_px, p_obj, models)
        )
        if cut is None or models is None:
            return prior & (labels != BGD)
        if cfg.prior_fusion:  # the warped mask as a prior beside colour: the cut alone trims and shrinks
            fused = fuse_prior(
                frame.image,
                labels,
                prior if vouched is None else prior & vouched,
                cut,
                models,
                tau_px=cfg.prior_tau_frac * band,
                colour_weight=cfg.prior_colour_weight,
                radius_px=cfg.fusion_radius_px,
                eps=cfg.fusion_eps,
                sure=None if p_obj is None else p_obj >= 0.25,
                target_px=cfg.target_px,
            )
            if fused.any():
                return keep_components(fused, fused & (labels == FGD), min_frac=0.05)
        return keep_components(cut, labels == FGD, min_frac=0.05)

    def _core_px(self, m: np.ndarray) -> int:
        return int(self.config.core_frac * np.sqrt(np.count_nonzero(m)))

    def _band_px(self, m: np.ndarray, expected_area: float | None = None) -> int:
        """Uncertain band around a warped mask; wide enough for the growth depth predicts (an object
        approaching fast outgrows its flow-warped mask: at 2x the size the flow cannot follow)."""
        area = np.count_nonzero(m)
        band = max(self.config.band_min_px, int(self.config.band_frac * np.sqrt(area)))
        if expected_area is not None and expected_area > area:
            grow = (np.sqrt(expected_area) - np.sqrt(area)) / np.sqrt(np.pi)  # radius gain of a disc
            band = max(band, int(1.2 * grow) + self.config.band_min_px)
        return band

    def _far(
        self,
        frame: _Frame,
        position: np.ndarray | None,
        radius_m: float,
        around: np.ndarray | None = None,
        pad: int = 0,
        dist: _Distance | None = None,
    ) -> np.ndarray | None:
        """Pixels whose valid depth puts them outside the object's 3-D neighbourhood (soft cue).

        Evaluated only within ``pad`` px of the box of ``around`` (where GrabCut will look), else
        everywhere; pixels without depth are never far. ``dist``: ``_distance`` of the same arguments.
        """
        if frame.points is None or position is None:
            return None
        h, w = frame.gray.shape
        dist = dist or self._distance(frame, position, around, pad)
        assert dist is not None
        (x0, y0, x1, y1), d = dist
        far = np.zeros((h, w), bool)
        with np.errstate(invalid="ignore"):
            far[y0:y1, x0:x1] = d > 1.5 * radius_m + self.config.depth_gate_m
        return far

    @staticmethod
    def _distance(
        frame: _Frame, position: np.ndarray | None, around: np.ndarray | None, pad: int
    ) -> _Distance | None:
        """3-D distance of every point to ``position`` within ``pad`` px of the box of ``around`` (the
        whole frame when it is empty or None), with that box; None without points or position."""
        if frame.points is None or position is None:
            return None
        h, w = frame.gray.shape
        box = None if around is None else bbox(around)
        x0, y0, x1, y1 = (0, 0, w, h) if box is None else expand_box(box, pad, w, h)
        return (x0, y0, x1, y1), _norm3(frame.points[y0:y1, x0:x1] - position)

    def _near(
        self,
        frame: _Frame,
        position: np.ndarray | None,
        radius_m: float,
        around: np.ndarray,
        pad: int,
        dist: _Distance | None = None,
    ) -> np.ndarray | None:
        """Pixels clearly above the support plane and within the object's 3-D neighbourhood (``dist``:
        ``_distance`` of the same arguments)."""
        if not self.config.depth_grow or frame.height is None or frame.points is None or position is None:
            return None
        h, w = frame.gray.shape
        if bbox(around) is None:
            return None
        dist = dist or self._distance(frame, position, around, pad)
        assert dist is not None
        (x0, y0, x1, y1), d = dist
        near = np.zeros((h, w), bool)
        with np.errstate(invalid="ignore"):
            near[y0:y1, x0:x1] = (d <= radius_m + 0.5 * self.config.depth_gate_m) & (
                frame.height[y0:y1, x0:x1] > 2 * self.config.plane_min_height_m
            )
        return near

    # ---- prompts -> masks -----------------------------------------------------------------------
    def _segment_prompt(
        self, p: Prompt, frame: _Frame, s: float, W: int, H: int
    ) -> tuple[np.ndarray, tuple[int, int, int, int] | None]:
        """Working-resolution mask of a prompt, and the box (working px) when it was a box."""
        cfg = self.config
        h, w = frame.gray.shape
        if p.mask is not None:
            if (w, h) == (W, H):
                return p.mask.copy(), None
            return cv2.resize(p.mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0, None
        if p.box is not None:
            # Box corners to working pixels (pixel-centre convention), clipped to the image.
            x0, y0, x1, y1 = ((np.asarray(p.box, np.float64) + 0.5) * s - 0.5).tolist()
            b = (
                int(np.clip(np.floor(x0), 0, w - 1)),
                int(np.clip(np.floor(y0), 0, h - 1)),
                int(np.clip(np.ceil(x1) + 1, 1, w)),
                int(np.clip(np.ceil(y1) + 1, 1, h)),
            )
            # With depth the depth-aware second pass cleans the cut: keep the one context it was tuned on.
            fracs = cfg.box_context_fracs if frame.points is None else cfg.box_context_fracs[:1]
            m = segment_box_contexts(frame.image, b, fracs, cfg.init_iterations)
            if not m.any():  # GrabCut found nothing: the box itself is the honest fallback
                m = np.zeros((h, w), bool)
                m[b[1] : b[3], b[0] : b[2]] = True
            if p.points:  # box + clicks: foreground clicks are sure object, background clicks sure not
                pts = np.clip(np.round((p.points_array + 0.5) * s - 0.5), 0, [w - 1, h - 1]).astype(int)
                fg, bg = np.zeros((h, w), np.uint8), np.zeros((h, w), np.uint8)
                for (x, y), lab in zip(pts, p.labels, strict=True):
                    cv2.circle(fg if lab == 1 else bg, (int(x), int(y)), 3, 1, -1)
                m = refine_mask(
                    frame.image,
                    (m | (fg > 0)) & ~(bg > 0),
                    core_px=0,
                    band_px=self._band_px(m),
                    iterations=cfg.init_iterations,
                    sure_bg=bg > 0,
                    sure_fg=fg > 0,
                )
            return m, b
        pts = (p.points_array + 0.5) * s - 0.5
        labels = p.labels_array
        pts = np.clip(np.round(pts), 0, [w - 1, h - 1])
        z = None if frame.points is None else frame.points[..., 2]
        region = grow_from_points(frame.image, pts, labels, z, colour_tol=20.0, depth_tol_m=0.05)
        seeds = np.zeros((h, w), np.uint8)
        for x, y in pts[labels == 1].astype(int):
            cv2.circle(seeds, (int(x), int(y)), 3, 1, -1)
        region |= seeds > 0
        if np.count_nonzero(region) < 4 * _MIN_AREA_PX:
            region = dilate(region, 10)
        bg = np.zeros((h, w), np.uint8)
        for x, y in pts[labels == 0].astype(int):
            cv2.circle(bg, (int(x), int(y)), 3, 1, -1)
        # The grown region usually under-covers a textured object: let GrabCut grow it in rounds
        # (each round's band scales with the mask) until the mask stops growing.
        far = self._far(frame, *_robust_position(frame.points, region))  # growth may go anywhere
        m = region
        for _ in range(4):
            grown = refine_mask(
                frame.image,
                m,
                core_px=0,
                band_px=max(self._band_px(m), int(0.4 * np.sqrt(np.count_nonzero(m)))),
                iterations=cfg.init_iterations,
                sure_bg=bg > 0,
                far=far,
                sure_fg=seeds > 0,
            )
            if not grown.any():
                break
            done = np.count_nonzero(grown) <= 1.1 * np.count_nonzero(m)
            m = grown
            if done:
                break
        return (m if m.any() else region), None

    def _depth_refine_box(
        self, m: np.ndarray, b: tuple[int, int, int, int], frame: _Frame, others: np.ndarray
    ) -> np.ndarray:
        """Second GrabCut pass inside the box with depth as a soft cue.

        Pixels near the object in 3-D and above the table become probable foreground (recovers parts
        the colour pass missed); pixels on the table or far from it become probable background (drops
        table the box enclosed, e.g. inside a banana's curve). Nothing but other objects is forced:
        stereo sees the table through translucent objects, so the colour model has the last word.
        """
        assert frame.points is not None
        core = erode(m, self._core_px(m))
        pos, radius = _robust_position(frame.points, core)
        if pos is None:
            return m
        x0, y0, x1, y1 = b
        h, w = m.shape
        cx0, cy0, cx1, cy1 = expand_box(b, 6, w, h)
        crop = (slice(cy0, cy1), slice(cx0, cx1))
        inbox = np.zeros((cy1 - cy0, cx1 - cx0), bool)
        inbox[y0 - cy0 : y1 - cy0, x0 - cx0 : x1 - cx0] = True
        d = np.linalg.norm(frame.points[crop] - pos, axis=-1)
        gate = 1.5 * radius + self.config.depth_gate_m
        with np.errstate(invalid="ignore"):
            near, far = d <= gate, d > gate
            if frame.height is not None and self.config.box_plane_demote:
                hgt = frame.height[crop]
                near &= hgt > self.config.plane_min_height_m
                far |= hgt < 0.5 * self.config.plane_min_height_m
        mc = m[crop]
        labels = np.full(mc.shape, BGD, np.uint8)
        labels[inbox] = PR_BGD
        labels[inbox & near] = PR_FGD
        labels[mc] = PR_FGD
        labels[mc & far] = PR_BGD
        labels[core[crop] & ~far] = FGD  # the colour pass can enclose table: depth may demote its core
        labels[others[crop]] = BGD
        fg = run_grabcut(frame.image[crop], labels, self.config.track_iterations)
        if fg is None:
            return m
        out = np.zeros_like(m)
        out[crop] = keep_components(fg, labels == FGD, min_frac=0.05)
        return out if out.any() else m

    # ---- overlaps, loss test, memory ------------------------------------------------------------
    @staticmethod
    def _resolve_overlaps(
        proposals: dict[int, np.ndarray], warped: dict[int, np.ndarray], frame: _Frame
    ) -> None:
        ids = [i for i, m in proposals.items() if m.any()]
        if len(ids) < 2:
            return
        # Work on the box where objects overlap at all: cheap, and the result is the same.
        both = np.zeros_like(proposals[ids[0]])
        seen = np.zeros_like(both)
        for i in ids:
            both |= seen & proposals[i]
            seen |= proposals[i]
        box = bbox(both)
        if box is None:
            return
        x0, y0, x1, y1 = box
        crop = (slice(y0, y1), slice(x0, x1))
        stack = np.stack([proposals[i][crop] for i in ids])
        overlap = both[crop]
        prio = stack.astype(np.float32) * (1.0 + 2.0 * np.stack([warped[i][crop] for i in ids]))
        if frame.points is not None:  # nearer object wins ties: it is the one in front
            z = []
            for i in ids:  # each mask's depths gathered once, on its box (the same values in order)
                bx0, by0, bx1, by1 = bbox(proposals[i]) or (0, 0, 0, 0)
                zi = frame.points[by0:by1, bx0:bx1, 2][proposals[i][by0:by1, bx0:bx1]]
                z.append(np.nanmedian(zi) if np.isfinite(zi).any() else np.inf)
            order = np.argsort(np.asarray(z))
            rank = np.empty(len(ids))
            rank[order] = np.arange(len(ids))
            prio += (stack * (0.5 - 0.5 * rank / len(ids))[:, None, None]).astype(np.float32)
        winner = np.argmax(prio, axis=0)
        for k, i in enumerate(ids):
            proposals[i][crop] &= ~overlap | (winner == k)

    def _new_memory(self, m: np.ndarray, frame: _Frame) -> _Memory:
        cfg = self.config
        pos, radius = _robust_position(frame.points, m)
        hist = colour_histogram(frame.index, m, cfg.hist_bins)
        samples = sample_pixels(frame.image, m, cfg.colour_samples, self._rng)
        return _Memory(
            hist=hist,
            bg_hist=_surround_histogram(frame.index, m, cfg.hist_bins, frame.bin_counts),
            area=float(np.count_nonzero(m)),
            position=pos,
            radius_m=radius,
            colour=ColourSamples(anchor=samples, recent=samples, hist=hist.copy()),
        )

    def _start_track(self, obj_id: int, m: np.ndarray, frame: _Frame) -> None:
        mem = self._new_memory(m, frame)
        self._tracks[obj_id] = _Track(
            id=obj_id,
            mask=m,
            memory=mem,
            lost=not m.any(),
            score=1.0 if m.any() else 0.0,
            position=mem.position,
            centre=_centre(m),
        )

    def _update_track(self, t: _Track, m: np.ndarray, warped: np.ndarray, frame: _Frame) -> None:
        cfg = self.config
        mem = t.memory
        # Everything below is counted on the mask's box (found once): the same pixels in the same order.
        box = bbox(m)
        crop = (slice(0, 0), slice(0, 0)) if box is None else (slice(box[1], box[3]), slice(box[0], box[2]))
        area = float(np.count_nonzero(m[crop]))
        n_warped = int(np.count_nonzero(warped))
        inter = int(np.count_nonzero(m[crop] & warped[crop]))  # |m & warped|: m is empty off its box
        pos, radius = _robust_position(frame.points, m, box) if area >= _MIN_AREA_PX else (None, 0.0)
        ref = pos if pos is not None else t.position
        expected = mem.expected_area(None if ref is None else float(ref[2]))
        lost = area < max(cfg.lost_area_ratio * expected, _MIN_AREA_PX)
        sim = 0.0
        if not lost:
            hist = _box_histogram(frame.index, m, cfg.hist_bins, box)
            sim = similarity(hist, mem.hist)
            lost = sim < cfg.lost_min_similarity
            if pos is not None and t.position is not None:
                jump = float(np.linalg.norm(pos - t.position - t.velocity)) > self._jump_gate_m(t)
                # A jump the image vouches for (the mask holds the flow-warped one, same colours, the
                # size its new depth predicts) is motion the model has not seen yet (a fast approach),
                # not a switch to another object.
                held = inter / max(n_warped, 1)
                lost |= jump and not (held > 0.6 and sim > 0.8 and area / expected > 0.6)
        if not lost and t.probation > 0:  # re-found: must stay where the motion model puts it
            t.probation -= 1
            lost = t.trusted is not None and not t.trusted.agrees(m, cfg.reid_confirm_overlap)
        if lost:
            self._mark_lost(t, frame.gray.shape)
            t.anchors = {
                u.id: u.position.copy()
                for u in self._tracks.values()
                if u.id != t.id and not u.lost and u.position is not None
            }
            return
        ratio = min(area / expected, expected / area)
        t.mask, t.lost, t.frames_lost = m, False, 0
        t.centre = _centre(m, box)
        t.score = float(np.clip(sim * np.sqrt(ratio), 0.0, 1.0))
        union = int(area) + n_warped - inter
        t.quality = inter / union if union else float("nan")  # _iou(m, warped)
        if pos is not None:
            if t.position is not None:  # constant-velocity model: EMA of the 3-D step, its spread
                step = pos - t.position
                resid = float(np.linalg.norm(step - t.velocity))
                t.velocity = 0.5 * t.velocity + 0.5 * step
                t.jitter_m = 0.7 * t.jitter_m + 0.3 * resid
            t.position = pos
        # Memory follows confident frames only, so a gradual occlusion cannot rewrite it (nor a
        # re-found object on probation). With the prior fusion, confident means the mask agrees with
        # its warp and has not shrunk under 0.75 of memory; it may outgrow memory (a two-sided ratio
        # froze the memory of a growing object for good). The shrink bound keeps a disc passing
        # behind a trunk from handing recovery a sliver as its last confident mask.
        if cfg.prior_fusion and self._use_anchored(frame):
            agrees = t.quality > 0.75 and area > 0.75 * expected
        else:
            agrees = ratio > 0.75
        if agrees and sim > 0.7 and t.probation == 0:
            a = cfg.memory_rate
            shift = np.asarray(t.shift, np.float32)
            spread = 0.0 if t.trusted is None else t.trusted.spread  # EMA of |step - model|, like jitter_m
            spread = 0.7 * spread + 0.3 * float(np.hypot(*(shift - t.velocity_px)))
            t.velocity_px = 0.5 * t.velocity_px + 0.5 * shift
            t.trusted = Trusted(m, t.velocity_px.copy(), spread=spread)
            t.age += 1
            mem.hist = (1 - a) * mem.hist + a * hist
            mem.bg_hist = (1 - a) * mem.bg_hist + a * _surround_histogram(
                frame.index, m, cfg.hist_bins, frame.bin_counts, box
            )
            if mem.colour is not None and self._use_anchored(frame):
                mem.colour.recent = sample_pixels(frame.image, m, cfg.colour_samples, self._rng)
            mem.area = (1 - a) * (expected if pos is not None else mem.area) + a * area
            if pos is not None:  # position and area stay paired: expected_area rescales by depth
                mem.position = pos
                mem.radius_m = (1 - a) * mem.radius_m + a * radius if mem.radius_m > 0 else radius

    def _mark_lost(self, t: _Track, shape: tuple[int, int]) -> None:
        t.lost, t.frames_lost = True, 1
        t.gc_models.reset()
        t.mask = np.zeros(shape, bool)
        t.score, t.quality = 0.0, float("nan")

    def _reidentify(self, t: _Track, frame: _Frame) -> None:
        cfg = self.config
        mem = t.memory
        # Without depth the motion model is the second witness while its prediction is recent.
        predicted = region = None
        if self._use_anchored(frame) and t.trusted is not None and t.trusted.age <= cfg.reid_predict_frames:
            predicted, region = t.trusted.predict(), t.trusted.region()
            if cfg.reid_at_prediction and self._recover_at_prediction(t, predicted, frame):
                return
        prob = back_project(frame.index, ratio_table(mem.hist, mem.bg_hist))
        prob = cv2.blur(prob, (5, 5))  # per-pixel colour votes are noisy; vote over a neighbourhood
        cand = (prob > cfg.reid_threshold) & ~frame.claimed
        with np.errstate(invalid="ignore"):
            if frame.height is not None:
                cand &= ~(frame.height < cfg.plane_min_height_m)  # on/below the table (NaN kept)
            ref, gate = self._reid_region(t)
            if frame.points is not None and ref is not None:
                cand &= ~(np.linalg.norm(frame.points - ref, axis=-1) > gate)
        if frame.points is None and t.centre is not None:  # no depth: gate around the 2-D prediction
            h, w = cand.shape
            cx, cy = t.centre + t.velocity_px * t.frames_lost
            r = np.sqrt(mem.area) * (cfg.reid_gate_frac + cfg.reid_gate_growth_frac * t.frames_lost)
            yy, xx = np.ogrid[:h, :w]
            cand &= (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
        cand = cv2.morphologyEx(cand.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        _, lab, stats, _ = cv2.connectedComponentsWithStats(cand, connectivity=8)
        areas = stats[1:, cv2.CC_STAT_AREA]
        # Loose size pre-filter (the object's depth may have changed 2x); exact check per component.
        lo, hi = cfg.reid_min_area_frac * mem.area / 4, cfg.reid_max_area_frac * mem.area * 4
        ok = np.flatnonzero((areas >= lo) & (areas <= hi))
        # Without depth no 3-D gate vouches for a candidate: look-alike background must match closer.
        min_sim = cfg.reid_min_similarity if frame.points is not None else cfg.reid_min_similarity_no_depth
        best, best_sim, best_expected = None, min_sim, mem.area
        for k in ok[np.argsort(-areas[ok])][:8] + 1:  # a handful of components, not pixels
            comp = lab == k
            cpos, _ = _robust_position(frame.points, comp)
            motion = self.motion_gate
            if cpos is not None and motion is not None and not motion.accepts(t.id, cpos, mem.radius_m):
                continue  # not where the object's 3-D track puts it
            expected = mem.expected_area(None if cpos is None else float(cpos[2]))
            if not cfg.reid_min_area_frac * expected <= areas[k - 1] <= cfg.reid_max_area_frac * expected:
                continue
            if region is not None and share_on(comp, region) < cfg.reid_confirm_overlap:
                continue  # a look-alike off the object's path (motion disagrees)
            sim = similarity(colour_histogram(frame.index, comp, cfg.hist_bins), mem.hist)
            if sim > best_sim:
                best, best_sim, best_expected = comp, sim, expected
        if best is None:
            return
        m = refine_mask(
            frame.image,
            best,
            core_px=self._core_px(best),
            band_px=self._band_px(best),
            iterations=cfg.init_iterations,
            sure_bg=frame.claimed,
        )
        area = float(np.count_nonzero(m))
        if area < cfg.reid_min_area_frac * best_expected:
            return
        sim = similarity(colour_histogram(frame.index, m, cfg.hist_bins), mem.hist)
        if sim < min_sim:
            return
        ratio = min(area / best_expected, best_expected / area)
        t.mask, t.lost, t.frames_lost, t.anchors = m, False, 0, {}
        t.score = float(np.clip(sim * np.sqrt(ratio), 0.0, 1.0))
        t.quality = _iou(m, best)
        pos, _ = _robust_position(frame.points, m)
        t.position = pos if pos is not None else t.position
        t.centre = _centre(m)
        frame.claimed |= m

    def _recover_at_prediction(self, t: _Track, predicted: np.ndarray, frame: _Frame) -> bool:
        """Re-segment a lost object where its motion model puts it (no depth): the last confident mask
        coasted by its image velocity is the prior of one frozen-model cut; the cut is the object
        again when its size and colour agree with memory (``recover.py``)."""
        cfg = self.config
        mem = t.memory
        if mem.colour is None:
            return False
        prior = predicted & ~frame.claimed
        if np.count_nonzero(prior) < _MIN_AREA_PX:
            return False
        m = self._anchored(t, prior, frame.claimed, None, None, frame)
        area = float(np.count_nonzero(m))
        if not cfg.reid_min_area_frac * mem.area <= area <= cfg.reid_max_area_frac * mem.area:
            return False
        sim = similarity(colour_histogram(frame.index, m, cfg.hist_bins), mem.hist)
        if sim < cfg.reid_min_similarity_coast:
            return False
        ratio = min(area / mem.area, mem.area / area)
        t.mask, t.lost, t.frames_lost, t.anchors = m, False, 0, {}
        t.score = float(np.clip(sim * np.sqrt(ratio), 0.0, 1.0))
        t.quality = _iou(m, prior)
        t.centre = _centre(m)
        t.probation = cfg.reid_confirm_frames
        frame.claimed |= m
        return True

    def _current_position(self, t: _Track, core: np.ndarray, frame: _Frame) -> np.ndarray | None:
        """Where the object is in 3-D now, for the depth cues: this frame's depth under the warped
        mask's core when it has enough valid pixels (a fast approach moves it far from last frame's
        position), else the motion model's prediction."""
        box = None if frame.points is None else bbox(core)
        if frame.points is not None and box is not None:
            x0, y0, x1, y1 = box  # gathered on the core's box: the same points in the same order
            p = frame.points[y0:y1, x0:x1][core[y0:y1, x0:x1]][::4]  # a quarter of the core: plenty
            p = p[np.isfinite(p[:, 2])]
            if len(p) >= _MIN_DEPTH_POINTS:
                return column_median(p).astype(np.float32)  # np.median(p, axis=0), faster
        return None if t.position is None else t.position + t.velocity

    def _reid_region(self, t: _Track) -> tuple[np.ndarray | None, float]:
        """Where (camera frame) and how far (m) to search a lost object in 3-D: the 3-D track's
        prediction and uncertainty when the pipeline set ``motion_gate`` and the track is live, else the
        last position (moved with its neighbours) within the fixed ``reid_gate_m`` growing per frame."""
        region = None if self.motion_gate is None else self.motion_gate.search_region(t.id, t.memory.radius_m)
        if region is not None:
            return region
        cfg = self.config
        return self._predicted_position(t), cfg.reid_gate_m + cfg.reid_gate_growth_m * t.frames_lost

    def _jump_gate_m(self, t: _Track) -> float:
        """How far (m) the object may land from its constant-velocity prediction before it is judged
        lost: the fixed floor ``max_jump_m`` plus its speed and the spread of its recent steps (fast
        approaches are motion, not loss), measured from the last position plus the velocity."""
        return self.config.max_jump_m + 0.5 * float(np.linalg.norm(t.velocity)) + 3.0 * t.jitter_m

    def _predicted_position(self, t: _Track) -> np.ndarray | None:
        """Where a lost object should be now in the camera frame: its last position moved by the
        median shift of the objects that were visible with it (static scene, moving camera)."""
        ref = t.memory.position if t.memory.position is not None else t.position
        if ref is None:
            return None
        shifts = [
            u.position - t.anchors[u.id]
            for u in self._tracks.values()
            if u.id in t.anchors and not u.lost and u.position is not None
        ]
        return ref + np.median(np.stack(shifts), axis=0) if shifts else ref

    # ---- output -----------------------------------------------------------------------------------
    def _output(self, W: int, H: int, s: float) -> TrackOutput:
        ids = sorted(self._tracks)
        if not ids:
            return TrackOutput.empty(H, W)
        masks = np.zeros((len(ids), H, W), bool)
        h, w = self._tracks[ids[0]].mask.shape
        f = W // w
        # A power-of-two upscale maps pixel centres to the same source positions on a crop of the frame
        # as on the frame, so upsampling the mask's box (2 px of empty margin: the border rows the
        # interpolation reads are empty either way) gives the frame's pixels there, at the object's cost.
        on_box = f > 1 and (f * w, f * h) == (W, H) and f & (f - 1) == 0
        for k, i in enumerate(ids):
            m = self._tracks[i].mask
            box = bbox(m)
            if box is None:
                continue
            if s == 1.0:
                masks[k] = m
            elif on_box:
                x0, y0, x1, y1 = expand_box(box, 2, w, h)
                crop = m[y0:y1, x0:x1].view(np.uint8) * 255
                up = cv2.resize(crop, (f * (x1 - x0), f * (y1 - y0)), interpolation=cv2.INTER_LINEAR)
                np.greater(up, 127, out=masks[k, f * y0 : f * y1, f * x0 : f * x1])
            else:  # smooth upsampling: threshold a linearly interpolated mask, not nearest blocks
                up = cv2.resize(m.view(np.uint8) * 255, (W, H), interpolation=cv2.INTER_LINEAR)
                np.greater(up, 127, out=masks[k])
        tr = [self._tracks[i] for i in ids]
        return TrackOutput(
            ids=np.asarray(ids, np.int64),
            masks=masks,
            scores=np.asarray([t.score for t in tr], np.float64),
            ious=np.asarray([t.quality for t in tr], np.float64),
            present=np.asarray([not t.lost for t in tr], bool),
        )
