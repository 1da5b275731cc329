"""2D points that stand for an object in one image: the mask centroid (the paper) and the
bounding-box centre (the authors' robot code, docs/authors_code.md §5).

Pixel coordinates follow the OpenCV / intrinsics convention: the centre of pixel (row r,
column c) is at (u, v) = (c, r), so a centroid can go straight into ``K^-1 [u v 1]``.
"""

from __future__ import annotations

import numpy as np

from ..errors import LabglassError
from ..masks import mask_pixel_bounds


def _as_mask(mask: np.ndarray) -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim != 2:
        raise LabglassError(f"a mask must be 2-D (H, W), got shape {m.shape}")
    return m.astype(bool, copy=False)


def mask_centroid(mask: np.ndarray) -> np.ndarray:
    """Mean pixel coordinate (u, v) of a binary mask; raises on an empty mask."""
    m = _as_mask(mask)
    rows = m.any(axis=1)
    cols = m.any(axis=0)
    n_r = m.sum(axis=1)
    total = int(n_r.sum())
    if total == 0:
        raise LabglassError("mask is empty: it has no centroid")
    # Marginal sums keep this O(H + W) after one pass, instead of materialising nonzero().
    v = float(np.dot(np.nonzero(rows)[0], n_r[rows])) / total
    n_c = m.sum(axis=0)
    u = float(np.dot(np.nonzero(cols)[0], n_c[cols])) / total
    return np.array([u, v])


def mask_centroids(masks: np.ndarray) -> np.ndarray:
    """Centroids (N, 2) of (N, H, W) masks; NaN rows for empty masks."""
    m = np.asarray(masks, dtype=bool)
    if m.ndim != 3:
        raise LabglassError(f"masks must be (N, H, W), got shape {m.shape}")
    area = m.sum(axis=(1, 2)).astype(np.float64)
    u = m.sum(axis=1) @ np.arange(m.shape[2], dtype=np.float64)
    v = m.sum(axis=2) @ np.arange(m.shape[1], dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.stack([u / area, v / area], axis=1)
    out[area == 0] = np.nan
    return out


def mask_box(mask: np.ndarray) -> np.ndarray:
    """[x1, y1, x2, y2] from the min/max of the mask's pixel indices (inclusive), as the
    authors' server computes its boxes (:func:`labglass_is.masks.mask_pixel_bounds`); raises
    on an empty mask."""
    bounds = mask_pixel_bounds(_as_mask(mask))
    if bounds is None:
        raise LabglassError("mask is empty: it has no box")
    return np.array(bounds, dtype=np.float64)


def box_centre(box_xyxy: np.ndarray) -> np.ndarray:
    """Centre ((x1 + x2) / 2, (y1 + y2) / 2) of an xyxy box (or of (N, 4) boxes)."""
    b = np.asarray(box_xyxy, dtype=np.float64)
    if b.shape[-1] != 4:
        raise LabglassError(f"a box must have 4 numbers x1 y1 x2 y2, got shape {b.shape}")
    return np.stack([(b[..., 0] + b[..., 2]) / 2, (b[..., 1] + b[..., 3]) / 2], axis=-1)


def mask_box_centre(mask: np.ndarray) -> np.ndarray:
    """The authors' 2D point: the centre of the mask-derived box."""
    return box_centre(mask_box(mask))


def object_point(mask: np.ndarray, method: str = "mask") -> np.ndarray:
    """The 2D point of one detection by ``method``: ``mask`` (centroid) or ``box`` (centre)."""
    if method == "mask":
        return mask_centroid(mask)
    if method == "box":
        return mask_box_centre(mask)
    raise LabglassError(f"unknown centroid method {method!r}; expected 'mask' or 'box'")
