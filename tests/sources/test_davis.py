"""DAVIS-format folders and mono video as stereo sources (right = left, no depth, GT masks)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from stereotrack import registry
from stereotrack.sources.davis import DavisSequence, DavisSource, MonoSource, find_sequences, read_annotation


def _write_seq(
    root: Path, n: int = 3, palette: bool = False, size: tuple[int, int] = (64, 48)
) -> list[np.ndarray]:
    """Frames with a moving square; annotations as palette (ids 1, 2 + a void border) or binary PNGs."""
    (root / "JPEGImages").mkdir(parents=True)
    (root / "Annotations").mkdir()
    w, h = size
    gts = []
    for k in range(n):
        img = np.full((h, w, 3), (30, 60, 90), np.uint8)
        ids = np.zeros((h, w), np.uint8)
        ids[10:20, 5 + k : 15 + k] = 1
        if palette:
            ids[30:40, 40:50] = 2
            ids[29, 40:50] = 255  # DAVIS-2017 void
        img[ids == 1] = (220, 40, 40)
        cv2.imwrite(str(root / "JPEGImages" / f"{k:05d}.jpg"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        if palette:
            im = Image.fromarray(ids).convert("P")
            im.putpalette([0, 0, 0, 128, 0, 0, 0, 128, 0] + [0] * (252 * 3) + [255, 255, 255])
            im.save(root / "Annotations" / f"{k:05d}.png")
            gts.append(np.where(ids == 255, 0, ids).astype(np.uint16))
        else:
            Image.fromarray((ids > 0).astype(np.uint8) * 255, mode="L").save(
                root / "Annotations" / f"{k:05d}.png"
            )
            gts.append((ids > 0).astype(np.uint16))
    return gts


def test_binary_annotations_become_object_1(tmp_path: Path) -> None:
    gts = _write_seq(tmp_path / "seq")
    with DavisSource(tmp_path / "seq") as src:
        frames = list(src)
    assert len(frames) == 3 and src.labels == {1: "object 1"}
    for k, f in enumerate(frames):
        assert f.right is f.left and f.depth is None and f.index == k
        assert f.camera.size == (64, 48)
        assert f.gt is not None and f.gt.masks is not None
        np.testing.assert_array_equal(f.gt.masks, gts[k])
        assert tuple(f.left[15, 10 + k]) > (150, 0, 0)  # RGB order: the red square is red


def test_palette_annotations_keep_ids_and_drop_void(tmp_path: Path) -> None:
    gts = _write_seq(tmp_path / "seq", palette=True)
    a = read_annotation(tmp_path / "seq" / "Annotations" / "00001.png")
    np.testing.assert_array_equal(a, gts[1])
    assert set(np.unique(a)) == {0, 1, 2}


def test_roots_and_release_layout(tmp_path: Path) -> None:
    _write_seq(tmp_path / "dev" / "b")
    _write_seq(tmp_path / "dev" / "a")
    assert [p.name for p in find_sequences(tmp_path / "dev")] == ["a", "b"]
    with pytest.raises(ValueError, match="sequence=<name>"):
        DavisSequence.open(tmp_path / "dev")
    with pytest.raises(FileNotFoundError, match="no sequence 'c'"):
        DavisSequence.open(tmp_path / "dev", "c")
    # DAVIS release: ROOT/JPEGImages/480p/<seq>, ROOT/Annotations/480p/<seq>
    rel = tmp_path / "rel"
    _write_seq(tmp_path / "tmp_x")
    (rel / "JPEGImages" / "480p").mkdir(parents=True)
    (rel / "Annotations" / "480p").mkdir(parents=True)
    (tmp_path / "tmp_x" / "JPEGImages").rename(rel / "JPEGImages" / "480p" / "x")
    (tmp_path / "tmp_x" / "Annotations").rename(rel / "Annotations" / "480p" / "x")
    seq = DavisSequence.open(rel, "x")
    assert seq.name == "x" and len(seq.frames) == 3 and sorted(seq.annotations) == [0, 1, 2]
    with pytest.raises(FileNotFoundError, match="no DAVIS sequence"):
        DavisSequence.open(tmp_path / "tmp_x")


def test_registered_sources_open_through_the_registry(tmp_path: Path) -> None:
    _write_seq(tmp_path / "s", n=4)
    src = registry.create("source", "davis", str(tmp_path / "s"), max_frames=2)
    assert len(list(src)) == 2
    with pytest.raises(ValueError, match="unknown option"):
        registry.create("source", "davis", str(tmp_path / "s"), bogus=1)


def test_mono_video_file_is_a_stereo_stream(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for k in range(5):
        img = np.zeros((48, 64, 3), np.uint8)
        img[:, : 10 * (k + 1)] = 200
        vw.write(img)
    vw.release()
    with MonoSource(str(path)) as src:
        frames = list(src)
    assert len(frames) == 5 and not src.is_live
    assert all(f.right is f.left and f.depth is None for f in frames)
    assert [round(f.timestamp, 3) for f in frames[:2]] == [0.0, 0.1]
    assert frames[2].left[:, :25].mean() > 150 and frames[2].left[:, 35:].mean() < 50
    with pytest.raises(FileNotFoundError, match="mono video not found"):
        MonoSource(str(tmp_path / "missing.mp4"))
