"""ZED custom-mask objects and positional tracking against the fake ``pyzed.sl`` of test_zed_fake, extended
with the object-detection calls: the fake SDK "tracks" each ingested mask by back-projecting its box
centre at the fake depth, so positions have exact expected values."""

from __future__ import annotations

import enum
import itertools
import json
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from sources.test_zed_fake import BASELINE, CX, CY, DISP, FX, FakeWorld, H, W, _Ns, make_fake_sl
from stereotrack.sources.base import open_source

Z = FX * BASELINE / DISP  # the fake camera's depth everywhere


class POSITIONAL_TRACKING_STATE(enum.Enum):
    OK = 0
    SEARCHING = 1


def extend_fake_sl(sl: types.ModuleType, log: dict) -> None:
    """Add the object-detection and positional-tracking API the backend uses."""
    sl.POSITIONAL_TRACKING_STATE = POSITIONAL_TRACKING_STATE
    sl.REFERENCE_FRAME = _Ns("WORLD", "CAMERA")
    sl.COORDINATE_SYSTEM = _Ns("IMAGE", "RIGHT_HANDED_Y_UP")
    sl.OBJECT_DETECTION_MODEL = _Ns("CUSTOM_BOX_OBJECTS", "MULTI_CLASS_BOX_FAST")
    sl.MAT_TYPE = _Ns("U8_C1")
    sl.MEM = _Ns("CPU")
    sl.OBJECT_TRACKING_STATE = _Ns("OK", "OFF")
    counter = itertools.count(100)
    sl.generate_unique_id = lambda: f"uid-{next(counter)}"

    class PositionalTrackingParameters:
        pass

    class ObjectDetectionParameters:
        detection_model = None
        enable_tracking = False

    class ObjectDetectionRuntimeParameters:
        pass

    class CustomMaskObjectData:
        pass

    class Objects:
        def __init__(self) -> None:
            self.object_list: list = []

    class Pose:
        def __init__(self) -> None:
            self.m = np.eye(4)

        def pose_data(self) -> types.SimpleNamespace:
            return types.SimpleNamespace(m=self.m)

    base_mat = sl.Mat

    class Mat(base_mat):  # type: ignore[misc, valid-type]
        def __init__(
            self, width: int = 1, height: int = 1, mat_type: str = "", memory_type: str = ""
        ) -> None:
            super().__init__()
            self.data = np.zeros((height, width), np.uint8)

    cam = sl.Camera

    class Camera(cam):  # type: ignore[misc, valid-type]
        def enable_positional_tracking(self, params: object) -> object:
            log["tracking"] = True
            return sl.ERROR_CODE.SUCCESS

        def enable_object_detection(self, params: ObjectDetectionParameters) -> object:
            log["od"] = (params.detection_model, params.enable_tracking)
            return sl.ERROR_CODE.SUCCESS

        def get_position(self, pose: Pose, ref: str) -> POSITIONAL_TRACKING_STATE:
            assert ref == "WORLD"
            pose.m = np.eye(4)
            pose.m[0, 3] = 0.01 * self.pos  # the camera slides along x, 1 cm per frame
            return POSITIONAL_TRACKING_STATE.SEARCHING if self.pos == 0 else POSITIONAL_TRACKING_STATE.OK

        def ingest_custom_mask_objects(self, objects: list) -> object:
            for o in objects:  # the SDK copies the masks' pixels at ingest time
                assert o.box_mask.data.dtype == np.uint8 and set(np.unique(o.box_mask.data)) <= {0, 255}
                (x0, y0), _, (x1, y1), _ = o.bounding_box_2d
                assert o.box_mask.data.shape == (y1 - y0, x1 - x0)
            self.ingested = list(objects)
            log.setdefault("ingested", []).append([(o.label, o.unique_object_id) for o in objects])
            return sl.ERROR_CODE.SUCCESS

        def retrieve_custom_objects(self, found: Objects, runtime: object) -> object:
            found.object_list = []
            for k, o in enumerate(self.ingested):
                (x0, y0), _, (x1, y1), _ = o.bounding_box_2d
                u, v = (x0 + x1 - 1) / 2, (y0 + y1 - 1) / 2
                p = np.array([(u - CX) * Z / FX, (v - CY) * Z / FX, Z])
                found.object_list.append(
                    types.SimpleNamespace(
                        id=k,
                        unique_object_id=o.unique_object_id,
                        raw_label=o.label,
                        position=p,
                        velocity=np.array([0.0, 0.0, 0.0]),
                        bounding_box=np.tile(p, (8, 1)),
                        dimensions=np.zeros(3),
                        tracking_state=types.SimpleNamespace(name="OK"),
                    )
                )
            return sl.ERROR_CODE.SUCCESS

    for obj in (PositionalTrackingParameters, ObjectDetectionParameters, ObjectDetectionRuntimeParameters,
                CustomMaskObjectData, Objects, Pose, Mat, Camera):  # fmt: skip
        setattr(sl, obj.__name__, obj)


