"""ZedSource against a fake ``pyzed.sl`` that mimics the SDK calls the backend makes.

The fake camera shows a random texture shifted by a known disparity, so depth and intrinsics have
exact expected values; it can be "unplugged" after some frames and refuse re-opening.
"""

from __future__ import annotations

import enum
import json
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from stereotrack.sources.base import open_source
from stereotrack.sources.live import LiveConfig

W, H, FX, CX, CY, BASELINE, DISP = 64, 48, 50.0, 31.5, 23.5, 0.12, 8


class ERROR_CODE(enum.Enum):  # the SDK spelling
    SUCCESS = 0
    END_OF_SVOFILE_REACHED = 1
    CAMERA_NOT_DETECTED = 2
    CORRUPTED_FRAME = 3
    INVALID_SVO_FILE = 4


class _Ns:
    def __init__(self, *names: str) -> None:
        for n in names:
            setattr(self, n, n)


class FakeWorld:
    """Shared state the tests steer: cameras by serial, open/grab logs, failure injection."""

    def __init__(self) -> None:
        self.serials = [1000, 2000]
        self.unplug_after: int | None = None
        self.reopen_failures = 0
        self.corrupt_at: set[int] = set()
        self.opened: list[dict] = []
        self.grabs = 0


def make_fake_sl(world: FakeWorld) -> types.ModuleType:
    sl = types.ModuleType("pyzed.sl")
    sl.ERROR_CODE = ERROR_CODE
    sl.UNIT = _Ns("METER", "MILLIMETER")
    sl.DEPTH_MODE = _Ns("NONE", "PERFORMANCE", "QUALITY", "ULTRA", "NEURAL_LIGHT", "NEURAL", "NEURAL_PLUS")
    sl.RESOLUTION = _Ns("HD2K", "HD1080", "HD1200", "HD720", "SVGA", "VGA")
    sl.VIEW = _Ns("LEFT", "RIGHT")
    sl.MEASURE = _Ns("DEPTH")
    sl.TIME_REFERENCE = _Ns("IMAGE", "CURRENT")

    class InitParameters:
        def __init__(self) -> None:
            self.camera_resolution = "HD720"
            self.camera_fps = 0
            self.depth_mode = "NEURAL"
            self.coordinate_units = "MILLIMETER"
            self.depth_minimum_distance = -1.0
            self.depth_maximum_distance = -1.0
            self.svo_real_time_mode = True
            self.serial: int | None = None
            self.svo: str | None = None

        def set_from_serial_number(self, serial: int) -> None:
            self.serial = serial

        def set_from_svo_file(self, path: str) -> None:
            self.svo = path

    class RuntimeParameters:
        pass

    class Mat:
        def __init__(self) -> None:
            self.data = np.zeros((1, 1, 4), np.uint8)

        def get_data(self) -> np.ndarray:
            return self.data

    class Timestamp:
        def __init__(self, ns: int) -> None:
            self.ns = ns

        def get_nanoseconds(self) -> int:
            return self.ns

    class Camera:
        def __init__(self) -> None:
            self.init: InitParameters | None = None
            self.pos = -1
            self.n_svo = 0
            rng = np.random.default_rng(7)
            self.texture = rng.integers(0, 255, (H, W + DISP, 3), dtype=np.uint8)

        def open(self, init: InitParameters) -> ERROR_CODE:
            if init.svo is not None:
                try:
                    self.n_svo = json.loads(Path(init.svo).read_text())["frames"]
                except (OSError, ValueError, KeyError):
                    return ERROR_CODE.INVALID_SVO_FILE
            else:
                if world.reopen_failures and world.opened:
                    world.reopen_failures -= 1
                    return ERROR_CODE.CAMERA_NOT_DETECTED
                if init.serial is not None and init.serial not in world.serials:
                    return ERROR_CODE.CAMERA_NOT_DETECTED
                if world.opened:  # a successful re-open: the cable is back in
                    world.unplug_after = None
            self.init = init
            world.opened.append(dict(vars(init)))
            return ERROR_CODE.SUCCESS

        def grab(self, runtime: RuntimeParameters) -> ERROR_CODE:
            assert self.init is not None, "grab before open"
            if self.init.svo is not None and self.pos + 1 >= self.n_svo:
                return ERROR_CODE.END_OF_SVOFILE_REACHED
            if self.init.svo is None and world.unplug_after is not None and world.grabs >= world.unplug_after:
                return ERROR_CODE.CAMERA_NOT_DETECTED
            world.grabs += 1
            self.pos += 1
            if self.pos in world.corrupt_at:
                return ERROR_CODE.CORRUPTED_FRAME
            return ERROR_CODE.SUCCESS

        def retrieve_image(self, mat: Mat, view: str) -> ERROR_CODE:
            # left sees texture[:, DISP:], right sees it shifted: x_right = x_left - DISP
            rgb = self.texture[:, DISP:] if view == "LEFT" else self.texture[:, :W]
            bgra = np.concatenate([rgb[..., ::-1], np.full((H, W, 1), 255, np.uint8)], axis=2)
            mat.data = (bgra.astype(np.int32) + self.pos % 3).clip(0, 255).astype(np.uint8)
            return ERROR_CODE.SUCCESS

        def retrieve_measure(self, mat: Mat, measure: str) -> ERROR_CODE:
            assert self.init.coordinate_units == "METER"
            z = np.full((H, W), FX * BASELINE / DISP, np.float32)
            z[0, :4] = np.nan  # occluded
            z[1, :4] = -np.inf  # too close
            z[2, :4] = np.inf  # too far
            mat.data = z
            return ERROR_CODE.SUCCESS

        def get_timestamp(self, ref: str) -> Timestamp:
            return Timestamp(1_700_000_000_000_000_000 + self.pos * 33_333_333)

        def get_svo_position(self) -> int:
            return self.pos

        def get_svo_number_of_frames(self) -> int:
            return self.n_svo

        def get_camera_information(self) -> object:
            cam = types.SimpleNamespace
            left = cam(fx=FX, fy=FX, cx=CX, cy=CY)
            right = cam(fx=FX, fy=FX, cx=CX, cy=CY)
            calib = cam(left_cam=left, right_cam=right, get_camera_baseline=lambda: BASELINE)
            conf = cam(calibration_parameters=calib, resolution=cam(width=W, height=H), fps=30)
            return cam(camera_configuration=conf, serial_number=self.init.serial)

        def close(self) -> None:
            self.init = None

    for obj in (InitParameters, RuntimeParameters, Mat, Camera):
        setattr(sl, obj.__name__, obj)
    return sl


