"""The packed atlas (many crop pairs per canvas, 64 pixels to a word) gives, pair by pair, the
values of a port of DAVIS' ``db_eval_boundary``.

The reference below follows DAVIS' structure on the full image: ``seg2bmap`` (neighbour arrays,
then the last-row, last-column and corner rules), ``skimage.morphology.disk`` and a binary
dilation of each whole boundary map, the matched counts and DAVIS' empty cases. Nothing in it is
cropped, packed or taken from the implementation under test. The batches mix masks cut by the
image border on every side, empty and full masks, lines along the last row and column, and
tolerances up to several pixels (and fractions of the diagonal), and the atlas is also run with
tiny canvases so that pairs are spread over many canvases and fill groups.
"""

from __future__ import annotations

import math
from unittest import mock

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pycocotools import mask as mask_utils
from scipy import ndimage
from skimage.morphology import disk

from labglass_is.metrics import boundary_atlas
from labglass_is.metrics.boundary import (
    boundary_f_scores,
    boundary_f_scores_batch,
    boundary_f_scores_boxed,
    boundary_f_scores_rle,
    pair_windows,
)
from labglass_is.metrics.rle_crop import (
    batch_counts,
    rle_counts,
    window_runs,
    write_windows_bits,
)

# --------------------------------------------------------------------------------------------
# DAVIS db_eval_boundary, ported (same-size masks, so seg2bmap never resizes)


def davis_seg2bmap(seg: np.ndarray) -> np.ndarray:
    seg = seg.astype(bool)
    east = np.zeros_like(seg)
    south = np.zeros_like(seg)
    south_east = np.zeros_like(seg)
    east[:, :-1] = seg[:, 1:]
    south[:-1, :] = seg[1:, :]
    south_east[:-1, :-1] = seg[1:, 1:]
    b = (seg ^ east) | (seg ^ south) | (seg ^ south_east)
    b[-1, :] = seg[-1, :] ^ east[-1, :]
    b[:, -1] = seg[:, -1] ^ south[:, -1]
    b[-1, -1] = False
    return b


def davis_boundary(pred: np.ndarray, gt: np.ndarray, bound_th: float):
    if bound_th >= 1:
        bound_pix = bound_th
    else:
        bound_pix = math.ceil(bound_th * np.linalg.norm(pred.shape))
    fg_b = davis_seg2bmap(pred)
    gt_b = davis_seg2bmap(gt)
    selem = disk(int(bound_pix)).astype(bool)
    fg_dil = ndimage.binary_dilation(fg_b, structure=selem)
    gt_dil = ndimage.binary_dilation(gt_b, structure=selem)
    gt_match = gt_b & fg_dil
    fg_match = fg_b & gt_dil
    n_fg = int(fg_b.sum())
    n_gt = int(gt_b.sum())
    if n_fg == 0 and n_gt > 0:
        precision, recall = 1.0, 0.0
    elif n_fg > 0 and n_gt == 0:
        precision, recall = 0.0, 1.0
    elif n_fg == 0 and n_gt == 0:
        precision, recall = 1.0, 1.0
    else:
        precision = int(fg_match.sum()) / float(n_fg)
        recall = int(gt_match.sum()) / float(n_gt)
    f = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
    return f, precision, recall


def rle_of(m: np.ndarray) -> dict:
    return mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))


# --------------------------------------------------------------------------------------------
# masks that meet every rule


