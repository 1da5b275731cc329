"""The fast boundary-F paths (given boxes, window decoding of RLEs, batches) equal the plain
whole-image definition, value for value.

The reference here computes everything on the full image, with no cropping and no OpenCV: the
seg2bmap rule by array shifts, the tolerance disk by scipy's binary dilation (what DAVIS' skimage
call does), the empty-mask conventions as docs/metrics.md states them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pycocotools import mask as mask_utils
from scipy import ndimage

from labglass_is.metrics.boundary import (
    boundary_f_score,
    boundary_f_scores_batch,
    boundary_f_scores_boxed,
    pair_window,
)
from labglass_is.metrics.matching import pair_boundary_scores, pairs_boundary_scores
from labglass_is.metrics.rle_crop import decode_window_t, rle_counts


def plain_boundary(m: np.ndarray) -> np.ndarray:
    b = np.zeros(m.shape, bool)
    b[:, :-1] |= m[:, :-1] != m[:, 1:]
    b[:-1, :] |= m[:-1, :] != m[1:, :]
    b[:-1, :-1] |= m[:-1, :-1] != m[1:, 1:]
    return b


def plain_bf(pred: np.ndarray, gt: np.ndarray, tol: float) -> tuple[float, float, float]:
    h, w = pred.shape
    r = tol if tol >= 1 else math.ceil(tol * math.hypot(h, w))
    bp, bg = plain_boundary(pred), plain_boundary(gt)
    n = int(math.floor(r))
    yy, xx = np.mgrid[-n : n + 1, -n : n + 1]
    disk = yy * yy + xx * xx <= r * r
    pd = ndimage.binary_dilation(bp, structure=disk)
    gd = ndimage.binary_dilation(bg, structure=disk)
    n_p, n_g = int(bp.sum()), int(bg.sum())
    if n_p == 0 and n_g == 0:
        return 1.0, 1.0, 1.0
    if n_p == 0:
        return 0.0, 1.0, 0.0
    if n_g == 0:
        return 0.0, 0.0, 1.0
    p = int((bp & gd).sum()) / float(n_p)
    rc = int((bg & pd).sum()) / float(n_g)
    return (0.0 if p + rc == 0 else 2 * p * rc / (p + rc)), p, rc


def rle_of(m: np.ndarray) -> dict:
    return mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))


@st.composite
def mask_pair(draw) -> tuple[np.ndarray, np.ndarray]:
    """Two masks of one size: random rectangles (often cut by the image border), noise, empty
    or full, so that every DAVIS edge rule and empty convention is met."""
    h = draw(st.integers(1, 36))
    w = draw(st.integers(1, 36))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)

    def one() -> np.ndarray:
        kind = draw(st.sampled_from(["rects", "rects", "noise", "empty", "full"]))
        m = np.zeros((h, w), bool)
        if kind == "full":
            m[:] = True
        elif kind == "noise":
            m = rng.random((h, w)) < rng.uniform(0.05, 0.6)
        elif kind == "rects":
            for _ in range(int(rng.integers(1, 4))):
                y0, x0 = int(rng.integers(-3, h)), int(rng.integers(-3, w))
                y1, x1 = y0 + int(rng.integers(1, h + 4)), x0 + int(rng.integers(1, w + 4))
                m[max(y0, 0) : max(y1, 0), max(x0, 0) : max(x1, 0)] ^= True
        return m

    return one(), one()


def grown_box(m: np.ndarray, rng: np.random.Generator) -> list[float] | None:
    """The mask's box grown by a random margin (still inside the image): any box that holds
    the mask must give the same value."""
    ys, xs = np.nonzero(m)
    if not len(ys):
        return None if rng.random() < 0.5 else [0.0, 0.0, 0.0, 0.0]
    h, w = m.shape
    y0 = max(int(ys.min()) - int(rng.integers(0, 3)), 0)
    x0 = max(int(xs.min()) - int(rng.integers(0, 3)), 0)
    y1 = min(int(ys.max()) + 1 + int(rng.integers(0, 3)), h)
    x1 = min(int(xs.max()) + 1 + int(rng.integers(0, 3)), w)
    return [float(x0), float(y0), float(x1 - x0), float(y1 - y0)]


TOLS = (2.0, 1.0, 3.0, 0.05)


@settings(max_examples=150, deadline=None)
@given(pair=mask_pair(), seed=st.integers(0, 2**16))
def test_fast_paths_equal_the_whole_image_definition(pair, seed) -> None:
    pred, gt = pair
    want = [plain_bf(pred, gt, t) for t in TOLS]
    rng = np.random.default_rng(seed)
    # given boxes (exact and grown)
    exact = mask_utils.toBbox([rle_of(pred), rle_of(gt)]).tolist()
    for pb, gb in ((exact[0], exact[1]), (grown_box(pred, rng), grown_box(gt, rng))):
        got = boundary_f_scores_boxed([pred], [gt], [pb], [gb], TOLS)[0]
        assert [tuple(s) for s in got] == want
    # from the RLEs, decoding only the window
    got = pair_boundary_scores(rle_of(pred), rle_of(gt), TOLS)
    assert [tuple(s) for s in got] == want
    # the simple entry point
    assert tuple(boundary_f_score(pred, gt, 2.0)) == want[0]


@settings(max_examples=40, deadline=None)
@given(pairs=st.lists(mask_pair(), min_size=1, max_size=6))
def test_batches_equal_pair_by_pair(pairs) -> None:
    by_size: dict[tuple[int, int], list] = {}
    for p, g in pairs:
        by_size.setdefault(p.shape, []).append((p, g))
    for group in by_size.values():
        rles = [(rle_of(p), rle_of(g)) for p, g in group]
        got = pairs_boundary_scores(rles, TOLS)
        assert [[tuple(s) for s in v] for v in got] == [
            [plain_bf(p, g, t) for t in TOLS] for p, g in group
        ]


@settings(max_examples=100, deadline=None)
@given(pair=mask_pair())
def test_window_decoding_and_counts(pair) -> None:
    m = pair[0]
    rle = rle_of(m)
    assert rle_counts(rle).sum() == m.size
    win = pair_window(mask_utils.toBbox(rle).tolist(), None, m.shape)
    if win is None:
        assert not m.any()
        return
    y0, y1, x0, x1 = win
    assert np.array_equal(decode_window_t(rle, y0, y1, x0, x1), m[y0:y1, x0:x1].T)


def test_uncompressed_and_large_counts() -> None:
    m = np.zeros((300, 400), bool)
    m[5:290, 3:397] = True  # runs beyond 5 bits and negative deltas
    m[100:120, 50:60] = False
    rle = rle_of(m)
    counts = rle_counts(rle)
    assert counts.sum() == m.size
    flat = m.T.reshape(-1)
    assert np.array_equal(np.repeat(np.arange(len(counts)) % 2 == 1, counts), flat)
    assert np.array_equal(rle_counts({"size": [300, 400], "counts": counts.tolist()}), counts)


def test_a_window_that_misses_pixels_is_refused() -> None:
    m = np.zeros((20, 20), bool)
    m[5:10, 5:10] = True
    with pytest.raises(ValueError, match="does not hold"):
        decode_window_t(rle_of(m), 6, 12, 4, 12)
    with pytest.raises(ValueError, match="not inside"):
        decode_window_t(rle_of(m), 0, 21, 0, 5)


def test_batch_entries_may_be_empty() -> None:
    got = boundary_f_scores_batch([None], (2.0,), (10, 10))
    assert [tuple(s) for s in got[0]] == [(1.0, 1.0, 1.0)]


@settings(max_examples=40, deadline=None)
@given(pairs=st.lists(mask_pair(), min_size=1, max_size=5), seed=st.integers(0, 2**16))
def test_boxed_reads_any_mask_dtype_and_missing_boxes(pairs, seed) -> None:
    """Masks as 0/255 uint8 or as probabilities (binarised at > 0.5, like every entry point),
    with a None box for an empty mask, give the bool masks' values."""
    shape = pairs[0][0].shape
    pairs = [(p, g) for p, g in pairs if p.shape == shape]
    rng = np.random.default_rng(seed)
    preds, gts = [p for p, _ in pairs], [g for _, g in pairs]
    pb = [grown_box(p, rng) for p in preds]
    gb = [grown_box(g, rng) for g in gts]
    want = boundary_f_scores_boxed(preds, gts, pb, gb, TOLS)
    as_u8 = [m.astype(np.uint8) * 255 for m in preds]
    as_prob = [np.where(m, 0.75, 0.25).astype(np.float32) for m in gts]
    assert boundary_f_scores_boxed(as_u8, as_prob, pb, gb, TOLS) == want
    assert [[tuple(s) for s in v] for v in want] == [
        [plain_bf(p, g, t) for t in TOLS] for p, g in pairs
    ]


