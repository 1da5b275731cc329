"""Boundary F-scores of many crop pairs at once, on bit-packed canvases (an "atlas").

The boundary F of one pair is a handful of whole-image operations on a crop of about a hundred
pixels square; done pair by pair, the fixed cost of each numpy or OpenCV call (a few
microseconds) was most of the time, and done on byte images every pixel costs a byte in every
operation. Here the crops of a batch are written into canvases, separated by empty gutters, the
canvases are packed 64 pixels to a machine word, and the seg2bmap boundary, every dilation and
every count run once per canvas on the words. Definitions: docs/metrics.md, "Boundary F-score of
one pair".

Layout: a canvas has two halves of one layout, predictions above, GTs below, so that pair
``k``'s two crops sit at ``(y_k, 1)`` and ``(half + y_k, 1)``. The crops are stacked one above
the other, widest first, in canvases whose width is a multiple of 64 pixels, so that a row is
a whole number of words and "the row below" is an offset into the word array, not a shift.
Then the matched pixels of every prediction are one AND of the upper half with the lower half
of the dilated boundaries, every count is a popcount summed over a band of rows
(``np.add.reduceat``), and the crops of a canvas, in that order, lie in increasing flat
positions, which lets an RLE decoder write a whole group of canvases with one ``np.repeat``
(:func:`labglass_is.metrics.rle_crop.write_windows_t`).

Bits: the canvas is packed in little bit order, so pixel ``i`` of the flattened canvas is bit
``i % 64`` of word ``i // 64``, and "the east neighbour" of every pixel is one right shift of
the word stream by a bit (with the low bit of the next word carried in). Rows follow each other
in that stream, so a shift also reaches across the end of a row into the next; the gutters are
sized so that it only ever reaches background.

Why the canvas gives the per-pair values exactly:

* **Gutters.** With ``R`` the largest disk radius (whole pixels), crops are ``R + 2`` rows apart
  and a canvas row has at least ``R + 2`` columns beside its widest crop (column 0 and the
  columns right of the crop). A crop's boundary pixels lie in its own rows and columns ``1 ..
  cols``, so no dilation reaches from one crop into another, neither down nor across the end of
  a row into the next one, and the boundary of a crop never sees another crop's pixels: a
  pixel's boundary value depends only on it and its east, south and south-east neighbours.
* **Crop edges that are the image's.** A crop holds both masks with a one-pixel background
  margin, except on a side where it reaches the image border. There DAVIS' rules apply (last
  row: east only; last column: south only; the corner: never), and they are exactly the
  "differs from E, S or SE" rule with the last row and column *replicated* once into the
  gutter, which is what is written. Gutter pixels next to such a side can then come out as
  boundary (against the replicated line, or against foreground in the crop's first row or
  column); those lines are cleared before anything is dilated or counted. On a side with the
  margin the gutter meets background, and nothing needs doing.
* **Counts.** After that clearing, boundary pixels exist only inside crops, so the popcount over
  a band of rows is the count over the crop in it.
* **The disk.** Every row ``dy`` of the inclusive disk is a run ``|dx| <= a(dy)`` (the kernel's
  own rows give ``a``), so the dilation is the OR, over ``dy``, of the horizontal dilation by
  ``a(dy)`` moved ``dy`` rows; horizontal dilations are built up from smaller ones.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

# A canvas is processed once it holds about this many pixels (its working word arrays, a few
# hundred KiB, then stay in cache), and canvases are filled in groups of at most GROUP_PIXELS
# (one decoding call per group; memory stays bounded however large the batch).
ATLAS_PIXELS = 1 << 20
GROUP_PIXELS = 1 << 22
WORD = 64

# (top, bottom, left, right): which sides of a crop are the image's border
Edges = tuple[bool, bool, bool, bool]
ALL_EDGES: Edges = (True, True, True, True)


# Working memory kept between calls, per thread: a fresh array of a megabyte is fresh pages,
# and their faults cost more than the arithmetic on them; an evaluation calls this per image.
_KEPT = threading.local()


def _scratch(name: str, size: int, dtype: str) -> np.ndarray:
    """A flat array of at least ``size`` items of ``dtype``, reused by later calls on this
    thread (its contents are whatever the last user left)."""
    have = getattr(_KEPT, name, None)
    if have is None or have.size < size:
        have = np.empty(size, dtype)
        setattr(_KEPT, name, have)
    return have[:size]


class Canvas(NamedTuple):
    """One canvas of a group: where it starts in the group's buffer, its shape (``width`` a
    multiple of 64), and its pairs with the row ``y`` of each (prediction at ``(y, 1)``, GT at
    ``(half + y, 1)``)."""

    offset: int
    height: int
    width: int
    half: int
    pairs: list[int]
    ys: list[int]


def canvas_width(cols: int, reach: int) -> int:
    """Canvas width (pixels, a multiple of 64) for crops up to ``cols`` wide dilated by up to
    ``reach`` pixels: margin column, crop, replicated column, and enough empty columns that a
    dilation running off the end of a row lands in another row's gutter."""
    need = cols + max(reach, 1) + 2
    return -(-need // WORD) * WORD


def layout(shapes: Sequence[tuple[int, int]], reach: int) -> list[list[Canvas]]:
    """Groups of canvases for crops of ``shapes`` (rows, cols) dilated by up to ``reach`` px."""
    gap = reach + 2
    order = sorted(range(len(shapes)), key=lambda k: (-shapes[k][1], -shapes[k][0], k))
    groups: list[list[Canvas]] = []
    group: list[Canvas] = []
    used = 0
    pairs: list[int] = []
    ys: list[int] = []
    y = width = 0

    def close() -> None:
        nonlocal used, group
        half = y
        c = Canvas(used, 2 * half, width, half, pairs, ys)
        if group and used + 2 * half * width > GROUP_PIXELS:
            groups.append(group)
            group, c = [], c._replace(offset=0)
        group.append(c)
        used = c.offset + 2 * half * width

    for k in order:
        rows, cols = shapes[k]
        w = canvas_width(cols, reach)
        # a narrower width class starts a new canvas: the widest crop sets a canvas' width
        if pairs and (w != width or 2 * (y + rows + gap) * width > ATLAS_PIXELS):
            close()
            pairs, ys = [], []
        if not pairs:
            y, width = 1, w
        pairs.append(k)
        ys.append(y)
        y += rows + gap
    if pairs:
        close()
    if group:
        groups.append(group)
    return groups


class _Words:
    """Shift helpers on a flat little-endian uint64 bit stream of ``n`` words; ``tmp`` is
    scratch of at least ``n`` words."""

    def __init__(self, n: int, tmp: np.ndarray) -> None:
        self.n = n
        self.tmp = tmp

    def east_or(self, x: np.ndarray, s: int, out: np.ndarray) -> None:
        """``out |= x`` moved so that bit ``i`` takes the value of bit ``i + s`` (0 past the
        end)."""
        n = self.n
        q, b = divmod(s, WORD)
        if q >= n:
            return
        if b == 0:
            np.bitwise_or(out[: n - q], x[q:], out=out[: n - q])
            return
        t = self.tmp[: n - q]
        np.right_shift(x[q:], b, out=t)
        np.bitwise_or(out[: n - q], t, out=out[: n - q])
        if n - q - 1 > 0:
            t = self.tmp[: n - q - 1]
            np.left_shift(x[q + 1 :], WORD - b, out=t)
            np.bitwise_or(out[: n - q - 1], t, out=out[: n - q - 1])

    def east(self, x: np.ndarray, s: int, out: np.ndarray) -> None:
        """``out = x`` moved as in :meth:`east_or` (one pass less than zeroing, then ORing)."""
        n = self.n
        q, b = divmod(s, WORD)
        if q >= n:
            out.fill(0)
            return
        if b == 0:
            out[: n - q] = x[q:]
        else:
            np.right_shift(x[q:], b, out=out[: n - q])
            if n - q - 1 > 0:
                t = self.tmp[: n - q - 1]
                np.left_shift(x[q + 1 :], WORD - b, out=t)
                np.bitwise_or(out[: n - q - 1], t, out=out[: n - q - 1])
        out[n - q :] = 0

    def west_or(self, x: np.ndarray, s: int, out: np.ndarray) -> None:
        """``out |= x`` moved so that bit ``i`` takes the value of bit ``i - s`` (0 before the
        start)."""
        n = self.n
        q, b = divmod(s, WORD)
        if q >= n:
            return
        if b == 0:
            np.bitwise_or(out[q:], x[: n - q], out=out[q:])
            return
        t = self.tmp[: n - q]
        np.left_shift(x[: n - q], b, out=t)
        np.bitwise_or(out[q:], t, out=out[q:])
        if n - q - 1 > 0:
            t = self.tmp[: n - q - 1]
            np.right_shift(x[: n - q - 1], WORD - b, out=t)
            np.bitwise_or(out[q + 1 :], t, out=out[q + 1 :])


def _seg2bmap(x: np.ndarray, row_words: int, ops: _Words, h: np.ndarray, b: np.ndarray) -> None:
    """Bits of ``x`` that differ from their east, south or south-east neighbour, into ``b``
    (``h`` is scratch). ``h | v | h-of-the-row-below`` is that rule (``h``: differs from E;
    ``v``: from S): if a pixel equals E and S, and S equals SE, all four are equal. The last
    row is gutter and comes out 0."""
    n = ops.n
    ops.east(x, 1, h)
    np.bitwise_xor(h, x, out=h)
    m = n - row_words
    np.bitwise_xor(x[:m], x[row_words:], out=b[:m])
    np.bitwise_or(b[:m], h[:m], out=b[:m])
    np.bitwise_or(b[:m], h[row_words:], out=b[:m])
    b[m:] = 0


class _Border(NamedTuple):
    """Where a canvas' crops reach the image border, as index arrays over the canvas rows, so
    that replicating and clearing are a few numpy calls per canvas, not per crop."""

    last_rows: np.ndarray  # rows below a bottom-border crop: copy of the row above
    col_rows: np.ndarray  # rows y .. y + rows of every right-border crop
    col: np.ndarray  # that crop's last column, per row of col_rows
    clear_rows: np.ndarray  # gutter rows to clear: above top-border, below bottom-border crops
    left_rows: np.ndarray  # rows y - 1 .. y + rows of left-border crops: clear column 0
    right_rows: np.ndarray  # rows y - 1 .. y + rows of right-border crops: clear col + 1
    right_col: np.ndarray


def _ranges(starts: list[int], lengths: list[int]) -> np.ndarray:
    """The concatenated ranges ``start .. start + length - 1``."""
    if not starts:
        return np.zeros(0, np.int64)
    st = np.asarray(starts, np.int64)
    ln = np.asarray(lengths, np.int64)
    return np.repeat(st - np.cumsum(ln) + ln, ln) + np.arange(int(ln.sum()))


def _border(c: Canvas, shapes: Sequence[tuple[int, int]], edges: Sequence[Edges]) -> _Border:
    last: list[int] = []
    clear: list[int] = []
    col_y: list[int] = []
    col_n: list[int] = []
    col_c: list[int] = []
    left_y: list[int] = []
    left_n: list[int] = []
    right_y: list[int] = []
    right_n: list[int] = []
    right_c: list[int] = []
    for k, y0 in zip(c.pairs, c.ys):
        top, bottom, left, right = edges[k]
        if not (top or bottom or left or right):
            continue
        rows, cols = shapes[k]
        for y in (y0, c.half + y0):
            if bottom:
                last.append(y + rows)
                clear.append(y + rows)
            if top:
                clear.append(y - 1)
            if right:
                col_y.append(y)
                col_n.append(rows + 1)
                col_c.append(cols)
                right_y.append(y - 1)
                right_n.append(rows + 2)
                right_c.append(cols + 1)
            if left:
                left_y.append(y - 1)
                left_n.append(rows + 2)
    return _Border(
        np.asarray(last, np.int64),
        _ranges(col_y, col_n),
        np.repeat(np.asarray(col_c, np.int64), col_n),
        np.asarray(clear, np.int64),
        _ranges(left_y, left_n),
        _ranges(right_y, right_n),
        np.repeat(np.asarray(right_c, np.int64), right_n),
    )


def _replicate(c8: np.ndarray, fix: _Border) -> None:
    """Copy each border crop's last row into the gutter row below it and its last column into
    the gutter column right of it (``c8``: the packed canvas as uint8, one row of the canvas
    per row, little bit order). Rows first, so that the corner is replicated too."""
    if fix.last_rows.size:
        c8[fix.last_rows] = c8[fix.last_rows - 1]  # those gutter rows hold nothing else
    if fix.col_rows.size:
        src, dst = fix.col, fix.col + 1
        bit = (c8[fix.col_rows, src >> 3] >> (src & 7).astype(np.uint8)) & np.uint8(1)
        c8[fix.col_rows, dst >> 3] |= bit << (dst & 7).astype(np.uint8)


def _clear_frame(b8: np.ndarray, fix: _Border) -> None:
    """Clear the gutter lines around the crops' border sides in the packed boundary ``b8``."""
    if fix.clear_rows.size:
        b8[fix.clear_rows] = 0  # gutter rows hold nothing else
    if fix.left_rows.size:
        b8[fix.left_rows, 0] &= np.uint8(0xFE)
    if fix.right_rows.size:
        c = fix.right_col
        b8[fix.right_rows, c >> 3] &= ~(np.uint8(1) << (c & 7).astype(np.uint8))


def _half_widths(kern: np.ndarray) -> list[int]:
    """``a(dy)`` for dy = 0, 1, ..., R of a symmetric disk kernel: its row dy is |dx| <= a."""
    r = kern.shape[0] // 2
    return [(int(np.count_nonzero(kern[r + dy])) - 1) // 2 for dy in range(r + 1)]


def _width_steps(widths: set[int]) -> list[tuple[int, int]]:
    """Steps ``(a, a')`` that build horizontal dilations by every half-width in ``widths``
    from 0 (the boundary itself): ORing the dilation by ``a`` moved by ``d = a' - a`` both
    ways fills the run ``|dx| <= a'`` while ``d <= 2a + 1``."""
    steps: list[tuple[int, int]] = []
    a = 0
    for target in sorted(widths - {0}):
        while a < target:
            nxt = min(target, 3 * a + 1)
            steps.append((a, nxt))
            a = nxt
    return steps


FillFn = Callable[[np.ndarray, list[Canvas]], None]


def atlas_counts(
    shapes: Sequence[tuple[int, int]],
    edges: Sequence[Edges],
    fill: FillFn,
    radii: Sequence[float],
    kernel: Callable[[float], np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Boundary pixel counts and matched counts of non-empty crop pairs of ``shapes``:
    ``n_pred``, ``n_gt`` (per pair) and ``hit_pred``, ``hit_gt`` (per pair and radius).

    ``fill(words, canvases)`` writes the crops of a group of canvases, packed, into the uint64
    array ``words``: pixel ``p`` of the group (canvas ``c``'s pixels are ``p = c.offset ..
    c.offset + c.height * c.width - 1``, row-major) is bit ``p % 64`` of word ``p // 64``, and
    every pixel outside the crops is 0. ``edges`` per pair: which crop sides are the image's
    border (a side that is not must be background in both crops); ``kernel(r)`` is the disk
    of radius ``r``, symmetric, each row a centred run."""
    n = len(shapes)
    n_pred = np.zeros(n, np.int64)
    n_gt = np.zeros(n, np.int64)
    hit_pred = np.zeros((n, len(radii)), np.int64)
    hit_gt = np.zeros((n, len(radii)), np.int64)
    if not n:
        return n_pred, n_gt, hit_pred, hit_gt
    kernels = [kernel(r) for r in radii]
    half_widths = [_half_widths(k) for k in kernels]
    reach = max(len(a) - 1 for a in half_widths)
    needed = {a for hw in half_widths for a in hw}
    any_border = any(any(e) for e in edges)
    steps = _width_steps(needed)
    groups = layout(shapes, reach)
    buf = _scratch("buf", max(sum(c.height * c.width for c in g) for g in groups) // WORD, "<u8")
    # every working array at the largest canvas' size, kept between calls (_scratch): tmp, h,
    # b, d, hit and one per horizontal dilation
    most = max(c.height * c.width for g in groups for c in g) // WORD
    pool = _scratch("pool", (5 + len(steps)) * most, "<u8").reshape(5 + len(steps), most)
    for group in groups:
        size = sum(c.height * c.width for c in group) // WORD
        fill(buf[:size], group)
        for c in group:
            nw = c.height * c.width // WORD
            words = buf[c.offset // WORD : c.offset // WORD + nw]
            tmp, h, b, d, hit = (row[:nw] for row in pool[:5])
            fix = _border(c, shapes, edges) if any_border else None
            c8 = words.view(np.uint8).reshape(c.height, c.width // 8)
            if fix is not None:
                _replicate(c8, fix)
            row_words = c.width // WORD
            ops = _Words(nw, tmp)
            _seg2bmap(words, row_words, ops, h, b)
            if fix is not None:
                _clear_frame(b.view(np.uint8).reshape(c.height, c.width // 8), fix)
            idx = np.asarray(c.pairs)
            half = c.half * row_words
            bands = np.asarray(c.ys, np.int64) * row_words
            starts = np.concatenate([bands, bands + half])
            counts = np.add.reduceat(np.bitwise_count(b), starts, dtype=np.int64)
            m = len(idx)
            n_pred[idx], n_gt[idx] = counts[:m], counts[m:]
            horiz = {0: b}
            for j, (a0, a1) in enumerate(steps):
                grown = pool[5 + j, :nw]
                np.copyto(grown, horiz[a0])
                ops.east_or(horiz[a0], a1 - a0, grown)
                ops.west_or(horiz[a0], a1 - a0, grown)
                horiz[a1] = grown
            for i, hw in enumerate(half_widths):
                np.copyto(d, horiz[hw[0]])
                for dy in range(1, len(hw)):
                    s, src = dy * row_words, horiz[hw[dy]]
                    np.bitwise_or(d[:-s], src[s:], out=d[:-s])
                    np.bitwise_or(d[s:], src[:-s], out=d[s:])
                np.bitwise_and(b[:half], d[half:], out=hit[:half])
                np.bitwise_and(b[half:], d[:half], out=hit[half:])
                counts = np.add.reduceat(np.bitwise_count(hit), starts, dtype=np.int64)
                hit_pred[idx, i], hit_gt[idx, i] = counts[:m], counts[m:]
    return n_pred, n_gt, hit_pred, hit_gt


def array_fill(preds: Sequence[np.ndarray], gts: Sequence[np.ndarray]) -> FillFn:
    """A ``fill`` for crops given as arrays (bool, or anything binarised at > 0.5; views of
    full-size masks too)."""
    return window_fill(preds, gts, [(0, p.shape[0], 0, p.shape[1]) for p in preds])


def window_fill(
    preds: Sequence[np.ndarray], gts: Sequence[np.ndarray], windows: Sequence[Sequence[int]]
) -> FillFn:
    """A ``fill`` for full-size masks (bool, or anything binarised at > 0.5) and the window
    ``(y0, y1, x0, x1)`` of each pair: only the windows are read."""

    def fill(words: np.ndarray, group: list[Canvas]) -> None:
        # the shared byte canvas as bool: a bool crop is then copied as it is, without a view
        scratch = _scratch("canvas", max(c.height * c.width for c in group), "u1").view(np.bool_)
        for c in group:
            area = c.height * c.width
            canvas = scratch[:area].reshape(c.height, c.width)
            canvas.fill(False)
            for k, y in zip(c.pairs, c.ys):
                y0, y1, x0, x1 = windows[k]
                rows, cols = y1 - y0, x1 - x0
                for m, top in ((preds[k], y), (gts[k], c.half + y)):
                    crop = m[y0:y1, x0:x1]
                    dst = canvas[top : top + rows, 1 : 1 + cols]
                    if crop.dtype == np.bool_:
                        dst[...] = crop
                    else:
                        np.greater(crop, 0.5, out=dst)
            packed = np.packbits(scratch[:area], bitorder="little").view("<u8")
            words[c.offset // WORD : (c.offset + area) // WORD] = packed

    return fill
