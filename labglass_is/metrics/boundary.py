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


def _scores_on_crop(
    pred: np.ndarray, gt: np.ndarray, radii: Sequence[float]
) -> list[BoundaryScore]:
    # 0/1 uint8 views so that counting and intersecting stay inside OpenCV (a third faster
    # than boolean gathers on 640x480 instance crops)
    bp8 = boundary_map(pred).view(np.uint8)
    bg8 = boundary_map(gt).view(np.uint8)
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
        hit_pred = cv2.countNonZero(cv2.bitwise_and(gt_dil, bp8))
        hit_gt = cv2.countNonZero(cv2.bitwise_and(pred_dil, bg8))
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
