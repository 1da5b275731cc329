"""Whole-process ``labglass predict`` with the chosen default threads vs 1 thread vs torch's
default, on a quiet machine and beside two CPU-burner processes.

The peer is torch's own default (one intra-op thread per core, ``--threads torch``); the
project's default is ``--threads auto`` (idle usable cores, docs/conventions.md "Threads").
Each configuration runs ``--runs`` times, interleaved (auto, 1, torch, auto, 1, torch, ...),
so a load change hits all alike; the median wall time is printed with its ratio to torch's
default of the same load level, and the load average before and after.

A checkpoint of the edge-aware model (``--model``, size ``--size``) is made by one optimiser
step on toy data (weights barely trained: the timing is the network's, and the score
threshold is lowered so every image pastes masks back), and ``--images`` synthetic 640x480
frames are rendered once.

    python benchmarks/bench_threads.py [--images 6] [--imgsz 320] [--runs 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

VARIANTS = ("auto", "1", "torch")
BURN = "while True:\n    pass\n"


def _load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def _prepare(work: Path, n_images: int, model: str, size: str) -> tuple[Path, Path]:
    from labglass_is.models.toy import make_toy_dataset
    from labglass_is.models.train import TrainConfig, train
    from labglass_is.synth.benchmark import render_benchmark

    toy = make_toy_dataset(work / "toy", n_images=4, size=(96, 96), seed=0)
    run = train(
        TrainConfig(
            data=str(toy),
            images=str(toy.parent),
            model=model,
            size=size,
            epochs=1,
            batch=4,
            imgsz=96,
            max_steps=1,
            out=str(work / "run"),
            progress=False,
        )
    )
    paths = render_benchmark(
        work / "synth", n_scenes=max(1, n_images // 3), frames_per_scene=3, seed=0, progress=False
    )
    images = work / "images"
    images.mkdir()
    for p in sorted(paths.images_dir.iterdir())[:n_images]:
        (images / p.name).symlink_to(p)
    return run / "last.pt", images


def _predict(weights: Path, images: Path, out: Path, threads: str, imgsz: int) -> float:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    cmd = [
        sys.executable,
        "-m",
        "labglass_is",
        "predict",
        "--weights",
        str(weights),
        "--images",
        str(images),
        "--out",
        str(out),
        "--imgsz",
        str(imgsz),
        "--conf",
        "0.001",
        "--threads",
        threads,
        "--quiet",
    ]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--images", type=int, default=6)
    ap.add_argument("--imgsz", type=int, default=320)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--model", default="full")
    ap.add_argument("--size", default="n")
    ap.add_argument("--burners", default="0,2", help="comma-separated burner counts")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    out: dict = {"cores": len(os.sched_getaffinity(0)), "levels": {}}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        weights, images = _prepare(work, args.images, args.model, args.size)
        print(
            f"labglass predict on {args.images} images at {args.imgsz} px, {args.model}-"
            f"{args.size}, {out['cores']} usable cores; median of {args.runs} whole-process runs"
        )
        for n_burn in (int(b) for b in args.burners.split(",")):
            burners = [subprocess.Popen([sys.executable, "-c", BURN]) for _ in range(n_burn)]
            try:
                if n_burn:
                    time.sleep(3)  # let the burners take their cores
                load_before = _load()
                times: dict[str, list[float]] = {v: [] for v in VARIANTS}
                for _ in range(args.runs):
                    for v in VARIANTS:
                        times[v].append(_predict(weights, images, work / "r.json", v, args.imgsz))
                load_after = _load()
            finally:
                for p in burners:
                    p.kill()
                    p.wait()
            med = {v: statistics.median(t) for v, t in times.items()}
            print(f"\n{n_burn} burner processes (load before {load_before}, after {load_after})")
            print(f"{'--threads':>10} {'median s':>9} {'min s':>7} {'vs torch default':>17}")
            for v in VARIANTS:
                ratio = med["torch"] / med[v]
                print(f"{v:>10} {med[v]:9.2f} {min(times[v]):7.2f} {ratio:16.2f}x")
            out["levels"][str(n_burn)] = {
                "load_before": load_before,
                "load_after": load_after,
                "seconds": times,
                "median_s": med,
            }
    if args.json:
        args.json.write_text(json.dumps(out, indent=2), encoding="utf-8")


if __name__ == "__main__":
    main()
