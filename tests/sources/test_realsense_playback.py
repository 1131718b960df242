"""RealSense playback: the test records a small .db3 with a librealsense software device, then replays it."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

rs = pytest.importorskip("pyrealsense2", reason="pip install pyrealsense2 (and apt-get install libusb-1.0-0)")

from stereotrack.sources.base import open_source  # noqa: E402
from stereotrack.sources.realsense import RealSenseSource  # noqa: E402

W, H, FX, BASELINE, DISP, DEPTH_UNITS = 96, 64, 80.0, 0.05, 10, 0.0005
N_WRITTEN = 6


def _units(n: int) -> np.ndarray:
    z = np.full((H, W), FX * BASELINE / DISP, np.float64) + 0.01 * n  # 0.40 m + 1 cm per frame
    u = np.rint(z / DEPTH_UNITS).astype(np.uint16)
    u[:4, :4] = 0  # no depth there
    return u


def _texture() -> np.ndarray:
    return np.random.default_rng(3).integers(0, 255, (H, W + DISP), dtype=np.uint8)


def write_recording(path: Path) -> None:
    """A D400-like software device: depth + IR1/IR2 + colour, extrinsics and depth units registered."""
    dev = rs.software_device()
    stereo = dev.add_sensor("Stereo Module")
    rgb = dev.add_sensor("RGB Camera")

    def stream(kind: object, index: int, uid: int, fmt: object, bpp: int, ppx: float) -> object:
        intr = rs.intrinsics()
        intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = W, H, FX, FX, ppx, (H - 1) / 2
        intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
        vs = rs.video_stream()
        vs.type, vs.index, vs.uid, vs.width, vs.height, vs.fps, vs.bpp, vs.fmt = (
            kind,
            index,
            uid,
            W,
            H,
            30,
            bpp,
            fmt,
        )
        vs.intrinsics = intr
        return vs

    p_depth = stereo.add_video_stream(stream(rs.stream.depth, 0, 0, rs.format.z16, 2, 47.5))
    p_ir1 = stereo.add_video_stream(stream(rs.stream.infrared, 1, 1, rs.format.y8, 1, 47.5))
    p_ir2 = stereo.add_video_stream(stream(rs.stream.infrared, 2, 2, rs.format.y8, 1, 47.5))
    p_rgb = rgb.add_video_stream(stream(rs.stream.color, 0, 3, rs.format.rgb8, 3, 47.5))
    stereo.add_read_only_option(rs.option.depth_units, DEPTH_UNITS)

    def extr(tx: float) -> object:
        e = rs.extrinsics()
        e.rotation, e.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [tx, 0.0, 0.0]
        return e

    p_ir1.register_extrinsics_to(p_ir2, extr(-BASELINE))  # IR2 is BASELINE to the right of IR1
    p_depth.register_extrinsics_to(p_ir1, extr(0.0))
    p_depth.register_extrinsics_to(p_rgb, extr(0.0))  # colour co-located: aligned depth = depth
    dev.create_matcher(rs.matchers.default)
    recorder = rs.recorder(str(path), dev)
    stereo.open([p_depth, p_ir1, p_ir2])
    rgb.open(p_rgb)
    stereo.start(lambda f: None)
    rgb.start(lambda f: None)
    tex = _texture()
    keep = []  # librealsense reads the pixel buffers after on_video_frame returns
    for n in range(N_WRITTEN):
        colour = np.dstack([tex[:, DISP:], np.full((H, W), n * 20, np.uint8), tex[:, DISP:]])
        for sensor, prof, bpp, pixels in (
            (stereo, p_depth, 2, _units(n)),
            (stereo, p_ir1, 1, np.ascontiguousarray(tex[:, DISP:])),  # x_right = x_left - DISP
            (stereo, p_ir2, 1, np.ascontiguousarray(tex[:, :W])),
            (rgb, p_rgb, 3, np.ascontiguousarray(colour)),
        ):
            keep.append(pixels)
            f = rs.software_video_frame()
            f.pixels, f.bpp, f.stride = pixels, bpp, W * bpp
            f.timestamp, f.domain, f.frame_number = 1000.0 + n * 33.3, rs.timestamp_domain.hardware_clock, n
            f.profile = prof.as_video_stream_profile()
            sensor.on_video_frame(f)
        time.sleep(0.005)
    for s in (stereo, rgb):
        s.stop()
        s.close()
    del recorder  # flushes and closes the file


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rs") / "take.db3"
    write_recording(path)
    assert path.stat().st_size > 0
    return path


def test_color_playback_with_depth_in_metres(recording: Path) -> None:
    src = open_source(str(recording))
    assert isinstance(src, RealSenseSource) and not src.is_live and not src.has_right
    assert src.depth_scale == pytest.approx(DEPTH_UNITS)
    cam = src.camera
    assert (cam.fx, cam.width, cam.height) == (FX, W, H) and cam.baseline_m == pytest.approx(BASELINE)
    frames = list(src)
    src.close()
    assert src.stop_reason == "end of file"
    # every recorded frame exactly once (the pipeline pads framesets with repeats; the source skips those).
    # Known librealsense 2.59 limitation: under CPU load rs.pipeline playback still loses the very
    # first frameset now and then (~1 run in 10 here, even after rewinding; the file holds it), so
    # frame 0 alone may be missing.
    seq = [round(f.left[0, 0, 1] / 20) for f in frames]
    assert seq in (list(range(N_WRITTEN)), list(range(1, N_WRITTEN))), (seq, src.stats)
    for n, f in zip(seq, frames, strict=True):
        z = f.depth
        assert z is not None and z.dtype == np.float32 and np.isnan(z[:2, :2]).all()  # 0 = unknown -> NaN
        ok = np.isfinite(z) & (_units(n) > 0)
        assert ok.mean() > 0.9  # rs.align leaves a few one-pixel holes even for co-located cameras
        np.testing.assert_allclose(z[ok], _units(n)[ok] * DEPTH_UNITS, rtol=1e-6)
        assert 0.39 < float(np.nanmedian(z)) < 0.47  # metres, not units
        assert f.timestamp == pytest.approx(1.0 + n * 0.0333, abs=1e-3)
    assert [f.index for f in frames] == list(range(len(frames)))


def test_ir_pair_playback_is_a_rectified_stereo_pair(recording: Path) -> None:
    src = open_source(str(recording), stream="ir")
    assert src.has_right
    frame = next(iter(src))
    src.close()
    tex = _texture()
    np.testing.assert_array_equal(frame.left[..., 0], tex[:, DISP:])
    np.testing.assert_array_equal(frame.right[..., 1], tex[:, :W])
    assert (
        np.isnan(frame.depth[:4, :4]).all() and np.isfinite(frame.depth[4:]).all()
    )  # IR1 frame: no alignment
    # the camera's depth agrees with the geometry of the IR pair: Z = fx * B / d
    n = round((float(np.nanmedian(frame.depth)) - FX * BASELINE / DISP) / 0.01)
    assert float(np.nanmedian(frame.depth)) == pytest.approx(
        float(frame.camera.depth_from_disparity(DISP)) + 0.01 * n, abs=DEPTH_UNITS
    )


def test_missing_recording_and_bad_stream(tmp_path: Path, recording: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"nope\.db3"):
        open_source(str(tmp_path / "nope.db3"))
    with pytest.raises(ValueError, match="'color' or 'ir'"):
        open_source(str(recording), stream="depth")
