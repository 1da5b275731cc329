"""Polygon <-> RLE <-> bitmap, with one rasterisation convention: pycocotools'.

Conventions (the same as the COCO evaluator, so areas and IoUs here equal what the benchmark
scores):

* A polygon is an ``(N, 2)`` float array of ``(x, y)`` vertices in pixel units; the pixel with
  column ``j`` and row ``i`` covers ``[j, j+1) x [i, i+1)``. pycocotools rasterises a polygon by
  scan-converting its edges at 5x and keeping the pixels whose centres fall inside; PIL (and so
  labelme) fills every pixel the outline touches, which makes labelme masks about 1 px fatter
  (measured in ``tests/test_io_labelme.py``).
* An RLE is the COCO compressed form ``{"size": [h, w], "counts": str}``, column-major.
* A bitmap is a ``(h, w)`` uint8 array of 0/1.
* Area is always the pixel count of the pycocotools rasterisation (``maskUtils.area``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pycocotools import mask as mask_utils

from . import limits

RLE = dict  # {"size": [h, w], "counts": str}

Polygon = np.ndarray  # (N, 2) float64, x, y


def as_polygon(points: Sequence[Sequence[float]] | np.ndarray) -> Polygon:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr.reshape(-1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"polygon must be (N, 2), got shape {arr.shape}")
    return arr


def polygon_to_coco(poly: Polygon) -> list[float]:
    """Flatten to COCO's ``[x1, y1, x2, y2, ...]`` list of Python floats."""
    return np.asarray(poly, dtype=np.float64).reshape(-1).tolist()  # Python floats, exactly


def _rle_str(rle: dict) -> RLE:
    counts = rle["counts"]
    if isinstance(counts, bytes):
        counts = counts.decode("ascii")
    return {"size": [int(rle["size"][0]), int(rle["size"][1])], "counts": counts}


def _rle_bytes(rle: RLE) -> dict:
    counts = rle["counts"]
    if isinstance(counts, list):  # uncompressed RLE
        return mask_utils.frPyObjects(rle, int(rle["size"][0]), int(rle["size"][1]))
    if isinstance(counts, str):
        counts = counts.encode("ascii")
    return {"size": [int(rle["size"][0]), int(rle["size"][1])], "counts": counts}


def rle_run_lengths(counts: str) -> np.ndarray:
    """Decode COCO's compressed RLE string into run lengths (pycocotools ``rleFrString``).

    Raises ValueError on characters outside the alphabet, a truncated last value, or a value
    of more than 7 characters (35 bits: more than any run of a 65535 x 65535 image needs, and
    the bound that keeps the running sums below overflow).
    """
    raw = np.frombuffer(counts.encode("ascii"), dtype=np.uint8).astype(np.int64) - 48
    if raw.size == 0:
        return np.zeros(0, dtype=np.int64)
    if raw.min() < 0 or raw.max() > 63:
        raise ValueError("character outside the RLE alphabet")
    more = (raw & 0x20) != 0
    if more[-1]:
        raise ValueError("truncated last run")
    ends = np.flatnonzero(~more)
    starts = np.concatenate(([0], ends[:-1] + 1))
    lengths = ends - starts + 1
    if lengths.max() > 7:
        raise ValueError("run value too long")
    within = np.arange(raw.size) - np.repeat(starts, lengths)
    vals = np.add.reduceat((raw & 0x1F) << (5 * within), starts)
    negative = (raw[ends] & 0x10) != 0
    vals = np.where(negative, vals - (np.int64(1) << (5 * lengths)), vals)
    # entries from index 3 on are deltas against the entry two before
    out = vals.copy()
    if out.size > 3:
        odd = out[1::2]
        out[1::2] = np.cumsum(odd)
        even_tail = out[2::2]
        out[2::2] = np.cumsum(even_tail)
    return out


def rle_counts_problem(counts: str, h: int, w: int) -> str | None:
    """Why a compressed RLE string is not a valid ``h`` x ``w`` mask, or None when it is.

    Checked on the run lengths alone, never by decoding the mask: pycocotools writes past its
    buffer on runs that do not cover the image exactly.
    """
    try:
        runs = rle_run_lengths(counts)
    except (ValueError, UnicodeEncodeError) as exc:
        return f"undecodable RLE counts ({exc})"
    if runs.size and runs.min() < 0:
        return "undecodable RLE counts (negative run length)"
    total = int(runs.sum())
    if total != h * w:
        return f"RLE runs cover {total} pixels, the image has {h}x{w} = {h * w}"
    return None


