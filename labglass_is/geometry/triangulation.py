"""Multi-ray least-squares triangulation, batched over many tracks (docs/geometry.md).

For rays (C_i, d_i) with unit d_i and weights w_i, the point minimising
Σ w_i ‖(I − d_i d_iᵀ)(p − C_i)‖² solves the 3x3 normal equations

    [Σ w_i P_i] p = Σ w_i P_i C_i,      P_i = I − d_i d_iᵀ.

Everything here works on a batch of B tracks with up to R rays each: ``origins`` and
``directions`` are (B, R, 3) with a boolean ``mask`` (B, R) for padded slots, or (R, 3) for one
track. The normal matrices are formed with one stacked matmul, and solved, conditioned and
eigen-decomposed in closed form, so 100,000 tracks of 27 rays take a fraction of a second.

Conditioning is reported as the smallest eigenvalue of the *normalised* normal matrix
M = Σ w_i P_i / Σ w_i (unit-free: for two rays at angle θ it is (1 − cos θ) / 2 ≈ θ²/4, and it
is at most 2/3) and as the largest pairwise angle between rays. Ray sets below the thresholds
are refused with :class:`DegenerateRaysError`, never returned as a wild point.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..errors import LabglassError

#: Default refusal thresholds: λ_min(M) 1e-8 is two rays 0.011° apart; 0.05° is the smallest
#: triangulation angle accepted (at 0.5 m range that is a 0.44 mm baseline).
MIN_EIGENVALUE = 1e-8
MIN_ANGLE_DEG = 0.05


class DegenerateRaysError(LabglassError):
    """A ray set that does not determine a point (too few rays, near-parallel, non-finite)."""

    def __init__(self, message: str, tracks: Sequence[int] = ()):
        super().__init__(message)
        self.tracks = list(tracks)


@dataclass
class Triangulation:
    """Result for B tracks (leading axis dropped when a single (R, 3) track was given).

    ``points`` (B, 3) metres, NaN where not ``valid``; ``residuals`` (B, R) perpendicular
    distances of the point from each ray (NaN in padded slots); ``rms`` (B,) RMS residual;
    ``ranges`` (B, R) signed distance along each ray to the point (negative = behind the camera);
    ``n_rays`` (B,); ``min_eigenvalue`` (B,) of the normalised normal matrix;
    ``condition_number`` (B,) λ_max/λ_min; ``max_angle_deg`` (B,) largest pairwise ray angle;
    ``covariance`` (B, 3, 3) first-order covariance for ``centroid_sigma_px`` (None if not
    asked); ``reasons`` maps a track index to why it was refused.
    """

    points: np.ndarray
    residuals: np.ndarray
    rms: np.ndarray
    ranges: np.ndarray
    n_rays: np.ndarray
    min_eigenvalue: np.ndarray
    condition_number: np.ndarray
    max_angle_deg: np.ndarray
    valid: np.ndarray
    covariance: np.ndarray | None = None
    centroid_sigma_px: float | None = None
    reasons: dict[int, str] = field(default_factory=dict)

    def std(self) -> np.ndarray:
        """Per-axis standard deviation (…, 3) from the covariance."""
        if self.covariance is None:
            raise LabglassError("no covariance: pass centroid_sigma_px and focal_px")
        return np.sqrt(np.clip(np.diagonal(self.covariance, axis1=-2, axis2=-1), 0, None))


# --------------------------------------------------------------------------------------------
# Small closed-form 3x3 helpers (vectorised over a leading batch axis)
# --------------------------------------------------------------------------------------------


def _sym3_eigvalsh(M: np.ndarray) -> np.ndarray:
    """Eigenvalues (ascending) of symmetric 3x3 matrices (…, 3, 3), trigonometric method."""
    a11, a22, a33 = M[..., 0, 0], M[..., 1, 1], M[..., 2, 2]
    a12, a13, a23 = M[..., 0, 1], M[..., 0, 2], M[..., 1, 2]
    q = (a11 + a22 + a33) / 3.0
    p1 = a12 * a12 + a13 * a13 + a23 * a23
    b11, b22, b33 = a11 - q, a22 - q, a33 - q
    p2 = b11 * b11 + b22 * b22 + b33 * b33 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv_p = np.where(p > 0, 1.0 / p, 0.0)
    c11, c22, c33 = b11 * inv_p, b22 * inv_p, b33 * inv_p
    c12, c13, c23 = a12 * inv_p, a13 * inv_p, a23 * inv_p
    det_c = (
        c11 * (c22 * c33 - c23 * c23)
        - c12 * (c12 * c33 - c23 * c13)
        + c13 * (c12 * c23 - c22 * c13)
    )
    r = np.clip(det_c / 2.0, -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    e_max = q + 2.0 * p * np.cos(phi)
    e_min = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    e_mid = 3.0 * q - e_max - e_min
    return np.stack([e_min, e_mid, e_max], axis=-1)


def _sym3_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve A x = b for symmetric 3x3 A (…, 3, 3), b (…, 3) via the adjugate."""
    a, b_, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
    d, e, f = A[..., 1, 1], A[..., 1, 2], A[..., 2, 2]
    c00 = d * f - e * e
    c01 = c * e - b_ * f
    c02 = b_ * e - c * d
    c11 = a * f - c * c
    c12 = b_ * c - a * e
    c22 = a * d - b_ * b_
    det = a * c00 + b_ * c01 + c * c02
    # singular systems (degenerate tracks, flagged by the caller) give inf/NaN, not a warning
    with np.errstate(invalid="ignore", divide="ignore"):
        inv_det = 1.0 / det
        x0 = (c00 * b[..., 0] + c01 * b[..., 1] + c02 * b[..., 2]) * inv_det
        x1 = (c01 * b[..., 0] + c11 * b[..., 1] + c12 * b[..., 2]) * inv_det
        x2 = (c02 * b[..., 0] + c12 * b[..., 1] + c22 * b[..., 2]) * inv_det
    return np.stack([x0, x1, x2], axis=-1)