@pytest.fixture
def world(monkeypatch: pytest.MonkeyPatch) -> FakeWorld:
    w = FakeWorld()
    pkg = types.ModuleType("pyzed")
    sl = make_fake_sl(w)
    pkg.sl = sl
    monkeypatch.setitem(sys.modules, "pyzed", pkg)
    monkeypatch.setitem(sys.modules, "pyzed.sl", sl)
    return w


@pytest.fixture
def svo(tmp_path: Path) -> Path:
    path = tmp_path / "take.svo2"
    path.write_text(json.dumps({"frames": 6}))
    return path


FAST = LiveConfig(backoff_s=0.01, backoff_max_s=0.02, reconnect_attempts=2, stall_timeout_s=0.5)


def test_svo_playback_every_frame_with_depth_and_intrinsics(world: FakeWorld, svo: Path) -> None:
    src = open_source(str(svo))
    assert not src.is_live and len(src) == 6
    cam = src.camera
    assert (cam.fx, cam.cx, cam.cy, cam.baseline_m, cam.size) == (FX, CX, CY, BASELINE, (W, H))
    frames = list(src)
    src.close()
    assert [f.index for f in frames] == list(range(6))
    assert src.stop_reason == "end of file"
    f = frames[2]
    # BGRA -> RGB: left pixel equals the texture's RGB
    tex = sys.modules["pyzed.sl"].Camera().texture
    np.testing.assert_array_equal(f.left.astype(int), (tex[:, DISP:].astype(int) + 2).clip(0, 255))
    assert f.depth is not None and f.depth.dtype == np.float32
    assert np.isnan(f.depth[:3, :4]).all()  # NaN, -inf and +inf all become NaN
    np.testing.assert_allclose(f.depth[5:], FX * BASELINE / DISP)
    # depth agrees with the geometry of the images: the SDK depth and the disparity match
    np.testing.assert_allclose(cam.depth_from_disparity(DISP), f.depth[10, 10], rtol=1e-6)
    assert f.timestamp == pytest.approx(1.7e9 + 2 / 30, abs=1e-3)
    opened = world.opened[-1]
    assert opened["depth_mode"] == "NEURAL" and opened["coordinate_units"] == "METER"
    assert opened["svo_real_time_mode"] is False


