"""ZED cameras through the Stereolabs SDK (``pyzed.sl``): live by serial number, SVO/SVO2 playback.

``pyzed`` ships with the ZED SDK installer (https://www.stereolabs.com/developers/release), which
needs CUDA; it is not on PyPI. Without the SDK, read the camera as a UVC device with its factory
calibration instead: ``uvc:0`` + ``calib=SN<serial>.conf`` (see stereo_video.py).

Frames carry the rectified left/right images the SDK produces, the SDK's depth in metres (NaN where
unknown: the SDK marks occlusions NaN and out-of-range pixels +-inf) and the SDK's rectified intrinsics.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.config import options
from stereotrack.frame import StereoFrame
from stereotrack.registry import register
from stereotrack.sources.live import (
    CorruptFrame,
    DeviceConfig,
    DeviceSource,
    NoFrameYet,
)

log = logging.getLogger(__name__)

RESOLUTIONS = {
    "2k": "HD2K",
    "hd2k": "HD2K",
    "1080p": "HD1080",
    "hd1080": "HD1080",
    "1200p": "HD1200",
    "hd1200": "HD1200",
    "720p": "HD720",
    "hd720": "HD720",
    "600p": "SVGA",
    "svga": "SVGA",
    "vga": "VGA",
    "376p": "VGA",
}
DEPTH_MODES = ("NEURAL", "NEURAL_PLUS", "NEURAL_LIGHT", "ULTRA", "QUALITY", "PERFORMANCE", "NONE")


def require_pyzed() -> ModuleType:
    """Import ``pyzed.sl`` or explain where it comes from."""
    try:
        import pyzed.sl as sl
    except ImportError as err:
        raise ImportError(
            "the ZED SDK backend needs pyzed, which comes with the Stereolabs ZED SDK installer (CUDA), not "
            "PyPI: install the SDK from https://www.stereolabs.com/developers/release, then run its "
            "get_python_api.py in this environment. Without the SDK, read the ZED as a UVC camera: "
            "--source uvc:0 --calib SN<serial>.conf"
        ) from err
    return sl


@dataclass(frozen=True)
class ZedConfig(DeviceConfig):
    """How to open a ZED camera or SVO file (``fps`` and ``live`` from DeviceConfig)."""

    serial: int | None = None
    """Live camera serial number; None opens the first camera found."""
    svo: str | None = None
    """SVO/SVO2 file to play back instead of a live camera."""
    resolution: str = "720p"
    """Live capture mode: 2K, 1080p, 1200p (ZED X), 720p, 600p (ZED X), VGA; SVOs keep their own."""
    depth_mode: str = "NEURAL"
    """SDK depth: NEURAL (default), NEURAL_PLUS, NEURAL_LIGHT, ULTRA, QUALITY, PERFORMANCE, or NONE (no depth)."""
    depth_min_m: float = 0.15
    """Nearest depth the SDK reports, metres."""
    depth_max_m: float = 5.0
    """Farthest depth the SDK reports, metres."""
    svo_real_time: bool = False
    """SVO playback at recorded speed (dropping frames) instead of every frame as fast as possible."""
    positional_tracking: bool = False
    """Enable the SDK's positional tracking: frames carry T_world_cam (world = the first camera frame), so
    3-D tracks are kept in the world frame."""
    custom_objects: bool = False
    """Hand our masks and ids to the SDK's custom-mask object detection and tracking
    (``ZedSource.ingest_custom_masks``) to report ZED's own position, velocity and 3-D box beside ours;
    turns positional tracking on (the SDK's object tracking needs it)."""


def _enum(ns: object, name: str, what: str, choices: object) -> object:
    try:
        return getattr(ns, name)
    except AttributeError:
        raise ValueError(f"ZED {what} {name!r} is not known to this SDK; choose from {choices}") from None


class _ZedCamera:
    """One ``sl.Camera`` and its reusable buffers; shared by the live grabber and SVO playback."""

    def __init__(self, config: ZedConfig) -> None:
        self.sl = require_pyzed()
        self.config = config
        self.zed: Any = None  # an sl.Camera once opened; pyzed has no type stubs
        self.camera: StereoCamera
        self.index = 0
        self.with_depth = config.depth_mode.upper() != "NONE"

    def open(self) -> None:
        sl, cfg = self.sl, self.config
        init = sl.InitParameters()
        init.coordinate_units = sl.UNIT.METER
        init.depth_mode = _enum(sl.DEPTH_MODE, cfg.depth_mode.upper(), "depth mode", DEPTH_MODES)
        init.depth_minimum_distance = cfg.depth_min_m
        init.depth_maximum_distance = cfg.depth_max_m
        if hasattr(sl, "COORDINATE_SYSTEM"):  # x right, y down, z forward: our (OpenCV) camera frame
            init.coordinate_system = sl.COORDINATE_SYSTEM.IMAGE
        if cfg.svo is not None:
            path = Path(cfg.svo)
            if not path.is_file():
                raise FileNotFoundError(f"SVO file not found: {path}")
            init.set_from_svo_file(str(path))
            init.svo_real_time_mode = cfg.svo_real_time
            what = f"SVO {path}"
        else:
            res = RESOLUTIONS.get(cfg.resolution.lower().replace(" ", ""))
            if res is None:
                raise ValueError(
                    f"ZED resolution {cfg.resolution!r} unknown; choose from {sorted(set(RESOLUTIONS))}"
                )
            init.camera_resolution = _enum(sl.RESOLUTION, res, "resolution", sorted(RESOLUTIONS))
            init.camera_fps = int(cfg.fps)
            if cfg.serial is not None:
                init.set_from_serial_number(int(cfg.serial))
            what = f"ZED camera {cfg.serial if cfg.serial is not None else '(first found)'}"
        zed = sl.Camera()
        err = zed.open(init)
        if err != sl.ERROR_CODE.SUCCESS:
            hint = (
                "check the serial (ZED_Explorer --all lists cameras) and the USB 3 cable"
                if cfg.svo is None
                else "is it a complete SVO/SVO2 recording?"
            )
            raise OSError(f"cannot open {what}: {err}; {hint}")
        self.zed = zed
        self.runtime = sl.RuntimeParameters()
        if hasattr(sl, "REFERENCE_FRAME"):  # measures (and custom objects) in the camera frame
            self.runtime.measure3D_reference_frame = sl.REFERENCE_FRAME.CAMERA
        self.tracking = cfg.positional_tracking or cfg.custom_objects
        if self.tracking:
            err = zed.enable_positional_tracking(sl.PositionalTrackingParameters())
            if err != sl.ERROR_CODE.SUCCESS:
                raise OSError(
                    f"ZED positional tracking could not start: {err}; set positional_tracking=False"
                )
            self._pose = sl.Pose()
        if cfg.custom_objects:
            self.objects = ZedCustomObjects(sl, zed)
        self._left, self._right, self._depth = sl.Mat(), sl.Mat(), sl.Mat()
        self.camera = self._read_camera()

    def _read_camera(self) -> StereoCamera:
        info = self.zed.get_camera_information()
        conf = getattr(info, "camera_configuration", info)  # SDK >= 4 nests it; 3.x did not
        calib = conf.calibration_parameters
        left = calib.left_cam
        res = conf.resolution
        # In coordinate_units (metres, set in open); the accessor moved between SDK versions.
        if hasattr(calib, "get_camera_baseline"):
            baseline = float(calib.get_camera_baseline())
        elif hasattr(calib, "stereo_transform"):
            baseline = abs(float(calib.stereo_transform.get_translation().get()[0]))
        else:  # SDK 3.x
            baseline = abs(float(calib.T[0]))
        right = calib.right_cam
        return StereoCamera(
            fx=float(left.fx),
            fy=float(left.fy),
            cx=float(left.cx),
            cy=float(left.cy),
            baseline_m=baseline,
            width=int(res.width),
            height=int(res.height),
            doffs=float(right.cx) - float(left.cx),
        )

    @property
    def svo_frames(self) -> int:
        return int(self.zed.get_svo_number_of_frames()) if self.zed is not None else 0

    def grab(self) -> StereoFrame | None:
        """The next frame; None at the end of an SVO; CorruptFrame / OSError on failures."""
        sl, zed = self.sl, self.zed
        if zed is None:
            raise OSError("ZED camera is closed")
        err = zed.grab(self.runtime)
        if err != sl.ERROR_CODE.SUCCESS:
            name = _code_name(sl, err)
            if name == "END_OF_SVOFILE_REACHED":
                return None
            if name == "CORRUPTED_FRAME":
                self.index += 1
                raise CorruptFrame(name)
            if name in ("CAMERA_REBOOTING", "NOT_A_NEW_FRAME") or "TIMEOUT" in name:
                raise NoFrameYet(name)
            raise OSError(f"ZED grab failed: {name}")
        zed.retrieve_image(self._left, sl.VIEW.LEFT)
        zed.retrieve_image(self._right, sl.VIEW.RIGHT)
        depth = None
        if self.with_depth:
            zed.retrieve_measure(self._depth, sl.MEASURE.DEPTH)
            depth = np.array(self._depth.get_data(), dtype=np.float32, copy=True)
            depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
        ts = zed.get_timestamp(sl.TIME_REFERENCE.IMAGE).get_nanoseconds() * 1e-9
        index = int(zed.get_svo_position()) if self.config.svo is not None else self.index
        self.index += 1
        pose = None
        if self.tracking:
            state = zed.get_position(self._pose, sl.REFERENCE_FRAME.WORLD)
            ok = getattr(getattr(sl, "POSITIONAL_TRACKING_STATE", None), "OK", None)
            if state == ok or str(getattr(state, "name", state)) == "OK":  # SEARCHING / OFF: no pose
                pose = np.array(self._pose.pose_data().m, dtype=np.float64).reshape(4, 4)
        try:
            return StereoFrame(
                left=_bgra_to_rgb(self._left.get_data()),
                right=_bgra_to_rgb(self._right.get_data()),
                camera=self.camera,
                index=index,
                timestamp=float(ts),
                depth=depth,
                pose=pose,
            )
        except ValueError as err:  # wrong size / dtype from the SDK
            raise CorruptFrame(str(err)) from err

    def close(self) -> None:
        if self.zed is not None:
            self.zed.close()
            self.zed = None


def _code_name(sl: ModuleType, err: object) -> str:
    """Name of an sl.ERROR_CODE (compared by identity first: str() formats differ across SDK versions)."""
    for name in ("END_OF_SVOFILE_REACHED", "CORRUPTED_FRAME", "CAMERA_REBOOTING", "NOT_A_NEW_FRAME"):
        if err == getattr(sl.ERROR_CODE, name, object()):
            return name
    return str(getattr(err, "name", err))


def _bgra_to_rgb(img: np.ndarray) -> np.ndarray:
    img = np.asarray(img)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"ZED image has shape {img.shape}, expected (H, W, 4) BGRA")
    return np.ascontiguousarray(img[..., 2::-1], dtype=np.uint8)


