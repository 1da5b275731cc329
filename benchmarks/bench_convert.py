"""Conversion benchmark: 3,485 LabelMe files (640x480, 1-3 instances) -> COCO and -> YOLO-seg.

Generates the input in a temporary folder (not timed), then times ``labglass_is.conversion.convert``
end to end (read, map, sanitize, write) for both targets, against two baselines measured in the
same run: the I/O floor (just ``json.load`` of every file) and the way labelme's own
``labelme2coco`` example works (PIL rasterisation of every shape, then pycocotools encoding for
area and bbox). Target: under 10 s per conversion on the project machine.

    python benchmarks/bench_convert.py [--n 3485] [--seed 0] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def make_labelme_set(root: Path, n: int, seed: int) -> int:
    """Write ``n`` LabelMe JSONs + JPEGs (640x480); returns the number of instances."""
    from labglass_is.taxonomy import default_taxonomy

    names = default_taxonomy().names
    rng = np.random.default_rng(seed)
    base = (rng.random((480, 640, 3)) * 40 + 100).astype(np.uint8)
    total = 0
    for k in range(n):
        img = base.copy()
        img[:, :, k % 3] = (k * 7) % 255  # every image different, all cheap to encode
        cv2.imwrite(str(root / f"frame_{k:05d}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 70])
        shapes = []
        for j in range(int(rng.integers(1, 4))):
            cx, cy = rng.uniform(80, 560), rng.uniform(80, 400)
            rx, ry = rng.uniform(10, 70), rng.uniform(20, 80)
            nv = int(rng.integers(20, 60))
            t = np.linspace(0, 2 * math.pi, nv, endpoint=False)
            pts = np.stack([cx + rx * np.cos(t), cy + ry * np.sin(t)], 1)
            pts += rng.normal(0, 0.8, pts.shape)
            label = names[int(rng.integers(0, len(names)))]
            group = j if rng.random() < 0.1 else None
            shapes.append(
                {
                    "label": label,
                    "points": np.round(pts, 2).tolist(),
                    "group_id": group,
                    "shape_type": "polygon",
                    "flags": {},
                }
            )
            if group is not None:  # a second part of the same instance
                shapes.append(
                    {
                        "label": label,
                        "points": np.round(pts + [0, 90], 2).tolist(),
                        "group_id": group,
                        "shape_type": "polygon",
                        "flags": {},
                    }
                )
            total += 1
        doc = {
            "version": "5.4.1",
            "flags": {},
            "shapes": shapes,
            "imagePath": f"frame_{k:05d}.jpg",
            "imageData": None,
            "imageHeight": 480,
            "imageWidth": 640,
        }
        (root / f"frame_{k:05d}.json").write_text(json.dumps(doc))
    return total


def baseline_io(root: Path) -> float:
    t0 = time.perf_counter()
    for p in sorted(root.glob("*.json")):
        json.loads(p.read_text())
    return time.perf_counter() - t0


def baseline_labelme2coco(root: Path, out: Path) -> float:
    """The labelme example's recipe: PIL mask per (label, group), pycocotools area/bbox."""
    from PIL import Image as PILImage
    from PIL import ImageDraw
    from pycocotools import mask as mask_utils

    t0 = time.perf_counter()
    anns = []
    images = []
    for i, p in enumerate(sorted(root.glob("*.json"))):
        doc = json.loads(p.read_text())
        h, w = doc["imageHeight"], doc["imageWidth"]
        images.append({"id": i, "file_name": doc["imagePath"], "height": h, "width": w})
        groups: dict = {}
        for k, s in enumerate(doc["shapes"]):
            key = (s["label"], s["group_id"] if s["group_id"] is not None else f"u{k}")
            groups.setdefault(key, []).append(s["points"])
        for (label, _), parts in groups.items():
            im = PILImage.new("L", (w, h), 0)
            draw = ImageDraw.Draw(im)
            for pts in parts:
                draw.polygon([tuple(q) for q in pts], outline=1, fill=1)
            m = np.asfortranarray(np.array(im, dtype=np.uint8))
            rle = mask_utils.encode(m)
            anns.append(
                {
                    "id": len(anns),
                    "image_id": i,
                    "category_id": label,
                    "segmentation": [sum(pts, []) for pts in parts],
                    "area": float(mask_utils.area(rle)),
                    "bbox": mask_utils.toBbox(rle).tolist(),
                    "iscrowd": 0,
                }
            )
    out.write_text(json.dumps({"images": images, "annotations": anns}))
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3485)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, help="generate here and keep it (default: temp dir)")
    args = ap.parse_args()

    from labglass_is.conversion import convert
    from labglass_is.io.options import YoloSegWriteOptions

    tmp = Path(tempfile.mkdtemp(prefix="lg_bench_")) if args.keep is None else args.keep
    src = tmp / "labelme"
    src.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    n_inst = make_labelme_set(src, args.n, args.seed)
    print(
        f"generated {args.n} LabelMe files, {n_inst} instances in "
        f"{time.perf_counter() - t0:.1f} s (not timed)"
    )
    with open("/proc/loadavg") as fh:
        print(f"load average at start: {fh.read().split()[:3]} on {os.cpu_count()} cpus")

    t_io = baseline_io(src)
    t_lm = baseline_labelme2coco(src, tmp / "baseline_coco.json")
    rep = convert(src, tmp / "coco.json", "labelme", "coco")
    t_coco = rep.seconds
    rep_y = convert(src, tmp / "yolo", "labelme", "yolo_seg")
    t_yolo = rep_y.seconds
    rep_l = convert(
        src, tmp / "yolo_link", "labelme", "yolo_seg", write_options=YoloSegWriteOptions(link=True)
    )
    t_link = rep_l.seconds

    print(
        f"images {rep.images}, instances {rep.instances}, "
        f"multi-part bridged in YOLO-seg: {rep_y.lossy.get('parts_bridged', 0)}"
    )
    print(f"baseline json.load only (I/O floor):        {t_io:6.2f} s")
    print(f"baseline labelme2coco recipe (PIL masks):   {t_lm:6.2f} s")
    print(
        f"labglass convert labelme -> coco:           {t_coco:6.2f} s   "
        f"({t_lm / t_coco:.1f}x faster than the labelme2coco recipe, "
        f"{t_coco / t_io:.1f}x the I/O floor)   target < 10 s: "
        f"{'PASS' if t_coco < 10 else 'FAIL'}"
    )
    print(
        f"labglass convert labelme -> yolo_seg (copy): {t_yolo:6.2f} s   "
        f"target < 10 s: {'PASS' if t_yolo < 10 else 'FAIL'}"
    )
    print(f"labglass convert labelme -> yolo_seg (link): {t_link:6.2f} s")
    with open("/proc/loadavg") as fh:
        print(f"load average at end: {fh.read().split()[:3]}")
    if args.keep is None:
        shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
