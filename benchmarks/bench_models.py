"""CPU (and, where present, GPU) latency of the edge-aware YOLOv5-Seg family.

Batch 1, a real 640x480 RGB frame (a ClearGrasp D435 photo of transparent bottles, resized),
letterboxed to 640x480 (already a multiple of 32). Two measurements per model, each with its
own warm-up (docs/metrics.md, Speed): model-only (forward on a prepared tensor) and end-to-end (JPEG
decode, letterbox, forward, NMS, masks pasted back at 640x480). Reports median and IQR, the
ratios full/baseline and full-lite/full from the same run, and parameters / FLOPs. Models are
timed round-robin after their warm-up so that load changes on a shared machine hit all alike.

Weights are random (nothing may be downloaded), so end-to-end post-processing is timed with
the objectness and class biases raised until at least ``--dets`` detections survive NMS and
``max_det = --dets``, so every model pastes the same number of masks (printed as "dets").

    python benchmarks/bench_models.py [--warmup 10] [--iters 50] [--threads N] [--gpu]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from labglass_is.metrics.timing import environment_record  # noqa: E402
from labglass_is.models.flops import compute_report  # noqa: E402
from labglass_is.models.model import build_model  # noqa: E402
from labglass_is.models.predict import Predictor  # noqa: E402

MODELS = ("baseline", "full", "full-lite")
FRAME = (
    ROOT.parent
    / "shared"
    / "fixtures"
    / "cleargrasp_real_d435"
    / "000000080-transparent-rgb-img.jpg"
)


def load_frame() -> np.ndarray:
    img = cv2.imread(str(FRAME), cv2.IMREAD_COLOR)
    if img is None:  # fixtures absent: a deterministic textured frame instead
        rng = np.random.default_rng(0)
        img = cv2.GaussianBlur(rng.integers(0, 255, (480, 640, 3), np.uint8), (7, 7), 2)
    return cv2.resize(img, (640, 480), interpolation=cv2.INTER_AREA)


def calibrate_detections(model, predictor: Predictor, frame: np.ndarray, target: int) -> int:
    """Raise the objectness and class biases until at least ``target`` detections survive NMS.

    A bias shift is the same as shifting those raw logits, so the search reuses one forward
    pass and only re-runs decode + NMS; the final shift is then written into the biases.
    """
    from labglass_is.models.nms import non_max_suppression

    nc = model.nc
    x, _ = predictor.preprocess([frame])
    with torch.no_grad():
        raw, _, _ = model(x, return_edge=False)

    def kept(shift: float) -> int:
        shifted = []
        for r in raw:
            r = r.clone()
            r[..., 4 : 5 + nc] += shift
            shifted.append(r)
        dets = non_max_suppression(
            model.head.decode(shifted).float(), nc, conf=predictor.conf, iou=predictor.iou,
            max_det=predictor.max_det,
        )  # fmt: skip
        return len(dets[0])

    lo, hi = 0.0, 20.0
    for _ in range(16):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if kept(mid) < target else (lo, mid)

    def shift_biases(delta: float) -> None:
        with torch.no_grad():
            for conv in model.head.m:
                conv.bias.view(model.head.na, -1)[:, 4 : 5 + nc] += delta

    shift_biases(hi)
    # Detections with an empty mask at native size are dropped by the predictor; push on
    # until enough with non-empty masks remain.
    for _ in range(20):
        n = len(predictor.predict_one(frame))
        if n >= target:
            break
        shift_biases(0.5)
    return n


def _stats(samples: list[float]) -> dict[str, float]:
    p25, med, p75 = np.percentile(np.asarray(samples), [25, 50, 75])
    return {"median": float(med), "iqr": float(p75 - p25), "n": len(samples)}


def prepare(name: str, frame: np.ndarray, args, device: str, half: bool) -> dict:
    torch.manual_seed(0)
    model = build_model(name, 21, "s").eval().to(device)
    # max_det = --dets: after calibration every model pastes exactly that many masks, so the
    # end-to-end comparison is not skewed by how many detections random weights happen to give.
    pred = Predictor(
        model, imgsz=640, conf=0.25, iou=0.45, max_det=args.dets, device=device, half=half
    )
    n_dets = calibrate_detections(model, pred, frame, args.dets)
    ok, jpg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    x, _ = pred.preprocess([frame])

    def model_only() -> None:
        with torch.no_grad():
            pred.model(x, return_edge=False)

    def end_to_end() -> None:
        pred.predict_one(cv2.imdecode(jpg, cv2.IMREAD_COLOR))

    rep = compute_report(name, 21, "s", (480, 640))
    return {
        "model": name,
        "params": rep.params,
        "gflops_640x480": round(rep.gflops, 2),
        "detections_per_frame": n_dets,
        "fns": {"model_only": model_only, "end_to_end": end_to_end},
    }


def run(device: str, half: bool, args) -> list[dict]:
    """Warm up each model, then time them round-robin, so that a change in machine load
    during the run (this machine is shared) hits every model alike and the ratios stay fair."""
    frame = load_frame()
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    rows = [prepare(m, frame, args, device, half) for m in MODELS]
    for r in rows:
        for fn in r["fns"].values():
            for _ in range(args.warmup):
                fn()
    samples = {(r["model"], k): [] for r in rows for k in r["fns"]}
    for _ in range(args.iters):
        for r in rows:
            for kind, fn in r["fns"].items():
                sync()
                t0 = time.perf_counter()
                fn()
                sync()
                samples[(r["model"], kind)].append((time.perf_counter() - t0) * 1000.0)
    for r in rows:
        fns = r.pop("fns")
        for kind in fns:
            r[f"{kind}_ms"] = _stats(samples[(r["model"], kind)])
        r["protocol_ok"] = args.warmup >= 10 and args.iters >= 50
    label = f"{device} {'fp16' if half else 'fp32'}"
    print(f"\n== {label}, batch 1, input 640x480 (letterboxed, /32), {args.warmup} warm-up, "
          f"{args.iters} timed runs each, round-robin ==")  # fmt: skip
    print(f"{'model':<10} {'params':>10} {'GFLOPs':>7} {'dets':>5} "
          f"{'model ms (IQR)':>18} {'end-to-end ms (IQR)':>22}")  # fmt: skip
    for r in rows:
        m, e = r["model_only_ms"], r["end_to_end_ms"]
        print(f"{r['model']:<10} {r['params']:>10,} {r['gflops_640x480']:>7.2f} "
              f"{r['detections_per_frame']:>5} {m['median']:>10.1f} ({m['iqr']:5.1f}) "
              f"{e['median']:>13.1f} ({e['iqr']:5.1f})")  # fmt: skip
    by = {r["model"]: r for r in rows}
    for a, b in (("full", "baseline"), ("full-lite", "full")):
        for kind in ("model_only_ms", "end_to_end_ms"):
            ratio = by[a][kind]["median"] / by[b][kind]["median"]
            print(f"ratio {a}/{b} {kind[:-3]}: {ratio:.2f}x")
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--iters", type=int, default=50)
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    ap.add_argument("--dets", type=int, default=10, help="detections per frame for end-to-end")
    ap.add_argument("--gpu", action="store_true", help="also fp32 and fp16 on CUDA if present")
    ap.add_argument("--json", type=Path, help="write all figures here")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    out = {"environment": environment_record(device="cpu"), "cpu": run("cpu", False, args)}
    if args.gpu and torch.cuda.is_available():
        out["gpu_name"] = torch.cuda.get_device_name(0)
        print(f"\nGPU: {out['gpu_name']}")
        out["cuda_fp32"] = run("cuda", False, args)
        out["cuda_fp16"] = run("cuda", True, args)
    elif args.gpu:
        print("\nno CUDA device: GPU figures not measured")
    try:
        load = Path("/proc/loadavg").read_text().split()[:3]
        print(
            f"\nload average at the end: {' '.join(load)}; torch threads {torch.get_num_threads()}"
        )
        out["loadavg_end"] = load
    except OSError:
        pass
    if args.json:
        args.json.write_text(json.dumps(out, indent=2, default=str))
    return 0 if all(math.isfinite(r["end_to_end_ms"]["median"]) for r in out["cpu"]) else 1


if __name__ == "__main__":
    sys.exit(main())