def _sym3_inverse(A: np.ndarray) -> np.ndarray:
    eye = np.broadcast_to(np.eye(3), A.shape)
    return np.stack([_sym3_solve(A, eye[..., k]) for k in range(3)], axis=-1)


# --------------------------------------------------------------------------------------------
# Input normalisation
# --------------------------------------------------------------------------------------------


def _prepare(
    origins: np.ndarray,
    directions: np.ndarray,
    weights: np.ndarray | None,
    mask: np.ndarray | None,
    defer_norm: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool, bool]:
    """Shapes checked, padded slots zeroed, directions unit. With ``defer_norm`` and no mask,
    directions come back as given and the block solver normalises (and checks) them while they
    are in cache."""
    C = np.asarray(origins, dtype=np.float64)
    D = np.asarray(directions, dtype=np.float64)
    single = C.ndim == 2
    if single:
        C, D = C[None], D[None]
    if C.ndim != 3 or C.shape[-1] != 3 or D.shape != C.shape:
        raise LabglassError(
            f"origins and directions must both be (R, 3) or (B, R, 3); got "
            f"{np.shape(origins)} and {np.shape(directions)}"
        )
    B, R, _ = C.shape
    m = np.ones((B, R), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if single and m.ndim == 1:
        m = m[None]
    if m.shape != (B, R):
        raise LabglassError(f"mask must be ({B}, {R}) to match the rays, got {m.shape}")
    if weights is None:
        w = m.astype(np.float64)
    else:
        w = np.asarray(weights, dtype=np.float64)
        if single and w.ndim == 1:
            w = w[None]
        if w.shape != (B, R):
            raise LabglassError(f"weights must be ({B}, {R}) to match the rays, got {w.shape}")
        if np.any(w[m] < 0) or not np.all(np.isfinite(w[m])):
            raise LabglassError("ray weights must be finite and non-negative")
        w = np.where(m, w, 0.0)
    if defer_norm and mask is None and np.isfinite(np.einsum("brk->", C)):
        return C, D, w, m, single, False
    norms = np.sqrt(np.einsum("brk,brk->br", D, D))
    # One cheap global test; the per-ray search runs only when something is wrong.
    if np.isfinite(np.einsum("brk->", C)) and np.isfinite(norms).all() and norms.min() > 0:
        bad = None
    else:
        finite = np.isfinite(C).all(-1) & np.isfinite(norms) & (norms > 0)
        bad = m & ~finite
    if bad is not None and np.any(bad):
        # A non-finite ray is an input error, not a condition to be silently padded away.
        b, r = np.argwhere(bad)[0]
        raise DegenerateRaysError(
            f"ray {r} of track {b} has a non-finite origin/direction or a zero direction",
            tracks=sorted(set(np.nonzero(bad.any(1))[0].tolist())),
        )
    if mask is None and bad is None:
        return C, D / norms[..., None], w, m, single, True
    scale = np.divide(m, norms, out=np.zeros_like(norms), where=m & (norms > 0))
    D = D * scale[..., None]
    C = C * m[..., None] if bad is None else np.where(m[..., None], np.nan_to_num(C), 0.0)
    return C, D, w, m, single, True


def _max_pairwise_angle_deg(D: np.ndarray, m: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Largest angle between any two valid rays of each track, in degrees (exact: the minimum
    of the Gram matrix of unit directions; arccos keeps ~1e-8 rad precision, far below any
    degeneracy threshold in use)."""
    B = D.shape[0]
    out = np.ones(B)
    # Padded slots take a copy of the track's first valid ray: a duplicate never lowers the
    # minimum cosine, so one dense matmul per chunk needs no masking.
    if not m.all():
        first = np.argmax(m, axis=1)
        filler = D[np.arange(B), first]
        D = np.where(m[..., None], D, filler[:, None, :])
    for s in range(0, B, chunk):
        block = D[s : s + chunk]
        gram = np.matmul(block, block.transpose(0, 2, 1))
        out[s : s + chunk] = gram.reshape(len(block), -1).min(axis=1)
    return np.degrees(np.arccos(np.clip(out, -1.0, 1.0)))


# --------------------------------------------------------------------------------------------
# Least squares
# --------------------------------------------------------------------------------------------


_BLOCK = 1024


def _solve_block(
    C: np.ndarray,
    D: np.ndarray,
    w: np.ndarray,
    m: np.ndarray,
    sig_rad: float | None,
    normalise: bool = False,
    offset: int = 0,
) -> tuple[np.ndarray, ...]:
    """Least squares, conditioning and (optionally) covariance for one block of tracks.

    Works on contiguous per-component (B, R) arrays: elementwise passes over them vectorise
    far better than reductions over a trailing axis of length 3.
    """
    dx, dy, dz = (np.ascontiguousarray(D[..., k]) for k in range(3))
    if normalise:
        n = np.sqrt(dx * dx + dy * dy + dz * dz)
        if not (np.isfinite(n).all() and n.min() > 0):
            bad = ~np.isfinite(n) | (n <= 0)
            b, r = np.argwhere(bad)[0]
            raise DegenerateRaysError(
                f"ray {r} of track {offset + b} has a non-finite or zero direction",
                tracks=sorted((offset + np.nonzero(bad.any(1))[0]).tolist()),
            )
        dx, dy, dz = dx / n, dy / n, dz / n
        D = np.stack([dx, dy, dz], axis=-1)
    cx, cy, cz = (np.ascontiguousarray(C[..., k]) for k in range(3))
    wsum = w.sum(axis=1)
    safe = np.where(wsum > 0, wsum, 1.0)
    # Work relative to each track's weighted origin centroid: removes the cancellation that
    # large base-frame coordinates would otherwise cause, and makes Σ w_i (C_i - ref) vanish.
    ref = np.stack([(w * cx).sum(1), (w * cy).sum(1), (w * cz).sum(1)], axis=1) / safe[:, None]
    cx = cx - ref[:, 0:1]
    cy = cy - ref[:, 1:2]
    cz = cz - ref[:, 2:3]
    wdx, wdy, wdz = w * dx, w * dy, w * dz
    sxx, syy, szz = (wdx * dx).sum(1), (wdy * dy).sum(1), (wdz * dz).sum(1)
    sxy, sxz, syz = (wdx * dy).sum(1), (wdx * dz).sum(1), (wdy * dz).sum(1)
    A = np.empty((len(w), 3, 3))
    A[:, 0, 0], A[:, 1, 1], A[:, 2, 2] = wsum - sxx, wsum - syy, wsum - szz
    A[:, 0, 1] = A[:, 1, 0] = -sxy
    A[:, 0, 2] = A[:, 2, 0] = -sxz
    A[:, 1, 2] = A[:, 2, 1] = -syz
    proj = dx * cx + dy * cy + dz * cz  # d·(C - ref)
    # Σ w P (C - ref) = Σ w (C - ref) - Σ w d (d·(C - ref)); the first sum is zero by design.
    rhs = -np.stack([(wdx * proj).sum(1), (wdy * proj).sum(1), (wdz * proj).sum(1)], axis=1)
    M = A / safe[:, None, None]
    eig = _sym3_eigvalsh(M)
    lam_min = np.clip(eig[:, 0], 0.0, None)
    with np.errstate(invalid="ignore", divide="ignore"):
        cond = np.where(lam_min > 0, eig[:, 2] / lam_min, np.inf)
    max_angle = _max_pairwise_angle_deg(D, m)
    rel = _sym3_solve(A, rhs)
    # The perpendicular vector itself, not |p-C|² - range², which cancels catastrophically.
    ex = rel[:, 0:1] - cx
    ey = rel[:, 1:2] - cy
    ez = rel[:, 2:3] - cz
    ranges = ex * dx + ey * dy + ez * dz
    px, py, pz = ex - ranges * dx, ey - ranges * dy, ez - ranges * dz
    perp2 = px * px + py * py + pz * pz
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt((w * perp2).sum(axis=1) / wsum)
    residuals = np.where(m, np.sqrt(perp2), np.nan)
    ranges = np.where(m, ranges, np.nan)
    out: tuple[np.ndarray, ...] = (rel + ref, residuals, ranges, rms, lam_min, cond, max_angle)
    if sig_rad is not None:
        w2s = w * w * sig_rad**2 * np.where(m, ranges, 0.0) ** 2
        t = w2s.sum(axis=1)
        Bm = np.empty_like(A)
        Bm[:, 0, 0] = t - (w2s * dx * dx).sum(1)
        Bm[:, 1, 1] = t - (w2s * dy * dy).sum(1)
        Bm[:, 2, 2] = t - (w2s * dz * dz).sum(1)
        Bm[:, 0, 1] = Bm[:, 1, 0] = -(w2s * dx * dy).sum(1)
        Bm[:, 0, 2] = Bm[:, 2, 0] = -(w2s * dx * dz).sum(1)
        Bm[:, 1, 2] = Bm[:, 2, 1] = -(w2s * dy * dz).sum(1)
        Ainv = _sym3_inverse(A)
        out = out + (Ainv @ Bm @ Ainv,)
    return out


def triangulate_rays(
    origins: np.ndarray,
    directions: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    mask: np.ndarray | None = None,
    centroid_sigma_px: float | None = None,
    focal_px: float | None = None,
    min_eigenvalue: float = MIN_EIGENVALUE,
    min_angle_deg: float = MIN_ANGLE_DEG,
    on_degenerate: Literal["raise", "nan"] = "raise",
) -> Triangulation:
    """Closed-form least-squares point of each track's rays.

    ``origins``/``directions`` (R, 3) or (B, R, 3) (directions need not be unit); ``weights``
    and ``mask`` (B, R). With ``centroid_sigma_px`` (isotropic std of the 2D centroid in pixels)
    and ``focal_px`` the first-order covariance is returned: each ray's lateral error at the
    point is σ_px·range_i/f, so Cov = A⁻¹ (Σ w_i² σ_i² P_i) A⁻¹ with A = Σ w_i P_i.

    Degenerate tracks (fewer than 2 rays, λ_min(M) < ``min_eigenvalue`` or largest pairwise
    angle < ``min_angle_deg``) raise :class:`DegenerateRaysError`, or with
    ``on_degenerate="nan"`` come back with NaN points, ``valid=False`` and a reason.

    >>> import numpy as np
    >>> origins = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]])
    >>> directions = np.array([[0.0, 0.0, 1.0], [-0.2, 0.0, 1.0]])  # both pass (0, 0, 1)
    >>> triangulate_rays(origins, directions).points.round(6).tolist()
    [0.0, 0.0, 1.0]
    """
    if on_degenerate not in ("raise", "nan"):
        raise LabglassError(f"on_degenerate must be 'raise' or 'nan', got {on_degenerate!r}")
    if (centroid_sigma_px is None) != (focal_px is None):
        raise LabglassError("the covariance needs both centroid_sigma_px and focal_px")
    C, D, w, m, single, unit = _prepare(origins, directions, weights, mask, defer_norm=True)
    B, R, _ = C.shape
    want_cov = centroid_sigma_px is not None
    if want_cov and (centroid_sigma_px < 0 or focal_px <= 0):
        raise LabglassError("centroid_sigma_px must be >= 0 and focal_px > 0")
    sig_rad = 0.0 if not want_cov else centroid_sigma_px / focal_px
    points = np.empty((B, 3))
    residuals = np.empty((B, R))
    ranges = np.empty((B, R))
    rms = np.empty(B)
    lam_min = np.empty(B)
    cond = np.empty(B)
    max_angle = np.empty(B)
    cov = np.empty((B, 3, 3)) if want_cov else None
    # Blocks that fit in cache: the work is memory-bound, and (B, R, 3) temporaries of a
    # 100k-track batch would each be 65 MB.
    step = _BLOCK
    for s in range(0, B, step):
        sl = slice(s, s + step)
        out = _solve_block(C[sl], D[sl], w[sl], m[sl], sig_rad if want_cov else None, not unit, s)
        points[sl], residuals[sl], ranges[sl], rms[sl] = out[0], out[1], out[2], out[3]
        lam_min[sl], cond[sl], max_angle[sl] = out[4], out[5], out[6]
        if want_cov:
            cov[sl] = out[7]
    n_rays = m.sum(axis=1)

    valid = (n_rays >= 2) & (lam_min >= min_eigenvalue) & (max_angle >= min_angle_deg)
    valid &= np.isfinite(points).all(axis=1)
    reasons: dict[int, str] = {}
    for b in np.nonzero(~valid)[0].tolist():
        if n_rays[b] < 2:
            reasons[b] = f"{int(n_rays[b])} ray(s); at least 2 are needed"
        elif max_angle[b] < min_angle_deg:
            reasons[b] = (
                f"rays are near-parallel: largest pairwise angle {max_angle[b]:.4g} deg "
                f"< {min_angle_deg:g} deg"
            )
        else:
            reasons[b] = (
                f"ill-conditioned: smallest eigenvalue {lam_min[b]:.3g} of the normalised "
                f"normal matrix < {min_eigenvalue:g}"
            )
    if reasons and on_degenerate == "raise":
        first = next(iter(reasons))
        where = "" if single else f"track {first}: "
        more = "" if len(reasons) == 1 else f" (and {len(reasons) - 1} more degenerate tracks)"
        raise DegenerateRaysError(f"{where}{reasons[first]}{more}", tracks=list(reasons))
    points[~valid] = np.nan

    if cov is not None:
        cov[~valid] = np.nan

    res = Triangulation(
        points=points,
        residuals=residuals,
        rms=rms,
        ranges=ranges,
        n_rays=n_rays,
        min_eigenvalue=lam_min,
        condition_number=cond,
        max_angle_deg=max_angle,
        valid=valid,
        covariance=cov,
        centroid_sigma_px=centroid_sigma_px,
        reasons=reasons,
    )
    return _squeeze(res) if single else res


def _squeeze(res: Triangulation) -> Triangulation:
    return Triangulation(
        points=res.points[0],
        residuals=res.residuals[0],
        rms=res.rms[0],
        ranges=res.ranges[0],
        n_rays=res.n_rays[0],
        min_eigenvalue=res.min_eigenvalue[0],
        condition_number=res.condition_number[0],
        max_angle_deg=res.max_angle_deg[0],
        valid=res.valid[0],
        covariance=None if res.covariance is None else res.covariance[0],
        centroid_sigma_px=res.centroid_sigma_px,
        reasons={0: res.reasons[0]} if 0 in res.reasons else {},
    )


def point_ray_distances(
    point: np.ndarray, origins: np.ndarray, directions: np.ndarray
) -> np.ndarray:
    """Perpendicular distance of ``point`` (…, 3) from rays (…, R, 3) (directions any length)."""
    D = np.asarray(directions, dtype=np.float64)
    D = D / np.linalg.norm(D, axis=-1, keepdims=True)
    diff = np.asarray(point, dtype=np.float64)[..., None, :] - np.asarray(origins, dtype=np.float64)
    along = np.einsum("...k,...k->...", diff, D)
    return np.sqrt(np.clip(np.einsum("...k,...k->...", diff, diff) - along**2, 0.0, None))


def reprojection_errors(
    point: np.ndarray,
    uv: np.ndarray,
    K: np.ndarray,
    T_base_cam: np.ndarray,
) -> np.ndarray:
    """Pixel distance (R,) between each observed (undistorted) ``uv`` (R, 2) and the projection
    of ``point`` (3,) through the matching pose in ``T_base_cam`` (R, 4, 4)."""
    T = np.asarray(T_base_cam, dtype=np.float64)
    R_ = T[:, :3, :3]
    t = T[:, :3, 3]
    pc = np.einsum("rji,rj->ri", R_, np.asarray(point, dtype=np.float64)[None] - t)
    K = np.asarray(K, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 1] * pc[:, 1] / pc[:, 2] + K[0, 2]
        v = K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]
    return np.hypot(u - uv[:, 0], v - uv[:, 1])


def two_ray_midpoints(
    C1: np.ndarray, d1: np.ndarray, C2: np.ndarray, d2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Midpoints (…, 3) of the common perpendicular of ray pairs, and sin² of their angle
    (0 for parallel pairs, whose midpoint is NaN)."""
    d1 = d1 / np.linalg.norm(d1, axis=-1, keepdims=True)
    d2 = d2 / np.linalg.norm(d2, axis=-1, keepdims=True)
    w0 = C1 - C2
    b = np.einsum("...k,...k->...", d1, d2)
    dd = np.einsum("...k,...k->...", d1, w0)
    e = np.einsum("...k,...k->...", d2, w0)
    denom = 1.0 - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        s = (b * e - dd) / denom
        t = (e - b * dd) / denom
    mid = 0.5 * ((C1 + s[..., None] * d1) + (C2 + t[..., None] * d2))
    mid[denom <= 1e-12] = np.nan
    return mid, np.clip(denom, 0.0, 1.0)


