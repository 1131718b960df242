"""A 16-bit grayscale PNG encoder for instance maps: only the rows that hold objects are deflated.

An instance map is background outside the rows its objects' boxes span, and OpenCV's encoder deflates
every row (at 1280x720 with 3 objects: ~3.7 ms CPU of the recorder's ~6 ms per frame). Here the
background rows above, between and below the object bands are cached deflate blocks of all-zero rows
(one per power of two of rows; each block is deflated on its own and flushed to a byte boundary, so
blocks join in any order), and only the
bands are compressed (PNG's Sub filter and zlib level 1 with run-length matches, as OpenCV's fast default;
background rows unfiltered). The file is a standard PNG that decodes to the same array with any reader
(tests/sinks/test_png16.py: OpenCV and Pillow).
"""

from __future__ import annotations

import functools
import struct
import zlib
from collections.abc import Iterable

import numpy as np

_ADLER_MOD = 65521
_ZLIB_HEADER = b"\x78\x01"  # deflate, 32 KiB window, fastest level
_FINAL_EMPTY_BLOCK = b"\x03\x00"  # BFINAL=1, fixed Huffman, end of block (after a byte-aligned flush)
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@functools.lru_cache(maxsize=64)
def _zero_block(nbytes: int) -> bytes:
    """Raw deflate of ``nbytes`` zero bytes, ended by a full flush (byte-aligned, no back-references)."""
    c = zlib.compressobj(1, zlib.DEFLATED, -15, 9)
    return c.compress(bytes(nbytes)) + c.flush(zlib.Z_FULL_FLUSH)


def _zero_rows(rows: int, row_bytes: int) -> list[bytes]:
    out, k = [], 1
    while rows:
        if rows & 1:
            out.append(_zero_block(k * row_bytes))
        rows, k = rows >> 1, k << 1
    return out


def _chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(data, zlib.crc32(tag)))


def merge_bands(bands: Iterable[tuple[int, int]], height: int) -> list[tuple[int, int]]:
    """Sorted, disjoint [y0, y1) row bands inside 0..height from possibly overlapping ones."""
    out: list[tuple[int, int]] = []
    for y0, y1 in sorted((max(0, a), min(height, b)) for a, b in bands):
        if y1 <= y0:
            continue
        if out and y0 <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], y1))
        else:
            out.append((y0, y1))
    return out


def encode_png16(img: np.ndarray, bands: Iterable[tuple[int, int]]) -> bytes:
    """PNG bytes of a (H, W) uint16 image that is zero outside the row ``bands`` ([y0, y1) pairs).

    A nonzero pixel outside every band would be lost: callers pass the rows of the boxes that wrote it.
    """
    if img.ndim != 2 or img.dtype != np.uint16:
        raise ValueError(f"encode_png16 needs a (H, W) uint16 image, got {img.dtype} {img.shape}")
    h, w = img.shape
    row_bytes = 1 + 2 * w  # a filter-type byte and the big-endian samples
    parts, a, b, y = [_ZLIB_HEADER], 1, 0, 0  # a, b: the Adler-32 of the rows so far
    for y0, y1 in merge_bands(bands, h):
        parts += _zero_rows(y0 - y, row_bytes)
        b = (b + (y0 - y) * row_bytes * a) % _ADLER_MOD  # zero bytes leave a as it is
        samples = img[y0:y1].astype(">u2").view(np.uint8).reshape(y1 - y0, 2 * w)
        raw = np.empty((y1 - y0, row_bytes), dtype=np.uint8)
        raw[:, 0] = 1  # PNG's Sub filter: each byte minus the one a sample (2 bytes) to its left
        raw[:, 1:3] = samples[:, :2]
        np.subtract(samples[:, 2:], samples[:, :-2], out=raw[:, 3:])  # uint8: modulo 256, as PNG says
        c = zlib.compressobj(1, zlib.DEFLATED, -15, 9, zlib.Z_RLE)
        parts += [c.compress(raw.data), c.flush(zlib.Z_FULL_FLUSH)]
        adler = zlib.adler32(raw.data, (b << 16) | a)
        a, b, y = adler & 0xFFFF, adler >> 16, y1
    parts += _zero_rows(h - y, row_bytes)
    b = (b + (h - y) * row_bytes * a) % _ADLER_MOD
    parts += [_FINAL_EMPTY_BLOCK, struct.pack(">I", (b << 16) | a)]
    header = struct.pack(">IIBBBBB", w, h, 16, 0, 0, 0, 0)  # 16-bit grayscale, no interlace
    return _PNG_SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", b"".join(parts)) + _chunk(b"IEND", b"")