def draw_mask(rng: np.random.Generator, h: int, w: int, kind: str) -> np.ndarray:
    m = np.zeros((h, w), np.uint8)
    if kind == "full":
        m[:] = 1
    elif kind == "noise":
        m = (rng.random((h, w)) < rng.uniform(0.05, 0.7)).astype(np.uint8)
    elif kind == "rects":
        for _ in range(int(rng.integers(1, 4))):
            y0, x0 = int(rng.integers(-4, h)), int(rng.integers(-4, w))
            y1, x1 = y0 + int(rng.integers(1, h + 5)), x0 + int(rng.integers(1, w + 5))
            m[max(y0, 0) : max(y1, 0), max(x0, 0) : max(x1, 0)] ^= 1
    elif kind == "ellipse":
        centre = (int(rng.integers(-5, w + 5)), int(rng.integers(-5, h + 5)))
        axes = (int(rng.integers(1, w + 4)), int(rng.integers(1, h + 4)))
        cv2.ellipse(m, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    elif kind == "edge lines":  # the last row / column and corners, where DAVIS' rules act
        m[-1, int(rng.integers(0, w)) :] = 1
        m[int(rng.integers(0, h)) :, -1] = 1
        if rng.random() < 0.5:
            m[0, : int(rng.integers(1, w + 1))] = 1
        if rng.random() < 0.5:
            m[: int(rng.integers(1, h + 1)), 0] = 1
    elif kind == "pixel":
        m[int(rng.choice([0, h - 1])), int(rng.choice([0, w - 1]))] = 1
    return m.astype(bool)


KINDS = ["rects", "rects", "ellipse", "ellipse", "noise", "edge lines", "pixel", "empty", "full"]
TOLERANCES = [1.0, 2.0, 3.0, 4.0, 5.0, 7.0, 0.02, 0.1]


@st.composite
def batch(draw) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[float]]:
    """Pairs of one image size (a prediction is often a perturbed GT) and 1-3 tolerances."""
    h = draw(st.integers(1, 48))
    w = draw(st.integers(1, 70))
    n = draw(st.integers(1, 10))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    pairs = []
    for _ in range(n):
        gt = draw_mask(rng, h, w, draw(st.sampled_from(KINDS)))
        if draw(st.booleans()):
            dy, dx = (int(v) for v in rng.integers(-3, 4, 2))
            pred = np.roll(gt, (dy, dx), axis=(0, 1))
        else:
            pred = draw_mask(rng, h, w, draw(st.sampled_from(KINDS)))
        pairs.append((pred, gt))
    tols = draw(st.lists(st.sampled_from(TOLERANCES), min_size=1, max_size=3))
    return pairs, tols


def want(pairs, tols) -> list[list[tuple[float, float, float]]]:
    return [[davis_boundary(p, g, t) for t in tols] for p, g in pairs]


def as_tuples(scores) -> list[list[tuple[float, float, float]]]:
    return [[tuple(s) for s in v] for v in scores]


def every_path(pairs, tols) -> dict[str, list[list[tuple[float, float, float]]]]:
    """The same batch through every entry point that uses the atlas."""
    preds = [p for p, _ in pairs]
    gts = [g for _, g in pairs]
    rles = [(rle_of(p), rle_of(g)) for p, g in pairs]
    boxes = mask_utils.toBbox([r for pair in rles for r in pair]).tolist()
    shape = gts[0].shape
    wins = pair_windows(boxes[0::2], boxes[1::2], shape)
    crops, edges = [], []
    for (p, g), win in zip(pairs, wins):
        if win is None:
            crops.append(None)
            edges.append((True, True, True, True))
            continue
        y0, y1, x0, x1 = win
        crops.append((p[y0:y1, x0:x1], g[y0:y1, x0:x1]))
        edges.append((y0 == 0, y1 == shape[0], x0 == 0, x1 == shape[1]))
    return {
        "rle": as_tuples(boundary_f_scores_rle(rles, tols)),
        "boxed": as_tuples(boundary_f_scores_boxed(preds, gts, boxes[0::2], boxes[1::2], tols)),
        "batch, edges given": as_tuples(boundary_f_scores_batch(crops, tols, shape, edges)),
        "batch, all edges": as_tuples(boundary_f_scores_batch(crops, tols, shape)),
        "one by one": [as_tuples([boundary_f_scores(p, g, tols)])[0] for p, g in pairs],
    }


@settings(max_examples=120, deadline=None)
@given(case=batch())
def test_atlas_equals_the_davis_port(case) -> None:
    pairs, tols = case
    expected = want(pairs, tols)
    for path, got in every_path(pairs, tols).items():
        assert got == expected, path


