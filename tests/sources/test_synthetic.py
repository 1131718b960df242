"""Synthetic stereo scenes: geometry is exact, ground truth matches the pixels, scenarios do what they say."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

pytest.importorskip("pybullet")

from stereotrack.camera import StereoCamera
from stereotrack.sources import RecordingSource, open_source
from stereotrack.sources.synthetic import (
    SCENARIOS,
    SynthConfig,
    SyntheticSource,
    egl_works,
    list_scenarios,
    render_recording,
    resolve_renderer,
)
from stereotrack.sources.synthetic.render import SceneRenderer, right_pose
from stereotrack.sources.synthetic.scenes import ObjectSpec, Scene, fruit3_entry_frame, make_box

SMALL = (320, 180)
EXPECTED_LABELS = {
    "apple": {"apple"},
    "bottle": {"plastic bottle"},
    "controller-dark": {"controller"},
    "cup-dark": {"cup"},
    "fruit-1": {"apple", "banana"},
    "fruit-2": {"apple", "single banana", "banana bunch"},
    "fruit-3": {"apple", "banana bunch"},
    "occlusion": {"apple", "box", "banana"},
}


@pytest.fixture(autouse=True)
def _tiny_renderer(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tests run on TinyRenderer unless they ask for EGL: same pixels on every machine."""
    monkeypatch.setenv("STEREOTRACK_SYNTH_RENDERER", "tiny")


def frames_of(name: str, **options: object) -> list:
    with SyntheticSource.from_spec(name, **options) as src:
        return list(src)


def pixel_counts(masks: np.ndarray, obj_id: int) -> int:
    return int((masks == obj_id).sum())


# ---- config and registry --------------------------------------------------------------------------------
def test_registry_and_errors() -> None:
    names = [n for n, _ in list_scenarios()]
    assert names == list(SCENARIOS) and set(EXPECTED_LABELS) <= set(names)
    assert all(desc for _, desc in list_scenarios())
    with pytest.raises(ValueError, match="fruit-1"):  # the message lists the known names
        SynthConfig("banana-split")
    with pytest.raises(TypeError, match="frames"):
        SyntheticSource.from_spec("apple", frame=3)
    with pytest.raises(ValueError, match="supersample"):
        SynthConfig("apple", supersample=0)


def test_camera_is_zed_mini_like() -> None:
    cam = SynthConfig("apple", resolution=(1280, 720)).camera
    assert (cam.fx, cam.baseline_m, cam.cx, cam.cy) == (700.0, 0.063, 639.5, 359.5)
    hd = SynthConfig("apple", resolution=(1920, 1080)).camera
    assert hd.fx == pytest.approx(1050.0) and hd.size == (1920, 1080)
    assert SynthConfig.from_options("apple", resolution="640x360").camera.fx == pytest.approx(350.0)


def test_renderer_selection(monkeypatch: pytest.MonkeyPatch) -> None:
    assert resolve_renderer("auto") == "tiny"  # the env var forces it (fixture)
    assert resolve_renderer("tiny") == "tiny"
    monkeypatch.setenv("STEREOTRACK_SYNTH_RENDERER", "opengl")
    with pytest.raises(ValueError, match="tiny"):
        resolve_renderer("auto")


# ---- geometry ---------------------------------------------------------------------------------------------
def _top_down_scene(height_m: float) -> tuple[Scene, np.ndarray, ObjectSpec]:
    """A flat 10 cm x 6 cm box seen straight from above: its top face is fronto-parallel."""
    box = make_box(np.random.default_rng(0), size=(0.1, 0.06, 0.01))
    box = ObjectSpec(box.label, box.parts, np.array([0.01, -0.02, 0.0]), 0.0)
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])  # x right, y down the image = world -y, looking down
    pose[:3, 3] = (0.0, 0.0, height_m)
    return Scene("wood", (box,), pose[None]), pose, box


