"""Real stereo check on scikit-image's Middlebury 2014 motorcycle pair.

Calibration of the pair as scikit-image ships it (down-sampled 4x, documented in
``skimage.data.stereo_motorcycle``): f = 994.978 px, principal point (311.193, 254.877) px in the
left image, doffs = 31.086 px (the right principal point is cx + doffs), baseline 193.001 mm.
Middlebury convention: the left pixel (x, y) with disparity d is seen at (x - d, y) on the
right, and depth Z = f·B / (d + doffs).
"""

from __future__ import annotations

import numpy as np
import pytest

from labglass_is.geometry.rays import pixel_rays
from labglass_is.geometry.triangulation import triangulate_rays

F, CX, CY, DOFFS, BASELINE = 994.978, 311.193, 254.877, 31.086, 0.193001


@pytest.fixture(scope="module")
def motorcycle():
    data = pytest.importorskip("skimage.data")
    try:
        left, right, disp = data.stereo_motorcycle()
    except Exception as exc:  # the arrays ship with scikit-image; a broken install is a skip
        pytest.skip(f"skimage stereo_motorcycle unavailable: {exc}")
    return left, right, disp


def _matches(disp: np.ndarray, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    ys, xs = np.nonzero(np.isfinite(disp) & (disp > 0))
    keep = xs - disp[ys, xs] >= 1  # right pixel inside the image
    ys, xs = ys[keep], xs[keep]
    pick = rng.choice(len(xs), size=n, replace=False)
    return xs[pick].astype(float), ys[pick].astype(float), disp[ys[pick], xs[pick]].astype(float)


def test_disparity_convention_is_photo_consistent(motorcycle):
    """Matched pixels really look alike: guards the sign of the disparity we triangulate."""
    left, right, disp = motorcycle
    x, y, d = _matches(disp, 5000, seed=1)
    gl = left.mean(axis=2)
    gr = right.mean(axis=2)
    xr = np.round(x - d).astype(int)
    xi, yi = x.astype(int), y.astype(int)
    matched = np.abs(gl[yi, xi] - gr[yi, xr]).mean()
    wrong_sign = np.clip(np.round(x + d).astype(int), 0, gl.shape[1] - 1)
    unmatched = np.abs(gl[yi, xi] - gr[yi, wrong_sign]).mean()
    assert matched < 0.5 * unmatched


def test_triangulated_depth_equals_f_b_over_d_plus_doffs(motorcycle):
    _, _, disp = motorcycle
    x, y, d = _matches(disp, 20000)
    K_left = np.array([[F, 0, CX], [0, F, CY], [0, 0, 1.0]])
    K_right = np.array([[F, 0, CX + DOFFS], [0, F, CY], [0, 0, 1.0]])
    T_left = np.eye(4)
    T_right = np.eye(4)
    T_right[0, 3] = BASELINE  # rectified: same orientation, right camera along +x
    o_l, d_l = pixel_rays(K_left, T_left, np.column_stack([x, y]))
    o_r, d_r = pixel_rays(K_right, T_right, np.column_stack([x - d, y]))
    res = triangulate_rays(np.stack([o_l, o_r], 1), np.stack([d_l, d_r], 1))
    z_expected = F * BASELINE / (d + DOFFS)
    np.testing.assert_allclose(res.points[:, 2], z_expected, rtol=1e-10)
    np.testing.assert_allclose(res.points[:, 0], (x - CX) * z_expected / F, rtol=1e-9, atol=1e-12)
    # rectified rays intersect exactly
    assert np.nanmax(res.residuals) < 1e-9
    # the scene is a motorcycle 2-3 m from the camera pair
    assert 1.5 < np.median(res.points[:, 2]) < 4.0
