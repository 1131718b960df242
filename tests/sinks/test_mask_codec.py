"""The recorder's box-wise mask encoders against the full-frame references they replace: pycocotools'
``encode`` of the whole mask (byte-identical counts string) and ``FrameResult.instance_map``."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from pycocotools import mask as mask_utils

from stereotrack.frame import FrameResult, mask_box
from stereotrack.sinks.mask_codec import instance_map, mask_to_rle, rle_counts
from stereotrack.sinks.recorder import RunRecorder, read_results, rle_to_mask


def _reference_rle(mask: np.ndarray) -> str:
    """What the recorder wrote before: pycocotools on a Fortran copy of the whole mask."""
    counts: bytes = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))["counts"]
    return counts.decode("ascii")


def _blobs(h: int, w: int, n: int, seed: int) -> np.ndarray:
    """n overlapping ragged ellipses (tracker-like masks: holes, noisy edges, some touching the border)."""
    rng = np.random.default_rng(seed)
    masks = np.zeros((n, h, w), dtype=np.uint8)
    for k in range(n):
        centre = (int(rng.integers(-w // 8, w + w // 8)), int(rng.integers(-h // 8, h + h // 8)))
        axes = (int(rng.integers(5, w // 3)), int(rng.integers(5, h // 2)))
        cv2.ellipse(masks[k], centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    noise = rng.random((n, h, w)) < 0.02
    return (masks.astype(bool) ^ (noise & (masks > 0))) | (noise & (rng.random((n, h, w)) < 0.1))


@settings(max_examples=400, deadline=None)
@given(arrays(np.bool_, st.tuples(st.integers(1, 9), st.integers(1, 9))), st.booleans())
def test_rle_equals_pycocotools_on_any_mask(mask: np.ndarray, pass_box: bool) -> None:
    rle = mask_to_rle(mask, mask_box(mask) if pass_box else None)
    assert rle["counts"] == _reference_rle(mask) and rle["size"] == list(mask.shape)
    np.testing.assert_array_equal(rle_to_mask(rle), mask)


def test_rle_edge_masks() -> None:
    h, w = 6, 5
    cases = {"empty": np.zeros((h, w), bool), "full": np.ones((h, w), bool)}
    for name, (y, x) in {"first": (0, 0), "last": (h - 1, w - 1), "top right": (0, w - 1)}.items():
        m = np.zeros((h, w), bool)
        m[y, x] = True
        cases[name] = m
    cases["full columns 1-3"] = np.zeros((h, w), bool)
    cases["full columns 1-3"][:, 1:4] = True  # runs join across the columns' ends
    cases["full rows"] = np.zeros((h, w), bool)
    cases["full rows"][2:4] = True
    cases["checker"] = (np.indices((h, w)).sum(axis=0) % 2).astype(bool)
    for name, m in cases.items():
        assert mask_to_rle(m)["counts"] == _reference_rle(m), name
    assert rle_counts(cases["empty"], np.full(4, np.nan)) == [h * w]
    assert rle_counts(cases["full"]) == [0, h * w]


def test_rle_and_instance_map_on_720p_tracker_masks() -> None:
    for seed in range(4):
        masks = _blobs(720, 1280, 3, seed)
        for m in masks:
            assert mask_to_rle(m, mask_box(m))["counts"] == _reference_rle(m)
        result = FrameResult(index=0, timestamp=0.0, ids=np.array([3, 1, 7]), masks=masks)
        got = instance_map(result.ids, result.masks, result.shape, result.bboxes_xyxy())
        assert got.dtype == np.uint16
        np.testing.assert_array_equal(got, result.instance_map())


def test_recorder_writes_what_the_full_frame_encoders_wrote(tmp_path: Path) -> None:
    masks = _blobs(180, 320, 3, 9)
    masks[2] = False  # an object that is not seen in this frame
    result = FrameResult(index=4, timestamp=0.1, ids=np.array([2, 5, 9]), labels=["a", "b", "c"], masks=masks)
    rec = RunRecorder(tmp_path / "run")
    rec.write(result)
    rec.close()
    png = cv2.imread(str(tmp_path / "run" / "masks" / "000004.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16
    np.testing.assert_array_equal(png, result.instance_map())
    (line,) = read_results(tmp_path / "run")
    for obj, m in zip(line["objects"], masks, strict=True):
        assert obj["mask_rle"] == {"size": [180, 320], "counts": _reference_rle(m)}
