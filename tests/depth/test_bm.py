"""The StereoBM depth backend: accuracy against ground truth, and that one module is all it took."""

from __future__ import annotations

import numpy as np
import pytest

from stereotrack import StereoCamera, StereoFrame, registry
from stereotrack.depth.bm import BMConfig, BMDepth

MOTO_F, MOTO_B, MOTO_DOFFS = 994.978, 0.193001, 31.086  # Middlebury 2014 Motorcycle, quarter size


def _shifted_pair(d: int, h: int = 120, w: int = 200) -> tuple[np.ndarray, np.ndarray]:
    tex = np.random.default_rng(0).integers(0, 256, (h, w + d), dtype=np.uint8)
    tex = np.repeat(tex[..., None], 3, axis=2)
    return np.ascontiguousarray(tex[:, :w]), np.ascontiguousarray(tex[:, d:])  # x_right = x_left - d


def test_fronto_parallel_plane() -> None:
    cam = StereoCamera.from_fov(200, 120, 100.0, 0.1)  # fx*B = 10 px*m
    left, right = _shifted_pair(20)  # d = 20 -> Z = 0.5 m
    bm = BMDepth(cam, BMConfig(z_min_m=0.2, z_max_m=2.0))
    disp = bm.disparity(left, right)
    ok = np.isfinite(disp)
    assert ok[:, :20].mean() < 0.01  # x < d has no match in the right image
    assert ok[:, 30:-10].mean() > 0.9
    assert np.median(np.abs(disp[ok] - 20.0)) < 0.1
    depth = bm.estimate(StereoFrame(left, right, cam))
    np.testing.assert_allclose(np.nanmedian(depth), 0.5, rtol=5e-3)
    far = BMDepth(cam, z_min_m=1.0, z_max_m=2.0).disparity(left, right)  # Z = 0.5 m is out of range
    assert np.isfinite(far).mean() < 0.01


def test_middlebury_motorcycle_accuracy() -> None:
    skdata = pytest.importorskip("skimage.data")
    left, right, gt = skdata.stereo_motorcycle()
    h, w = gt.shape
    cam = StereoCamera(MOTO_F, MOTO_F, w / 2, h / 2, MOTO_B, w, h, doffs=MOTO_DOFFS)
    fb = cam.focal_baseline
    disp = BMDepth(cam, z_min_m=fb / (64 + MOTO_DOFFS), z_max_m=fb / (4 + MOTO_DOFFS)).disparity(left, right)
    valid = np.isfinite(gt)
    returned = np.isfinite(disp) & valid
    bad2 = float(np.mean(np.abs(disp[returned] - gt[returned]) > 2.0))
    density = returned.sum() / valid.sum()
    assert bad2 <= 0.06, f"bad-2.0 {bad2:.3f}"  # measured 0.044 (SGBM: 0.054 at density 0.91)
    assert density >= 0.75, f"density {density:.3f}"  # measured 0.79: BM leaves weak texture empty


def test_bad_settings_are_named() -> None:
    cam = StereoCamera.from_fov(200, 120, 100.0, 0.1)
    with pytest.raises(ValueError, match=r"block_size: 4 is out of range; valid: odd, 5\.\.255"):
        BMDepth(cam, block_size=4)
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['blocksize'\]"):
        BMDepth(cam, blocksize=5)
    with pytest.raises(ValueError, match="BM: left image is 100x120, the camera is 200x120"):
        BMDepth(cam).disparity(np.zeros((120, 100), np.uint8), np.zeros((120, 100), np.uint8))


@pytest.mark.slow
def test_it_is_a_backend_everywhere(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    """Registered from its own module: --depth choices, bench, eval depth and the config tree see it."""
    from stereotrack.cli import main
    from stereotrack.pipeline import PipelineConfig

    assert "bm" in registry.names("depth")
    for cmd in (["run", "--help"], ["bench", "--help"], ["eval", "aruco", "--help"]):
        with pytest.raises(SystemExit):
            main(cmd)
        assert "bm" in capsys.readouterr().out.split("--depth {", 1)[1].split("}", 1)[0].split(",")
    cfg = PipelineConfig(depth="bm").override({"bm.block_size": 7})
    assert cfg.backend_config("depth", "bm") == BMConfig(block_size=7)
    rec = tmp_path / "rec"
    assert (
        main(["synth", "apple", "--out", str(rec), "--frames", "1", "--resolution", "256x144", "--quiet"])
        == 0
    )
    capsys.readouterr()
    assert main(["eval", "depth", "--pred", "bm", "--gt", str(rec), "--json"]) == 0
    import json

    result = json.loads(capsys.readouterr().out)
    assert result["pred"] == "bm" and result["overall"]["n"] > 0 and result["overall"]["mae_m"] < 0.05