@settings(max_examples=60, deadline=None)
@given(case=batch())
def test_tiny_canvases_and_groups_change_nothing(case) -> None:
    """Canvases of a few hundred pixels: nearly every pair on a canvas of its own, several
    canvases per fill group and several groups, so the offsets between them are exercised."""
    pairs, tols = case
    expected = want(pairs, tols)
    with (
        mock.patch.object(boundary_atlas, "ATLAS_PIXELS", 1 << 9),
        mock.patch.object(boundary_atlas, "GROUP_PIXELS", 1 << 12),
    ):
        for path, got in every_path(pairs, tols).items():
            assert got == expected, path


def test_glassware_pairs_at_640x480() -> None:
    """Full-size silhouettes like the benchmark's (ellipses, thin rotated rods, flasks), some
    cut by the frame, against the port at the benchmark's tolerances and wide ones."""
    rng = np.random.default_rng(7)
    h, w = 480, 640
    pairs = []
    for i in range(16):
        gt = np.zeros((h, w), np.uint8)
        cx, cy = int(rng.integers(-20, w + 20)), int(rng.integers(-20, h + 20))
        if i % 3 == 0:
            axes = (int(rng.integers(8, 120)), int(rng.integers(8, 120)))
            cv2.ellipse(gt, (cx, cy), axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        elif i % 3 == 1:
            size = (float(rng.uniform(60, 500)), float(rng.uniform(1, 10)))
            box = cv2.boxPoints(((cx, cy), size, float(rng.uniform(0, 180))))
            cv2.fillPoly(gt, [np.round(box).astype(np.int32)], 1)
        else:
            r = int(rng.integers(20, 90))
            cv2.circle(gt, (cx, cy), r, 1, -1)
            cv2.rectangle(gt, (cx - r // 4, cy - 2 * r), (cx + r // 4, cy), 1, -1)
        dx, dy = (int(v) for v in rng.integers(-4, 5, 2))
        pred = np.roll(gt, (dy, dx), axis=(0, 1))
        if i % 2:
            pred = cv2.dilate(pred, np.ones((3, 3), np.uint8))
        pairs.append((pred.astype(bool), gt.astype(bool)))
    tols = [2.0, 1.0, 5.0, 0.01]
    expected = want(pairs, tols)
    for path, got in every_path(pairs, tols).items():
        assert got == expected, path


@pytest.mark.parametrize("cols", [40, 48, 55, 61, 62, 63])
def test_wide_tolerances_on_crops_that_fill_a_canvas_row(cols) -> None:
    """Crops as wide as the whole image (so cut by both side borders) whose width leaves a
    canvas row only a few columns beside them, dilated by up to 20 px: a dilation that runs off
    the end of a row must land in a gutter, never in the next row's pixels (the canvas width
    has to grow with the tolerance, not only with the crop). The prediction is a stripe at the
    left, the GT one at the right, further apart than the tolerance: a dilation of one that
    wrapped into the next row would match the other."""
    rng = np.random.default_rng(cols)
    h = 24
    pairs = []
    for _ in range(6):
        gt = np.zeros((h, cols), bool)
        pred = np.zeros((h, cols), bool)
        gt[:, cols - int(rng.integers(3, 9))] = True
        pred[:, int(rng.integers(1, 6))] = True
        pred[int(rng.integers(0, h)), : cols // 3] = True
        pairs.append((pred, gt))
    tols = [20.0, 12.0, 2.0]
    expected = want(pairs, tols)
    for path, got in every_path(pairs, tols).items():
        assert got == expected, path


# --------------------------------------------------------------------------------------------
# decoding the RLEs straight into packed canvases


@settings(max_examples=80, deadline=None)
@given(
    h=st.integers(1, 40),
    w=st.integers(1, 40),
    kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=6),
    seed=st.integers(0, 2**32 - 1),
)
def test_write_windows_bits_places_every_window(h, w, kinds, seed) -> None:
    rng = np.random.default_rng(seed)
    masks = [draw_mask(rng, h, w, k) for k in kinds]
    rles, windows, bases, strides = [], [], [], []
    pos = int(rng.integers(0, 70))
    for m in masks:
        ys, xs = np.nonzero(m)
        if not len(ys):
            continue
        y0 = max(int(ys.min()) - int(rng.integers(0, 3)), 0)
        y1 = min(int(ys.max()) + 1 + int(rng.integers(0, 3)), h)
        x0 = max(int(xs.min()) - int(rng.integers(0, 3)), 0)
        x1 = min(int(xs.max()) + 1 + int(rng.integers(0, 3)), w)
        stride = (y1 - y0) + int(rng.integers(0, 9))
        rles.append(rle_of(m))
        windows.append((y0, y1, x0, x1))
        bases.append(pos)
        strides.append(stride)
        pos += (x1 - x0) * stride + int(rng.integers(0, 70))
    n_words = -(-(pos + 1) // 64)
    expected = np.zeros(n_words * 64, np.uint8)
    for m, (y0, y1, x0, x1), base, stride in zip(
        [m for m in masks if m.any()], windows, bases, strides
    ):
        window_t = m[y0:y1, x0:x1].T
        for i, line in enumerate(window_t):
            expected[base + i * stride : base + i * stride + len(line)] = line
    out = np.full(n_words, 0xDEADBEEF, np.uint64)  # stale bits must be cleared
    write_windows_bits(out, rles, windows, bases, strides)
    assert np.array_equal(out.view(np.uint8), np.packbits(expected, bitorder="little"))


def test_batch_counts_equal_one_by_one() -> None:
    rng = np.random.default_rng(3)
    masks = [np.zeros((300, 400), bool), np.ones((300, 400), bool)]
    big = np.zeros((300, 400), bool)
    big[5:290, 3:397] = True  # runs beyond 5 bits and negative deltas
    big[100:120, 50:60] = False
    masks.append(big)
    masks += [rng.random((37, 23)) < p for p in (0.05, 0.3, 0.9)]
    for shape in ((1, 1), (1, 9), (9, 1)):
        masks += [np.zeros(shape, bool), np.ones(shape, bool)]
    rles = [rle_of(m) for m in masks]
    counts, per = batch_counts(rles)
    assert per.tolist() == [len(rle_counts(r)) for r in rles]
    assert np.array_equal(counts, np.concatenate([rle_counts(r) for r in rles]))
    for m, c in zip(masks, np.split(counts, np.cumsum(per)[:-1])):
        flat = np.repeat(np.arange(len(c)) % 2 == 1, c)
        assert np.array_equal(flat, m.T.reshape(-1))


def test_bad_windows_and_mixed_sizes_are_refused() -> None:
    m = np.zeros((20, 20), bool)
    m[5:10, 5:10] = True
    rle = rle_of(m)
    out = np.zeros(64, np.uint64)
    with pytest.raises(ValueError, match="does not hold"):
        write_windows_bits(out, [rle], [(6, 12, 4, 12)], [0], [6])
    with pytest.raises(ValueError, match="overlap"):
        window_runs([rle, rle], [(4, 11, 4, 11)] * 2, [0, 10], [7, 7])
    with pytest.raises(ValueError, match="one size"):
        boundary_f_scores_rle([(rle, rle), (rle_of(np.zeros((20, 21), bool)), rle)], (2.0,))


def test_the_tests_reference_is_davis_seg2bmap() -> None:
    """The port's boundary of a rectangle away from the border is the rectangle grown up and
    left by one pixel, outlined; along the image border there is none."""
    m = np.zeros((8, 9), bool)
    m[2:5, 3:7] = True
    b = davis_seg2bmap(m)
    ring = np.zeros_like(m)
    ring[1:5, 2:7] = True
    ring[2:4, 3:6] = False
    assert np.array_equal(b, ring)
    assert not davis_seg2bmap(np.ones((5, 5), bool)).any()
