"""Least-squares ray triangulation: exactness, OpenCV agreement, invariances, covariance,
degeneracy and robustness."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labglass_is.geometry.camera import D435I_640x480, look_at, project
from labglass_is.geometry.rays import pixel_rays
from labglass_is.geometry.triangulation import (
    DegenerateRaysError,
    _sym3_eigvalsh,
    reprojection_errors,
    triangulate_rays,
    triangulate_rays_irls,
    triangulate_rays_ransac,
    triangulate_rays_robust,
    two_ray_midpoints,
)

K = D435I_640x480.K


def _views(n: int, rng: np.random.Generator, target=(0.0, 0.0, 0.05), radius=0.5, spread=0.3):
    eyes = np.asarray(target) + rng.normal(0, spread, (n, 3)) + [0.0, -radius, radius]
    return np.stack([look_at(e, target) for e in eyes])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 30))
def test_exact_recovery_from_noise_free_rays(seed, n):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-0.1, 0.1, 3) + [0, 0, 0.05]
    Ts = _views(n, rng)
    Ts = Ts[[project(p[None], D435I_640x480, T)[1][0] > 0.05 for T in Ts]]  # in front only
    if len(Ts) < 2:
        return
    uv = np.stack([project(p[None], D435I_640x480, T)[0][0] for T in Ts])
    o, d = pixel_rays(K, Ts, uv)
    res = triangulate_rays(o, d, on_degenerate="nan")
    if res.valid:
        np.testing.assert_allclose(res.points, p, atol=1e-9)
        assert res.rms < 1e-9
        assert np.all(reprojection_errors(res.points, uv, K, Ts) < 1e-6)
        assert np.all(res.ranges > 0)


def test_batched_equals_one_by_one_and_padding_is_ignored():
    rng = np.random.default_rng(3)
    B, R = 40, 12
    P = rng.uniform(-0.2, 0.2, (B, 3))
    C = rng.normal(0, 0.3, (B, R, 3)) + [0, 0, 1.0]
    D = P[:, None] - C + rng.normal(0, 0.003, (B, R, 3))
    mask = rng.random((B, R)) > 0.3
    mask[:, :3] = True
    C_pad = np.where(mask[..., None], C, 1e6)  # garbage in padded slots must not leak in
    batched = triangulate_rays(C_pad, D, mask=mask, centroid_sigma_px=1.0, focal_px=600.0)
    for b in range(B):
        one = triangulate_rays(C[b][mask[b]], D[b][mask[b]], centroid_sigma_px=1.0, focal_px=600.0)
        np.testing.assert_allclose(batched.points[b], one.points, atol=1e-10)
        np.testing.assert_allclose(batched.covariance[b], one.covariance, rtol=1e-8, atol=1e-16)
        np.testing.assert_allclose(batched.max_angle_deg[b], one.max_angle_deg, atol=1e-9)
        np.testing.assert_allclose(batched.min_eigenvalue[b], one.min_eigenvalue, atol=1e-12)
        np.testing.assert_allclose(batched.residuals[b][mask[b]], one.residuals, atol=1e-10)
        assert np.all(np.isnan(batched.residuals[b][~mask[b]]))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_ray_order_invariance_and_direction_scale(seed):
    rng = np.random.default_rng(seed)
    R = int(rng.integers(3, 27))
    p = rng.uniform(-0.2, 0.2, 3)
    C = rng.normal(0, 0.3, (R, 3)) + [0, 0, 1.0]
    D = p - C + rng.normal(0, 0.01, (R, 3))
    w = rng.uniform(0.2, 2.0, R)
    perm = rng.permutation(R)
    a = triangulate_rays(C, D, w)
    b = triangulate_rays(C[perm], D[perm] * rng.uniform(0.1, 10, (R, 1)), w[perm])
    np.testing.assert_allclose(a.points, b.points, atol=1e-10)
    np.testing.assert_allclose(a.residuals[perm], b.residuals, atol=1e-10)
    assert a.max_angle_deg == pytest.approx(b.max_angle_deg, abs=1e-9)


def test_matches_brute_force_minimiser_and_two_ray_midpoint():
    rng = np.random.default_rng(7)
    C = rng.normal(0, 0.5, (6, 3))
    D = rng.normal(0, 1, (6, 3))
    res = triangulate_rays(C, D)
    Dn = D / np.linalg.norm(D, axis=1, keepdims=True)

    def cost(p):
        v = p - C
        return np.sum(np.sum(v * v, 1) - np.sum(v * Dn, 1) ** 2)

    # a gradient-free check: every small step away from the solution increases the cost
    for step in rng.normal(0, 1e-4, (50, 3)):
        assert cost(res.points + step) > cost(res.points)
    mid, _ = two_ray_midpoints(C[0], D[0], C[1], D[1])
    np.testing.assert_allclose(triangulate_rays(C[:2], D[:2]).points, mid, atol=1e-10)


@pytest.mark.parametrize("noise_px", [0.0, 0.5])
def test_agrees_with_opencv_two_view(noise_px):
    rng = np.random.default_rng(11)
    T1 = look_at([0.3, -0.4, 0.45], [0, 0, 0.05])
    T2 = look_at([-0.2, -0.45, 0.4], [0, 0, 0.05])
    pts = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.15], (200, 3))
    uv1 = project(pts, D435I_640x480, T1)[0] + rng.normal(0, noise_px, (200, 2))
    uv2 = project(pts, D435I_640x480, T2)[0] + rng.normal(0, noise_px, (200, 2))
    P1 = K @ np.linalg.inv(T1)[:3]
    P2 = K @ np.linalg.inv(T2)[:3]
    X = cv2.triangulatePoints(P1, P2, uv1.T.copy(), uv2.T.copy())
    X = (X[:3] / X[3]).T
    o1, d1 = pixel_rays(K, T1, uv1)
    o2, d2 = pixel_rays(K, T2, uv2)
    ours = triangulate_rays(np.stack([o1, o2], 1), np.stack([d1, d2], 1)).points
    if noise_px == 0:
        np.testing.assert_allclose(ours, X, atol=1e-8)
        np.testing.assert_allclose(ours, pts, atol=1e-9)
    else:
        # Midpoint and DLT minimise different costs; they agree to a small fraction of their
        # own error against the truth.
        gap = np.linalg.norm(ours - X, axis=1)
        err = np.linalg.norm(X - pts, axis=1)
        assert np.median(gap) < 0.25 * np.median(err)
        assert np.median(np.linalg.norm(ours - pts, axis=1)) < 1.2 * np.median(err)


def test_covariance_matches_monte_carlo():
    rng = np.random.default_rng(5)
    p = np.array([0.02, -0.01, 0.08])
    Ts = _views(15, rng, radius=0.45, spread=0.15)
    uv0 = np.stack([project(p[None], D435I_640x480, T)[0][0] for T in Ts])
    sigma = 1.5
    n = 4000
    noisy = uv0[None] + rng.normal(0, sigma, (n, len(Ts), 2))
    o, d = pixel_rays(
        K, np.broadcast_to(Ts, (n, *Ts.shape)).reshape(-1, 4, 4), noisy.reshape(-1, 2)
    )
    res = triangulate_rays(o.reshape(n, -1, 3), d.reshape(n, -1, 3))
    emp = np.cov(res.points.T)
    f = np.sqrt(D435I_640x480.fx * D435I_640x480.fy)
    pred = triangulate_rays(*pixel_rays(K, Ts, uv0), centroid_sigma_px=sigma, focal_px=f)
    np.testing.assert_allclose(np.sqrt(np.diag(emp)), pred.std(), rtol=0.12)
    assert np.abs(res.points.mean(0) - p).max() < 3 * pred.std().max() / np.sqrt(n) * 3


def test_closed_form_eigenvalues():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(500, 3, 3))
    M = M + M.transpose(0, 2, 1)
    M[:5] = np.diag([1.0, 1.0, 1.0])  # repeated eigenvalues
    np.testing.assert_allclose(_sym3_eigvalsh(M), np.linalg.eigvalsh(M), atol=1e-10)


def test_degenerate_ray_sets_are_refused():
    C = np.zeros((3, 3))
    D = np.tile([0.0, 0.0, 1.0], (3, 1))
    with pytest.raises(DegenerateRaysError, match="near-parallel"):
        triangulate_rays(C + [[0, 0, 0], [1e-6, 0, 0], [0, 1e-6, 0]], D)
    with pytest.raises(DegenerateRaysError, match="at least 2"):
        triangulate_rays(C[:1], D[:1])
    with pytest.raises(DegenerateRaysError, match="non-finite"):
        triangulate_rays(np.array([[0, 0, 0], [1, 0, np.nan]]), np.array([[0, 0, 1], [0, 1, 1]]))
    with pytest.raises(DegenerateRaysError, match="zero direction"):
        triangulate_rays(np.array([[0, 0, 0], [1, 0, 0]]), np.array([[0, 0, 1], [0, 0, 0]]))
    # batched: the good tracks survive, the bad one is NaN with a reason
    Cb = np.stack([np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]), C])
    Db = np.stack([np.array([[0, 0, 1], [-0.1, 0, 1], [0, -0.1, 1]]), D])
    res = triangulate_rays(Cb, Db, on_degenerate="nan")
    assert res.valid.tolist() == [True, False]
    assert np.isnan(res.points[1]).all() and "near-parallel" in res.reasons[1]
    with pytest.raises(DegenerateRaysError, match="track 1") as exc:
        triangulate_rays(Cb, Db)
    assert exc.value.tracks == [1]


def _track_with_outliers(rng, R=27, frac=0.3):
    p = np.array([0.03, 0.02, 0.07])
    Ts = _views(R, rng, radius=0.45, spread=0.1)
    uv = np.stack([project(p[None], D435I_640x480, T)[0][0] for T in Ts]) + rng.normal(
        0, 0.5, (R, 2)
    )
    n_out = int(round(frac * R))
    bad = rng.choice(R, n_out, replace=False)
    # wrong associations: the ray points at another object 5-20 cm away
    uv[bad] = rng.uniform([0, 0], [640, 480], (n_out, 2))
    o, d = pixel_rays(K, Ts, uv)
    return p, o, d, bad


@pytest.mark.parametrize("seed", range(5))
def test_robust_variants_survive_30_percent_outliers(seed):
    rng = np.random.default_rng(seed)
    p, o, d, bad = _track_with_outliers(rng)
    plain = triangulate_rays(o, d)
    ransac = triangulate_rays_ransac(o, d, threshold_m=0.01)
    assert np.linalg.norm(ransac.points - p) < 0.002
    assert not ransac.inliers[bad].any()
    assert ransac.inliers.sum() >= 27 - len(bad) - 1
    assert np.linalg.norm(plain.points - p) > 5 * np.linalg.norm(ransac.points - p)
    irls = triangulate_rays_robust(o, d, method="irls", scale_m=0.005)
    # IRLS from the least-squares start is the weaker method; it must still beat plain LS
    assert np.linalg.norm(irls.points - p) < np.linalg.norm(plain.points - p)


def test_ransac_batched_and_irls_batched():
    rng = np.random.default_rng(9)
    tracks = [_track_with_outliers(rng, frac=0.3) for _ in range(6)]
    O = np.stack([t[1] for t in tracks])
    D = np.stack([t[2] for t in tracks])
    P = np.stack([t[0] for t in tracks])
    r = triangulate_rays_ransac(O, D, threshold_m=0.01)
    assert np.abs(r.points - P).max() < 0.002
    i = triangulate_rays_irls(O, D, scale_m=0.005)
    assert i.points.shape == (6, 3)
    with pytest.raises(DegenerateRaysError):
        triangulate_rays_ransac(np.zeros((3, 3)), np.tile([0.0, 0, 1], (3, 1)))
