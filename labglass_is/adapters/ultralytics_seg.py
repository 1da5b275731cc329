"""Ultralytics YOLO-seg checkpoints (YOLOv5u, YOLOv8, YOLO11, ...) behind the adapter protocol.

Masks come back at native resolution (``retina_masks=True``: upsampled from the protos and cut
by the box before thresholding, at the original image size). Ultralytics is told it is offline
and is only ever given a path that exists, so it never tries to download weights.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LabglassError
from ..predictions import InstancePredictions
from ..taxonomy import Taxonomy
from .base import (
    AdapterMetadata,
    DryRunCheck,
    LabelMap,
    check_file,
    check_module,
    check_settings,
    default_tax,
    package_version,
    predictions_from_arrays,
    require_file,
    require_module,
    settings_with_defaults,
    sha256_file,
    to_numpy,
)
from .profiling import count_flops_g, count_params

INSTALL = 'pip install "labglass_is[ultralytics]"  (or: pip install ultralytics)'

# Benchmark defaults: a low confidence floor so mAP sees the whole ranking (the BF metric applies
# its own deployment threshold), NMS IoU as YOLOv5's val, at most 100 per image (COCO maxDets).
DEFAULTS: dict[str, Any] = {
    "imgsz": 640,
    "conf": 0.001,
    "iou": 0.6,
    "max_det": 100,
    "device": "cpu",
    "half": False,
    "label_map": None,
}


def ensure_offline() -> None:
    """Make Ultralytics believe it is offline before it is imported (no hub, no downloads)."""
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_VERBOSE", "False")


def keep_torch_threads() -> None:
    """Make Ultralytics keep the torch thread count this process set.

    Its ``select_device``, called by every trainer and predictor it builds, resets torch to its
    own ``NUM_THREADS`` (the cores less one, at most 8): one thread on a 2-core machine, so a
    row declared to train and be timed on 2 threads would run on 1."""
    import torch
    from ultralytics.utils import torch_utils

    torch_utils.NUM_THREADS = torch.get_num_threads()


def load_yolo(weights: str | Path, *, what: str, config: str | Path | None = None) -> Any:
    """An Ultralytics model from an existing local checkpoint; refuses anything else."""
    require_module("ultralytics", "Ultralytics", INSTALL)
    path = require_file(weights, what, config=config)
    if path.suffix not in {".pt", ".pth"}:
        raise LabglassError(
            f"{what} must be a PyTorch checkpoint (.pt), got {path.name}", path=path
        )
    return construct_model("YOLO", path, what="an Ultralytics")


def construct_model(cls_name: str, path: Path, *, what: str) -> Any:
    """``ultralytics.<cls_name>(path)`` offline; a file it cannot load is a :class:`LabglassError`
    ("cannot load as {what} checkpoint")."""
    ensure_offline()
    import ultralytics

    keep_torch_threads()
    try:
        return getattr(ultralytics, cls_name)(str(path))
    except Exception as exc:  # noqa: BLE001 — a broken file is a user input problem
        raise LabglassError(f"cannot load as {what} checkpoint: {exc}", path=path) from exc


class UltralyticsSegAdapter:
    """Any Ultralytics segmentation checkpoint."""

    name = "ultralytics"

    def __init__(
        self,
        weights: str | Path,
        *,
        settings: Mapping[str, Any] | None = None,
        taxonomy: Taxonomy | None = None,
        config_path: str | Path | None = None,
    ):
        self.settings = settings_with_defaults(settings, DEFAULTS, source=str(config_path or ""))
        self.weights = Path(weights)
        self.model = load_yolo(weights, what="Ultralytics weights", config=config_path)
        if self.model.task != "segment":
            raise LabglassError(
                f"checkpoint is a {self.model.task!r} model, not a segmentation model",
                path=self.weights,
            )
        self.taxonomy = default_tax(taxonomy)
        self.labels = LabelMap(
            self.taxonomy,
            model_names=self.model.names,
            explicit=self.settings["label_map"],
            source=str(self.weights),
        )
        self._input_hw: list[int] | None = None

    def _predict_kwargs(self) -> dict[str, Any]:
        s = self.settings
        kw = {
            "imgsz": s["imgsz"],
            "conf": s["conf"],
            "iou": s["iou"],
            "max_det": s["max_det"],
            "device": s["device"],
            "retina_masks": True,
            "verbose": False,
        }
        if s["half"]:  # only when asked: recent Ultralytics warns on the key itself
            kw["half"] = True
        return kw

    def predict(
        self, images: Sequence[np.ndarray], image_ids: Sequence[int] | None = None
    ) -> list[InstancePredictions]:
        out: list[InstancePredictions] = []
        # One image per call: batch 1 is the benchmark's timing protocol and keeps the
        # letterbox of each image exactly what it would be when deployed.
        for img in images:
            (res,) = self.model.predict(img, **self._predict_kwargs())
            out.append(self._convert(res, img.shape[:2]))
        return out

    def _convert(self, res: Any, shape: tuple[int, int]) -> InstancePredictions:
        if res.masks is None or res.boxes is None or len(res.boxes) == 0:
            return InstancePredictions.empty(*shape)
        return predictions_from_arrays(
            to_numpy(res.masks.data) > 0.5,
            to_numpy(res.boxes.conf),
            self.labels(to_numpy(res.boxes.cls).astype(np.int64)),
            to_numpy(res.boxes.xyxy),
            shape,
            source=str(self.weights),
        )

    def override_conf(self, conf: float) -> float:
        """Set the confidence threshold (for deployment-style timing); returns the old one."""
        prev = float(self.settings["conf"])
        self.settings["conf"] = float(conf)
        return prev

    def forward_only(self, image: np.ndarray) -> Callable[[], Any] | None:
        import torch

        predictor = _warm_predictor(self.model, image, self._predict_kwargs())
        batch = predictor.preprocess([image])
        self._input_hw = [int(batch.shape[2]), int(batch.shape[3])]

        def run() -> Any:
            with torch.inference_mode():
                return predictor.inference(batch)

        return run

    def metadata(self) -> AdapterMetadata:
        net = self.model.model
        hw = self._input_hw or [480, 640]
        return AdapterMetadata(
            adapter=self.name,
            framework="ultralytics",
            framework_version=package_version("ultralytics"),
            model=str(getattr(net, "yaml", {}).get("yaml_file", "") or self.weights.name),
            weights=str(self.weights),
            weights_sha256=sha256_file(self.weights),
            params=count_params(net),
            flops_g=count_flops_g(net, hw[0], hw[1]),
            flops_input=hw,
            input_size=hw,
            settings={**self.settings, "retina_masks": True, "label_map": self.labels.describe()},
        )


def _warm_predictor(model: Any, image: np.ndarray, kwargs: dict[str, Any]) -> Any:
    """Ultralytics builds its predictor lazily on the first call; make sure it exists."""
    if model.predictor is None:
        model.predict(image, **kwargs)
    return model.predictor


def dry_run(weights: str | Path | None, settings: Mapping[str, Any] | None) -> list[DryRunCheck]:
    checks = [check_module("ultralytics", INSTALL), check_file(weights, "weights")]
    detail = ", ".join(sorted(settings or {})) or "defaults"
    checks.append(check_settings(settings, DEFAULTS, detail=detail))
    return checks