class ZedSource(DeviceSource):
    """StereoFrames from a ZED camera (live, newest frame only) or an SVO/SVO2 file (every frame)."""

    def __init__(self, config: ZedConfig | None = None) -> None:
        self.config = cfg = config or ZedConfig()
        self._cam = _ZedCamera(cfg)
        self._read_errors = (OSError, NoFrameYet)
        playback = None if cfg.svo is None else str(cfg.svo)
        self._start(self._cam, cfg.live, playback, "ZED stream ended", f"zed:{cfg.serial or ''}")

    def __len__(self) -> int:
        if self.is_live:
            raise TypeError("a live ZED camera has no length")
        return self._cam.svo_frames

    def _grab_file(self) -> StereoFrame | None:
        return self._cam.grab()

    def ingest_custom_masks(
        self, ids: np.ndarray, masks: np.ndarray, scores: np.ndarray | None = None
    ) -> dict[int, ZedObject]:
        """Give the SDK this frame's masks (ZedConfig.custom_objects) and return its objects by our id.

        Call it for the frame just read, before reading the next one: the SDK pairs the masks with the
        image it grabbed last. Live cameras grab in a background thread, so there the SDK's image may be a
        newer one than the frame the masks came from (at most the capture queue's length): use SVO
        playback where the pairing must be exact.
        """
        objects = getattr(self._cam, "objects", None)
        if objects is None:
            raise RuntimeError("ZED custom objects are off: open the source with custom_objects=True")
        return objects.ingest(ids, masks, scores)

    def _close_device(self) -> None:
        self._cam.close()