@pytest.mark.parametrize("renderer", ["tiny", pytest.param("egl", marks=pytest.mark.slow)])
@pytest.mark.parametrize("shift", [(0.0, 0.0), (7.3, -4.6), (0.25, 0.75)])
def test_projection_matches_camera_model(shift: tuple[float, float], renderer: str) -> None:
    """Mask edges/area and depth of a fronto-parallel face agree with StereoCamera.project exactly."""
    if renderer == "egl" and not egl_works():
        pytest.skip("pybullet's EGL renderer does not work on this machine")
    scene, pose, box = _top_down_scene(0.5)
    base = StereoCamera.from_fov(320, 240, 300.0, 0.063)
    cam = StereoCamera(base.fx, base.fy, base.cx + shift[0], base.cy + shift[1], 0.063, 320, 240)
    renderer = SceneRenderer(scene, renderer)
    try:
        out = renderer.render(cam, pose)
    finally:
        renderer.close()
    top_z = 0.5 - 0.01
    corners_world = box.position + np.array(
        [[sx * 0.05, sy * 0.03, 0.01] for sx in (-1, 1) for sy in (-1, 1)]
    )
    corners_cam = (np.linalg.inv(pose) @ np.c_[corners_world, np.ones(4)].T).T[:, :3]
    uv = cam.project(corners_cam)
    mask = out.ids == 1
    v, u = np.nonzero(mask)
    # A pixel belongs to the face when its centre does: the first/last covered column is ceil/floor of
    # the projected edge (a 0.5 px convention error would move them).
    for coords, proj in ((u, uv[:, 0]), (v, uv[:, 1])):
        lo, hi = proj.min(), proj.max()
        if min(abs(lo - round(lo)), abs(hi - round(hi))) > 0.05:  # no ties at pixel centres
            assert (coords.min(), coords.max()) == (np.ceil(lo), np.floor(hi)), (lo, hi)
        assert coords.mean() == pytest.approx((np.ceil(lo) + np.floor(hi)) / 2, abs=0.01)
    side = [np.floor(p.max()) - np.ceil(p.min()) + 1 for p in (uv[:, 0], uv[:, 1])]
    assert mask.sum() == pytest.approx(side[0] * side[1], abs=2)  # a filled rectangle, nothing else
    assert np.nanmedian(out.depth[mask]) == pytest.approx(top_z, abs=2e-4)
    table = out.ids == 0
    assert np.nanmax(np.abs(out.depth[table] - 0.5)) < 1e-4  # the table plane at z = 0


@pytest.mark.slow
def test_table_depth_lies_on_the_table_plane() -> None:
    frames = frames_of("fruit-1", frames=3, resolution=SMALL, clean=True)
    for f in frames:
        table = (f.gt.masks == 0) & np.isfinite(f.gt.depth)
        assert table.mean() > 0.5
        pts = f.camera.backproject(f.gt.depth, table)
        world = pts @ f.pose[:3, :3].T + f.pose[:3, 3]
        assert np.abs(world[:, 2]).max() < 1e-3
        # Objects stand on the table: everything labelled is above it.
        obj = f.camera.backproject(f.gt.depth, f.gt.masks > 0) @ f.pose[:3, :3].T + f.pose[:3, 3]
        assert obj[:, 2].min() > -1e-3 and obj[:, 2].max() > 0.03


@pytest.mark.slow
def test_analytic_table_matches_pybullet_table() -> None:
    """The numpy table layer and a pybullet-rendered table give the same depth (pose/intrinsics agree)."""
    src = SyntheticSource(SynthConfig("apple", frames=2, resolution=SMALL, clean=True))
    try:
        pose = src.scene.poses[1]
        ours = src._renderer.render(src.camera, pose)
        ref = SceneRenderer(src.scene, "tiny", pybullet_table=True)
        try:
            theirs = ref.render(src.camera, pose)
        finally:
            ref.close()
    finally:
        src.close()
    assert np.array_equal(ours.ids, theirs.ids)
    table = ours.ids == 0
    assert np.nanmax(np.abs(ours.depth[table] - theirs.depth[table])) < 1e-3


