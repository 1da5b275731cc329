"""Boundary F speed: the project's paths against the whole-image cv2.dilate peer, one run.

    python benchmarks/bench_bf.py [--pairs 300] [--repeats 7]

Pairs are bench_metrics.py's glassware-like silhouettes at 640x480 (ellipses, thin rotated
rods, flasks) and a perturbed copy (shift, dilate or erode). Variants, interleaved, median of
``--repeats``:

* masks + boxes: full-size bool masks with their boxes known (what an evaluation has: the
  boxes are pycocotools ``toBbox`` of the RLEs, computed before the clock starts), only the
  window read: ``boundary_f_scores_boxed``;
* boundary_f_score: the simple entry point, which scans both masks for their box;
* whole image, cv2.dilate: the peer, seg2bmap on the whole image and both boundaries dilated;
* from RLEs: what ``match_regions`` does per image (one toBbox, window-only decoding) against
  pycocotools ``decode`` of both masks followed by the peer, and against the peer alone (its
  masks decoded for free: the strictest comparison, as evaluation starts from RLEs).

Values must be identical (exact floats) to the peer's; the script exits non-zero otherwise.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_metrics import H, W, bf_full_image, perturb, random_shape  # noqa: E402

from labglass_is.metrics.boundary import (  # noqa: E402
    boundary_f_score,
    boundary_f_scores_boxed,
)
from labglass_is.metrics.matching import pairs_boundary_scores  # noqa: E402


def load() -> str:
    with open("/proc/loadavg") as fh:
        return " ".join(fh.read().split()[:3])


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--pairs", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"load average at start: {load()}  (cpus: {os.cpu_count()})")
    rng = np.random.default_rng(args.seed)
    gts = [random_shape(rng) for _ in range(args.pairs)]
    preds = [perturb(g, rng) for g in gts]
    rles = [
        (
            mask_utils.encode(np.asfortranarray(p.astype(np.uint8))),
            mask_utils.encode(np.asfortranarray(g.astype(np.uint8))),
        )
        for p, g in zip(preds, gts)
    ]
    boxes = mask_utils.toBbox([r for pair in rles for r in pair]).tolist()
    pred_boxes, gt_boxes = boxes[0::2], boxes[1::2]

    def peer_from_rle() -> list[tuple[float, float, float]]:
        out = []
        for pr, gr in rles:
            p = mask_utils.decode(pr).astype(bool)
            g = mask_utils.decode(gr).astype(bool)
            out.append(bf_full_image(p, g, 2.0, "cv2"))
        return out

    variants: dict[str, Callable[[], list]] = {
        "masks + boxes (boundary_f_scores_boxed)": lambda: [
            tuple(v[0]) for v in boundary_f_scores_boxed(preds, gts, pred_boxes, gt_boxes)
        ],
        "boundary_f_score (scans for the box)": lambda: [
            tuple(boundary_f_score(p, g, 2.0)) for p, g in zip(preds, gts)
        ],
        "whole image, cv2.dilate (peer)": lambda: [
            bf_full_image(p, g, 2.0, "cv2") for p, g in zip(preds, gts)
        ],
        "from RLEs (pairs_boundary_scores)": lambda: [
            tuple(v[0]) for v in pairs_boundary_scores(rles, (2.0,))
        ],
        "from RLEs: decode + whole-image peer": peer_from_rle,
    }
    times: dict[str, list[float]] = {k: [] for k in variants}
    values: dict[str, list] = {}
    for _ in range(args.repeats):
        for name, fn in variants.items():
            t0 = time.perf_counter()
            values[name] = fn()
            times[name].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    ref = values["whole image, cv2.dilate (peer)"]
    print(
        f"\nBoundary F, {args.pairs} pairs at {W}x{H}, tolerance 2 px, median of {args.repeats} "
        f"(mean F {np.mean([v[0] for v in ref]):.4f})"
    )
    peer = med["whole image, cv2.dilate (peer)"]
    peer_rle = med["from RLEs: decode + whole-image peer"]
    ok = True
    for name, t in med.items():
        base = peer_rle if name.startswith("from RLEs") else peer
        same = values[name] == ref
        ok &= same
        print(
            f"  {name:42s} {1000 * t:8.1f} ms  {1e6 * t / args.pairs:7.1f} us/pair  "
            f"{base / t:6.1f}x  identical: {same}"
        )
    print(
        f"\nfast (masks + boxes) vs whole-image cv2.dilate: "
        f"{peer / med['masks + boxes (boundary_f_scores_boxed)']:.1f}x; "
        f"from RLEs vs decode + peer: {peer_rle / med['from RLEs (pairs_boundary_scores)']:.1f}x; "
        f"from RLEs vs the peer on masks already decoded: "
        f"{peer / med['from RLEs (pairs_boundary_scores)']:.1f}x"
    )
    print(f"load average at end: {load()}")
    if not ok:
        print("values differ from the whole-image implementation", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