# --------------------------------------------------------------------------------------------
# Robust variants
# --------------------------------------------------------------------------------------------


@dataclass
class RobustTriangulation:
    """A robust estimate: the least-squares result on the inliers, plus the inlier mask
    (B, R) (or (R,) for one track) and the method used."""

    result: Triangulation
    inliers: np.ndarray
    method: str

    @property
    def points(self) -> np.ndarray:
        return self.result.points


def triangulate_rays_irls(
    origins: np.ndarray,
    directions: np.ndarray,
    *,
    mask: np.ndarray | None = None,
    scale_m: float = 0.01,
    loss: Literal["cauchy", "huber", "tukey"] = "cauchy",
    iterations: int = 20,
    inlier_threshold_m: float | None = None,
    on_degenerate: Literal["raise", "nan"] = "nan",
    **kwargs,
) -> RobustTriangulation:
    """Iteratively reweighted least squares on the perpendicular residuals, batched.

    Starts from plain least squares, so it copes with moderate outlier fractions or moderate
    outliers; for many gross outliers use :func:`triangulate_rays_ransac`. Inliers are the rays
    within ``inlier_threshold_m`` (default 3·scale) of the final point.
    """
    C, D, w0, m, single, _ = _prepare(origins, directions, None, mask)
    res = triangulate_rays(C, D, mask=m, on_degenerate="nan", min_angle_deg=0.0)
    for _ in range(iterations):
        pts = np.where(res.valid[:, None], res.points, 0.0)
        r = point_ray_distances(pts, C, D) / scale_m
        if loss == "cauchy":
            w = 1.0 / (1.0 + r * r)
        elif loss == "huber":
            w = np.where(r <= 1.0, 1.0, 1.0 / np.maximum(r, 1e-12))
        elif loss == "tukey":
            w = np.where(r < 4.685, (1 - (r / 4.685) ** 2) ** 2, 0.0)
        else:
            raise LabglassError(f"unknown IRLS loss {loss!r}")
        w = np.where(m, w, 0.0)
        new = triangulate_rays(C, D, w, mask=m, on_degenerate="nan", min_angle_deg=0.0)
        keep = new.valid
        step = np.where(keep, np.linalg.norm(np.nan_to_num(new.points - res.points), axis=1), 0)
        res = new
        if float(np.max(step, initial=0.0)) < 1e-9:
            break
    thr = 3.0 * scale_m if inlier_threshold_m is None else inlier_threshold_m
    pts = np.where(res.valid[:, None], res.points, 0.0)
    inl = m & (point_ray_distances(pts, C, D) <= thr) & res.valid[:, None]
    final = triangulate_rays(C, D, mask=inl, on_degenerate=on_degenerate, **kwargs)
    return _robust_out(final, inl, "irls", single)


