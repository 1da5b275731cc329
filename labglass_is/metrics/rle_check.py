"""Many compressed RLE strings checked at once: which certainly cover their image exactly.

A results file holds up to millions of RLE strings; checking each on its own
(:func:`labglass_is.masks.rle_counts_problem`) costs a dozen numpy calls per string. Here the
strings of a batch are decoded together, as one byte array, with the same arithmetic
(pycocotools' ``rleFrString``): values cut at every string's end, so a broken string cannot
spill into the next one, and the delta decoding done as a cumulative sum within each string.

The answer is conservative: True means the string decodes to runs that are all >= 0 and add up
to the image's pixel count; False means "look at it one by one", which is where the message for
the user comes from. A string can therefore never pass here and fail there.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Longest value accepted here, in characters (35 bits): the bound of
#: :func:`labglass_is.masks.rle_run_lengths`; a longer one goes to the one-by-one check.
MAX_VALUE_CHARS = 7


_ALPHABET = bytes(range(48, 112))  # '0'..'o': 6 bits each, 0x20 the "more" flag


def rle_counts_ok(counts: Sequence[str], pixels: Sequence[int] | np.ndarray) -> np.ndarray:
    """For each string, True when its runs are valid and cover exactly ``pixels`` pixels."""
    n = len(counts)
    ok = np.zeros(n, dtype=bool)
    if n == 0:
        return ok
    lens = np.fromiter(map(len, counts), dtype=np.int64, count=n)
    usable = np.fromiter(map(str.isascii, counts), dtype=bool, count=n) & (lens > 0)
    if not usable.any():
        return ok
    buf = "".join(counts[k] for k in np.flatnonzero(usable).tolist()) if not usable.all() else ""
    if usable.all():
        buf = "".join(counts)
    data = buf.encode("ascii")
    if data.translate(None, _ALPHABET):  # a character outside the alphabet somewhere
        usable &= np.fromiter(
            (not c.encode("ascii", "replace").translate(None, _ALPHABET) for c in counts),
            dtype=bool,
            count=n,
        )
        return _ok_subset(counts, pixels, usable, ok)
    raw = np.frombuffer(data, dtype=np.uint8) - np.uint8(48)  # 6-bit codes
    seg_end = np.cumsum(lens[usable])
    term = raw < 32  # the last character of a value (no "more" flag)
    truncated = ~term[seg_end - 1]
    if truncated.any():  # its value would run on into the next string: check it on its own
        usable[np.flatnonzero(usable)[truncated]] = False
        return _ok_subset(counts, pixels, usable, ok)
    ends = np.flatnonzero(term)
    lengths = np.diff(ends, prepend=-1)
    first_value = np.searchsorted(ends, seg_end - lens[usable], side="left")
    per_string = np.diff(first_value, append=ends.size)
    good = np.ones(seg_end.size, dtype=bool)
    too_long = lengths > MAX_VALUE_CHARS
    if too_long.any():
        good[np.repeat(np.arange(seg_end.size), per_string)[too_long]] = False
        lengths = np.minimum(lengths, MAX_VALUE_CHARS)
    low = (raw[ends] & 0x1F).astype(np.int64)
    vals = low << (5 * (lengths - 1))
    for k in range(1, int(lengths.max())):  # the continuation characters, k before the end
        has = np.flatnonzero(lengths > k)
        vals[has] += (raw[ends[has] - k] & 0x1F).astype(np.int64) << (5 * (lengths[has] - 1 - k))
    negative = np.flatnonzero(low & 0x10)
    vals[negative] -= np.int64(1) << (5 * lengths[negative])
    # value m of a string (m >= 3) is a delta against value m - 2: with G the running sums over
    # every other value of the whole batch, run m (>= 1) is G[i] minus G at the value just before
    # its chain starts (m = 1 for odd m, m = 2 for even m) in the same string
    g = np.empty(vals.size + 1, dtype=np.int64)
    g[0] = 0
    g[1::2] = np.cumsum(vals[0::2])
    g[2::2] = np.cumsum(vals[1::2])
    first = np.repeat(first_value, per_string)
    m = np.arange(ends.size) - first
    runs = g[1:] - g[first + 1 - (m & 1)]
    runs[first_value] = vals[first_value]
    good &= np.minimum.reduceat(runs, first_value) >= 0
    good &= np.add.reduceat(runs, first_value) == np.asarray(pixels, dtype=np.int64)[usable]
    ok[usable] = good
    return ok


def _ok_subset(
    counts: Sequence[str], pixels: Sequence[int] | np.ndarray, usable: np.ndarray, ok: np.ndarray
) -> np.ndarray:
    keep = np.flatnonzero(usable)
    if keep.size:
        px = np.asarray(pixels, dtype=np.int64)[keep]
        ok[keep] = rle_counts_ok([counts[k] for k in keep.tolist()], px)
    return ok
