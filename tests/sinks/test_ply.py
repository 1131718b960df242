"""PLY export round trip through trimesh."""

from __future__ import annotations

import numpy as np
import pytest

from stereotrack.camera import StereoCamera
from stereotrack.frame import FrameResult, StereoFrame
from stereotrack.refine.synth import ellipsoid

trimesh = pytest.importorskip("trimesh")

from stereotrack.sinks.ply import PlySink, object_clouds, write_ply  # noqa: E402

CAM = StereoCamera.from_fov(320, 240, 200.0, 0.063)


def test_write_ply_round_trip(tmp_path) -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal(0.0, 0.1, (500, 3)) + np.array([0.0, 0.0, 0.6])
    cols = rng.integers(0, 256, (500, 3), dtype=np.uint8)
    path = write_ply(tmp_path / "sub" / "cloud.ply", pts, cols)
    loaded = trimesh.load(path)
    assert isinstance(loaded, trimesh.PointCloud)
    np.testing.assert_allclose(loaded.vertices, pts, atol=1e-6)  # stored as float32
    np.testing.assert_array_equal(np.asarray(loaded.colors)[:, :3], cols)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        write_ply(tmp_path / "bad.ply", pts[:, :2])


def test_ply_sink_writes_each_object(tmp_path) -> None:
    depth, mask = ellipsoid(CAM, (0.0, 0.0, 0.5), (0.05, 0.05, 0.05))
    left = np.zeros((CAM.height, CAM.width, 3), dtype=np.uint8)
    left[mask] = (200, 30, 20)
    frame = StereoFrame(left=left, right=left, camera=CAM, index=12)
    masks = np.stack([mask, np.zeros_like(mask)])  # the second object has no depth: not written
    result = FrameResult(index=12, timestamp=0.4, ids=np.array([3, 8]), labels=["apple", "x"], masks=masks,
                         depth=depth, frame=frame)  # fmt: skip
    with PlySink(tmp_path) as sink:
        paths = sink.write(result)
    assert [p.name for p in paths] == ["000012_id3.ply"]
    cloud = trimesh.load(paths[0])
    expected = CAM.backproject(depth, mask)
    assert len(cloud.vertices) == mask.sum()
    np.testing.assert_allclose(np.sort(cloud.vertices[:, 2]), np.sort(expected[:, 2]), atol=1e-6)
    assert (np.asarray(cloud.colors)[:, :3] == (200, 30, 20)).all()
    thin = object_clouds(depth, masks, CAM, voxel_m=0.01)
    assert 0 < len(thin[0][0]) < 0.2 * mask.sum() and len(thin[1][0]) == 0


def test_missing_trimesh_names_the_extra(tmp_path, monkeypatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "trimesh", None)  # import trimesh now raises ImportError
    with pytest.raises(ImportError, match=r"pip install stereotrack\[mesh\]"):
        write_ply(tmp_path / "x.ply", np.zeros((3, 3)))
    with pytest.raises(ImportError, match=r"stereotrack\[mesh\]"):
        PlySink(tmp_path)