def uncompressed_counts_problem(counts: list, h: int, w: int) -> str | None:
    """Why an uncompressed RLE ``counts`` list is not a valid ``h`` x ``w`` mask, or None."""
    if not all(type(c) is int for c in counts):  # bools, floats, strings, nested lists
        return "uncompressed RLE counts must be a list of non-negative integers"
    if any(c < 0 or c > h * w for c in counts):
        return "uncompressed RLE counts must be non-negative and at most the pixel count"
    total = sum(counts)
    if total != h * w:
        return (
            f"uncompressed RLE counts do not cover the image: {total} pixels, "
            f"the image has {h}x{w} = {h * w}"
        )
    return None


def rle_problem(seg: dict, h: int, w: int) -> str | None:
    """Why a COCO RLE dict is not a valid mask of an ``h`` x ``w`` image, or None when it is:
    ``size`` must be ``[h, w]`` and ``counts`` a compressed string or a list of non-negative
    integers whose runs add up to ``h * w`` (checked without decoding the mask)."""
    size = seg.get("size")
    if not (isinstance(size, list) and len(size) == 2 and all(type(v) is int for v in size)):
        return "RLE 'size' must be [height, width] integers"
    if size != [h, w]:
        return f"RLE size {size} disagrees with image size [{h}, {w}]"
    counts = seg.get("counts")
    if isinstance(counts, str):
        return rle_counts_problem(counts, h, w)
    if isinstance(counts, list):
        return uncompressed_counts_problem(counts, h, w)
    return "RLE 'counts' must be a string or a list of integers"


_FAR = 1e12


def _clip_half(poly: Polygon, axis: int, bound: float, below: bool) -> Polygon:
    """Sutherland-Hodgman against one half-plane (``x[axis] <= bound``, or ``>=``)."""
    v = poly[:, axis]
    inside = v <= bound if below else v >= bound
    nxt = np.roll(poly, -1, axis=0)
    nxt_inside = np.roll(inside, -1)
    crossing = inside != nxt_inside
    t = np.zeros(len(poly))
    dv = nxt[:, axis] - v
    np.divide(bound - v, dv, out=t, where=crossing)
    cut = poly + t[:, None] * (nxt - poly)
    cut[:, axis] = bound
    # per edge: its start vertex if inside, then the crossing point if it crosses
    both = np.stack([poly, cut], axis=1).reshape(-1, 2)
    keep = np.stack([inside, crossing], axis=1).reshape(-1)
    return both[keep]


def clip_far_polygon(poly: Polygon, height: int, width: int) -> Polygon:
    """``poly`` as it is when every vertex lies within :data:`~labglass_is.limits.
    COORDINATE_MARGIN` image sizes of the image, else clipped to that frame.

    The readers refuse such vertices; this is the net under every other caller (synthetic
    projections, hand-built datasets): pycocotools allocates by the coordinate span, so a
    vertex at 1e9 would exhaust memory. The frame holds the whole image with a wide border,
    so the clipped polygon covers the same pixels up to pycocotools' 1/5-px rounding of the
    new vertices (a pixel along a clipped edge may flip). Non-finite vertices raise ValueError.
    """
    mx, my = limits.COORDINATE_MARGIN * width, limits.COORDINATE_MARGIN * height
    lo = poly.min(axis=0)
    hi = poly.max(axis=0)
    if lo[0] >= -mx and lo[1] >= -my and hi[0] <= width + mx and hi[1] <= height + my:
        return poly
    if not np.isfinite(poly).all():
        raise ValueError("a polygon vertex is not finite")
    # beyond 1e12 px the differences of coordinates would overflow; no real edge reaches that
    poly = np.clip(poly, -_FAR, _FAR)
    for axis, bound, below in ((0, -mx, False), (0, width + mx, True), (1, -my, False)):
        poly = _clip_half(poly, axis, bound, below)
        if len(poly) == 0:
            return poly
    return _clip_half(poly, 1, height + my, True)