def test_boxed_refuses_batches_that_do_not_line_up() -> None:
    m = np.zeros((10, 12), bool)
    m[2:5, 3:7] = True
    box = [3.0, 2.0, 4.0, 3.0]
    with pytest.raises(ValueError, match="one shape"):
        boundary_f_scores_boxed([m], [m[:, :10]], [box], [box])
    with pytest.raises(ValueError, match="as many boxes"):
        boundary_f_scores_boxed([m, m], [m, m], [box], [box])
    with pytest.raises(ValueError, match="as many predictions"):
        boundary_f_scores_boxed([m, m], [m], [box], [box])


def test_threads_do_not_share_working_memory() -> None:
    """The atlas keeps its buffers between calls, per thread: two threads never get the same
    memory (the check that catches a shared buffer: with one, the concurrent run below still
    passed three times out of three here, as the GIL rarely interleaves such small batches),
    and batches of different sizes scored at once on four threads give their serial values."""
    import threading
    from concurrent.futures import ThreadPoolExecutor

    from labglass_is.metrics.boundary_atlas import _scratch

    got: list[np.ndarray] = []
    worker = threading.Thread(target=lambda: got.append(_scratch("canvas", 64, "u1")))
    worker.start()
    worker.join()
    mine = _scratch("canvas", 64, "u1")
    assert not np.shares_memory(mine, got[0])
    assert np.shares_memory(mine, _scratch("canvas", 32, "u1"))  # reused on one thread

    rng = np.random.default_rng(7)
    batches = []
    for n in (1, 5, 17, 40):
        gts = [rng.random((48, 64)) < rng.uniform(0.1, 0.7) for _ in range(n)]
        preds = [np.roll(g, int(rng.integers(-2, 3)), axis=1) for g in gts]
        batches.append([(rle_of(p), rle_of(g)) for p, g in zip(preds, gts)])
    serial = [pairs_boundary_scores(b, (2.0,)) for b in batches]
    with ThreadPoolExecutor(4) as pool:
        assert list(pool.map(lambda b: pairs_boundary_scores(b, (2.0,)), batches)) == serial
