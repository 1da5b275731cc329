"""CPU (and, where present, GPU) latency of the edge-aware YOLOv5-Seg family, in one table.

Batch 1, a real 640x480 RGB frame (a ClearGrasp D435 photo of transparent bottles, resized),
letterboxed to 640x480 (already a multiple of 32). Per model (docs/metrics.md, Speed):
model-only (torch forward on a prepared tensor), end-to-end (JPEG decode, letterbox, forward,
NMS, masks pasted back at 640x480) and, with onnxruntime installed, model-only on the same
tensor through the dynamic-size ONNX export (onnxruntime CPU, fp32; ``--ort-int8`` adds its
dynamic int8 quantisation). Every figure is the median and IQR; every ratio is to the baseline
of the same run. All models are warmed up first and then timed round-robin, so that load
changes on a shared machine hit all alike; ``uptime`` is recorded before and after.

torch's dynamic int8 quantisation (``quantize_dynamic``) covers only Linear and recurrent
layers; these networks are all convolutions, so it would change nothing and is not timed.

Weights are random (nothing may be downloaded), so end-to-end post-processing is timed with
the objectness and class biases raised until at least ``--dets`` detections survive NMS and
``max_det = --dets``, so every model pastes the same number of masks (printed as "dets").

    python benchmarks/bench_models.py [--models baseline,full,...] [--warmup 10] [--iters 50]
                                      [--threads N] [--ort-int8] [--gpu] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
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

# p2 and simam are there to show what each of the paper's parts costs on its own.
MODELS = ("baseline", "simam", "p2", "full", "full-lite", "full-fast")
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
    """Raise the objectness and class biases until at least ``target`` detections survive NMS,
    then the mask-coefficient biases until that many have non-empty masks.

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
    # Detections with an empty mask at native size are dropped by the predictor. Raising the
    # mask-coefficient biases (towards the sign of the mean prototype) fills the masks without
    # letting more boxes into NMS, which would slow the end-to-end path for no model's sake;
    # only if that is not enough are objectness and class pushed further.
    with torch.no_grad():
        sign = 1.0 if float(model(x, return_edge=False)[1].mean()) >= 0 else -1.0

    def shift_coefficients(delta: float) -> None:
        with torch.no_grad():
            for conv in model.head.m:
                conv.bias.view(model.head.na, -1)[:, 5 + nc :] += sign * delta

    for i in range(40):
        n = len(predictor.predict_one(frame))
        if n >= target:
            break
        shift_coefficients(0.25) if i < 20 else shift_biases(0.5)
    return n


def _stats(samples: list[float]) -> dict[str, float]:
    p25, med, p75 = np.percentile(np.asarray(samples), [25, 50, 75])
    return {"median": float(med), "iqr": float(p75 - p25), "n": len(samples)}


def uptime() -> str:
    """What ``uptime`` prints (its load averages are what the figures are read beside)."""
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "load average: " + " ".join(Path("/proc/loadavg").read_text().split()[:3])


def ort_session(model, x: torch.Tensor, work: Path, name: str, threads: int, int8: bool):
    """An onnxruntime CPU session on the dynamic-size export of ``model`` (None without ORT)."""
    try:
        import onnxruntime as ort
    except ImportError:
        return None
    from labglass_is.models.export import export_onnx

    path = export_onnx(model, work / f"{name}.onnx", tuple(x.shape[2:]))
    if int8:
        from onnxruntime.quantization import QuantType, quantize_dynamic

        q = work / f"{name}.int8.onnx"
        quantize_dynamic(str(path), str(q), weight_type=QuantType.QUInt8)
        path = q
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    feed = {"images": x.numpy()}
    return lambda: sess.run(None, feed)


def prepare(name: str, frame: np.ndarray, args, device: str, half: bool, work: Path) -> dict:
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

    fns: dict[str, Callable[[], object]] = {"model_only": model_only, "end_to_end": end_to_end}
    if device == "cpu" and not args.no_ort:
        threads = torch.get_num_threads()
        for kind, int8 in (("ort_fp32", False), ("ort_int8", True)):
            if int8 and not args.ort_int8:
                continue
            fn = ort_session(model, x.float(), work, name, threads, int8)
            if fn is not None:
                fns[kind] = fn
    rep = compute_report(name, 21, "s", (480, 640))
    return {
        "model": name,
        "params": rep.params,
        "gflops_640x480": round(rep.gflops, 2),
        "edge_gflops_640x480": round(rep.edge_gflops, 2),
        "detections_per_frame": n_dets,
        "fns": fns,
    }


