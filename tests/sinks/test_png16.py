"""The banded 16-bit PNG encoder decodes to the array it was given, with OpenCV and with Pillow."""

from __future__ import annotations

import io
import zlib

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from stereotrack.sinks.png16 import encode_png16, merge_bands


def _decoded(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """The image as OpenCV and Pillow read it, after zlib checked the stream's Adler-32 (libpng may not)."""
    zlib.decompress(data[8 + 25 + 8 : -12 - 4])  # after the signature, IHDR, IDAT's length + tag
    by_cv2 = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    by_pil = np.array(Image.open(io.BytesIO(data)))
    return by_cv2, by_pil


def _banded_image(h: int, w: int, bands: list[tuple[int, int]], seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w), dtype=np.uint16)
    for y0, y1 in bands:
        if y1 <= y0:
            continue
        img[y0:y1] = rng.integers(0, 65536, (y1 - y0, w), dtype=np.uint16) * (rng.random() < 0.8)
    return img


@settings(max_examples=150, deadline=None)
@given(
    st.integers(1, 40),
    st.integers(1, 30),
    st.lists(st.tuples(st.integers(-5, 45), st.integers(-5, 45)), max_size=4),
    st.integers(0, 2**16),
)
def test_any_banded_image_decodes_identically(
    h: int, w: int, bands: list[tuple[int, int]], seed: int
) -> None:
    img = _banded_image(h, w, [(max(0, a), min(h, b)) for a, b in bands], seed)
    by_cv2, by_pil = _decoded(encode_png16(img, bands))
    assert by_cv2.dtype == np.uint16
    np.testing.assert_array_equal(by_cv2, img)
    np.testing.assert_array_equal(by_pil, img)


def test_720p_instance_map_decodes_identically() -> None:
    img = np.zeros((720, 1280), dtype=np.uint16)
    for k, (cx, cy, r) in enumerate([(300, 360, 120), (640, 400, 160), (1000, 300, 90)]):
        cv2.ellipse(img, (cx, cy), (r, int(r * 1.3)), 15.0 * k, 0, 360, k + 1, -1)
    img[719, 1279] = 65535  # the last pixel, in a band of its own
    ys = np.flatnonzero(img[:719].any(axis=1))
    data = encode_png16(img, [(int(ys[0]), int(ys[-1]) + 1), (719, 720)])
    for by in _decoded(data):
        np.testing.assert_array_equal(by, img)
    assert len(zlib.decompress(data[8 + 25 + 8 : -12 - 4])) == 720 * (1 + 2 * 1280)  # a filter byte a row
    assert len(data) < 40_000  # still compressed (raw: 1.8 MB)


def test_background_only_and_full_images() -> None:
    zeros = np.zeros((33, 17), np.uint16)
    full = np.arange(33 * 17, dtype=np.uint16).reshape(33, 17)
    for img, bands in ((zeros, []), (full, [(0, 33)]), (full, [(10, 20), (0, 12), (19, 33)])):
        for by in _decoded(encode_png16(img, bands)):
            np.testing.assert_array_equal(by, img)


def test_merge_bands_and_bad_input() -> None:
    assert merge_bands([(5, 9), (-3, 2), (8, 12), (20, 18), (30, 50)], 40) == [(0, 2), (5, 12), (30, 40)]
    with pytest.raises(ValueError, match="uint16"):
        encode_png16(np.zeros((4, 4), np.uint8), [])