@register(
    "source",
    "zed",
    help="ZED SDK: zed: (first camera), zed:SERIAL, zed:FILE.svo2",
    extra="zed",
    suffixes=(".svo", ".svo2"),
)
def open_zed(arg: str = "", **opts: object) -> ZedSource:
    """``open_source`` factory: '' (first camera), a serial number, or an .svo/.svo2 path.

    Options are ZedConfig fields (resolution='1080p', fps=30, depth_mode='ULTRA', ...).
    """
    arg = str(arg).strip()
    fields = dict(opts)
    if arg.lower().endswith((".svo", ".svo2")):
        fields["svo"] = arg
    elif arg:
        if not arg.isdigit():
            raise ValueError(f"zed:{arg}: expected a serial number (digits) or an .svo/.svo2 file")
        fields["serial"] = int(arg)
    return ZedSource(options(ZedConfig, fields, "zed source"))


@dataclass(frozen=True, eq=False)
class ZedObject:
    """The SDK's view of one of our objects (left camera frame, metres)."""

    id: int
    """Our object id (the one we ingested the mask with)."""
    zed_id: int
    """The SDK's own tracking id."""
    position_m: np.ndarray
    """(3,) the SDK's 3-D position."""
    velocity_mps: np.ndarray
    """(3,) the SDK's velocity estimate."""
    box_corners_m: np.ndarray
    """(8, 3) the SDK's 3-D bounding box corners (NaN when it has none)."""
    dimensions_m: np.ndarray
    """(3,) the SDK's box width, height, length."""
    tracking_state: str
    """OK, OFF, SEARCHING or TERMINATE (the SDK's OBJECT_TRACKING_STATE)."""

    def to_dict(self, decimals: int = 4) -> dict[str, object]:
        return {
            "zed_id": self.zed_id,
            "position_m": np.round(self.position_m, decimals).tolist(),
            "velocity_mps": np.round(self.velocity_mps, decimals).tolist(),
            "box_corners_m": np.round(self.box_corners_m, decimals).tolist(),
            "tracking_state": self.tracking_state,
        }


