"""What the benchmark runner costs on top of the model: `bench run` vs a bare predict loop.

    python benchmarks/bench_runner.py [--images 8] [--threads 1]

Baseline: the adapter's own `predict` over every image of the split (what any script would do).
Measured: `run_benchmark` without latency timing (reads, predicts with per-image resumable
writes, writes COCO results, evaluates every metric, writes the record), and the
`leaderboard verify` re-score of the record it wrote. A random-initialised YOLO11n-seg
(Ultralytics, built from its yaml; no download) on a tiny 640x480 split stands in for a model.
Prints the seconds and the ratios against the bare loop measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("YOLO_OFFLINE", "1")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=8)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    import cv2
    import torch
    from ultralytics import YOLO
    from ultralytics.nn.tasks import SegmentationModel

    from labglass_is.adapters import load_adapter
    from labglass_is.bench.records import LoadedRecord, read_record
    from labglass_is.bench.runner import BenchRun, run_benchmark
    from labglass_is.bench.tiny import make_tiny_split
    from labglass_is.bench.verify import verify_record
    from labglass_is.io.coco import read_coco
    from labglass_is.taxonomy import default_taxonomy

    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        gt, images = make_tiny_split(t / "split", n_images=args.images, height=480, width=640)
        torch.manual_seed(0)
        net = SegmentationModel("yolo11n-seg.yaml", nc=21, verbose=False)
        net.task, net.names = "segment", dict(enumerate(default_taxonomy().names))
        for seq in net.model[-1].cv3:  # untrained heads predict nothing; make anchors fire
            seq[-1].bias.data.fill_(-2.0)
        shell = YOLO("yolo11n-seg.yaml")
        shell.model = net
        shell.save(str(t / "w.pt"))
        ad = load_adapter("ultralytics", weights=t / "w.pt")
        ds = read_coco(gt)
        arrays = [cv2.imread(str(images / im.file_name)) for im in ds.images]
        ad.predict(arrays[:1])  # warm-up (predictor setup) outside both measurements

        t0 = time.perf_counter()
        n_pred = sum(len(p) for p in ad.predict(arrays))
        bare = time.perf_counter() - t0

        out = t / "lb" / "results" / "r.json"
        t0 = time.perf_counter()
        rec = run_benchmark(
            BenchRun(gt=gt, images=images, out=out, timing=False, resume=False), adapter=ad
        )
        runner = time.perf_counter() - t0

        t0 = time.perf_counter()
        check = verify_record(LoadedRecord(out, read_record(out)))
        verify = time.perf_counter() - t0

    print(
        f"split: {args.images} images 640x480, {ds.num_instances} GT, {n_pred} predictions "
        f"(conf 0.001, max_det 100), torch threads {args.threads}"
    )
    print(f"bare predict loop        {bare:7.2f} s  ({1000 * bare / args.images:.0f} ms/image)")
    print(f"bench run (no timing)    {runner:7.2f} s  ratio {runner / bare:.2f}x the bare loop")
    print(
        f"leaderboard verify       {verify:7.2f} s  ratio {verify / bare:.2f}x the bare loop "
        f"({'reproduced' if check.ok else 'FAILED'}: {check.n_compared} numbers)"
    )
    print(f"record: BF {rec['headline']['BF']}, mAP {rec['headline']['mAP50_95']}")
    print(f"load average: {open('/proc/loadavg').read().strip()}")


if __name__ == "__main__":
    main()
