"""Boundary F-score of one pair of masks, with the DAVIS benchmark's semantics.

Definitions (docs/metrics.md, "Boundary F-score of one pair"), matching DAVIS ``seg2bmap`` /
``db_eval_boundary``:

* **Boundary pixels.** A pixel is on the boundary when its value differs from its east, south or
  south-east neighbour; neighbours outside the image count as background, except that in the
  last row only the east neighbour and in the last column only the south neighbour is compared,
  and the bottom-right pixel is never a boundary pixel. The image border is therefore not a
  boundary: a mask that touches it has no boundary along it. The boundary is one pixel thick,
  outside the mask along its top and left sides and inside it along its bottom and right sides.
* **Tolerance.** ``tolerance >= 1`` is a radius in pixels; ``tolerance < 1`` is a fraction of the
  image diagonal, rounded up to whole pixels (``ceil(t * hypot(h, w))``). A boundary pixel is
  matched when a boundary pixel of the other mask lies within the inclusive Euclidean disk of that
  radius (integer offsets ``dx*dx + dy*dy <= r*r``). For integer radii, and so for every
  fractional tolerance, this is exactly DAVIS' ``skimage.morphology.disk``; a non-integer pixel
  radius (e.g. 2.5) keeps this centred rule, where skimage's disk would be shifted off-centre.
* **Empty conventions** (on boundary pixel counts, as DAVIS): neither has boundary pixels -> P = R
  = F = 1; only the prediction is empty -> P = 1, R = 0; only the GT is empty -> P = 0, R = 1;
  F = 0 whenever P + R = 0.

Speed: both boundaries live inside the union of the two masks' boxes grown by one pixel, and the
boundary map of that crop equals the crop of the full boundary map (the extra pixel row/column is
background in both, so DAVIS' last-row/column rules change nothing there), so only that crop is
ever looked at. Every entry point hands its crops to the atlas
(:mod:`labglass_is.metrics.boundary_atlas`): many crops packed into canvases, 64 pixels to a
word, so one set of numpy calls counts a whole canvas.

Many pairs at once (:func:`boundary_f_scores_batch`, :func:`boundary_f_scores_boxed`,
:func:`boundary_f_scores_rle`): where the boxes are already known (pycocotools ``toBbox`` of the
RLEs, a detector's boxes) nothing scans the full masks, and from RLEs only the crops are decoded
(:mod:`labglass_is.metrics.rle_crop`), no full-size mask is ever made.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .boundary_atlas import ALL_EDGES, Edges, FillFn, array_fill, atlas_counts, window_fill
from .rle_crop import write_windows_bits


class CropPair(NamedTuple):
    """One pair's two crops (bool or 0/1 uint8, one shape) and which of the crop's sides are
    the image's border (top, bottom, left, right); a side that is not must be background in
    both crops (the one-pixel margin)."""

    pred: np.ndarray
    gt: np.ndarray
    edges: Edges = ALL_EDGES


class BoundaryScore(NamedTuple):
    """Boundary F-measure of a pair; unpacks as ``f, precision, recall``."""

    f: float
    precision: float
    recall: float


def binarise(mask: np.ndarray) -> np.ndarray:
    """A boolean (h, w) view of a mask: bool as is, anything else thresholded at > 0.5."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"a mask must be 2-D (h, w), got shape {m.shape}")
    if m.dtype == np.bool_:
        return m
    return m > 0.5


def tolerance_pixels(tolerance: float, shape: tuple[int, int]) -> float:
    """Disk radius in pixels: ``tolerance`` itself when >= 1, else a fraction of the diagonal."""
    t = float(tolerance)
    if not math.isfinite(t) or t <= 0:
        raise ValueError(f"boundary tolerance must be a positive number, got {tolerance!r}")
    if t >= 1:
        return t
    return float(math.ceil(t * math.hypot(shape[0], shape[1])))


@functools.lru_cache(maxsize=64)
def disk_kernel(radius: float) -> np.ndarray:
    """uint8 structuring element of the integer offsets within ``radius`` (inclusive)."""
    r = int(math.floor(radius))
    offs = np.arange(-r, r + 1)
    yy, xx = np.meshgrid(offs, offs, indexing="ij")
    return (yy * yy + xx * xx <= radius * radius).astype(np.uint8)


