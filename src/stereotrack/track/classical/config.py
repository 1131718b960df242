"""Settings of the classical (CPU, no weights) tracker."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from stereotrack.config import Range

_FLOW_PRESETS = ("ultrafast", "fast", "medium")
_PROPAGATION = ("auto", "grabcut", "anchored")


@dataclass(frozen=True)
class ClassicalTrackerConfig:
    """Tuning of ``ClassicalTracker``; the defaults are what the synthetic benchmark was tuned on."""

    work_long_side: Annotated[int, Range(ge=64, le=8192)] = 640
    """Long side (px) of the internal working resolution; larger frames are downscaled, masks upsampled."""
    flow_preset: str = "medium"
    """DIS optical-flow preset: 'ultrafast', 'fast' or 'medium' (accuracy vs. speed)."""
    flow_scale: Annotated[float, Range(ge=0.1, le=1)] = 0.5
    """Optical flow is computed at this fraction of the working size and upsampled (GrabCut fixes the
    last pixel of error; medium preset at 0.5 costs ~11 ms CPU vs ~42 ms at full size for 640x360)."""
    hist_bins: Annotated[int, Range(ge=2, le=64)] = 16
    """Colour histogram bins per RGB channel (bins^3 joint bins) for appearance memory and re-ID."""
    init_iterations: Annotated[int, Range(ge=1, le=100)] = 5
    """GrabCut iterations when an object is prompted."""
    track_iterations: Annotated[int, Range(ge=1, le=100)] = 2
    """GrabCut iterations per frame while tracking (the flow-warped mask is already a good start)."""
    band_frac: Annotated[float, Range(ge=0, le=1)] = 0.12
    """Half-width of the uncertain band around the warped mask, as a fraction of sqrt(mask area)."""
    band_min_px: Annotated[int, Range(ge=0, le=1000)] = 5
    """Smallest uncertain band half-width, px (at working resolution)."""
    core_frac: Annotated[float, Range(ge=0, le=1)] = 0.12
    """Erosion depth of the sure-foreground core, as a fraction of sqrt(mask area)."""
    box_context_fracs: Annotated[tuple[float, ...], Range(ge=0, le=10)] = (0.15, 1.0)
    """A box prompt is cut by GrabCut once per context margin (fraction of the box's long side) and
    the cut whose own tight box best matches the prompt box is kept (``box_init.py``). With depth only
    the first is used (the depth-aware second pass cleans the cut; fruit-3 lost 0.04 IoU with both)."""
    box_depth_refine: bool = True
    """After the box GrabCut, run a second pass with depth as a soft cue (needs depth in ``step``)."""
    box_plane_demote: bool = True
    """In that pass, pixels on the support plane start as probable background (the colour model can
    still claim them, which keeps translucent objects whole)."""
    depth_grow: bool = True
    """While tracking, pixels of the band clearly above the table and near the object in 3-D start as
    probable foreground (recovers parts the colour model lost, e.g. a banana's highlight)."""
    depth_gate_m: Annotated[float, Range(ge=0, le=10)] = 0.06
    """Slack (m) beyond the object's own 3-D radius within which pixels may belong to it (soft cue)."""
    plane_inlier_m: Annotated[float, Range(gt=0, le=1)] = 0.008
    """RANSAC inlier distance of the support plane at 1 m depth (grows with depth squared)."""
    plane_min_height_m: Annotated[float, Range(ge=0, le=1)] = 0.01
    """Pixels this far above the support plane count as 'above the table' for re-identification."""
    lost_area_ratio: Annotated[float, Range(ge=0, le=1)] = 0.2
    """Object judged lost when its mask shrinks below this fraction of the remembered area."""
    lost_min_similarity: Annotated[float, Range(ge=0, le=1)] = 0.45
    """Object judged lost when its colour histogram's similarity to memory falls below this."""
    max_jump_m: Annotated[float, Range(gt=0, le=100)] = 0.2
    """Object judged lost when its 3-D centroid lands farther than this from the motion model's
    prediction (m), plus the model's speed and 3x its recent deviation (see ``_jump_gate_m``)."""
    max_shift_frac: Annotated[float, Range(ge=0, le=10)] = 0.25
    """Anchored: when the flow in an object's region departs from its constant-velocity image motion by
    more than this fraction of sqrt(area) + 8 px, the flow is an occluder's: the last mask coasts on
    the motion model instead (0 disables)."""
    reid_threshold: Annotated[float, Range(ge=0, le=1)] = 0.55
    """Back-projected P(object | colour) above which a pixel is a re-identification candidate."""
    reid_min_area_frac: Annotated[float, Range(ge=0, le=1)] = 0.3
    """A re-identification candidate must cover at least this fraction of the remembered area."""
    reid_max_area_frac: Annotated[float, Range(ge=1, le=100)] = 3.0
    """... and at most this multiple of it."""
    reid_min_similarity: Annotated[float, Range(ge=0, le=1)] = 0.6
    """Histogram similarity to memory a candidate needs to be accepted as the lost object."""
    reid_min_similarity_no_depth: Annotated[float, Range(ge=0, le=1)] = 0.85
    """The same without depth, where no 3-D gate rules out look-alike background."""
    reid_predict_frames: Annotated[int, Range(ge=0, le=1000)] = 25
    """Without depth, for this many frames after an object's last confident frame its 2-D motion
    prediction (``recover.py``) is trusted: re-identification candidates must lie on it
    (``reid_confirm_overlap``); later the search goes by appearance alone (the object may be anywhere)."""
    reid_at_prediction: bool = True
    """Without depth, a lost object is first re-segmented where its last confident mask, coasted by
    its image velocity, puts it (``recover.py``): the motion model vouches for that candidate."""
    reid_min_similarity_coast: Annotated[float, Range(ge=0, le=1)] = 0.8
    """Histogram similarity that candidate needs (between the 3-D-gated 0.6 and the free 0.85: the
    motion model vouches for its place, as the 3-D gate does with depth)."""
    reid_confirm_frames: Annotated[int, Range(ge=0, le=100)] = 3
    """Without depth, an object re-found at its motion prediction is on probation this many frames: its
    memory is not written, and it is lost again when it leaves the prediction (0: off)."""
    reid_confirm_overlap: Annotated[float, Range(ge=0, le=1)] = 0.3
    """Share of a candidate's (or a re-found object's) mask that must lie on the prediction (the last
    confident mask coasted by its image velocity)."""
    reid_gate_m: Annotated[float, Range(ge=0, le=100)] = 0.25
    """Re-identification searches within this 3-D distance (m) of the last known position ..."""
    reid_gate_growth_m: Annotated[float, Range(ge=0, le=10)] = 0.02
    """... plus this much per frame lost (the object may have moved while hidden)."""
    reid_gate_frac: Annotated[float, Range(ge=0, le=100)] = 1.0
    """Without depth, re-identification searches within this many sqrt(area) of the object's 2-D
    constant-velocity prediction ..."""
    reid_gate_growth_frac: Annotated[float, Range(ge=0, le=10)] = 0.25
    """... plus this much per frame lost."""
    memory_rate: Annotated[float, Range(ge=0, le=1)] = 0.2
    """Rate at which the appearance memory (histogram, area) follows confident frames (EMA weight)."""
    propagation: str = "auto"
    """How a tracked mask is carried into the next frame: 'grabcut' (GrabCut in a band around the
    flow-warped mask, re-fitting its colour models every frame; depth as a soft cue), 'anchored' (one
    graph cut with colour models frozen to the prompt frame + the last confident frame and the
    object's current surroundings: no drift onto the background; see ``propagate.py``) or 'auto'
    (anchored on frames without depth, grabcut with depth: what the synthetic figures were tuned on)."""
    anchored_band_frac: Annotated[float, Range(ge=0, le=1)] = 0.2
    """Anchored: half-width of the uncertain band around the warped mask, fraction of sqrt(area)
    (wider than GrabCut's: frozen models do not follow a leak, and fast motion needs the room)."""
    anchor_weight: Annotated[float, Range(ge=0, le=1)] = 0.8
    """Anchored: share of prompt-frame samples in the object colour model (the rest from the last
    confident frame): adapts to lighting and turning, cannot drift away from the prompt entirely."""
    ring_frac: Annotated[float, Range(gt=0, le=10)] = 0.5
    """Anchored: the background model is sampled in a ring of this fraction of sqrt(area) around the
    warped mask (the object's own surroundings, not the whole frame)."""
    colour_samples: Annotated[int, Range(ge=10, le=1_000_000)] = 2000
    """Anchored: pixel samples per colour model (k-means GMM fit cost is linear in it)."""
    flow_target_px: Annotated[int, Range(ge=8, le=8192)] = 160
    """Anchored: flow runs on each object's region at the scale that brings its sqrt(area) to this
    (never finer than the working resolution, never coarser than ``flow_scale``): small and fast
    objects get full-resolution flow, large ones the cheaper coarse flow."""
    roi_margin_frac: Annotated[float, Range(ge=0, le=10)] = 0.5
    """Anchored: the flow region is the mask's box grown by this fraction of sqrt(area) + 8 px + the
    object's last image motion."""
    leak_guard: bool = True
    """Anchored: sure-foreground core pixels whose colour the prompt-frame histogram hardly shows
    (P(object | colour) < 0.25 against the surroundings) may be cut away (a leak that reached the core)."""
    prior_fusion: bool = True
    """Anchored: after the cut, each uncertain pixel is decided by the colour models' log-likelihood
    ratio plus the warped mask's inner distance as a prior, smoothed by a guided filter, within the
    union of cut and warped mask (``fuse.py``): parts the colour model finds ambiguous are kept while
    the flow vouches for them instead of being trimmed frame after frame; where the background moves
    apart from the object's own recent motion, only pixels moving with the object are vouched for and
    a mask that mostly moves with the background has slid and coasts on the motion model
    (``coherent.py``); memory follows frames whose mask agrees with its warp and has not shrunk below
    0.75 of the remembered area. DAVIS dev, ``--depth none``, J&F over sample seeds 0 / 1 / 2: mask
    prompt 0.709 / 0.691 / 0.702 without -> 0.791 / 0.783 / 0.773 with (bmx-trees 0.46 / 0.39 / 0.42 ->
    0.55 / 0.56 / 0.47), box prompt 0.628 / 0.645 / 0.626 -> 0.672 / 0.677 / 0.683 (bmx-trees 0.35 /
    0.45 / 0.36 -> 0.40 / 0.41 / 0.43); the synthetic demo runs with depth (GrabCut path), unchanged.
    False: the cut's mask as it is (and ``target_px`` 160 scored better there)."""
    prior_colour_weight: Annotated[float, Range(gt=0, le=10)] = 0.5
    """Prior fusion: weight of the colour log-likelihood ratio (pixels' colours are not independent
    evidence: the raw GMM ratio is overconfident)."""
    prior_tau_frac: Annotated[float, Range(gt=0, le=10)] = 0.33
    """Prior fusion: the prior's log-odds grow by one per this fraction of the band (px) inside the
    warped mask's edge (and fall as fast outside): the band is how far the flow may be off."""
    prior_flow_dev_frac: Annotated[float, Range(ge=0, le=10)] = 0.1
    """Prior fusion: the warped mask is a prior only where the flow departs from the object's motion
    (its median flow; its constant-velocity model where the surroundings move apart from that by more
    than the same tolerance) by at most this fraction of sqrt(area) + 1 px (``coherent.py``): a leak
    on the background or an occluder sweeping past moves otherwise (0: the whole warped mask and no
    slide test; DAVIS dev, seeds 0-2, before the background test: 0.1 scored box 0.63-0.67 and mask
    0.74-0.75, 0.2 box 0.60-0.62 and mask 0.74-0.75)."""
    fusion_radius_px: Annotated[int, Range(ge=1, le=64)] = 4
    """Prior fusion: guided-filter radius (working px) that snaps the posterior's 0.5 level to edges."""
    fusion_eps: Annotated[float, Range(gt=0, le=1)] = 1e-3
    """Prior fusion: guided-filter regulariser (colours in [0, 1]): smaller follows weaker edges."""
    target_px: Annotated[int, Range(ge=8, le=8192)] = 110
    """Anchored: an object whose sqrt(area) exceeds this (working px) is cut (and prior-fused) at a
    reduced resolution that brings it to this size: the cost per object is bounded, the mask is
    upsampled smoothly (with ``prior_fusion`` 110 scored better than 160 and cost ~30 % less CPU;
    without it 160 was the better)."""
    grabcut_target_px: Annotated[int, Range(ge=0, le=8192)] = 0
    """GrabCut path (frames with depth): a tracked object whose sqrt(area) exceeds this (working px) is
    cut at the reduced resolution that brings it to this size, the cut snapped back to the image's
    edges at full resolution (``segment.refine_mask``); 0: always at working resolution. GrabCut's
    cost is linear in its pixels; the boundary's loss depends on this size, not the object's (sharp-
    edged blob, 108-197 px: IoU -0.8/size upsampled, < 0.002 snapped). Measured at 64 (under load):
    720p fruit-1, 3 objects growing 28 -> 104 px, GT depth, tracker CPU interleaved, one thread:
    52.0 -> 47.1 ms/frame, IoU 0.9826 -> 0.9828; demo IoU within 0.002 everywhere, fast apple kept;
    but sgbm-roi's depth error inside cup-dark's GT masks moves from +0.43 to +0.76 mm over full-frame
    SGBM (which pixels its regions cover follows the masks: 72 gave +0.46, 88 +0.65), past the 0.5 mm
    bound, so it is off. At 48 the cut's smoothness outweighs colour on large low-contrast objects,
    which erode frame after frame (controller-dark 0.950 -> 0.889, occlusion's occluder 0.99 -> 0.80)."""
    grabcut_warm_runs: Annotated[int, Range(ge=0, le=10000)] = 8
    """GrabCut path (frames with depth): consecutive frames a tracked object's cut starts from its
    previous frame's colour models (cv2.GC_EVAL) instead of a fresh k-means fit, then one fresh fit;
    fresh also after a prompt, a loss, a frame without a cut, or too few samples of a class. 0: off.
    Skips the k-means fit (~4.9 of 13.6 ms on a 24k px crop). Measured at 8 (under load, one thread,
    GT depth, fruit-1, 3 objects, interleaved in one process against 0): tracker CPU 720p 69.6 -> 59.0
    ms/frame (IoU 0.9832 -> 0.9835; 4: 63.0, always warm: 61.7 vs 70.4 in another run), 854x480
    64.6 -> 56.2 (IoU 0.9818 -> 0.9821); demo IoU within 0.004 of the guard's values everywhere; fast
    apple 3/5/10 frames 0.908/0.983/0.983; sgbm-roi vs full-frame SGBM: IoU within 0.005, cup-dark's
    depth error +0.48 mm (main +0.43, bound 0.5)."""
    min_depth_fraction: Annotated[float, Range(ge=0, le=1)] = 0.01
    """A depth map with valid (confident) depth on at most this fraction of the frame is treated as no
    depth: the tracker runs its no-depth path instead of following a few stray pixels."""
    smooth_sigma: Annotated[float, Range(ge=0, le=50)] = 0.0
    """Gaussian blur (px) of the image before GrabCut; 0 disables (sensor noise is mostly harmless)."""
    sample_seed: Annotated[int, Range(ge=0, le=2**31 - 1)] = 0
    """Seed of the anchored path's colour-sample draws: a run repeats exactly with the same seed;
    other seeds show how much a score owes to the draw (``benchmarks/vos_davis.py --set``)."""
    workers: Annotated[int, Range(ge=1, le=64)] = 2
    """Threads for the per-object GrabCut and the flow (OpenCV releases the GIL): 1 runs everything on
    the calling thread. Results do not depend on it (each object's GrabCut draws from its own seed)."""

    def __post_init__(self) -> None:
        if self.flow_preset not in _FLOW_PRESETS:
            raise ValueError(f"flow_preset {self.flow_preset!r} unknown; choose one of {_FLOW_PRESETS}")
        if self.propagation not in _PROPAGATION:
            raise ValueError(f"propagation {self.propagation!r} unknown; choose one of {_PROPAGATION}")
        if not 0.1 <= self.flow_scale <= 1.0:
            raise ValueError(f"flow_scale must be in [0.1, 1], got {self.flow_scale}")
        if self.work_long_side < 64:
            raise ValueError(f"work_long_side must be >= 64 px, got {self.work_long_side}")
        if not 2 <= self.hist_bins <= 64:
            raise ValueError(f"hist_bins must be in 2..64, got {self.hist_bins}")
        if not 1 <= self.workers <= 16:
            raise ValueError(f"workers must be in 1..16, got {self.workers}")
        if not self.box_context_fracs or min(self.box_context_fracs) < 0:
            raise ValueError(f"box_context_fracs must be non-empty and >= 0, got {self.box_context_fracs}")
        if self.init_iterations < 1 or self.track_iterations < 1:
            raise ValueError("init_iterations and track_iterations must be >= 1")