def polygons_to_rle(polygons: Sequence[Polygon], height: int, width: int) -> RLE:
    """Rasterise one instance made of one or more polygon parts (union) into a compressed RLE.

    Parts reaching further than the coordinate margin outside the image are clipped first
    (:func:`clip_far_polygon`), so that no vertex can make pycocotools allocate without bound.
    """
    parts = (clip_far_polygon(as_polygon(p), height, width) for p in polygons if len(p) >= 3)
    flat = [polygon_to_coco(p) for p in parts if len(p) >= 3]
    if not flat:
        return mask_to_rle(np.zeros((height, width), dtype=np.uint8))
    # frPyObjects treats a 4-value list as a box; a triangle has 6 values so that never happens
    rles = mask_utils.frPyObjects(flat, int(height), int(width))
    return _rle_str(mask_utils.merge(rles))


def mask_to_rle(mask: np.ndarray) -> RLE:
    m = np.asfortranarray(np.asarray(mask, dtype=np.uint8) > 0, dtype=np.uint8)
    return _rle_str(mask_utils.encode(m))


def rle_to_mask(rle: RLE) -> np.ndarray:
    return np.ascontiguousarray(mask_utils.decode(_rle_bytes(rle)), dtype=np.uint8)


def uncompressed_to_rle(rle: dict) -> RLE:
    """COCO uncompressed RLE (``counts`` a list of ints) to compressed (``counts`` a str)."""
    return _rle_str(_rle_bytes(rle))


def rle_area(rle: RLE) -> int:
    return int(mask_utils.area(_rle_bytes(rle)))


def rle_bbox(rle: RLE) -> list[float]:
    """``[x, y, w, h]`` of the RLE's pixels, as pycocotools computes it."""
    return [float(v) for v in mask_utils.toBbox(_rle_bytes(rle))]


def rle_iou(a: RLE, b: RLE) -> float:
    return float(mask_utils.iou([_rle_bytes(a)], [_rle_bytes(b)], [0])[0][0])


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    a = np.asarray(a) > 0
    b = np.asarray(b) > 0
    union = np.logical_or(a, b).sum()
    if union == 0:
        return 1.0
    return float(np.logical_and(a, b).sum() / union)


def polygons_to_mask(polygons: Sequence[Polygon], height: int, width: int) -> np.ndarray:
    return rle_to_mask(polygons_to_rle(polygons, height, width))


@dataclass(frozen=True)
class PolygonizeResult:
    """Outer contours of a mask; what could not be represented is counted, never hidden."""

    polygons: list[Polygon]
    holes_dropped: int
    tiny_parts_dropped: int


def mask_to_polygons(mask: np.ndarray, *, min_area: float = 1.0) -> PolygonizeResult:
    """Trace the outer boundary of each connected part as a polygon.

    OpenCV traces the centres of the boundary pixels; each vertex is moved half a pixel outward
    so that pycocotools re-rasterises the polygon to the original pixels (exact for convex and
    most smooth shapes, IoU >= 0.98 in the tests otherwise). Holes cannot be expressed in COCO
    polygons and are counted in ``holes_dropped``; parts of zero extent in ``tiny_parts_dropped``.
    """
    import cv2  # here, not at the top: scoring (eval) reads masks without tracing any

    m = (np.asarray(mask) > 0).astype(np.uint8)
    contours, hierarchy = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    polys: list[Polygon] = []
    holes = 0
    tiny = 0
    if hierarchy is None:
        return PolygonizeResult([], 0, 0)
    for contour, h in zip(contours, hierarchy[0]):
        if h[3] != -1:  # has a parent: a hole
            holes += 1
            continue
        pts = contour.reshape(-1, 2).astype(np.float64)
        if len(pts) < 3 or cv2.contourArea(contour) < min_area:
            # single pixels and 1-px lines still deserve a polygon: expand them to a box outline
            x, y, w, h_ = cv2.boundingRect(contour)
            if w * h_ == 0:
                tiny += 1
                continue
            pts = np.array([[x, y], [x + w, y], [x + w, y + h_], [x, y + h_]], dtype=np.float64)
            polys.append(pts)
            continue
        polys.append(_outline_through_pixel_corners(pts))
    return PolygonizeResult(polys, holes, tiny)


