"""Decode one window of a COCO compressed RLE, without the full-size mask.

pycocotools decodes a whole ``h x w`` image (on a 640x480 mask about half a millisecond, most
of a boundary-F evaluation); the boundary F of a pair needs only the union of the two boxes. The
run lengths are read from the compressed string here, vectorised in numpy (pycocotools has no
call that returns them), and only the runs inside the window are written.

The window is returned **transposed** (``(x1 - x0, y1 - y0)``): COCO runs are column-major, so
the transpose is the contiguous layout, and every measure that treats the two axes alike (the
boundary F-score does) can use it as it is.
"""

from __future__ import annotations

import numpy as np


def rle_counts(rle: dict) -> np.ndarray:
    """The run lengths of a COCO RLE (compressed ``bytes``/``str`` or uncompressed list), int64.

    The compressed form is pycocotools' ``rleToString``: each count in 5-bit groups, low group
    first, 0x20 marking "more groups follow", the last group's 0x10 its sign, each offset by 48
    ('0'); from the third count on, a count is stored as its difference to the count two before.
    """
    counts = rle["counts"]
    if isinstance(counts, list):
        return np.asarray(counts, dtype=np.int64)
    raw = counts.encode("ascii") if isinstance(counts, str) else bytes(counts)
    if not raw:
        return np.zeros(0, dtype=np.int64)
    c = np.frombuffer(raw, dtype=np.uint8).astype(np.int64) - 48
    last = np.flatnonzero((c & 0x20) == 0)  # the final group of each count
    if not len(last) or last[-1] != len(c) - 1 or c.min() < 0 or c.max() > 63:
        raise ValueError("not a COCO compressed RLE string")
    first = np.empty_like(last)
    first[0] = 0
    first[1:] = last[:-1] + 1
    groups = last - first + 1
    shift = 5 * (np.arange(len(c)) - np.repeat(first, groups))
    values = np.add.reduceat((c & 0x1F) << shift, first)
    negative = (c[last] & 0x10) != 0
    values[negative] -= np.left_shift(1, 5 * groups[negative])
    # undo the delta coding: count m (m > 2) was stored as count m - count m-2
    values[3::2] = np.cumsum(values[1::2])[1:]
    values[4::2] = np.cumsum(values[2::2])[1:]
    return values


def decode_window_t(rle: dict, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
    """``mask[y0:y1, x0:x1].T`` of an RLE as a contiguous bool array, for a window that holds
    every foreground pixel of the mask (its box, grown or not); raises ValueError otherwise."""
    h, w = (int(v) for v in rle["size"])
    if not (0 <= y0 < y1 <= h and 0 <= x0 < x1 <= w):
        raise ValueError(f"window {(y0, y1, x0, x1)} is not inside a {h}x{w} mask")
    wh, ww = y1 - y0, x1 - x0
    counts = rle_counts(rle)
    ends = np.cumsum(counts)
    if len(ends) and ends[-1] != h * w:
        raise ValueError(f"RLE counts sum to {int(ends[-1])}, not {h}x{w}")
    length = counts[1::2]
    start = ends[1::2] - length
    start, length = start[length > 0], length[length > 0]
    if not len(start):
        return np.zeros((ww, wh), dtype=bool)
    col, row = np.divmod(start, h)
    last_col, last_row = np.divmod(start + length - 1, h)
    # a run that wraps into the next column needs the whole column height in the window
    inside = (col >= x0) & (last_col < x1) & (row >= y0) & (last_row < y1)
    inside &= (col == last_col) | ((y0 == 0) & (y1 == h))
    if not inside.all():
        raise ValueError("the window does not hold every foreground pixel of the mask")
    at = (col - x0) * wh + (row - y0)
    # runs, in window coordinates, alternating with the gaps between them: one np.repeat writes
    # the window (ten times faster than a slice assignment per run)
    spans = np.empty(2 * len(at) + 1, dtype=np.int64)
    spans[0] = at[0]
    spans[1::2] = length
    spans[2:-1:2] = at[1:] - (at[:-1] + length[:-1])
    spans[-1] = ww * wh - (at[-1] + length[-1])
    values = np.zeros(len(spans), dtype=bool)
    values[1::2] = True
    return np.repeat(values, spans).reshape(ww, wh)
