"""Per-frame measurements the filters use besides the hash (:mod:`labglass_is.imagehash`):
mpdecimate-style block differences, variance-of-Laplacian sharpness and SSIM.

Every measure is taken on the downscaled grey analysis image
(:func:`labglass_is.imagehash.analysis_image`) rather than the full frame, for the reasons given
there.
"""

from __future__ import annotations

import cv2
import numpy as np


def block_differences(a: np.ndarray, b: np.ndarray, block: int = 8) -> np.ndarray:
    """Mean absolute difference per ``block`` x ``block`` tile (mpdecimate's SAD / block area).

    Edge pixels that do not fill a whole tile are ignored, as ffmpeg does.
    """
    h = (a.shape[0] // block) * block
    w = (a.shape[1] // block) * block
    if h == 0 or w == 0:
        return np.abs(a.astype(np.int16) - b.astype(np.int16)).astype(np.float32).reshape(1, -1)
    diff = cv2.absdiff(a[:h, :w], b[:h, :w]).astype(np.float32)
    # INTER_AREA with an integer factor is exactly the per-tile mean.
    return cv2.resize(diff, (w // block, h // block), interpolation=cv2.INTER_AREA)


def mpdecimate_similar(diffs: np.ndarray, hi: float, lo: float, frac: float) -> bool:
    """ffmpeg mpdecimate's rule: similar when no tile differs by more than ``hi`` and fewer than
    ``frac`` of the tiles differ by more than ``lo`` (thresholds per pixel, i.e. SAD / 64)."""
    if diffs.size == 0:
        return True
    if float(diffs.max()) > hi:
        return False
    return float((diffs > lo).mean()) < frac


def sharpness(gray: np.ndarray) -> float:
    """Variance of the Laplacian (3x3 aperture); low for defocus and motion blur."""
    _, std = cv2.meanStdDev(cv2.Laplacian(gray, cv2.CV_32F))
    return float(std[0, 0]) ** 2


def thumbnail(gray: np.ndarray, width: int) -> np.ndarray:
    """The small grey image the SSIM confirmation compares (aspect kept)."""
    h, w = gray.shape[:2]
    new_h = max(7, round(h * width / w))
    return cv2.resize(gray, (width, new_h), interpolation=cv2.INTER_AREA)


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Structural similarity of two grey ``uint8`` images (scikit-image, 7x7 window)."""
    from skimage.metrics import structural_similarity

    if a.shape != b.shape:
        b = cv2.resize(b, (a.shape[1], a.shape[0]), interpolation=cv2.INTER_AREA)
    return float(structural_similarity(a, b, data_range=255))