def _outline_through_pixel_corners(pts: np.ndarray) -> np.ndarray:
    """Move each traced pixel-centre vertex half a pixel away from the region's interior.

    OpenCV's contour runs through the centres of the boundary pixels; the region those pixels
    cover extends half a pixel further. Offsetting along the outward vertex normal keeps the
    polygon's rasterisation close to the original mask (IoU checked by the tests).
    """
    centred = pts + 0.5
    prev = np.roll(centred, 1, axis=0)
    nxt = np.roll(centred, -1, axis=0)
    tangent = nxt - prev
    normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    length[length == 0] = 1.0
    normal /= length
    # orientation decides which side is outward
    area2 = np.sum(
        centred[:, 0] * np.roll(centred[:, 1], -1) - np.roll(centred[:, 0], -1) * centred[:, 1]
    )
    sign = 1.0 if area2 > 0 else -1.0
    return centred + sign * 0.5 * normal


def mask_pixel_bounds(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """``(x_first, y_first, x_last, y_last)``: the first and last foreground column and row,
    inclusive pixel indices; None for an empty mask.

    This is the one box-from-mask computation; :func:`mask_box_xyxy` (pixel edges) and the
    crops of the LabelMe and CVAT mask shapes (inclusive indices) are both read off it.
    """
    # row/column projections are O(H + W) to scan, unlike np.nonzero's full index arrays
    rows = np.flatnonzero(np.any(mask, axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(np.any(mask, axis=0))
    return int(cols[0]), int(rows[0]), int(cols[-1]), int(rows[-1])


def mask_box_xyxy(mask: np.ndarray) -> np.ndarray:
    """xyxy box of a mask's pixels on pixel edges (x1, y1 exclusive), float; zeros when empty.

    The convention of :class:`~labglass_is.predictions.InstancePredictions` boxes: ``x1 - x0``
    is the width COCO's ``bbox`` states for the same pixels.
    """
    bounds = mask_pixel_bounds(mask)
    if bounds is None:
        return np.zeros(4)
    x0, y0, x1, y1 = bounds
    return np.array([x0, y0, x1 + 1, y1 + 1], dtype=np.float64)


def bbox_of_polygons(polygons: Sequence[Polygon]) -> list[float]:
    pts = np.concatenate([np.asarray(p).reshape(-1, 2) for p in polygons], axis=0)
    x0, y0 = pts.min(axis=0)
    x1, y1 = pts.max(axis=0)
    return [float(x0), float(y0), float(x1 - x0), float(y1 - y0)]


def polygon_signed_area(poly: Polygon) -> float:
    """Shoelace area (positive for counter-clockwise in x-right/y-up; sign flips in image rows)."""
    x = poly[:, 0]
    y = poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def mask_outlines_exact(mask: np.ndarray) -> tuple[list[Polygon], list[Polygon]]:
    """(outer outlines, hole outlines) of a mask, each a quarter pixel inside the foreground.

    The mask is upsampled 2x (nearest) and traced there, so each outline runs a quarter pixel
    inside the true pixel edges, on the foreground side: every foreground pixel centre lies
    inside the outer outlines and outside the hole outlines, every background centre the
    other way round. pycocotools' centre-sampling rasteriser (at its 1/5-px vertex grid) then
    gives back exactly the original pixels (tested on every instance of the COCO fixture).
    """
    import cv2

    m = (np.asarray(mask) > 0).astype(np.uint8)
    x0, y0, bw, bh = cv2.boundingRect(m)  # much faster than np.nonzero on a full frame
    if bw == 0 or bh == 0:
        return [], []
    crop = np.pad(m[y0 : y0 + bh, x0 : x0 + bw], 1)
    up = np.repeat(np.repeat(crop, 2, axis=0), 2, axis=1)
    contours, hierarchy = cv2.findContours(up, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    outers: list[Polygon] = []
    holes: list[Polygon] = []
    offset = np.array([x0, y0], dtype=np.float64)
    for contour, h in zip(contours, hierarchy[0]):
        pts = contour.reshape(-1, 2).astype(np.float64)
        # upsampled pixel centre -> original coordinates, undoing the 1-px pad
        poly = (pts + 0.5) / 2.0 - 1.0 + offset
        (holes if h[3] != -1 else outers).append(poly)
    return outers, holes


def mask_to_polygons_exact(mask: np.ndarray) -> PolygonizeResult:
    """Outer outlines (see :func:`mask_outlines_exact`): exact for masks without holes;
    holes cannot be expressed as separate COCO polygons and are counted."""
    outers, holes = mask_outlines_exact(mask)
    return PolygonizeResult(outers, len(holes), 0)