KINDS = ("model_only", "end_to_end", "ort_fp32", "ort_int8")
HEADERS = {
    "model_only": "torch model ms",
    "end_to_end": "torch end-to-end ms",
    "ort_fp32": "ORT fp32 model ms",
    "ort_int8": "ORT int8 model ms",
}


def run(device: str, half: bool, args) -> list[dict]:
    """Warm up each model, then time them round-robin, so that a change in machine load
    during the run (this machine is shared) hits every model alike and the ratios stay fair."""
    frame = load_frame()
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    with tempfile.TemporaryDirectory() as tmp:
        rows = [prepare(m, frame, args, device, half, Path(tmp)) for m in args.models]
        load_start = uptime()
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
        load_end = uptime()
    kinds = [k for k in KINDS if any(k in r["fns"] for r in rows)]
    for r in rows:
        fns = r.pop("fns")
        for kind in fns:
            r[f"{kind}_ms"] = _stats(samples[(r["model"], kind)])
        r["protocol_ok"] = args.warmup >= 10 and args.iters >= 50
    base = next((r for r in rows if r["model"] == "baseline"), rows[0])
    for r in rows:
        r["gflops_ratio"] = r["gflops_640x480"] / base["gflops_640x480"]
        for kind in kinds:
            if f"{kind}_ms" in r and f"{kind}_ms" in base:
                r[f"{kind}_ratio"] = r[f"{kind}_ms"]["median"] / base[f"{kind}_ms"]["median"]
    label = f"{device} {'fp16' if half else 'fp32'}"
    threads = torch.get_num_threads()
    print(
        f"\n== {label}, batch 1, input 640x480 (letterboxed, /32), {args.warmup} warm-up, "
        f"{args.iters} timed runs each, round-robin, {threads} threads =="
    )
    print(f"uptime before: {load_start}\nuptime after:  {load_end}")
    print(f"ratios (x) are to {base['model']} of this run; ms are median (IQR)\n")
    head = ["model", "params", "GFLOPs", "x", "dets"]
    for kind in kinds:
        head += [HEADERS[kind], "x"]
    print("| " + " | ".join(head) + " |")
    print("|---|" + "---:|" * (len(head) - 1))
    for r in rows:
        cells = [f"`{r['model']}`", f"{r['params']:,}", f"{r['gflops_640x480']:.2f}",
                 f"{r['gflops_ratio']:.2f}", str(r["detections_per_frame"])]  # fmt: skip
        for kind in kinds:
            st = r.get(f"{kind}_ms")
            if st is None:
                cells += ["–", "–"]
                continue
            cells += [f"{st['median']:.1f} ({st['iqr']:.1f})", f"{r[f'{kind}_ratio']:.2f}"]
        print("| " + " | ".join(cells) + " |")
    for r in rows:
        r["uptime_before"], r["uptime_after"] = load_start, load_end
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--models", default=",".join(MODELS), help="comma-separated configurations")
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--iters", type=int, default=50)
    ap.add_argument("--threads", type=int, default=None, help="torch and onnxruntime threads")
    ap.add_argument("--dets", type=int, default=10, help="detections per frame for end-to-end")
    ap.add_argument("--no-ort", action="store_true", help="skip the onnxruntime column")
    ap.add_argument("--ort-int8", action="store_true", help="also onnxruntime dynamic int8")
    ap.add_argument("--gpu", action="store_true", help="also fp32 and fp16 on CUDA if present")
    ap.add_argument("--json", type=Path, help="write all figures here")
    args = ap.parse_args()
    args.models = [m for m in args.models.split(",") if m]
    if args.threads:
        torch.set_num_threads(args.threads)
    out = {"environment": environment_record(device="cpu"), "cpu": run("cpu", False, args)}
    if args.gpu and torch.cuda.is_available():
        out["gpu_name"] = torch.cuda.get_device_name(0)
        print(f"\nGPU: {out['gpu_name']}")
        out["cuda_fp32"] = run("cuda", False, args)
        out["cuda_fp16"] = run("cuda", True, args)
    else:
        print("\nno CUDA device: GPU figures not measured" if args.gpu else "\nGPU: not measured")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2, default=str))
    return 0 if all(math.isfinite(r["end_to_end_ms"]["median"]) for r in out["cpu"]) else 1


if __name__ == "__main__":
    sys.exit(main())
