import numpy as np
import pytest

from stereotrack import StereoCamera


@pytest.fixture
def cam() -> StereoCamera:
    return StereoCamera(
        fx=700.0, fy=710.0, cx=639.5, cy=359.5, baseline_m=0.063, width=1280, height=720, doffs=2.0
    )


def test_depth_disparity_round_trip_and_formula(cam: StereoCamera) -> None:
    z = np.array([0.15, 0.3, 1.0, 2.0], dtype=np.float32)
    d = cam.disparity_from_depth(z)
    # Hand-computed: d = fx*B/Z - doffs = 44.1/Z - 2
    np.testing.assert_allclose(d, 44.1 / z - 2.0, rtol=1e-6)
    np.testing.assert_allclose(cam.depth_from_disparity(d), z, rtol=1e-6)


def test_invalid_disparity_and_depth_give_nan(cam: StereoCamera) -> None:
    out = cam.depth_from_disparity(np.array([np.nan, -2.0, -5.0, 10.0]))
    assert np.isnan(out[:3]).all() and np.isfinite(out[3])
    assert np.isnan(cam.disparity_from_depth(np.array([0.0, -1.0, np.nan]))).all()


def test_backproject_then_project_recovers_pixels(cam: StereoCamera) -> None:
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.2, 1.5, (720, 1280)).astype(np.float32)
    depth[::7, ::5] = np.nan
    mask = np.zeros((720, 1280), bool)
    mask[100:140, 200:260] = True
    pts = cam.backproject(depth, mask)
    v, u = np.nonzero(mask & np.isfinite(depth))
    assert pts.shape == (len(u), 3)
    np.testing.assert_allclose(cam.project(pts), np.stack([u, v], 1), atol=1e-6)
    np.testing.assert_allclose(pts[:, 2], depth[v, u], rtol=1e-6)


def test_backproject_known_point(cam: StereoCamera) -> None:
    depth = np.full((720, 1280), np.nan, np.float32)
    depth[359, 1339 - 700] = 1.0  # u = 639 -> x = (639 - 639.5) / 700
    (p,) = cam.backproject(depth)
    np.testing.assert_allclose(p, [-0.5 / 700, -0.5 / 710, 1.0], atol=1e-9)


def test_backproject_wrong_shape_names_fix(cam: StereoCamera) -> None:
    with pytest.raises(ValueError, match="resized"):
        cam.backproject(np.ones((360, 640)))


def test_resized_keeps_rays(cam: StereoCamera) -> None:
    half = cam.resized(640, 360)
    assert (half.width, half.height) == (640, 360)
    assert half.fx == pytest.approx(350.0) and half.doffs == pytest.approx(1.0)
    # The top-left corner of pixel (0, 0) is the same ray at both sizes.
    corner_full = ((-0.5 - cam.cx) / cam.fx, (-0.5 - cam.cy) / cam.fy)
    corner_half = ((-0.5 - half.cx) / half.fx, (-0.5 - half.cy) / half.fy)
    np.testing.assert_allclose(corner_full, corner_half, atol=1e-12)
    # Same depth -> disparity scales with the width.
    assert half.disparity_from_depth(0.5) == pytest.approx((cam.disparity_from_depth(0.5)) / 2, rel=1e-6)


def test_yaml_round_trip(tmp_path, cam: StereoCamera) -> None:
    path = tmp_path / "camera.yaml"
    cam.save(path, depth_scale=0.001)
    assert StereoCamera.load(path) == cam
    assert "depth_scale: 0.001" in path.read_text()


def test_yaml_errors_name_the_file(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match=r"camera\.yaml"):
        StereoCamera.load(tmp_path / "camera.yaml")
    bad = tmp_path / "camera.yaml"
    bad.write_text("fx: 1.0\nfy: 1.0\n")
    with pytest.raises(ValueError, match=r"camera.yaml.*baseline_m"):
        StereoCamera.load(bad)


def test_rejects_nonsense() -> None:
    with pytest.raises(ValueError, match="baseline"):
        StereoCamera(700, 700, 10, 10, 0.0, 20, 20)
