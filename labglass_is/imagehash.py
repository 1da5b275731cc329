"""Perceptual image hashes: the 64-bit DCT pHash, its hex form and Hamming distances.

The frames stage records each kept frame's hash in its manifest and groups near-duplicates by
it; the split audit hashes images the same way to find near-duplicates across splits. Both
take the hash on the same small grey "analysis image" (default 320 px wide): it is several
times cheaper than the full frame, and area averaging suppresses the sensor noise that would
otherwise make every frame of a still camera look different.
"""

from __future__ import annotations

import cv2
import numpy as np

ANALYSIS_WIDTH = 320

_POPCOUNT8 = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)


def analysis_image(frame_bgr: np.ndarray, width: int = ANALYSIS_WIDTH) -> np.ndarray:
    """Grey ``uint8`` image ``width`` px wide (aspect kept); frames narrower stay as they are."""
    h, w = frame_bgr.shape[:2]
    if w > width:
        new_h = max(1, round(h * width / w))
        frame_bgr = cv2.resize(frame_bgr, (width, new_h), interpolation=cv2.INTER_AREA)
    if frame_bgr.ndim == 3:
        return cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
    return frame_bgr


def phash(gray: np.ndarray) -> int:
    """64-bit perceptual hash: 8x8 lowest DCT coefficients of a 32x32 thumbnail vs their median.

    The same construction as the common ``imagehash.phash`` (DC term included), so distances
    are comparable with published thresholds (about 10 of 64 bits for "same picture").
    """
    small = cv2.resize(gray, (32, 32), interpolation=cv2.INTER_AREA).astype(np.float32)
    low = cv2.dct(small)[:8, :8]
    bits = (low > np.median(low)).reshape(-1)
    return int.from_bytes(np.packbits(bits).tobytes(), "big")


def hash_hex(value: int) -> str:
    """The 16-digit hex form a manifest stores."""
    return f"{value:016x}"


def hash_from_hex(text: str) -> int:
    return int(text, 16)


def hamming(a: int, b: int) -> int:
    return (a ^ b).bit_count()


_BITWISE_COUNT = getattr(np, "bitwise_count", None)


def hamming_matrix(hashes: np.ndarray, others: np.ndarray | None = None) -> np.ndarray:
    """Pairwise Hamming distances between two arrays of ``uint64`` hashes (``uint8`` matrix)."""
    a = np.ascontiguousarray(hashes, dtype=np.uint64)
    b = a if others is None else np.ascontiguousarray(others, dtype=np.uint64)
    x = a[:, None] ^ b[None, :]
    if _BITWISE_COUNT is not None:  # numpy >= 2.0: a popcount per word, several times faster
        return _BITWISE_COUNT(x).astype(np.uint8, copy=False)
    as_bytes = x.view(np.uint8).reshape(x.shape[0], x.shape[1], 8)
    return _POPCOUNT8[as_bytes].sum(axis=2, dtype=np.uint8)
