"""The global pass's SSIM: equal to scikit-image's, and its float32 screen within its margin."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.metrics import structural_similarity

from labglass_is.frames import analysis


@pytest.mark.parametrize("noise", [0, 2, 8, 40, 120])
def test_ssim_equals_scikit_image(noise: int) -> None:
    rng = np.random.default_rng(noise)
    for shape in [(96, 128), (7, 7), (9, 40)]:
        a = rng.integers(0, 256, shape).astype(np.uint8)
        b = np.clip(a.astype(int) + rng.integers(-noise, noise + 1, shape), 0, 255)
        b = b.astype(np.uint8)
        want = structural_similarity(a, b, data_range=255)
        stats_a, stats_b = analysis.SsimStats(a), analysis.SsimStats(b)
        assert abs(analysis.ssim_of(stats_a, stats_b) - want) < 1e-12
        assert abs(analysis.ssim(a, b) - want) < 1e-12
        # the screen is far inside its margin
        est = analysis.ssim_estimate(stats_a, stats_b)
        assert abs(est - want) < analysis.SCREEN_MARGIN / 100


def test_flat_and_identical_images() -> None:
    flat = np.full((30, 30), 17, np.uint8)
    s = analysis.SsimStats(flat)
    assert analysis.ssim_of(s, s) == 1.0
    dark = analysis.SsimStats(np.zeros((30, 30), np.uint8))
    want = structural_similarity(flat, np.zeros((30, 30), np.uint8), data_range=255)
    assert abs(analysis.ssim_of(s, dark) - want) < 1e-12