def test_svo_corrupt_frames_are_skipped_and_counted(world: FakeWorld, svo: Path) -> None:
    world.corrupt_at = {1, 4}
    src = open_source(f"zed:{svo}")
    frames = list(src)
    assert [f.index for f in frames] == [0, 2, 3, 5] and src.corrupt == 2


def test_live_by_serial_resolution_fps_and_depth_mode(world: FakeWorld) -> None:
    src = open_source("zed:2000", resolution="1080p", fps=15, depth_mode="ULTRA", live=FAST)
    assert src.is_live
    opened = world.opened[-1]
    assert (opened["serial"], opened["camera_resolution"], opened["camera_fps"], opened["depth_mode"]) == (
        2000,
        "HD1080",
        15,
        "ULTRA",
    )
    got = []
    for frame in src:
        got.append(frame)
        if len(got) == 3:
            break
    src.close()
    assert len(got) == 3 and all(f.depth is not None for f in got)
    assert [f.index for f in got] == sorted(f.index for f in got)


def test_no_depth_mode(world: FakeWorld, svo: Path) -> None:
    src = open_source(str(svo), depth_mode="NONE")
    assert next(iter(src)).depth is None
    src.close()


def test_unknown_serial_and_bad_options(world: FakeWorld) -> None:
    with pytest.raises(OSError, match="cannot open ZED camera 3000"):
        open_source("zed:3000")
    with pytest.raises(ValueError, match="resolution"):
        open_source("zed:", resolution="8k")
    with pytest.raises(ValueError, match="depth mode"):
        open_source("zed:", depth_mode="MAGIC")


def test_unplugged_camera_reconnects_then_stops_cleanly(world: FakeWorld) -> None:
    world.unplug_after = 4
    world.reopen_failures = 99  # never comes back
    src = open_source("zed:1000", live=FAST)
    frames = list(src)  # must end, not hang or raise
    stats = src.stats
    src.close()
    assert 1 <= len(frames) <= 4
    assert stats.disconnects == 1 and stats.reconnects == 0
    assert "reconnection attempts failed" in stats.stop_reason
    assert stats.captured == stats.delivered + stats.dropped == world.grabs


def test_unplugged_camera_comes_back(world: FakeWorld) -> None:
    world.unplug_after = 3
    world.reopen_failures = 1  # first re-open fails, the second works
    src = open_source("zed:1000", live=FAST)
    got = []
    for frame in src:
        got.append(frame)
        if src.stats.reconnects and len(got) >= 3:
            break
    src.close()
    assert src.stats.reconnects == 1 and src.stats.disconnects == 1
    assert world.grabs > 3  # frames were captured after the reconnection
    assert src.stats.stop_reason == "closed"


def test_missing_sdk_names_the_installer(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyzed", None)
    monkeypatch.setitem(sys.modules, "pyzed.sl", None)
    with pytest.raises(ImportError, match=r"ZED SDK installer.*uvc:0"):
        open_source("zed:")
