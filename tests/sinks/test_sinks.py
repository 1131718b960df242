import cv2
import numpy as np
from pycocotools import mask as mask_utils

from pipeline_helpers import CAM, textured_frame
from stereotrack.frame import FrameResult
from stereotrack.sinks.recorder import mask_to_rle, result_to_record, rle_to_mask
from stereotrack.sinks.video import VideoSink, annotate, colourise_depth


def _result(i: int) -> FrameResult:
    f = textured_frame(i)
    m = f.gt.masks == 1
    return FrameResult(
        index=i,
        timestamp=f.timestamp,
        ids=np.array([1]),
        labels=["box"],
        masks=m[None],
        scores=np.array([0.9]),
        present=np.array([True]),
        depth=f.gt.depth,
        depth_median_m=np.array([0.4]),
        centroids_m=np.array([[0.01, -0.02, 0.4]]),
        extents_m=np.array([[0.1, 0.1, 0.0]]),
        n_points=np.array([900]),
        frame=f,
    )


def test_rle_matches_pycocotools_and_round_trips() -> None:
    rng = np.random.default_rng(0)
    m = rng.random((37, 53)) > 0.6
    rle = mask_to_rle(m)
    np.testing.assert_array_equal(rle_to_mask(rle), m)
    ref = mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))
    assert rle["counts"] == ref["counts"].decode() and rle["size"] == [37, 53]
    assert mask_utils.area(ref) == m.sum()


def test_record_has_the_documented_fields_and_no_nan() -> None:
    r = _result(0)
    r.centroids_m[0, 0] = np.nan
    rec = result_to_record(r)
    (obj,) = rec["objects"]
    assert set(obj) == {
        "id", "label", "score", "present", "bbox_xyxy", "mask_rle", "depth_median_m", "centroid_m", "extent_m", "normal",
        "n_points",
    }  # fmt: skip
    assert obj["centroid_m"][0] is None and obj["bbox_xyxy"] == [50.0, 40.0, 80.0, 70.0]


def test_annotate_draws_masks_and_depth_side_by_side() -> None:
    r = _result(0)
    img = annotate(r)
    assert img.shape == (CAM.height, 2 * CAM.width, 3)
    left = img[:, : CAM.width]
    inside = r.masks[0]
    # the mask area is tinted with object 1's colour, the background is not
    assert np.abs(left[inside].astype(int) - r.frame.left[inside]).mean() > 20
    assert np.abs(left[100:, :40].astype(int) - r.frame.left[100:, :40]).mean() < 5
    depth_img = colourise_depth(np.array([[0.2, np.nan], [1.0, 0.5]], np.float32))
    assert depth_img[0, 1].tolist() == [0, 0, 0]


def test_video_sink_writes_every_frame(tmp_path) -> None:
    path = tmp_path / "a.mp4"
    sink = VideoSink(path, fps=10)
    for i in range(7):
        sink.write(_result(i))
    sink.close()
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 7