@pytest.fixture
def log(monkeypatch: pytest.MonkeyPatch) -> dict:
    events: dict = {}
    sl = make_fake_sl(FakeWorld())
    extend_fake_sl(sl, events)
    pkg = types.ModuleType("pyzed")
    pkg.sl = sl
    monkeypatch.setitem(sys.modules, "pyzed", pkg)
    monkeypatch.setitem(sys.modules, "pyzed.sl", sl)
    return events


@pytest.fixture
def svo(tmp_path: Path) -> Path:
    path = tmp_path / "take.svo2"
    path.write_text(json.dumps({"frames": 4}))
    return path


def test_custom_masks_round_trip_with_our_ids(log: dict, svo: Path) -> None:
    src = open_source(str(svo), custom_objects=True)
    assert log["tracking"] and log["od"] == ("CUSTOM_BOX_OBJECTS", True)
    frames, seen = [], []
    for frame in src:
        masks = np.zeros((2, H, W), bool)
        masks[0, 10:20, 5:15] = True  # object 7
        if frame.index != 2:
            masks[1, 30:40, 40:60] = True  # object 9, absent in frame 2
        seen.append(src.ingest_custom_masks(np.array([7, 9]), masks, np.array([0.9, 0.8])))
        frames.append(frame)
    src.close()
    # ids are ours, the SDK's unique ids are stable per object, absent objects are not ingested
    assert [sorted(s) for s in seen] == [[7, 9], [7, 9], [7], [7, 9]]
    uids = {label: uid for batch in log["ingested"] for label, uid in batch}
    assert len(uids) == 2 and all(len({u for lab, u in b if lab == 7}) == 1 for b in log["ingested"])
    # positions in our camera frame: the box centre pixel back-projected at the fake depth
    p = seen[0][7].position_m
    np.testing.assert_allclose(p, [(9.5 - CX) * Z / FX, (14.5 - CY) * Z / FX, Z])
    assert seen[0][9].box_corners_m.shape == (8, 3) and seen[0][9].tracking_state == "OK"
    assert set(seen[0][7].to_dict()) == {
        "zed_id",
        "position_m",
        "velocity_mps",
        "box_corners_m",
        "tracking_state",
    }
    # positional tracking: no pose while SEARCHING (frame 0), then T_world_cam from the SDK
    assert frames[0].pose is None
    np.testing.assert_allclose(frames[3].pose[0, 3], 0.03)


def test_positional_tracking_alone_gives_poses(log: dict, svo: Path) -> None:
    src = open_source(str(svo), positional_tracking=True)
    poses = [f.pose for f in src]
    src.close()
    assert "od" not in log and poses[0] is None and poses[1] is not None
    with pytest.raises(RuntimeError, match="custom_objects=True"):
        src.ingest_custom_masks(np.array([1]), np.zeros((1, H, W), bool))


def test_mismatched_masks_name_the_problem(log: dict, svo: Path) -> None:
    src = open_source(str(svo), custom_objects=True)
    next(iter(src))
    with pytest.raises(ValueError, match="2 ids but masks of shape"):
        src.ingest_custom_masks(np.array([1, 2]), np.zeros((1, H, W), bool))
    src.close()


class _OneMaskTracker:
    """A tracker that always finds object 4 in the same square."""

    uses_depth = False
    object_ids = (4,)

    def add_object(self, obj_id: int, **prompt: object) -> None:
        pass

    def remove_object(self, obj_id: int) -> None:
        pass

    def reset(self) -> None:
        pass

    def step(self, rgb: np.ndarray, depth: np.ndarray | None = None):
        from stereotrack.track.base import TrackOutput

        m = np.zeros((1, H, W), bool)
        m[0, 10:30, 10:40] = True
        return TrackOutput(np.array([4]), m, np.ones(1), np.ones(1), np.ones(1, bool))


def test_pipeline_reports_zed_objects_beside_ours(log: dict, svo: Path, tmp_path: Path) -> None:
    from stereotrack.pipeline import Pipeline, PipelineConfig
    from stereotrack.sinks.recorder import RunRecorder

    out = tmp_path / "run"
    src = open_source(str(svo), custom_objects=True)
    with Pipeline(
        PipelineConfig(depth="camera"), source=src, tracker=_OneMaskTracker(), sinks=[RunRecorder(out)]
    ) as p:
        results = list(p)
    assert all(r.zed_objects is not None and 4 in r.zed_objects for r in results), [
        r.zed_objects for r in results
    ]
    last = json.loads((out / "results.jsonl").read_text().splitlines()[-1])
    (obj,) = last["objects"]
    np.testing.assert_allclose(
        obj["zed"]["position_m"], [(24.5 - CX) * Z / FX, (19.5 - CY) * Z / FX, Z], atol=1e-4
    )
    # ours beside it: the fake scene is a fronto-parallel wall at Z, no table, so no plane: PCA box
    assert obj["box3d"] is not None and not obj["box3d"]["on_plane"]
    assert obj["position_filtered_m"][2] == pytest.approx(Z, abs=1e-3)
