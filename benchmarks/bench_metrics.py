"""Speed of the metrics, with ratios against the natural baselines measured in the same run.

1. Boundary F over N instance pairs at 640x480 (default 2,000): the project's cropped,
   OpenCV-dilated implementation against two full-image implementations of the same definition
   (DAVIS seg2bmap over the whole image, then the whole boundary maps dilated with the disk):
   (a) scipy.ndimage.binary_dilation, what DAVIS' skimage call does; (b) cv2.dilate, the same
   primitive as ours, to isolate the gain of cropping. Values must be identical (exact floats).
2. ``labglass eval`` (a fresh process, imports included) on a synthetic 700-image,
   ~1,200-instance split in the glassware taxonomy, generated here; plus ``evaluate()`` in-process.

Run: python benchmarks/bench_metrics.py [--pairs 2000] [--images 700] [--instances 1200]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from labglass_is import masks as mask_ops  # noqa: E402
from labglass_is.metrics.boundary import boundary_f_score, boundary_map, disk_kernel  # noqa: E402
from labglass_is.taxonomy import default_taxonomy  # noqa: E402

H, W = 480, 640


def random_shape(rng: np.random.Generator) -> np.ndarray:
    """A glassware-like silhouette: an ellipse, a rotated bar (rod) or a flask (disk + neck)."""
    m = np.zeros((H, W), np.uint8)
    cx, cy = int(rng.integers(40, W - 40)), int(rng.integers(40, H - 40))
    kind = rng.integers(3)
    if kind == 0:
        axes = (int(rng.integers(8, 90)), int(rng.integers(8, 90)))
        cv2.ellipse(m, (cx, cy), axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    elif kind == 1:
        length, width = float(rng.uniform(60, 300)), float(rng.uniform(2, 10))
        box = cv2.boxPoints(((cx, cy), (length, width), float(rng.uniform(0, 180))))
        cv2.fillPoly(m, [np.round(box).astype(np.int32)], 1)
    else:
        r = int(rng.integers(20, 70))
        cv2.circle(m, (cx, cy), r, 1, -1)
        cv2.rectangle(m, (cx - r // 4, cy - 2 * r), (cx + r // 4, cy), 1, -1)
    return m.astype(bool)


def perturb(m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    dx, dy = (int(v) for v in rng.integers(-3, 4, 2))
    out = np.roll(m, (dy, dx), axis=(0, 1))
    k = int(rng.integers(0, 3))
    if k:
        op = cv2.dilate if rng.random() < 0.5 else cv2.erode
        out = op(out.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=k).astype(bool)
    return out


def bf_full_image(pred: np.ndarray, gt: np.ndarray, radius: float, dilate: str):
    """The definition over the whole image, no cropping (DAVIS db_eval_boundary's structure)."""
    bp = boundary_map(pred)
    bg = boundary_map(gt)
    k = disk_kernel(radius)
    if dilate == "scipy":
        pd = ndimage.binary_dilation(bp, structure=k.astype(bool))
        gd = ndimage.binary_dilation(bg, structure=k.astype(bool))
    else:
        pd = cv2.dilate(bp.view(np.uint8), k).astype(bool)
        gd = cv2.dilate(bg.view(np.uint8), k).astype(bool)
    n_p, n_g = int(bp.sum()), int(bg.sum())
    if n_p == 0 and n_g == 0:
        return 1.0, 1.0, 1.0
    if n_p == 0:
        return 0.0, 1.0, 0.0
    if n_g == 0:
        return 0.0, 0.0, 1.0
    p = int((bp & gd).sum()) / float(n_p)
    r = int((bg & pd).sum()) / float(n_g)
    f = 0.0 if p + r == 0 else 2 * p * r / (p + r)
    return f, p, r


def bench_bf(n_pairs: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    pairs = []
    for _ in range(n_pairs):
        gt = random_shape(rng)
        pairs.append((perturb(gt, rng), gt))
    t0 = time.perf_counter()
    fast = [tuple(boundary_f_score(p, g, 2.0)) for p, g in pairs]
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    full_cv = [bf_full_image(p, g, 2.0, "cv2") for p, g in pairs]
    t_cv = time.perf_counter() - t0
    t0 = time.perf_counter()
    full_sp = [bf_full_image(p, g, 2.0, "scipy") for p, g in pairs]
    t_sp = time.perf_counter() - t0
    return {
        "pairs": n_pairs,
        "fast_s": t_fast,
        "full_cv2_s": t_cv,
        "full_scipy_s": t_sp,
        "identical_vs_cv2": fast == full_cv,
        "identical_vs_scipy": fast == full_sp,
        "ratio_vs_cv2": t_cv / t_fast,
        "ratio_vs_scipy": t_sp / t_fast,
        "mean_f": float(np.mean([v[0] for v in fast])),
    }


def polygon_of(m: np.ndarray) -> list[list[float]]:
    res = mask_ops.mask_to_polygons(m)
    return [mask_ops.polygon_to_coco(p) for p in res.polygons]


def make_split(n_images: int, n_instances: int, seed: int = 1) -> tuple[dict, list[dict]]:
    """A synthetic split: GT polygons in the 21 glassware classes; predictions: most GT found
    (perturbed), some missed, some false positives, scores in (0, 1)."""
    rng = np.random.default_rng(seed)
    tax = default_taxonomy()
    per_image = rng.multinomial(n_instances, np.ones(n_images) / n_images)
    images, anns, results = [], [], []
    ann_id = 1
    for i, k in enumerate(per_image, start=1):
        images.append({"id": i, "file_name": f"{i:05d}.png", "width": W, "height": H})
        for _ in range(int(k)):
            gt = random_shape(rng)
            cat = int(rng.choice(tax.ids))
            seg = polygon_of(gt)
            if not seg:
                continue
            rle = mask_ops.polygons_to_rle([np.reshape(s, (-1, 2)) for s in seg], H, W)
            anns.append(
                {
                    "id": ann_id,
                    "image_id": i,
                    "category_id": cat,
                    "segmentation": seg,
                    "area": float(mask_ops.rle_area(rle)),
                    "bbox": mask_ops.rle_bbox(rle),
                    "iscrowd": 0,
                }
            )
            ann_id += 1
            if rng.random() < 0.85:
                pm = perturb(mask_ops.rle_to_mask(rle).astype(bool), rng)
                results.append(
                    {
                        "image_id": i,
                        "category_id": cat,
                        "segmentation": mask_ops.mask_to_rle(pm),
                        "score": float(rng.uniform(0.2, 1.0)),
                    }
                )
        if rng.random() < 0.15:
            results.append(
                {
                    "image_id": i,
                    "category_id": int(rng.choice(tax.ids)),
                    "segmentation": mask_ops.mask_to_rle(random_shape(rng)),
                    "score": float(rng.uniform(0.0, 0.6)),
                }
            )
    gt_doc = {"images": images, "annotations": anns, "categories": tax.to_coco()}
    return gt_doc, results


def bench_eval(n_images: int, n_instances: int) -> dict:
    from labglass_is.metrics import evaluate

    gt_doc, results = make_split(n_images, n_instances)
    with tempfile.TemporaryDirectory() as tmp:
        gt_p = Path(tmp) / "gt.json"
        res_p = Path(tmp) / "res.json"
        gt_p.write_text(json.dumps(gt_doc))
        res_p.write_text(json.dumps(results))
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        cmd = [sys.executable, "-m", "labglass_is", "eval", "--gt", str(gt_p), "--pred", str(res_p)]
        cmd += ["--json", str(Path(tmp) / "out.json")]
        # CPU seconds next to wall seconds: on a shared machine the wall clock mostly measures
        # the other tenants, the CPU time of the process is what the evaluation itself costs
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
        t_cli = time.perf_counter() - t0
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_cli = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
        if proc.returncode != 0:
            raise SystemExit(f"labglass eval failed: {proc.stderr}")
        t0, c0 = time.perf_counter(), time.process_time()
        rep = evaluate(gt_p, res_p)
        t_lib, cpu_lib = time.perf_counter() - t0, time.process_time() - c0
    return {
        "images": n_images,
        "gt_instances": len(gt_doc["annotations"]),
        "predictions": len(results),
        "cli_s": t_cli,
        "cli_cpu_s": cpu_cli,
        "evaluate_s": t_lib,
        "evaluate_cpu_s": cpu_lib,
        "table": proc.stdout.strip(),
        "headline": rep.headline().to_dict(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=2000)
    ap.add_argument("--images", type=int, default=700)
    ap.add_argument("--instances", type=int, default=1200)
    args = ap.parse_args()
    load = open("/proc/loadavg").read().split()[:3] if os.path.exists("/proc/loadavg") else []
    print(f"load average at start: {' '.join(load)}  (cpus: {os.cpu_count()})")
    bf = bench_bf(args.pairs) if args.pairs > 0 else None
    if bf is not None:
        _print_bf(bf)
    ev = bench_eval(args.images, args.instances)
    _print_eval(ev)
    load = open("/proc/loadavg").read().split()[:3] if os.path.exists("/proc/loadavg") else []
    print(f"\nload average at end: {' '.join(load)}")
    if bf is not None and not (bf["identical_vs_cv2"] and bf["identical_vs_scipy"]):
        raise SystemExit("values differ from the full-image implementation")


def _print_bf(bf: dict) -> None:
    print(
        f"\nBoundary F, {bf['pairs']} pairs at {W}x{H}, tolerance 2 px (mean F {bf['mean_f']:.4f})"
    )
    print(
        f"  cropped (labglass_is)        {bf['fast_s']:8.3f} s  "
        f"{1000 * bf['fast_s'] / bf['pairs']:7.3f} ms/pair"
    )
    print(
        f"  full image, cv2.dilate       {bf['full_cv2_s']:8.3f} s  "
        f"ratio {bf['ratio_vs_cv2']:6.1f}x  identical values: {bf['identical_vs_cv2']}"
    )
    print(
        f"  full image, scipy (DAVIS)    {bf['full_scipy_s']:8.3f} s  "
        f"ratio {bf['ratio_vs_scipy']:6.1f}x  identical values: {bf['identical_vs_scipy']}"
    )


def _print_eval(ev: dict) -> None:
    print(
        f"\nlabglass eval: {ev['images']} images, {ev['gt_instances']} GT instances, "
        f"{ev['predictions']} predictions"
    )
    print(
        f"  CLI (fresh process, imports included) {ev['cli_s']:6.2f} s wall, "
        f"{ev['cli_cpu_s']:6.2f} s CPU  (target < 5 s)"
    )
    print(
        f"  evaluate() in-process                 {ev['evaluate_s']:6.2f} s wall, "
        f"{ev['evaluate_cpu_s']:6.2f} s CPU"
    )
    print("  " + ev["table"].replace("\n", "\n  "))


if __name__ == "__main__":
    main()
