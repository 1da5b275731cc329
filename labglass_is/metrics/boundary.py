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
background in both, so DAVIS' last-row/column rules change nothing there). Dilations are computed
on the crop only, with OpenCV, so one pair costs a small fraction of a full-image evaluation.

Many pairs at once (:func:`boundary_f_scores_batch`, :func:`boundary_f_scores_boxed`): where the
boxes are already known (pycocotools ``toBbox`` of the RLEs) nothing scans the full masks, and
only the crops are decoded (:mod:`labglass_is.metrics.rle_crop`). On a crop both boundaries are
computed together by XORs over the flattened crop (see ``_pair_boundaries``), and hits are masked
L1 norms of the dilated boundaries, so no intersection image is made. Packing many crops into one
canvas was measured too: the copies cost more than the calls it saves.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import NamedTuple

import cv2
import numpy as np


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


def _from_counts(n_pred: int, n_gt: int, hit_pred: int, hit_gt: int) -> BoundaryScore:
    if n_pred == 0 and n_gt == 0:
        return BoundaryScore(1.0, 1.0, 1.0)
    if n_pred == 0:
        return BoundaryScore(0.0, 1.0, 0.0)
    if n_gt == 0:
        return BoundaryScore(0.0, 0.0, 1.0)
    precision = hit_pred / float(n_pred)
    recall = hit_gt / float(n_gt)
    if precision + recall == 0:
        return BoundaryScore(0.0, precision, recall)
    return BoundaryScore(2 * precision * recall / (precision + recall), precision, recall)


def _pair_boundaries(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """seg2bmap of two bool crops of one shape, as 0/1 uint8 images, computed together.

    Both masks go into one contiguous image (prediction in bit 0, GT in bit 1), so that every
    comparison is a single XOR over the flattened image for both masks at once: on crop views
    of a full-size mask numpy would otherwise step row by row. ``h`` holds each pixel XOR its
    east neighbour, ``v`` XOR its south one; a pixel differs from one of E, S, SE exactly when
    ``h | v | h-of-the-row-below`` (if x = E, x = S and S = SE all four are equal). The last
    column (where ``h`` compares with the next row's first pixel) and the last row are then
    set by DAVIS' rule: south only, east only.
    """
    rows, cols = pred.shape
    both = np.left_shift(gt.view(np.uint8), 1)
    np.bitwise_or(both, pred.view(np.uint8), out=both)
    out = np.empty(rows * cols, np.uint8)
    if rows == 1 or cols == 1:
        out[:] = 0
        b = out.reshape(rows, cols)
        b[:, :-1] = both[:, :-1] ^ both[:, 1:]
        b[:-1, :] = both[:-1, :] ^ both[1:, :]
    else:
        f = both.reshape(-1)
        n = rows * cols
        h = np.bitwise_xor(f[:-1], f[1:])
        np.bitwise_xor(f[:-cols], f[cols:], out=out[:-cols])
        out[:-cols] |= h[: n - cols]
        out[: n - cols - 1] |= h[cols:]
        b = out.reshape(rows, cols)
        b[:-1, -1] = both[:-1, -1] ^ both[1:, -1]
        b[-1, :-1] = h[n - cols : n - 1]
        b[-1, -1] = 0
    return b & 1, b >> 1


def _scores_on_crop(
    pred: np.ndarray, gt: np.ndarray, radii: Sequence[float]
) -> list[BoundaryScore]:
    if pred.size == 0:
        return [BoundaryScore(1.0, 1.0, 1.0) for _ in radii]
    bp8, bg8 = _pair_boundaries(pred, gt)
    n_pred = cv2.countNonZero(bp8)
    n_gt = cv2.countNonZero(bg8)
    if n_pred == 0 or n_gt == 0:
        return [_from_counts(n_pred, n_gt, 0, 0) for _ in radii]
    done: dict[float, BoundaryScore] = {}
    for r in radii:
        if r in done:
            continue
        k = disk_kernel(r)
        gt_dil = cv2.dilate(bg8, k, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        pred_dil = cv2.dilate(bp8, k, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        # sum of the 0/1 dilated map under the other boundary = the matched pixels
        hit_pred = int(cv2.norm(gt_dil, cv2.NORM_L1, mask=bp8))
        hit_gt = int(cv2.norm(pred_dil, cv2.NORM_L1, mask=bg8))
        done[r] = _from_counts(n_pred, n_gt, hit_pred, hit_gt)
    return [done[r] for r in radii]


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
    return _scores_on_crop(binarise(pred_crop), binarise(gt_crop), radii)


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
    y0, y1, x0, x1 = box
    return _scores_on_crop(pred[y0:y1, x0:x1], gt[y0:y1, x0:x1], radii)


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


def boundary_f_scores_batch(
    pairs: Sequence[tuple[np.ndarray, np.ndarray] | None],
    tolerances: Sequence[float],
    image_shape: tuple[int, int],
) -> list[list[BoundaryScore]]:
    """Boundary F-scores of many pairs given as crops, at several tolerances.

    Each item is ``(pred_crop, gt_crop)`` of one shape that holds both masks with a 1-px margin
    on every side that does not reach the image border (what :func:`pair_window` returns; the
    caller guarantees it), or None for a pair whose masks are both empty. ``image_shape``
    resolves fractional tolerances. Equal, value for value, to :func:`boundary_f_scores` on the
    full masks.
    """
    radii = [tolerance_pixels(t, image_shape) for t in tolerances]
    out: list[list[BoundaryScore]] = []
    for pair in pairs:
        if pair is None:
            out.append([BoundaryScore(1.0, 1.0, 1.0) for _ in radii])
            continue
        pred, gt = binarise(pair[0]), binarise(pair[1])
        if pred.shape != gt.shape:
            raise ValueError(f"crop shapes differ: prediction {pred.shape}, GT {gt.shape}")
        out.append(_scores_on_crop(pred, gt, radii))
    return out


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
    crops: list[tuple[np.ndarray, np.ndarray] | None] = []
    for pred, gt, pb, gb in zip(preds, gts, pred_boxes, gt_boxes, strict=True):
        if np.shape(pred) != shape or np.shape(gt) != shape:
            raise ValueError("all masks of a batch must have one shape")
        win = pair_window(pb, gb, shape)
        if win is None:
            crops.append(None)
            continue
        y0, y1, x0, x1 = win
        crops.append((pred[y0:y1, x0:x1], gt[y0:y1, x0:x1]))
    return boundary_f_scores_batch(crops, tolerances, shape)