def boundary_map(mask: np.ndarray) -> np.ndarray:
    """DAVIS ``seg2bmap`` boundary of a binary mask, as a bool array of the same shape."""
    seg = binarise(mask)
    b = np.zeros(seg.shape, dtype=bool)
    if seg.size == 0:
        return b
    # east (not for the last column), south (not for the last row), south-east (neither)
    np.not_equal(seg[:, :-1], seg[:, 1:], out=b[:, :-1])
    b[:-1, :] |= seg[:-1, :] != seg[1:, :]
    b[:-1, :-1] |= seg[:-1, :-1] != seg[1:, 1:]
    return b


def _pair_box(pred: np.ndarray, gt: np.ndarray) -> tuple[int, int, int, int] | None:
    """(y0, y1, x0, x1) of the union of both masks grown by 1 px, clipped; None if both empty."""
    union = pred | gt
    rows = np.flatnonzero(union.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(union[rows[0] : rows[-1] + 1].any(axis=0))
    h, w = union.shape
    return (
        max(int(rows[0]) - 1, 0),
        min(int(rows[-1]) + 2, h),
        max(int(cols[0]) - 1, 0),
        min(int(cols[-1]) + 2, w),
    )


def _crop_pair(pred: np.ndarray, gt: np.ndarray, win: tuple[int, int, int, int]) -> CropPair:
    """The window ``(y0, y1, x0, x1)`` of two full-size masks, with the sides that are the
    image's border (a window grown by one pixel has a background margin on the others)."""
    y0, y1, x0, x1 = win
    h, w = np.shape(pred)
    return CropPair(
        binarise(pred[y0:y1, x0:x1]),
        binarise(gt[y0:y1, x0:x1]),
        (y0 == 0, y1 == h, x0 == 0, x1 == w),
    )


def _scores_from_counts(
    n_pred: np.ndarray, n_gt: np.ndarray, hit_pred: np.ndarray, hit_gt: np.ndarray
) -> tuple[list[list[float]], list[list[float]], list[list[float]]]:
    """(F, P, R) of pairs x radii from boundary and matched pixel counts, with the empty
    conventions of the module doc. Written as the scalar formula ``2 * p * r / (p + r)`` is:
    numpy's float64 operations, in that order, give the scalar values to the last bit."""
    n_p = n_pred[:, None]
    n_g = n_gt[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        precision = hit_pred / n_p
        recall = hit_gt / n_g
        f = 2 * precision * recall / (precision + recall)
    f = np.where(precision + recall == 0, 0.0, f)
    no_pred, no_gt = n_p == 0, n_g == 0
    f = np.where(no_pred | no_gt, np.where(no_pred & no_gt, 1.0, 0.0), f)
    precision = np.where(no_pred, 1.0, np.where(no_gt, 0.0, precision))
    recall = np.where(no_gt, 1.0, np.where(no_pred, 0.0, recall))
    return f.tolist(), precision.tolist(), recall.tolist()


def _scores(
    shapes: Sequence[tuple[int, int] | None],
    edges: Sequence[Edges],
    fill: FillFn,
    radii: Sequence[float],
) -> list[list[BoundaryScore]]:
    """Scores at every radius of crop pairs of ``shapes`` (None: both masks empty), counted
    on the atlas (:mod:`labglass_is.metrics.boundary_atlas`); ``shapes`` and ``edges`` list
    the non-empty pairs in ``fill``'s numbering."""
    distinct = sorted(set(radii))
    at = [distinct.index(r) for r in radii]
    todo = [s for s in shapes if s is not None]
    both_empty = BoundaryScore(1.0, 1.0, 1.0)
    if not todo:
        return [[both_empty] * len(radii) for _ in shapes]
    n_pred, n_gt, hit_pred, hit_gt = atlas_counts(todo, edges, fill, distinct, disk_kernel)
    f, p, r = _scores_from_counts(n_pred, n_gt, hit_pred[:, at], hit_gt[:, at])
    out: list[list[BoundaryScore]] = []
    j = 0
    for s in shapes:
        if s is None:
            out.append([both_empty] * len(radii))
            continue
        out.append([BoundaryScore(*v) for v in zip(f[j], p[j], r[j])])
        j += 1
    return out


def _scores_of_pairs(
    pairs: Sequence[CropPair | None], radii: Sequence[float]
) -> list[list[BoundaryScore]]:
    """Scores at every radius of crop pairs given as arrays (None: both masks empty)."""
    todo = [p for p in pairs if p is not None and p.pred.size]
    shapes = [None if p is None or not p.pred.size else p.pred.shape for p in pairs]
    fill = array_fill([p.pred for p in todo], [p.gt for p in todo])
    return _scores(shapes, [p.edges for p in todo], fill, radii)


def boundary_f_scores_on_crops(
    pred_crop: np.ndarray,
    gt_crop: np.ndarray,
    tolerances: Sequence[float],
    image_shape: tuple[int, int],
) -> list[BoundaryScore]:
    """As :func:`boundary_f_scores`, for crops that hold both masks with a 1-px margin (or reach
    the image border) -- the caller guarantees it; ``image_shape`` resolves fractional
    tolerances against the full image's diagonal."""
    radii = [tolerance_pixels(t, image_shape) for t in tolerances]
    pred, gt = binarise(pred_crop), binarise(gt_crop)
    if pred.shape != gt.shape:
        raise ValueError(f"crop shapes differ: prediction {pred.shape}, GT {gt.shape}")
    return _scores_of_pairs([CropPair(pred, gt)], radii)[0]


def boundary_f_scores(
    pred_mask: np.ndarray, gt_mask: np.ndarray, tolerances: Sequence[float]
) -> list[BoundaryScore]:
    """Boundary F-scores of one pair at several tolerances (boundaries computed once)."""
    pred = binarise(pred_mask)
    gt = binarise(gt_mask)
    if pred.shape != gt.shape:
        raise ValueError(f"mask shapes differ: prediction {pred.shape}, ground truth {gt.shape}")
    radii = [tolerance_pixels(t, pred.shape) for t in tolerances]
    box = _pair_box(pred, gt)
    if box is None:
        return [BoundaryScore(1.0, 1.0, 1.0) for _ in radii]
    return _scores_of_pairs([_crop_pair(pred, gt, box)], radii)[0]


def boundary_f_score(
    pred_mask: np.ndarray, gt_mask: np.ndarray, tolerance: float = 2.0
) -> BoundaryScore:
    """Boundary F-score ``(f, precision, recall)`` of a predicted and a GT mask (DAVIS semantics).

    ``tolerance`` >= 1 is in pixels, < 1 a fraction of the image diagonal (see module doc).
    Masks are (h, w), bool or binarised at > 0.5, at the same (native) resolution.

    >>> import numpy as np
    >>> gt = np.zeros((40, 40), bool); gt[10:30, 10:30] = True
    >>> pred = np.roll(gt, 1, axis=1)  # one pixel to the right: within 2 px everywhere
    >>> boundary_f_score(pred, gt, tolerance=2.0).f
    1.0
    """
    return boundary_f_scores(pred_mask, gt_mask, (tolerance,))[0]


# --------------------------------------------------------------------------------------------
# many pairs at once

# (x, y, w, h) as COCO and pycocotools' toBbox write it; a zero width or height is an empty mask
Box = Sequence[float]


def pair_window(
    pred_box: Box | None, gt_box: Box | None, shape: tuple[int, int]
) -> tuple[int, int, int, int] | None:
    """(y0, y1, x0, x1) of the union of two boxes grown by 1 px and clipped to ``shape``;
    None when both are empty. Each box must contain its whole mask."""
    boxes = [b for b in (pred_box, gt_box) if b is not None and b[2] > 0 and b[3] > 0]
    if not boxes:
        return None
    h, w = shape
    return (
        max(math.floor(min(b[1] for b in boxes)) - 1, 0),
        min(math.ceil(max(b[1] + b[3] for b in boxes)) + 1, h),
        max(math.floor(min(b[0] for b in boxes)) - 1, 0),
        min(math.ceil(max(b[0] + b[2] for b in boxes)) + 1, w),
    )


def _window_array(
    pred_boxes: Sequence[Box | None], gt_boxes: Sequence[Box | None], shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """(y0, y1, x0, x1) per pair as an int64 (n, 4) array and whether each pair has a window
    (:func:`pair_window`'s values, in numpy)."""
    n = len(pred_boxes)
    if n != len(gt_boxes):
        raise ValueError("as many prediction boxes as GT boxes are needed")
    if not n:
        return np.zeros((0, 4), np.int64), np.zeros(0, bool)
    try:  # every box given: one conversion, no per-box Python
        b = np.stack(
            [np.asarray(pred_boxes, np.float64), np.asarray(gt_boxes, np.float64)], axis=1
        ).reshape(n, 2, 4)
    except (TypeError, ValueError):  # a None among them: an empty mask
        empty = [0.0, 0.0, 0.0, 0.0]
        b = np.array(
            [
                [empty if v is None else list(v) for v in (p, g)]
                for p, g in zip(pred_boxes, gt_boxes)
            ],
            dtype=np.float64,
        ).reshape(n, 2, 4)
    valid = (b[..., 2] > 0) & (b[..., 3] > 0)
    lo = np.where(valid[..., None], b[..., :2], np.inf).min(axis=1)
    hi = np.where(valid[..., None], b[..., :2] + b[..., 2:], -np.inf).max(axis=1)
    any_valid = valid.any(axis=1)
    lo[~any_valid] = 0
    hi[~any_valid] = 0
    h, w = shape
    y0 = np.maximum(np.floor(lo[:, 1]) - 1, 0)
    y1 = np.minimum(np.ceil(hi[:, 1]) + 1, h)
    x0 = np.maximum(np.floor(lo[:, 0]) - 1, 0)
    x1 = np.minimum(np.ceil(hi[:, 0]) + 1, w)
    return np.stack([y0, y1, x0, x1], axis=1).astype(np.int64), any_valid


def pair_windows(
    pred_boxes: Sequence[Box | None], gt_boxes: Sequence[Box | None], shape: tuple[int, int]
) -> list[tuple[int, int, int, int] | None]:
    """:func:`pair_window` of many pairs at once (the same values, in numpy)."""
    wins, ok = _window_array(pred_boxes, gt_boxes, shape)
    return [tuple(v) if k else None for v, k in zip(wins.tolist(), ok.tolist())]


def boundary_f_scores_batch(
    pairs: Sequence[tuple[np.ndarray, np.ndarray] | None],
    tolerances: Sequence[float],
    image_shape: tuple[int, int],
    edges: Sequence[tuple[bool, bool, bool, bool]] | None = None,
) -> list[list[BoundaryScore]]:
    """Boundary F-scores of many pairs given as crops, at several tolerances.

    Each item is ``(pred_crop, gt_crop)`` of one shape that holds both masks with a 1-px margin
    on every side that does not reach the image border (what :func:`pair_window` returns; the
    caller guarantees it), or None for a pair whose masks are both empty. ``image_shape``
    resolves fractional tolerances. ``edges``, per pair, says which sides of the crop (top,
    bottom, left, right) are the image's border; a side marked False must be background in
    both crops. Without it every side is taken as the border, which is always right, and
    costs a little more. Equal, value for value, to :func:`boundary_f_scores` on the full
    masks.
    """
    radii = [tolerance_pixels(t, image_shape) for t in tolerances]
    items: list[CropPair | None] = []
    for k, pair in enumerate(pairs):
        if pair is None:
            items.append(None)
            continue
        pred, gt = binarise(pair[0]), binarise(pair[1])
        if pred.shape != gt.shape:
            raise ValueError(f"crop shapes differ: prediction {pred.shape}, GT {gt.shape}")
        items.append(CropPair(pred, gt) if edges is None else CropPair(pred, gt, edges[k]))
    return _scores_of_pairs(items, radii)


def boundary_f_scores_boxed(
    preds: Sequence[np.ndarray],
    gts: Sequence[np.ndarray],
    pred_boxes: Sequence[Box | None],
    gt_boxes: Sequence[Box | None],
    tolerances: Sequence[float] = (2.0,),
) -> list[list[BoundaryScore]]:
    """Boundary F-scores of many full-size pairs whose boxes are known (COCO ``x, y, w, h``, e.g.
    pycocotools ``toBbox``; each box must contain its mask): only the crops are read."""
    if not preds:
        return []
    shape = np.shape(gts[0])
    radii = [tolerance_pixels(t, shape) for t in tolerances]
    h, w = shape
    if len(preds) != len(gts):
        raise ValueError("as many predictions as GT masks are needed")
    preds = [m if isinstance(m, np.ndarray) else np.asarray(m) for m in preds]
    gts = [m if isinstance(m, np.ndarray) else np.asarray(m) for m in gts]
    if any(m.shape != shape for m in (*preds, *gts)):
        raise ValueError("all masks of a batch must have one shape")
    wins, has = _window_array(pred_boxes, gt_boxes, shape)
    if len(wins) != len(preds):
        raise ValueError("as many boxes as masks are needed")
    todo = np.flatnonzero(has)
    kept = wins[todo]
    sizes = np.stack([kept[:, 1] - kept[:, 0], kept[:, 3] - kept[:, 2]], axis=1).tolist()
    at_border = kept == np.array([0, h, 0, w])  # (top, bottom, left, right) per pair
    edges: list[Edges] = [tuple(e) for e in at_border.tolist()]
    it = iter(sizes)
    shapes = [tuple(next(it)) if k else None for k in has.tolist()]
    order = todo.tolist()
    fill = window_fill([preds[k] for k in order], [gts[k] for k in order], kept.tolist())
    return _scores(shapes, edges, fill, radii)


def boundary_f_scores_rle(
    pairs: Sequence[tuple[dict, dict]], tolerances: Sequence[float]
) -> list[list[BoundaryScore]]:
    """Boundary F-scores of many ``(pred_rle, gt_rle)`` pairs (COCO RLEs of one image size) at
    several tolerances, without any full-size mask: the boxes come from one pycocotools
    ``toBbox`` call, and the RLEs are decoded, transposed, straight into the atlas's packed
    canvases (:func:`labglass_is.metrics.rle_crop.write_windows_bits`; the boundary F-score
    treats both axes alike, and the transpose is the RLE's own layout)."""
    if not pairs:
        return []
    from pycocotools import mask as mask_utils

    h, w = (int(v) for v in pairs[0][1]["size"])
    for pair in pairs:
        for rle in pair:
            if (int(rle["size"][0]), int(rle["size"][1])) != (h, w):
                raise ValueError(
                    f"all RLEs of a batch must have one size: {h}x{w} and {rle['size']}"
                )
    radii = [tolerance_pixels(t, (h, w)) for t in tolerances]
    boxes = mask_utils.toBbox([r for pair in pairs for r in pair]).tolist()
    wins = pair_windows(boxes[0::2], boxes[1::2], (h, w))
    todo = [k for k, win in enumerate(wins) if win is not None]
    shapes: list[tuple[int, int] | None] = []
    edges: list[Edges] = []
    for win in wins:
        if win is None:
            shapes.append(None)
            continue
        y0, y1, x0, x1 = win
        shapes.append((x1 - x0, y1 - y0))  # transposed: rows are image columns
        edges.append((x0 == 0, x1 == w, y0 == 0, y1 == h))

    def fill(buf: np.ndarray, group: list) -> None:
        rles, windows, bases, strides = [], [], [], []
        for c in group:
            for half in (0, c.half):
                for k, y in zip(c.pairs, c.ys):
                    pair = todo[k]
                    rles.append(pairs[pair][0 if half == 0 else 1])
                    windows.append(wins[pair])
                    bases.append(c.offset + (half + y) * c.width + 1)
                    strides.append(c.width)
        write_windows_bits(buf, rles, windows, bases, strides)

    return _scores(shapes, edges, fill, radii)
