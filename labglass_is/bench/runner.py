"""``labglass bench run``: score one model on one split, fairly timed, into one record.

Stages (each a function): load and hash the data -> predict every image (resumable: one line per
image appended to ``<out>.partial.jsonl``, a restarted run skips what is there) -> write the COCO
results JSON -> evaluate with the benchmark's metrics -> time the model alone and end to end
(batch 1, warm-up excluded, median and IQR) -> write the record atomically.
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import shutil
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from ..adapters import Adapter, load_adapter, sha256_file
from ..adapters.baseline_config import BaselineConfig
from ..adapters.registry import load_baseline_config, require_available, resolve
from ..atomic import write_gzip, write_json
from ..dataset import Dataset
from ..errors import LabglassError
from ..io.coco import read_coco
from ..metrics.results import drop_exact_duplicates
from .records import SCHEMA, relative_to, validate_record

PARTIAL_SUFFIX = ".partial.jsonl"


@dataclass
class BenchRun:
    """Everything ``bench run`` needs; the CLI fills it from its flags."""

    gt: Path
    images: Path | None  # None only for precomputed results (nothing to predict or time)
    out: Path
    adapter: str | None = None
    config: Path | None = None
    weights: Path | None = None
    model_config: Path | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    name: str | None = None
    bf_tolerance: float = 2.0
    score_threshold: float = 0.25
    slender: list[str] | None = None
    timing: bool = True
    warmup: int = 10
    repeats: int = 50
    timing_images: int = 5
    timing_conf: float | None = 0.25  # deployment confidence while timing (None: as scored)
    threads: int | None = None
    resume: bool = True
    copy_gt_to: Path | None = None  # store the GT beside the leaderboard so verify works anywhere
    data_name: str | None = None
    command: str | None = None
    notes: list[str] = field(default_factory=list)
    training: dict[str, Any] | None = None
    progress: bool | None = None


def predictions_path_for(out: Path) -> Path:
    return out.with_name(out.stem + ".predictions.json")


def partial_path_for(out: Path) -> Path:
    return out.with_name(out.stem + PARTIAL_SUFFIX)


# ------------------------------------------------------------------------------- data


def load_split(gt: Path, images: Path | None) -> Dataset:
    """The GT and a check that every image file is there (named in the error if not); with no
    image folder (precomputed predictions, not timed) only the GT is read."""
    ds = read_coco(gt)
    if images is None:
        if not ds.images:
            raise LabglassError("the GT has no images", path=gt)
        return ds
    if not images.is_dir():
        raise LabglassError("images folder not found", path=images)
    for img in ds.images:
        if not (images / img.file_name).is_file():
            raise LabglassError(
                f"image file {img.file_name} not found under {images}",
                path=gt,
                record=f"image {img.id}",
            )
    if not ds.images:
        raise LabglassError("the GT has no images", path=gt)
    return ds


def images_digest(ds: Dataset, images: Path | None) -> str | None:
    """SHA-256 over (file name, SHA-256 of bytes) of every image, in GT order (None: no
    images were used)."""
    if images is None:
        return None
    h = hashlib.sha256()
    for img in ds.images:
        h.update(img.file_name.encode())
        h.update(bytes.fromhex(sha256_file(images / img.file_name)))
    return h.hexdigest()


def read_image(images: Path, img: Any, gt: Path) -> np.ndarray:
    import cv2

    from ..io.image_files import read_image_cv2

    path = images / img.file_name
    arr = read_image_cv2(path, cv2.IMREAD_COLOR, record=f"image {img.id}")
    if arr is None:
        raise LabglassError("cannot decode image", path=path, record=f"image {img.id}")
    if arr.shape[:2] != (img.height, img.width):
        raise LabglassError(
            f"image is {arr.shape[1]}x{arr.shape[0]} but the GT says {img.width}x{img.height}",
            path=gt,
            record=f"image {img.id} ({img.file_name})",
        )
    return arr


# ------------------------------------------------------------------------------- predict


def _read_partial(path: Path, header: Mapping[str, Any]) -> dict[int, list[dict[str, Any]]]:
    """Results already written by an interrupted run with the same model, data and settings."""
    if not path.is_file():
        return {}
    done: dict[int, list[dict[str, Any]]] = {}
    with path.open(encoding="utf-8") as fh:
        lines = fh.read().split("\n")
    if not lines or not lines[0].strip():
        return {}
    try:
        first = json.loads(lines[0])
    except json.JSONDecodeError:
        return {}
    if first.get("header") != dict(header):
        raise LabglassError(
            "an interrupted run with a different model, data or settings left this file; "
            "delete it or pass --restart",
            path=path,
        )
    for line in lines[1:]:
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            break  # the line being written when the run died; it is redone
        done[int(rec["image_id"])] = rec["results"]
    return done


def predict_split(
    adapter: Adapter,
    ds: Dataset,
    images: Path | None,
    gt: Path,
    partial: Path,
    header: Mapping[str, Any],
    *,
    resume: bool = True,
    progress: bool | None = None,
) -> tuple[list[dict[str, Any]], int]:
    """COCO results for every GT image (in GT order) and how many images were resumed."""
    from ..progress import Progress

    if not resume and partial.exists():
        partial.unlink()
    done = _read_partial(partial, header) if resume else {}
    todo = [img for img in ds.images if img.id not in done]
    partial.parent.mkdir(parents=True, exist_ok=True)
    mode = "a" if done else "w"
    with partial.open(mode, encoding="utf-8") as fh:
        if mode == "w":
            fh.write(json.dumps({"header": dict(header)}) + "\n")
        # a bar on a terminal, timed lines elsewhere (a busy machine's log must show it moving)
        bar = Progress(
            len(todo),
            f"predict ({len(done)} of {len(ds.images)} resumed)" if done else "predict",
            unit="img",
            enabled=True if progress is None else progress,
        )
        for img in bar.wrap(todo):
            # precomputed predictions need only the image's size, not its pixels
            arr = (
                read_image(images, img, gt)
                if images is not None
                else np.broadcast_to(np.zeros(1, np.uint8), (img.height, img.width, 3))
            )
            (pred,) = adapter.predict([arr], [img.id])
            if pred.image_size != (img.height, img.width):
                raise LabglassError(
                    f"adapter returned masks of size {pred.image_size} for a "
                    f"{img.height}x{img.width} image",
                    path=gt,
                    record=f"image {img.id}",
                )
            res = pred.to_coco_results(img.id)
            done[img.id] = res
            fh.write(json.dumps({"image_id": img.id, "results": res}) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
    entries = [e for img in ds.images for e in done[img.id]]
    return entries, len(ds.images) - len(todo)


# ------------------------------------------------------------------------------- timing


def time_adapter(
    adapter: Adapter,
    ds: Dataset,
    images: Path,
    *,
    warmup: int,
    repeats: int,
    n_images: int,
    conf: float | None = None,
    progress: bool | None = None,
) -> dict[str, Any]:
    """Model-only and end-to-end latency (decode from the file's bytes included end to end).

    Scoring runs at a near-zero confidence so mAP sees the whole ranking; timed that way, the
    end-to-end figure would mostly measure pasting back a hundred junk masks per image. So the
    end-to-end latency is taken at the deployment confidence ``conf`` (the BF threshold by
    default) for adapters that can change it (``override_conf``), and the record says which.
    """
    prev = None
    hook = getattr(adapter, "override_conf", None)
    if conf is not None and callable(hook):
        prev = hook(conf)
    try:
        out = _time_adapter(
            adapter,
            ds,
            images,
            warmup=warmup,
            repeats=repeats,
            n_images=n_images,
            progress=progress,
        )
    finally:
        if prev is not None:
            hook(prev)  # type: ignore[misc]
    out["conf"] = conf if prev is not None else None
    out["conf_note"] = (
        f"end-to-end timed at confidence {conf}"
        if prev is not None
        else "end-to-end timed at the adapter's scoring settings"
    )
    return out


def _time_adapter(
    adapter: Adapter,
    ds: Dataset,
    images: Path,
    *,
    warmup: int,
    repeats: int,
    n_images: int,
    progress: bool | None = None,
) -> dict[str, Any]:
    import cv2

    from ..io.image_files import probe_image_bytes
    from ..metrics import measure_latency
    from ..progress import Progress

    sample = ds.images[: max(1, n_images)]
    blobs = [
        (img.id, np.frombuffer((images / img.file_name).read_bytes(), np.uint8)) for img in sample
    ]
    for (image_id, blob), img in zip(blobs, sample):
        # checked once, outside the timed decode: an image within the size limits
        probe_image_bytes(blob.tobytes(), path=images / img.file_name, record=f"image {image_id}")

    def end_to_end(item: tuple[int, np.ndarray]) -> Any:
        image_id, blob = item
        arr = cv2.imdecode(blob, cv2.IMREAD_COLOR)
        return adapter.predict([arr], [image_id])

    # every call shown: on a loaded machine 2 x (warm-up + repeats) forward passes take minutes
    bar = Progress(
        2 * (warmup + repeats),
        f"timing {adapter.name}",
        unit="call",
        enabled=True if progress is None else progress,
    )
    e2e = measure_latency(
        end_to_end, warmup=warmup, repeats=repeats, inputs=blobs, on_call=bar.update
    )
    n_det = [len(end_to_end(b)[0]) for b in blobs]
    closures = [adapter.forward_only(cv2.imdecode(b, cv2.IMREAD_COLOR)) for _, b in blobs]
    model = None
    if all(c is not None for c in closures):
        model = measure_latency(
            lambda c: c(), warmup=warmup, repeats=repeats, inputs=closures, on_call=bar.update
        )
    bar.close()

    def stats(t: Any) -> dict[str, Any] | None:
        if t is None:
            return None
        d = t.to_dict()
        return {
            "median": d["median_ms"],
            "iqr": d["iqr_ms"],
            "p25": d["p25_ms"],
            "p75": d["p75_ms"],
            "mean": d["mean_ms"],
            "min": d["min_ms"],
            "max": d["max_ms"],
            "repeats": d["repeats"],
            "warmup": d["warmup"],
            "protocol_ok": d["protocol_ok"],
        }

    return {
        "batch": 1,
        "images_cycled": len(blobs),
        "end_to_end_ms": stats(e2e),
        "model_only_ms": stats(model),
        "fps": e2e.fps,
        "detections_per_timed_image": float(np.mean(n_det)),
        "end_to_end_includes": "image decode, preprocess, forward, NMS, masks at native size",
    }


def hardware_summary(env: Mapping[str, Any]) -> str:
    """One line for the leaderboard: the device, threads, and how loaded the machine was."""
    if env.get("gpu") and "cuda" in str(env.get("device")):
        return f"{env['gpu']} ({env.get('dtype', 'float32')})"
    threads = env.get("torch_threads")
    text = str(env.get("cpu_model") or "CPU")
    if threads:
        text += f", {threads} thread{'s' if threads != 1 else ''}"
    load = env.get("load_average")
    cpus = env.get("affinity_cpus") or env.get("cpu_count_logical")
    if load:
        text += f", load {load[0]:.1f} on {cpus} CPUs"  # timings under shared load say so
    return text


def metrics_for_record(report: Any) -> dict[str, Any]:
    """The evaluator's full report minus what varies between identical runs (its run time)."""
    d = report.to_dict()
    d.pop("seconds", None)
    settings = dict(d.get("settings", {}))
    settings.pop("gt", None)
    settings.pop("results", None)
    d["settings"] = settings
    return d


def default_command(run: BenchRun) -> str:
    """The ``labglass bench run`` command line that reproduces ``run``."""
    parts = ["labglass", "bench", "run"]
    if run.adapter:
        parts += ["--adapter", run.adapter]
    if run.config:
        parts += ["--config", str(run.config)]
    if run.weights:
        parts += ["--weights", str(run.weights)]
    if run.model_config:
        parts += ["--model-config", str(run.model_config)]
    for k, v in run.settings.items():
        parts += ["--set", f"{k}={v}"]
    parts += ["--data", str(run.gt)]
    if run.images is not None:
        parts += ["--images", str(run.images)]
    parts += ["--out", str(run.out)]
    if run.name:
        parts += ["--name", run.name]
    if run.bf_tolerance != 2.0:
        parts += ["--bf-tolerance", f"{run.bf_tolerance:g}"]
    if run.score_threshold != 0.25:
        parts += ["--score-threshold", f"{run.score_threshold:g}"]
    if run.slender is not None:
        parts += ["--slender", ",".join(run.slender)]
    if not run.timing:
        parts.append("--no-timing")
    else:
        if run.warmup != 10:
            parts += ["--warmup", str(run.warmup)]
        if run.repeats != 50:
            parts += ["--repeats", str(run.repeats)]
        if run.timing_images != 5:
            parts += ["--timing-images", str(run.timing_images)]
        if run.timing_conf != 0.25:
            parts += [
                "--timing-conf",
                "none" if run.timing_conf is None else f"{run.timing_conf:g}",
            ]
    if run.threads:
        parts += ["--threads", str(run.threads)]
    if run.copy_gt_to:
        parts += ["--store-gt", str(run.copy_gt_to)]
    if run.data_name:
        parts += ["--data-name", run.data_name]
    return shlex.join(parts)


def run_benchmark(run: BenchRun, *, adapter: Adapter | None = None) -> dict[str, Any]:
    """Run the benchmark and write ``run.out`` (the record) and its predictions file."""
    from ..metrics import environment_record, evaluate

    if run.threads:
        import torch

        torch.set_num_threads(int(run.threads))
    t0 = time.perf_counter()
    out = Path(run.out)
    cfg: BaselineConfig | None = load_baseline_config(run.config) if run.config else None
    # an adapter passed in is already loaded; otherwise a missing framework is reported
    # before any data is read
    if adapter is None:
        spec = resolve(run.adapter, cfg)[0]
        require_available(spec)
    name = adapter.name if adapter is not None else spec.name
    if run.images is None and not is_precomputed_name(name):
        raise LabglassError(
            f"--images is required: the {name} adapter predicts from the image files "
            "(only precomputed results are scored without them)"
        )
    ds = load_split(run.gt, run.images)
    gt_sha = sha256_file(run.gt)
    img_sha = images_digest(ds, run.images)
    if adapter is None:
        adapter = load_adapter(
            run.adapter,
            config=cfg,
            weights=run.weights,
            settings=run.settings,
            model_config=run.model_config,
            taxonomy=ds.taxonomy,
        )
    weights = run.weights or (cfg.weights_path() if cfg else None)
    if adapter.name == "coco-results" and weights is not None:
        # the whole file, against the GT, before anything is scored: entries for images or
        # categories the GT lacks would otherwise never be looked up and vanish silently
        from ..metrics import validate_results

        validate_results(weights, ds).raise_for_errors()
    header = {
        "adapter": adapter.name,
        "weights_sha256": sha256_file(weights) if weights and Path(weights).is_file() else None,
        "settings": {k: str(v) for k, v in sorted(run.settings.items())},
        "gt_sha256": gt_sha,
        "images_sha256": img_sha,
    }
    partial = partial_path_for(out)
    entries, resumed = predict_split(
        adapter, ds, run.images, run.gt, partial, header, resume=run.resume, progress=run.progress
    )
    if not is_precomputed_name(adapter.name):
        entries, n_dup = drop_exact_duplicates(entries)
    else:
        n_dup = 0  # someone else's file is scored as it is (the validator names duplicates)
    pred_path = predictions_path_for(out)
    write_json(pred_path, entries, indent=None)
    report = evaluate(
        run.gt,
        pred_path,
        bf_tolerance=run.bf_tolerance,
        score_threshold=run.score_threshold,
        slender=run.slender,
    )
    is_precomputed = is_precomputed_name(adapter.name)
    timing: dict[str, Any] = {"end_to_end_ms": None, "model_only_ms": None, "fps": None}
    if run.timing and not is_precomputed:
        timing = time_adapter(
            adapter,
            ds,
            run.images,
            warmup=run.warmup,
            repeats=run.repeats,
            n_images=run.timing_images,
            conf=run.timing_conf,
            progress=run.progress,
        )
    elif is_precomputed:
        timing["note"] = "precomputed predictions: latency not measurable here"
    meta = adapter.metadata().to_dict()
    used = meta.get("settings", {})
    device = str(used.get("device", "cpu"))
    env = environment_record(device=device, dtype="float16" if used.get("half") else "float32")
    gt_store = Path(run.gt)
    if run.copy_gt_to is not None:
        gt_store = Path(run.copy_gt_to)
        gt_store.parent.mkdir(parents=True, exist_ok=True)
        if gt_store.resolve() != Path(run.gt).resolve():
            if gt_store.suffix == ".gz":
                write_gzip(gt_store, Path(run.gt).read_bytes())
            else:
                shutil.copyfile(run.gt, gt_store)
    record = {
        "schema": SCHEMA,
        "name": run.name or (cfg.name if cfg else out.stem),
        "adapter": adapter.name,
        "kind": "measured",
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "command": run.command or default_command(run),
        "model": meta,
        "baseline_config": cfg.to_dict() if cfg else None,
        "data": {
            "name": run.data_name or Path(run.gt).name,
            "gt": relative_to(gt_store, out.parent),
            "gt_sha256": gt_sha,
            "images": None if run.images is None else str(run.images),
            "images_sha256": img_sha,
            "n_images": len(ds.images),
            "n_instances": ds.num_instances,
        },
        "predictions": {
            "path": relative_to(pred_path, out.parent),
            "sha256": sha256_file(pred_path),
            "n": len(entries),
            "n_at_threshold": sum(
                1 for e in entries if float(e.get("score", 0.0)) >= run.score_threshold
            ),
            "resumed_images": resumed,
            "exact_duplicates_removed": n_dup,
        },
        "evaluation": {
            "bf_tolerance": run.bf_tolerance,
            "bf_tolerance_unit": "pixels"
            if run.bf_tolerance >= 1
            else "fraction of image diagonal",
            "score_threshold": run.score_threshold,
            "slender": report.settings["slender_categories"],
            "iou_threshold": report.settings["iou_threshold"],
        },
        "headline": report.headline().to_dict(),
        "metrics": metrics_for_record(report),
        "timing": timing,
        "environment": env,
        "hardware": hardware_summary(env),
        "training": run.training,
        "notes": list(run.notes) + list(meta.get("notes") or []),
        "wall_seconds": time.perf_counter() - t0,
    }
    validate_record(record, out)
    write_json(out, record)
    partial.unlink(missing_ok=True)
    return record


def is_precomputed_name(name: str) -> bool:
    return name == "coco-results"


def parse_settings(pairs: Sequence[str]) -> dict[str, Any]:
    """``key=value`` pairs from ``--set``; values parsed as YAML scalars (numbers, bools, null)."""
    import yaml

    out: dict[str, Any] = {}
    for p in pairs:
        if "=" not in p:
            raise LabglassError(f"--set expects key=value, got {p!r}")
        k, v = p.split("=", 1)
        out[k.strip()] = yaml.safe_load(v)
    return out
