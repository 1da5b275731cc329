"""Fair latency measurement for adapters: warm-up, median and IQR, and the environment.

Protocol (docs/metrics.md, "Speed"): batch 1, at least 10 warm-up calls that are not timed, then
at least 50 timed calls; report the median and the interquartile range (robust to the occasional
scheduler hiccup, unlike mean and standard deviation). Time the model alone (forward pass on a
prepared tensor) and end to end (decode, preprocess, forward, NMS, masks pasted back at native
resolution) as two separate measurements. On a GPU the callable is synchronised before the clock
is read, otherwise asynchronous kernel launches would be timed instead of the work.
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from importlib import metadata
from typing import Any

import numpy as np

MIN_WARMUP = 10
MIN_REPEATS = 50


@dataclass(frozen=True)
class TimingStats:
    """Latency of one callable in milliseconds over ``repeats`` timed calls."""

    median_ms: float
    iqr_ms: float
    p25_ms: float
    p75_ms: float
    mean_ms: float
    min_ms: float
    max_ms: float
    repeats: int
    warmup: int
    protocol_ok: bool
    samples_ms: tuple[float, ...]

    @property
    def fps(self) -> float:
        """Throughput implied by the median latency at batch 1."""
        return 1000.0 / self.median_ms if self.median_ms > 0 else float("inf")

    def to_dict(self, *, samples: bool = False) -> dict[str, Any]:
        d = asdict(self)
        d["fps"] = self.fps
        if not samples:
            d.pop("samples_ms")
        else:
            d["samples_ms"] = list(self.samples_ms)
        return d


def cuda_synchronizer(device: Any = None) -> Callable[[], None] | None:
    """``torch.cuda.synchronize`` for a CUDA device, else None (nothing to wait for)."""
    if device is None or "cuda" not in str(device):
        return None
    import torch

    return lambda: torch.cuda.synchronize(device)


def measure_latency(
    fn: Callable[..., Any],
    *,
    warmup: int = MIN_WARMUP,
    repeats: int = MIN_REPEATS,
    inputs: Sequence[Any] | None = None,
    sync: Callable[[], None] | None = None,
    clock: Callable[[], float] = time.perf_counter,
    on_call: Callable[[], None] | None = None,
) -> TimingStats:
    """Call ``fn`` ``warmup`` times untimed, then ``repeats`` times timed; median and IQR in ms.

    With ``inputs``, call ``fn(inputs[i % len(inputs)])`` (cycling through real frames);
    otherwise ``fn()``. ``sync`` is called before each clock reading (see
    :func:`cuda_synchronizer`). Fewer than 10 warm-up or 50 timed calls are allowed for quick
    checks but flagged ``protocol_ok=False``, so a record can never pass them off as the
    benchmark's protocol. ``on_call`` runs after every call, outside the timed span (progress).
    """
    if repeats < 1:
        raise ValueError("repeats must be >= 1")
    if warmup < 0:
        raise ValueError("warmup must be >= 0")

    def call(i: int) -> None:
        if inputs is None:
            fn()
        else:
            fn(inputs[i % len(inputs)])
        if on_call is not None:
            on_call()

    for i in range(warmup):
        call(i)
    if sync is not None:
        sync()
    samples = []
    for i in range(repeats):
        item = None if inputs is None else inputs[(warmup + i) % len(inputs)]
        t0 = clock()
        fn() if inputs is None else fn(item)
        if sync is not None:
            sync()
        samples.append((clock() - t0) * 1000.0)
        if on_call is not None:
            on_call()
    arr = np.asarray(samples, dtype=np.float64)
    p25, med, p75 = (float(v) for v in np.percentile(arr, [25, 50, 75]))
    return TimingStats(
        median_ms=med,
        iqr_ms=p75 - p25,
        p25_ms=p25,
        p75_ms=p75,
        mean_ms=float(statistics.fmean(samples)),
        min_ms=float(arr.min()),
        max_ms=float(arr.max()),
        repeats=repeats,
        warmup=warmup,
        protocol_ok=warmup >= MIN_WARMUP and repeats >= MIN_REPEATS,
        samples_ms=tuple(float(v) for v in samples),
    )


def measure_model_and_end_to_end(
    model_only: Callable[..., Any],
    end_to_end: Callable[..., Any],
    *,
    warmup: int = MIN_WARMUP,
    repeats: int = MIN_REPEATS,
    model_inputs: Sequence[Any] | None = None,
    e2e_inputs: Sequence[Any] | None = None,
    sync: Callable[[], None] | None = None,
) -> dict[str, TimingStats]:
    """Both measurements of the protocol, each with its own warm-up."""
    return {
        "model_only": measure_latency(
            model_only, warmup=warmup, repeats=repeats, inputs=model_inputs, sync=sync
        ),
        "end_to_end": measure_latency(
            end_to_end, warmup=warmup, repeats=repeats, inputs=e2e_inputs, sync=sync
        ),
    }


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def environment_record(
    *, device: str = "cpu", dtype: str = "float32", torch_info: bool = True
) -> dict[str, Any]:
    """What a timing depends on: CPU, GPU, threads, device, dtype, library versions, load."""
    rec: dict[str, Any] = {
        "device": device,
        "dtype": dtype,
        "cpu_model": _cpu_model(),
        "cpu_count_logical": os.cpu_count(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "env_threads": {
            k: os.environ.get(k)
            for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
            if os.environ.get(k) is not None
        },
        "libraries": {
            name: _version(dist)
            for name, dist in (
                ("labglass_is", "labglass_is"),
                ("numpy", "numpy"),
                ("torch", "torch"),
                ("torchvision", "torchvision"),
                ("opencv", "opencv-python-headless"),
                ("opencv_full", "opencv-python"),
                ("pycocotools", "pycocotools"),
                ("onnxruntime", "onnxruntime"),
                ("ultralytics", "ultralytics"),
                ("ultralytics", "ultralytics-opencv-headless"),
            )
            if _version(dist) is not None
        },
    }
    try:
        rec["load_average"] = list(os.getloadavg())
    except OSError:
        pass
    try:
        rec["affinity_cpus"] = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        pass
    if torch_info and rec["libraries"].get("torch"):
        import torch

        rec["torch_threads"] = torch.get_num_threads()
        rec["torch_interop_threads"] = torch.get_num_interop_threads()
        rec["cuda_available"] = bool(torch.cuda.is_available())
        if torch.cuda.is_available():
            idx = torch.cuda.current_device()
            rec["gpu"] = torch.cuda.get_device_name(idx)
            rec["cuda_version"] = torch.version.cuda
            rec["cudnn_version"] = torch.backends.cudnn.version()
        else:
            rec["gpu"] = None
    import cv2

    rec["opencv_threads"] = cv2.getNumThreads()
    return rec