class ZedCustomObjects:
    """The SDK's custom-mask object detection: ingest our masks, read back its tracked objects."""

    def __init__(self, sl: ModuleType, zed: Any) -> None:
        self.sl, self.zed = sl, zed
        params = sl.ObjectDetectionParameters()
        params.detection_model = sl.OBJECT_DETECTION_MODEL.CUSTOM_BOX_OBJECTS
        params.enable_tracking = True
        err = zed.enable_object_detection(params)
        if err != sl.ERROR_CODE.SUCCESS:
            raise OSError(f"ZED custom object detection could not start: {err}; set custom_objects=False")
        self.runtime = sl.ObjectDetectionRuntimeParameters()
        self.found = sl.Objects()
        self._uid: dict[int, str] = {}  # our id -> the SDK's unique_object_id
        self._mats: list[object] = []  # the SDK reads the masks after ingest: keep them alive

    def ingest(self, ids: np.ndarray, masks: np.ndarray, scores: np.ndarray | None) -> dict[int, ZedObject]:
        sl = self.sl
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        masks = np.asarray(masks, dtype=bool)
        if masks.ndim != 3 or len(masks) != len(ids):
            raise ValueError(f"ingest_custom_masks: {len(ids)} ids but masks of shape {masks.shape}")
        batch, mats = [], []
        for k, (obj_id, m) in enumerate(zip(ids, masks, strict=True)):
            rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
            if not len(rows):
                continue  # absent this frame: nothing to ingest
            y0, y1, x0, x1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
            obj = sl.CustomMaskObjectData()
            uid = self._uid.setdefault(int(obj_id), str(sl.generate_unique_id()))
            obj.unique_object_id = uid
            obj.label = int(obj_id)
            obj.probability = float(scores[k]) if scores is not None and np.isfinite(scores[k]) else 1.0
            obj.bounding_box_2d = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float32)
            obj.is_grounded = False  # table objects, not on the floor the SDK would assume
            crop = np.ascontiguousarray(m[y0:y1, x0:x1].astype(np.uint8) * 255)
            mat = sl.Mat(x1 - x0, y1 - y0, sl.MAT_TYPE.U8_C1, sl.MEM.CPU)
            np.copyto(mat.get_data(), crop)
            obj.box_mask = mat
            batch.append(obj)
            mats.append(mat)
        self._mats = mats
        err = self.zed.ingest_custom_mask_objects(batch)
        if err not in (None, sl.ERROR_CODE.SUCCESS):
            raise OSError(f"ZED ingest_custom_mask_objects failed: {err}")
        retrieve = getattr(self.zed, "retrieve_custom_objects", None) or self.zed.retrieve_objects
        retrieve(self.found, self.runtime)
        ours = {uid: obj_id for obj_id, uid in self._uid.items()}
        out: dict[int, ZedObject] = {}
        for o in self.found.object_list:
            ours_id = ours.get(str(getattr(o, "unique_object_id", "")))
            if ours_id is None:  # SDK builds without unique ids: the label we gave is our id
                ours_id = int(getattr(o, "raw_label", -1))
            if ours_id not in self._uid:
                continue
            box = np.asarray(o.bounding_box, dtype=np.float64)
            out[ours_id] = ZedObject(
                id=ours_id,
                zed_id=int(o.id),
                position_m=np.asarray(o.position, dtype=np.float64).reshape(3),
                velocity_mps=np.asarray(o.velocity, dtype=np.float64).reshape(3),
                box_corners_m=box.reshape(8, 3) if box.size == 24 else np.full((8, 3), np.nan),
                dimensions_m=np.asarray(o.dimensions, dtype=np.float64).reshape(3),
                tracking_state=str(getattr(o.tracking_state, "name", o.tracking_state)),
            )
        return out
