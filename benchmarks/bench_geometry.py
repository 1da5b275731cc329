"""Benchmark: batched closed-form triangulation of 100,000 tracks of 27 rays.

Baselines measured in the same run: a per-track Python loop solving the same 3x3 normal
equations with ``np.linalg.solve`` (the straightforward implementation), and the authors'
``scipy.optimize.minimize(L-BFGS-B)`` of Σ‖(p−C)×d‖² from the mean origin (docs/authors_code.md §5),
both on a subset and scaled per track. Usage: ``python benchmarks/bench_geometry.py [--tracks N]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from labglass_is.geometry.triangulation import triangulate_rays  # noqa: E402


def make_tracks(n: int, rays: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points on a table seen from a 3x3x3 +-1 cm grid around a camera 0.6 m away, jittered
    per track, with 0.5 px-equivalent ray noise."""
    rng = np.random.default_rng(seed)
    P = rng.uniform([0.35, -0.2, 0.0], [0.75, 0.2, 0.25], (n, 3))
    grid = np.stack(np.meshgrid(*([np.array([-0.01, 0.0, 0.01])] * 3), indexing="ij"), -1)
    grid = grid.reshape(-1, 3)[:rays]
    eye = P + np.array([-0.45, 0.0, 0.4])
    C = eye[:, None, :] + grid[None] + rng.normal(0, 0.002, (n, rays, 3))
    D = P[:, None, :] - C
    D /= np.linalg.norm(D, axis=2, keepdims=True)
    D += rng.normal(0, 0.5 / 604.0, D.shape)
    return P, C, D


def loop_solve(C: np.ndarray, D: np.ndarray) -> np.ndarray:
    out = np.empty((len(C), 3))
    eye = np.eye(3)
    for b in range(len(C)):
        A = np.zeros((3, 3))
        rhs = np.zeros(3)
        for c, d in zip(C[b], D[b]):
            d = d / np.linalg.norm(d)
            Pm = eye - np.outer(d, d)
            A += Pm
            rhs += Pm @ c
        out[b] = np.linalg.solve(A, rhs)
    return out


def authors_lbfgs(C: np.ndarray, D: np.ndarray) -> np.ndarray:
    from scipy.optimize import minimize

    out = np.empty((len(C), 3))
    for b in range(len(C)):
        c, d = C[b], D[b]
        nn = np.sum(d * d, axis=1)

        def f(p, c=c, d=d, nn=nn):
            return float(np.sum(np.sum(np.cross(p - c, d) ** 2, axis=1) / nn))

        out[b] = minimize(f, c.mean(axis=0), method="L-BFGS-B").x
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tracks", type=int, default=100_000)
    ap.add_argument("--rays", type=int, default=27)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    P, C, D = make_tracks(args.tracks, args.rays)
    triangulate_rays(C[:1000], D[:1000])  # warm-up
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        res = triangulate_rays(C, D)
        times.append(time.perf_counter() - t0)
    t_cov = []
    for _ in range(max(args.repeats // 2, 1)):
        t0 = time.perf_counter()
        triangulate_rays(C, D, centroid_sigma_px=0.5, focal_px=604.0)
        t_cov.append(time.perf_counter() - t0)
    err = np.linalg.norm(res.points - P, axis=1)

    n_loop = min(2000, args.tracks)
    t0 = time.perf_counter()
    ref = loop_solve(C[:n_loop], D[:n_loop])
    t_loop = (time.perf_counter() - t0) / n_loop * args.tracks
    n_lb = min(200, args.tracks)
    t0 = time.perf_counter()
    lb = authors_lbfgs(C[:n_lb], D[:n_lb])
    t_lb = (time.perf_counter() - t0) / n_lb * args.tracks

    ours = float(np.median(times))
    print(
        f"machine: {platform.processor() or platform.machine()}, numpy {np.__version__}, "
        f"load average {open('/proc/loadavg').read().split()[:3]}"
    )
    print(f"tracks {args.tracks} x rays {args.rays}")
    print(
        f"batched closed form: median {ours:.3f} s over {args.repeats} runs "
        f"(min {min(times):.3f}, max {max(times):.3f}); with covariance {np.median(t_cov):.3f} s"
    )
    print(f"  -> {args.tracks / ours / 1e6:.2f} M tracks/s; under 1 s: {ours < 1.0}")
    print(
        f"per-track np.linalg.solve loop: {t_loop:.1f} s (scaled from {n_loop} tracks); "
        f"speed-up {t_loop / ours:.0f}x; max |diff| {np.abs(ref - res.points[:n_loop]).max():.2e} m"
    )
    print(
        f"authors' L-BFGS-B: {t_lb:.1f} s (scaled from {n_lb} tracks); speed-up "
        f"{t_lb / ours:.0f}x; max |diff| {np.abs(lb - res.points[:n_lb]).max():.2e} m"
    )
    print(
        f"accuracy vs truth (0.5 px-equivalent noise, ±1 cm grid): median "
        f"{np.median(err) * 1000:.1f} mm; min eigenvalue median "
        f"{np.median(res.min_eigenvalue):.2e}; "
        f"max angle median {np.median(res.max_angle_deg):.2f} deg"
    )


if __name__ == "__main__":
    main()
