"""Pinned behaviour of the per-frame measures (hash, block differences, sharpness, SSIM)."""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from labglass_is import imagehash
from labglass_is.frames import analysis

hashes = st.integers(min_value=0, max_value=2**64 - 1)


@settings(max_examples=50, deadline=None)
@given(st.lists(hashes, min_size=1, max_size=12), st.lists(hashes, min_size=1, max_size=12))
def test_hamming_matrix_matches_bit_count(a: list[int], b: list[int]) -> None:
    """Both ways of counting (numpy's bitwise_count, the byte table where numpy lacks it)."""
    expected = [[(x ^ y).bit_count() for y in b] for x in a]
    ha, hb = np.array(a, dtype=np.uint64), np.array(b, dtype=np.uint64)
    counter = imagehash._BITWISE_COUNT
    try:
        for imagehash._BITWISE_COUNT in {counter, None}:
            m = imagehash.hamming_matrix(ha, hb)
            assert m.dtype == np.uint8 and m.tolist() == expected
    finally:
        imagehash._BITWISE_COUNT = counter


@settings(max_examples=50, deadline=None)
@given(hashes)
def test_hash_hex_round_trip(h: int) -> None:
    text = imagehash.hash_hex(h)
    assert len(text) == 16
    assert imagehash.hash_from_hex(text) == h


@settings(max_examples=30, deadline=None)
@given(st.integers(8, 80), st.integers(8, 80), st.integers(0, 2**31 - 1))
def test_block_differences_are_tile_means(h: int, w: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.integers(0, 256, (h, w), dtype=np.uint8)
    b = rng.integers(0, 256, (h, w), dtype=np.uint8)
    d = analysis.block_differences(a, b)
    hh, ww = (h // 8) * 8, (w // 8) * 8
    ref = np.abs(a[:hh, :ww].astype(float) - b[:hh, :ww]).reshape(hh // 8, 8, ww // 8, 8)
    np.testing.assert_allclose(d, ref.mean(axis=(1, 3)), atol=1e-3)


def test_mpdecimate_rule() -> None:
    quiet = np.full((4, 4), 1.0)
    assert analysis.mpdecimate_similar(quiet, hi=12, lo=5, frac=0.33)
    one_hot = quiet.copy()
    one_hot[0, 0] = 13.0  # a single tile above hi makes the frame different
    assert not analysis.mpdecimate_similar(one_hot, hi=12, lo=5, frac=0.33)
    many = quiet.copy()
    many.flat[:6] = 6.0  # 6/16 tiles above lo >= frac
    assert not analysis.mpdecimate_similar(many, hi=12, lo=5, frac=0.33)
    many.flat[5] = 1.0  # 5/16 < 0.33
    assert analysis.mpdecimate_similar(many, hi=12, lo=5, frac=0.33)


def _texture(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.resize(
        rng.integers(0, 256, (60, 80), dtype=np.uint8), (320, 240), interpolation=cv2.INTER_NEAREST
    )
    return img


def test_sharpness_drops_under_blur_and_phash_tolerates_noise() -> None:
    img = _texture()
    blurred = cv2.GaussianBlur(img, (0, 0), 3)
    assert analysis.sharpness(blurred) < 0.2 * analysis.sharpness(img)
    noisy = np.clip(img + np.random.default_rng(1).normal(0, 3, img.shape), 0, 255)
    noisy = noisy.astype(np.uint8)
    assert imagehash.hamming(imagehash.phash(img), imagehash.phash(noisy)) <= 4
    other = _texture(seed=7)
    assert imagehash.hamming(imagehash.phash(img), imagehash.phash(other)) > 16
    assert analysis.ssim(img, img) == 1.0
    assert analysis.ssim(img, other) < 0.3


def test_analysis_image_keeps_aspect_and_never_upscales() -> None:
    frame = np.zeros((464, 848, 3), np.uint8)
    assert imagehash.analysis_image(frame, 320).shape == (175, 320)
    small = np.zeros((100, 200, 3), np.uint8)
    assert imagehash.analysis_image(small, 320).shape == (100, 200)