def _warp_error(f, extra_px: float = 0.0) -> tuple[float, float]:
    """Median |left - right warped by GT disparity| on textured table pixels and on object interiors."""
    cam = f.camera
    disp = cam.disparity_from_depth(f.gt.depth) + extra_px
    h, w = disp.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    left = cv2.cvtColor(f.left, cv2.COLOR_RGB2GRAY).astype(np.float32)
    right = cv2.cvtColor(f.right, cv2.COLOR_RGB2GRAY).astype(np.float32)
    warped = cv2.remap(right, u - np.nan_to_num(disp, nan=-1e4), v, cv2.INTER_LINEAR, borderValue=-1000)
    grad = np.abs(cv2.Sobel(left, cv2.CV_32F, 1, 0, ksize=3))
    objects = f.gt.masks > 0
    near_object = cv2.dilate(objects.astype(np.uint8), np.ones((3, 41), np.uint8)) > 0  # occlusion bands
    valid = (warped > -1) & np.isfinite(disp) & (grad > 8)
    table = valid & ~near_object
    interior = valid & (cv2.erode(objects.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0)
    err = np.abs(left - warped)
    return float(np.median(err[table])), float(np.median(err[interior]))


def test_stereo_pair_is_rectified_with_gt_disparity() -> None:
    f = frames_of("fruit-1", frames=3, resolution=SMALL, clean=True)[-1]
    good_table, good_obj = _warp_error(f)
    bad_table, bad_obj = _warp_error(f, extra_px=1.5)
    assert good_table < 3.0 and good_obj < 4.0
    assert good_table < 0.5 * bad_table and good_obj < 0.6 * bad_obj  # the check can fail


# ---- scenarios ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(EXPECTED_LABELS))
def test_scenario_labels_and_visibility(name: str) -> None:
    frames = frames_of(name, frames=3, resolution=(160, 90), clean=True)
    labels = frames[0].gt.labels
    assert set(labels.values()) == EXPECTED_LABELS[name]
    for f in frames:
        assert f.depth is None and f.gt.masks.dtype == np.uint16 and f.gt.depth.dtype == np.float32
        assert set(np.unique(f.gt.masks)) <= {0, *labels}
    last = frames[-1].gt.masks
    hidden_ok = {"occlusion"}  # its apple may be behind the box at any sampled frame
    for obj_id in labels:
        if name not in hidden_ok:
            assert pixel_counts(last, obj_id) > 20, (
                f"{name}: {labels[obj_id]} ({obj_id}) not in the last frame"
            )
    # All objects stay inside the image at the closest point: nothing touches the border.
    if name not in {"occlusion"}:
        border = np.concatenate([last[0], last[-1], last[:, 0], last[:, -1]])
        assert not border.any(), f"{name}: an object is cut by the image border in the last frame"


@pytest.mark.slow
def test_fruit1_objects_do_not_touch() -> None:
    src = SyntheticSource(SynthConfig("fruit-1", frames=1, resolution=(160, 90)))
    try:
        clouds = []
        for obj in src.scene.objects:
            c, s = np.cos(obj.yaw), np.sin(obj.yaw)
            rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
            clouds.append(np.concatenate([p.mesh.vertices for p in obj.parts]) @ rot.T + obj.position)
    finally:
        src.close()
    for i in range(len(clouds)):
        for j in range(i + 1, len(clouds)):
            gap = np.linalg.norm(clouds[i][:, None] - clouds[j][None], axis=-1).min()
            assert gap > 0.005, f"objects {i + 1} and {j + 1} are {gap * 1000:.1f} mm apart"


@pytest.mark.slow
def test_fruit3_apple_enters_after_first_third() -> None:
    n = 9
    frames = frames_of("fruit-3", frames=n, resolution=SMALL, clean=True)
    late = max(frames[0].gt.labels)  # the last object is the late apple
    assert frames[0].gt.labels[late] == "apple"
    t0 = fruit3_entry_frame(n)
    counts = [pixel_counts(f.gt.masks, late) for f in frames]
    assert all(c == 0 for c in counts[:t0]), counts
    assert all(c > 0 for c in counts[t0 + 1 :]), counts


@pytest.mark.slow
def test_occlusion_object_hidden_then_back() -> None:
    frames = frames_of("occlusion", frames=12, resolution=SMALL, clean=True)
    apple = next(k for k, v in frames[0].gt.labels.items() if v == "apple")
    counts = [pixel_counts(f.gt.masks, apple) for f in frames]
    hidden = [i for i, c in enumerate(counts) if c == 0]
    assert counts[0] > 50 and counts[-1] > 50, counts
    assert len(hidden) >= 3, counts
    assert min(hidden) > 0 and max(hidden) < len(frames) - 1
    assert hidden == list(range(min(hidden), max(hidden) + 1)), counts  # one contiguous occlusion


def test_bottle_is_translucent() -> None:
    """Through the bottle the table's texture still shows: the clear body is a blend, not a new surface."""
    src = SyntheticSource(SynthConfig("bottle", frames=2, resolution=SMALL, clean=True))
    try:
        f = src[1]
        r = src._renderer
        pose = src.scene.poses[1]
        table_only = r.table.render(src.camera, pose)[0]
        front, _, seg = r._raw(src.camera, pose)
    finally:
        src.close()
    mask = f.gt.masks == 1
    assert mask.sum() > 300
    clear = mask & (seg >= 0) & ((seg >> 24) == 0)  # the base link: the clear body (label, cap are links)
    inside = cv2.erode(clear.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert inside.sum() > 200
    assert np.abs(f.left[inside].astype(float) - front[inside]).mean() > 10  # blended, not the opaque surface

    # Correlation of the high-pass texture with the table behind: clearly positive on the clear body.
    def hp(img: np.ndarray) -> np.ndarray:
        g = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_RGB2GRAY).astype(np.float32)
        return g - cv2.GaussianBlur(g, (0, 0), 2.0)

    a, b = hp(f.left)[inside], hp(table_only)[inside]
    corr = np.corrcoef(a, b)[0, 1]
    assert corr > 0.2, corr


# ---- realism and determinism --------------------------------------------------------------------------------
@pytest.mark.slow
def test_deterministic_for_a_seed() -> None:
    opts = {"frames": 2, "resolution": SMALL}
    a, b = frames_of("fruit-2", **opts), frames_of("fruit-2", **opts)
    c = frames_of("fruit-2", seed=1, **opts)
    for fa, fb in zip(a, b, strict=True):
        assert np.array_equal(fa.left, fb.left) and np.array_equal(fa.right, fb.right)
        assert np.array_equal(fa.gt.masks, fb.gt.masks)
        assert np.array_equal(fa.gt.depth, fb.gt.depth, equal_nan=True)
        assert np.array_equal(fa.pose, fb.pose)
    assert not np.array_equal(a[1].left, c[1].left)
    assert not np.array_equal(a[1].gt.masks, c[1].gt.masks)


@pytest.mark.slow
def test_realism_on_by_default_and_clean_is_noise_free() -> None:
    src_clean = SyntheticSource(SynthConfig("apple", frames=1, resolution=SMALL, clean=True))
    try:
        clean = src_clean[0]
        raw = src_clean._renderer.render(src_clean.camera, src_clean.scene.poses[0])
    finally:
        src_clean.close()
    assert np.array_equal(clean.left, raw.rgb)  # clean = the render itself, untouched
    real = frames_of("apple", frames=1, resolution=SMALL)[0]
    quiet = frames_of("apple", frames=1, resolution=SMALL, noise_sigma=0.0)[0]
    assert np.abs(real.left.astype(float) - clean.left).mean() > 1.0
    # Sensor noise: the only difference between these two is sigma 2 grey levels (JPEG smooths it a bit).
    diff = real.left.astype(np.float32) - quiet.left
    assert 0.8 < diff.std() < 2.5
    # Exposure difference: the right camera is brighter on average over the same table.
    assert real.right.mean() > real.left.mean()
    assert np.array_equal(clean.gt.masks, real.gt.masks)  # realism never touches ground truth


def test_timestamps_pose_and_indexing() -> None:
    with SyntheticSource.from_spec("apple", frames=3, resolution=(160, 90), fps=10.0) as src:
        assert len(src) == 3 and not src.is_live
        f2 = src[2]
        assert f2.index == 2 and f2.timestamp == pytest.approx(0.2)
        poses = src.scene.poses
        dist = [np.linalg.norm(p[:3, 3]) for p in poses]
        assert dist[0] > dist[-1]  # approaching
        assert np.allclose(np.linalg.inv(poses[0]) @ right_pose(poses[0], 0.063), _shift_x(0.063))
    with pytest.raises(RuntimeError, match="closed"):
        src.render_frame(0)


def _shift_x(b: float) -> np.ndarray:
    t = np.eye(4)
    t[0, 3] = b
    return t


def test_open_source_spec() -> None:
    src = open_source("synth:cup-dark", frames=1, resolution=(160, 90))
    try:
        assert isinstance(src, SyntheticSource) and src.camera.size == (160, 90)
    finally:
        src.close()


# ---- recording round trip -------------------------------------------------------------------------------------
@pytest.mark.slow
def test_render_recording_round_trip(tmp_path) -> None:
    cfg = SynthConfig("fruit-3", frames=3, resolution=SMALL)
    out = render_recording(cfg, tmp_path / "rec", progress=False)
    with SyntheticSource(cfg) as src:
        originals = list(src)
    rec = RecordingSource(out)
    assert len(rec) == 3 and rec.camera == originals[0].camera
    for a, b in zip(originals, rec, strict=True):
        assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
        assert np.array_equal(a.gt.masks, b.gt.masks)
        assert a.gt.labels == b.gt.labels
        both = np.isfinite(a.gt.depth)
        assert np.array_equal(both, np.isfinite(b.gt.depth))
        assert np.abs(a.gt.depth[both] - b.gt.depth[both]).max() <= 0.0005 + 1e-6
        assert np.allclose(a.pose, b.pose) and b.timestamp == pytest.approx(a.timestamp)
        assert b.depth is None  # no measured depth: only gt/depth
    scene = json.loads((out / "meta.json").read_text())["scene"]
    assert scene["scenario"] == "fruit-3" and scene["seed"] == 0
    assert scene["table"]["plane_world"] == [0.0, 0.0, 1.0, 0.0]
    assert {o["label"] for o in scene["objects"]} == {"apple", "banana bunch"}
    assert scene["realism"]["noise_sigma"] == 2.0
    with pytest.raises(FileExistsError):
        render_recording(cfg, out, progress=False)


# ---- EGL, where it works ----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_egl_agrees_with_tiny(monkeypatch: pytest.MonkeyPatch) -> None:
    if not egl_works():
        pytest.skip("pybullet's EGL renderer does not work on this machine")
    monkeypatch.delenv("STEREOTRACK_SYNTH_RENDERER")
    tiny = frames_of("apple", frames=2, resolution=SMALL, clean=True, renderer="tiny")[-1]
    egl = frames_of("apple", frames=2, resolution=SMALL, clean=True, renderer="egl")[-1]
    a, b = tiny.gt.masks > 0, egl.gt.masks > 0
    assert (a & b).sum() / (a | b).sum() > 0.97
    both = (tiny.gt.masks == 0) & (egl.gt.masks == 0)
    assert np.nanmax(np.abs(tiny.gt.depth[both] - egl.gt.depth[both])) < 1e-3
