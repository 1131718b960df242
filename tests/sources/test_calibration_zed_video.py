"""Must-show for the ZED section choice: ``stereotrack run --source video.mkv --calib SN.conf`` on a ZED-like
rig recorded at 640x360 (HD720 halved) whose HD section is not the 2K section scaled, as on real ZEDs.

The raw side-by-side video is made from a synthetic rectified scene: each raw pixel samples the rendered
rectified view through the TRUE rig's lens model and rectifying rotation (``cv2.stereoRectify`` of the
truth, computed here), so the table depth the run writes can be compared with the renderer's ground truth.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from calib_helpers import K, halved
from stereotrack.camera import StereoCamera
from stereotrack.sources.calibration import StereoCalibration, write_zed_conf
from stereotrack.sources.recording import RecordingSource, decode_depth

FRAMES = 2
SIZE = (640, 360)
HD_L, HD_R = K(700.9, 700.6, 643.2, 356.1), K(699.8, 699.5, 639.4, 362.3)  # the sections at 1280x720
D_L = np.array([-0.17, 0.027, 0.0002, -0.0002, 0.0004])
D_R = np.array([-0.168, 0.026, 0.0001, -0.0001, 0.0004])
R_TRUE = cv2.Rodrigues(np.array([0.0031, 0.0062, -0.0011]))[0]


def _rig(baseline: float) -> StereoCalibration:
    t = np.array([-1.0, -0.006, 0.012])
    T = t / np.linalg.norm(t) * baseline
    return StereoCalibration(halved(HD_L), D_L, halved(HD_R), D_R, R_TRUE, T, *SIZE)


def _truth_rectification(rig: StereoCalibration) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    R1, R2, P1, _P2, *_ = cv2.stereoRectify(
        rig.K1,
        rig.D1,
        rig.K2,
        rig.D2,
        SIZE,
        rig.R,
        rig.T.reshape(3, 1),
        flags=cv2.CALIB_ZERO_DISPARITY,
        alpha=0,
    )
    return R1, R2, P1


def _raw_view(
    img: np.ndarray, K_raw: np.ndarray, D: np.ndarray, R_rect: np.ndarray, K_synth: np.ndarray
) -> np.ndarray:
    h, w = img.shape[:2]
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    src = cv2.undistortPoints(pts, K_raw, D, R=R_rect, P=K_synth).reshape(h, w, 2).astype(np.float32)
    return cv2.remap(img, src[..., 0], src[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _resample(cam: StereoCamera, synth: StereoCamera, img: np.ndarray) -> np.ndarray:
    """A synthetic-camera image seen through ``cam`` (same rectified orientation, other intrinsics)."""
    u, v = np.meshgrid(np.arange(cam.width, dtype=np.float32), np.arange(cam.height, dtype=np.float32))
    mx = synth.fx * (u - cam.cx) / cam.fx + synth.cx
    my = synth.fy * (v - cam.cy) / cam.fy + synth.cy
    return cv2.remap(img, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)


@pytest.fixture(scope="module")
def zed_video(tmp_path_factory: pytest.TempPathFactory) -> dict:
    pytest.importorskip("pybullet")
    from stereotrack.sources.synthetic import SynthConfig, render_recording

    out = tmp_path_factory.mktemp("zedvideo")
    rec = RecordingSource(
        render_recording(SynthConfig("fruit-1", frames=FRAMES, resolution=SIZE), out / "rec", progress=False)
    )
    rig = _rig(rec.camera.baseline_m)
    R1, R2, P1 = _truth_rectification(rig)
    # The file: HD as binned (the rig at 1280x720) and a 2K mode with twice the HD focal length and its own
    # principal point. Scaling 2K to 640 gives fx 2 * 700.9 * 640 / 2208 = 406.3, 16 % above HD/2 = 350.5.
    hd = rig.scaled(1280, 720)
    k2k_l, k2k_r = 2 * HD_L, 2 * HD_R
    k2k_l[2, 2] = k2k_r[2, 2] = 1.0
    k2k_l[:2, 2], k2k_r[:2, 2] = (1110.3, 628.4), (1103.9, 640.2)
    two_k = StereoCalibration(k2k_l, D_L, k2k_r, D_R, R_TRUE, rig.T, 2208, 1242)
    conf = out / "SN28000777.conf"
    write_zed_conf({"HD": hd, "2K": two_k}, conf)
    video = out / "zed_640x360.mkv"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 15.0, (2 * SIZE[0], SIZE[1]))
    assert writer.isOpened()
    truth = []
    for frame in rec:
        left = _raw_view(frame.left, rig.K1, rig.D1, R1, rec.camera.K)
        right = _raw_view(frame.right, rig.K2, rig.D2, R2, rec.camera.K)
        writer.write(cv2.cvtColor(np.hstack([left, right]), cv2.COLOR_RGB2BGR))
        truth.append((frame.gt.depth, frame.gt.masks == 0))
    writer.release()
    cam = StereoCamera(
        float(P1[0, 0]), float(P1[1, 1]), float(P1[0, 2]), float(P1[1, 2]), rig.baseline_m, *SIZE
    )
    return {"video": video, "conf": conf, "truth": truth, "synth": rec.camera, "cam": cam}


def _table_error(depths: list[np.ndarray], data: dict) -> tuple[float, float]:
    errs, density = [], []
    for depth, (gt_depth, table_mask) in zip(depths, data["truth"], strict=True):
        gt = _resample(data["cam"], data["synth"], gt_depth)
        table = _resample(data["cam"], data["synth"], table_mask.astype(np.float32)) > 0.5
        ok = table & np.isfinite(gt) & np.isfinite(depth)
        errs.append(np.abs(depth[ok] - gt[ok]) / gt[ok])
        density.append(ok.sum() / max(1, (table & np.isfinite(gt)).sum()))
    return float(np.median(np.concatenate(errs))), float(np.mean(density))


@pytest.mark.slow
def test_stereotrack_run_on_zed_video_at_640x360(zed_video: dict, tmp_path: Path) -> None:
    from stereotrack.cli import main

    run = tmp_path / "run"
    argv = [
        "run",
        "--source",
        str(zed_video["video"]),
        "--calib",
        str(zed_video["conf"]),
        "--box",
        "260,150,380,250",
    ]
    assert main([*argv, "--out", str(run), "--save-depth", "--quiet"]) == 0
    files = sorted((run / "depth").glob("*.png"))
    assert len(files) == FRAMES
    depths = [decode_depth(cv2.imread(str(f), cv2.IMREAD_UNCHANGED)) for f in files]
    median, density = _table_error(depths, zed_video)
    print(f"ZED 640x360 via stereotrack run: median table depth error {median:.4f}, density {density:.2f}")
    assert median <= 0.02 and density > 0.5


@pytest.mark.slow
def test_2k_section_scaled_to_640x360_is_16_percent_off(zed_video: dict) -> None:
    """Control: the old choice (the 2K section scaled) on the same video misses the 2 % bound by far."""
    from stereotrack.depth.sgbm import SGBMDepth
    from stereotrack.sources.stereo_video import StereoVideoConfig, StereoVideoSource

    with StereoVideoSource(
        zed_video["video"], calib=zed_video["conf"], config=StereoVideoConfig(zed_section="2K")
    ) as src:
        frames = list(src)
    assert frames[0].camera.size == SIZE
    sgbm = SGBMDepth(frames[0].camera)
    assert frames[0].camera.fx > 1.1 * zed_video["cam"].fx  # rectified from fx 406.3 instead of 350.5
    depths = [sgbm.depth(f.left, f.right) for f in frames]
    median, _ = _table_error(depths, {**zed_video, "cam": frames[0].camera})
    print(f"2K section scaled: median table depth error {median:.4f}")
    assert median > 0.1


def test_run_at_a_size_no_zed_section_fits_is_one_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from calib_helpers import FIXTURES
    from stereotrack.cli import main

    video = tmp_path / "odd.mkv"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 10.0, (1600, 450))
    for _ in range(2):
        writer.write(np.random.default_rng(0).integers(0, 255, (450, 1600, 3), dtype=np.uint8))
    writer.release()
    conf = FIXTURES / "SN28000001.conf"
    assert main(["run", "--source", str(video), "--calib", str(conf), "--box", "10,10,50,50", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert (
        str(conf) in err[0] and "800x450" in err[0] and "HD 1280x720" in err[0] and "--zed-section" in err[0]
    )


@pytest.mark.slow
@pytest.mark.parametrize("flag", [["--zed-section", "2K"], ["--source-option", "zed_section=2K"]])
def test_zed_section_flag_reaches_the_source(zed_video: dict, tmp_path: Path, flag: list[str]) -> None:
    """Naming the 2K section scales it (the user's call): the run then shows the 16 % error."""
    from stereotrack.cli import main

    run = tmp_path / "run"
    argv = [
        "run",
        "--source",
        str(zed_video["video"]),
        "--calib",
        str(zed_video["conf"]),
        "--box",
        "260,150,380,250",
    ]
    assert main([*argv, *flag, "--out", str(run), "--save-depth", "--quiet"]) == 0
    depths = [
        decode_depth(cv2.imread(str(f), cv2.IMREAD_UNCHANGED)) for f in sorted((run / "depth").glob("*.png"))
    ]
    from stereotrack.sources.calibration import load_calibration

    cam = load_calibration(zed_video["conf"], image_size=SIZE, zed_section="2K").rectify().camera
    median, _ = _table_error(depths, {**zed_video, "cam": cam})
    assert median > 0.1