def _robust_out(
    res: Triangulation, inl: np.ndarray, method: str, single: bool
) -> RobustTriangulation:
    if single:
        return RobustTriangulation(_squeeze(res), inl[0], method)
    return RobustTriangulation(res, inl, method)


def triangulate_rays_ransac(
    origins: np.ndarray,
    directions: np.ndarray,
    *,
    mask: np.ndarray | None = None,
    threshold_m: float = 0.02,
    max_hypotheses: int = 500,
    min_inliers: int = 2,
    min_pair_angle_deg: float = 0.2,
    seed: int = 0,
    on_degenerate: Literal["raise", "nan"] = "raise",
    **kwargs,
) -> RobustTriangulation:
    """RANSAC over rays: two-ray hypotheses (every pair when there are at most
    ``max_hypotheses``, else a seeded random sample), MSAC scoring with truncated squared
    perpendicular distance, then least squares on the consensus set, re-evaluated until stable.
    Survives far more than 30 % gross outliers as long as the inliers form the largest
    consistent set.
    """
    C, D, _, m, single, _ = _prepare(origins, directions, None, mask)
    B, R, _ = C.shape
    rng = np.random.default_rng(seed)
    inliers = np.zeros((B, R), dtype=bool)
    min_den = np.sin(np.radians(min_pair_angle_deg)) ** 2
    for b in range(B):
        idx = np.nonzero(m[b])[0]
        n = idx.size
        if n < 2:
            continue
        pairs = np.array(np.triu_indices(n, k=1)).T
        if len(pairs) > max_hypotheses:
            pairs = pairs[rng.choice(len(pairs), size=max_hypotheses, replace=False)]
        i, j = idx[pairs[:, 0]], idx[pairs[:, 1]]
        mids, den = two_ray_midpoints(C[b, i], D[b, i], C[b, j], D[b, j])
        ok = den >= min_den
        if not np.any(ok):
            continue
        mids = mids[ok]
        dist = point_ray_distances(mids, C[b, idx][None], D[b, idx][None])
        # Rays must see the point in front of the camera to vote for it.
        ahead = np.einsum("hrk,rk->hr", mids[:, None, :] - C[b, idx][None], D[b, idx]) > 0
        cost = np.where(ahead, np.minimum(dist, threshold_m) ** 2, threshold_m**2).sum(axis=1)
        best = int(np.argmin(cost))
        inl = (dist[best] <= threshold_m) & ahead[best]
        for _ in range(10):
            if inl.sum() < 2:
                break
            res = triangulate_rays(C[b, idx][inl], D[b, idx][inl], on_degenerate="nan", **kwargs)
            if not res.valid:
                break
            d_all = point_ray_distances(res.points, C[b, idx], D[b, idx])
            new = d_all <= threshold_m
            if np.array_equal(new, inl):
                break
            inl = new
        if inl.sum() >= min_inliers:
            inliers[b, idx[inl]] = True
    final = triangulate_rays(C, D, mask=inliers, on_degenerate="nan", **kwargs)
    if on_degenerate == "raise" and not np.all(final.valid):
        bad = np.nonzero(~final.valid)[0]
        why = final.reasons.get(int(bad[0]), "no consensus set")
        where = "" if single else f"track {int(bad[0])}: "
        raise DegenerateRaysError(
            f"{where}RANSAC found no valid consensus: {why}", tracks=bad.tolist()
        )
    return _robust_out(final, inliers, "ransac", single)


def triangulate_rays_robust(
    origins: np.ndarray,
    directions: np.ndarray,
    *,
    method: Literal["ransac", "irls"] = "ransac",
    **kwargs,
) -> RobustTriangulation:
    """Robust triangulation by ``method`` (see :func:`triangulate_rays_ransac` / ``_irls``)."""
    if method == "ransac":
        return triangulate_rays_ransac(origins, directions, **kwargs)
    if method == "irls":
        return triangulate_rays_irls(origins, directions, **kwargs)
    raise LabglassError(f"unknown robust method {method!r}; expected 'ransac' or 'irls'")
