"""Per-frame mask encoders of the run recorder, working on each mask's bounding box, not the full frame.

At 1280x720 with 3 objects the full-frame versions cost the recorder's sink thread ~5 ms CPU per frame
(pycocotools' encode of a Fortran copy of each whole mask ~1.3 ms, the instance map's full-frame
passes); outside its box a mask is all background, so those runs and pixels are known. The output is
the same: ``mask_to_rle`` returns pycocotools' string byte for byte, ``instance_map`` the array of
``FrameResult.instance_map`` (tests/sinks/test_mask_codec.py checks both against them).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from stereotrack.frame import mask_box


def _box(mask: np.ndarray, box: np.ndarray | None) -> tuple[int, int, int, int] | None:
    """The mask's tight [x0, y0, x1, y1) box as ints (computed when not given), None when empty."""
    if box is None:
        box = mask_box(mask)
    if box is None or not np.all(np.isfinite(box)):
        return None
    x0, y0, x1, y1 = (int(v) for v in box)
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


def rle_counts(mask: np.ndarray, box: np.ndarray | None = None) -> list[int]:
    """Uncompressed COCO RLE counts of a 2-D mask (column-major, starting with a run of zeros).

    ``box``: the mask's tight box (``frame.mask_box``; NaN or None for an empty mask), so only its
    pixels are read: a run starts where a column of the box changes value (the rows above and below
    the box are zero), at flat position ``x * H + y``.
    """
    h, w = mask.shape
    b = _box(mask, box)
    if b is None:
        return [h * w]
    x0, y0, x1, y1 = b
    pad = np.zeros((y1 - y0 + 2, x1 - x0), dtype=bool)  # a zero row above and below the box
    pad[1:-1] = mask[y0:y1, x0:x1]
    rows, cols = np.nonzero(pad[1:] != pad[:-1])  # first pixel of each new run, row-major order
    pos = np.sort((cols + x0).astype(np.int64) * h + (rows + y0))
    if y0 == 0 and y1 == h and len(pos) > 1:
        # a run reaching the bottom of a column and one starting at the top of the next one: one run
        same = np.flatnonzero(pos[1:] == pos[:-1])
        if len(same):
            pos = np.delete(pos, np.concatenate([same, same + 1]))
    counts = np.diff(pos, prepend=0, append=h * w)
    if counts[-1] == 0:  # the mask runs to the last pixel: pycocotools ends on that run
        counts = counts[:-1]
    out: list[int] = counts.tolist()
    return out


def mask_to_rle(mask: np.ndarray, box: np.ndarray | None = None) -> dict[str, Any]:
    """COCO RLE (column-major, counts as a UTF-8 string), byte for byte as pycocotools' ``encode``
    writes it; ``box``: the mask's tight box when the caller has it (saves finding it again)."""
    from pycocotools import mask as mask_utils

    h, w = mask.shape
    rle = mask_utils.frPyObjects({"size": [h, w], "counts": rle_counts(mask, box)}, h, w)
    return {"size": [int(h), int(w)], "counts": rle["counts"].decode("ascii")}


def instance_map(
    ids: np.ndarray, masks: np.ndarray | None, shape: tuple[int, int], boxes: np.ndarray
) -> np.ndarray:
    """(H, W) uint16 instance ids, 0 = background, later rows winning where masks overlap (as
    ``FrameResult.instance_map``), written box by box; ``boxes``: (N, 4) tight boxes, NaN when empty."""
    out = np.zeros(shape, dtype=np.uint16)
    if masks is None:
        return out
    for obj_id, mask, box in zip(np.asarray(ids).tolist(), masks, boxes, strict=True):
        b = _box(mask, box)
        if b is not None:
            x0, y0, x1, y1 = b
            out[y0:y1, x0:x1][mask[y0:y1, x0:x1]] = obj_id
    return out
