"""Training images/s of the edge-aware family against Ultralytics on the same images, in one run.

Same synthetic training split (640x480 frames), image size, batch, thread count and optimiser
(Adam 1e-3) for every model, all from scratch on CPU. Setup costs (building the model, reading
and converting the data, Ultralytics' dataset cache) are cancelled by timing each trainer twice,
for ``--epochs`` and for ``--epochs + --extra`` epochs, and dividing the extra epochs' images by
the extra wall time. With few images an epoch is shorter than the setup's run-to-run variation
(measured: 30 images, one extra epoch, gave 0 s for one trainer): keep ``--extra`` epochs of
the default split well above a minute. Ultralytics runs with ``val=False`` and its default
augmentation (mosaic and all), ours with its default (flip, brightness/contrast): the data work
differs, and the ratio says what a user gets from each trainer's defaults (the models' FLOPs:
docs/model.md).

    python benchmarks/bench_train_throughput.py [--imgsz 256] [--batch 8] [--threads 2]
        [--models baseline,full-fast] [--ultralytics yolov8n-seg.yaml,yolo11n-seg.yaml]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def _ours(split, work: Path, model: str, epochs: int, args) -> float:
    from labglass_is.models.train import TrainConfig, train

    t0 = time.perf_counter()
    train(
        TrainConfig(
            data=str(split.train),
            images=str(split.images),
            model=model,
            size="n",
            epochs=epochs,
            batch=args.batch,
            imgsz=args.imgsz,
            threads=args.threads,
            out=str(work / f"{model}-{epochs}"),
            progress=False,
            save_period=10**6,
        )
    )
    return time.perf_counter() - t0


def _ultralytics(split, work: Path, yaml: str, epochs: int, args) -> float:
    from labglass_is.bench.ultralytics_train import train_ultralytics_seg

    t0 = time.perf_counter()
    train_ultralytics_seg(
        split.train,
        split.images,
        work / f"{yaml}-{epochs}",
        model_yaml=yaml,
        epochs=epochs,
        imgsz=args.imgsz,
        batch=args.batch,
        threads=args.threads,
    )
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--imgsz", type=int, default=256)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=1, help="the shorter run's epochs")
    ap.add_argument("--extra", type=int, default=3, help="epochs added in the longer run")
    ap.add_argument("--scenes", type=int, default=16)
    ap.add_argument("--models", default="baseline,full-fast")
    ap.add_argument("--ultralytics", default="yolov8n-seg.yaml,yolo11n-seg.yaml")
    args = ap.parse_args()

    import torch

    from labglass_is.bench.synthetic_data import prepare_synthetic_benchmark
    from labglass_is.io.coco import read_coco

    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        split = prepare_synthetic_benchmark(
            work / "data", n_scenes=args.scenes, frames_per_scene=6, test_scenes=1, seed=0
        )
        n_train = len(read_coco(split.train).images)
        print(
            f"training images/s: {n_train} training images (640x480), imgsz {args.imgsz}, batch "
            f"{args.batch}, {args.threads} threads, from scratch; extra-epoch timing "
            f"({args.epochs} vs {args.epochs + args.extra} epochs); load before {_load()}"
        )
        rows = []
        trainers = [("ours", m) for m in args.models.split(",") if m] + [
            ("ultralytics", y) for y in args.ultralytics.split(",") if y
        ]
        for kind, name in trainers:
            run = _ours if kind == "ours" else _ultralytics
            t_short = run(split, work, name, args.epochs, args)
            t_long = run(split, work, name, args.epochs + args.extra, args)
            extra = t_long - t_short
            if extra < 5.0:
                print(f"  {name}: {t_short:.1f} s / {t_long:.1f} s: unmeasurable, raise --extra")
                continue
            ips = n_train * args.extra / extra
            rows.append((kind, name, ips, t_short, t_long))
            print(f"  {name}: {t_short:.1f} s / {t_long:.1f} s -> {ips:.2f} img/s")
        ref = next((r[2] for r in rows if r[0] == "ultralytics"), None)
        print(f"\n{'model':>22} {'img/s':>7} {'vs first Ultralytics':>21}")
        for _kind, name, ips, _, _ in rows:
            ratio = f"{ips / ref:.2f}x" if ref else "-"
            print(f"{name:>22} {ips:7.2f} {ratio:>21}")
        print(f"load after {_load()}")


if __name__ == "__main__":
    main()
