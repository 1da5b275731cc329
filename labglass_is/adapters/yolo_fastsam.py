"""The paper's YOLO+FastSAM baseline: YOLO boxes prompt FastSAM's everything-masks.

Protocol of the authors' ``yolo_3D/val.py`` (docs/authors_code.md §6.14): a fine-tuned YOLO11n-seg
detector at conf 0.3 gives boxes; each box is a ``bboxes`` prompt to FastSAM-x (imgsz 640, conf 0.4,
iou 0.9, retina masks) and the first returned mask is that detection's mask; class and score are the
detector's. FastSAM's everything pass runs once per image; each box then gets the mask that
Ultralytics' box prompt (``FastSAMPredictor.prompt``, 8.4) picks for a single box: the largest (mask
area inside the box) / (box area + mask area - mask area inside the box), boxes truncated to int32
and clipped, first index on ties, in float32 as torch divides. That is exactly what prompting box by
box returns, without re-running the network per box (the test checks it against Ultralytics' own
code). A box for which FastSAM has no mask at all is dropped (counted in
``extra["boxes_without_mask"]``).
"""

from __future__ import annotations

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
    settings_with_defaults,
    sha256_file,
    to_numpy,
)
from .profiling import count_flops_g, count_params
from .ultralytics_seg import INSTALL, _warm_predictor, construct_model, load_yolo

DEFAULTS: dict[str, Any] = {
    "fastsam_weights": None,
    "yolo_imgsz": 640,
    "yolo_conf": 0.3,
    "yolo_iou": 0.7,
    "yolo_max_det": 100,
    "fastsam_imgsz": 640,
    "fastsam_conf": 0.4,
    "fastsam_iou": 0.9,
    "fastsam_max_det": 300,
    "device": "cpu",
    "half": False,  # fp16 for both networks (Ultralytics: CUDA only)
    "label_map": None,
}


class YoloFastSAMAdapter:
    name = "yolo-fastsam"

    def __init__(
        self,
        weights: str | Path,
        *,
        settings: Mapping[str, Any] | None = None,
        taxonomy: Taxonomy | None = None,
        config_path: str | Path | None = None,
    ):
        src = str(config_path or "")
        self.settings = settings_with_defaults(settings, DEFAULTS, source=src)
        self.weights = Path(weights)
        self.detector = load_yolo(weights, what="YOLO detector weights", config=config_path)
        fs_path = require_file(
            self.settings["fastsam_weights"], "settings.fastsam_weights", config=config_path
        )
        self.fastsam_weights = fs_path
        self.fastsam = construct_model("FastSAM", fs_path, what="a FastSAM")
        self.taxonomy = default_tax(taxonomy)
        self.labels = LabelMap(
            self.taxonomy,
            model_names=self.detector.names,
            explicit=self.settings["label_map"],
            source=str(self.weights),
        )
        self._input_hw: list[int] | None = None

    def _yolo_kwargs(self) -> dict[str, Any]:
        s = self.settings
        return {
            "imgsz": s["yolo_imgsz"],
            "conf": s["yolo_conf"],
            "iou": s["yolo_iou"],
            "max_det": s["yolo_max_det"],
            "device": s["device"],
            "verbose": False,
            **({"half": True} if s["half"] else {}),  # recent Ultralytics warns on the key
        }

    def _fastsam_kwargs(self) -> dict[str, Any]:
        s = self.settings
        return {
            "imgsz": s["fastsam_imgsz"],
            "conf": s["fastsam_conf"],
            "iou": s["fastsam_iou"],
            "max_det": s["fastsam_max_det"],
            "retina_masks": True,
            "device": s["device"],
            "verbose": False,
            **({"half": True} if s["half"] else {}),  # recent Ultralytics warns on the key
        }

    def predict(
        self, images: Sequence[np.ndarray], image_ids: Sequence[int] | None = None
    ) -> list[InstancePredictions]:
        return [self._predict_one(img) for img in images]

    def _predict_one(self, img: np.ndarray) -> InstancePredictions:
        shape = img.shape[:2]
        (det,) = self.detector.predict(img, **self._yolo_kwargs())
        if det.boxes is None or len(det.boxes) == 0:
            return InstancePredictions.empty(*shape)
        boxes = to_numpy(det.boxes.xyxy).astype(np.float64)
        scores = to_numpy(det.boxes.conf).astype(np.float64)
        cats = self.labels(to_numpy(det.boxes.cls).astype(np.int64))
        (everything,) = self.fastsam.predict(img, **self._fastsam_kwargs())
        if everything.masks is None or len(everything.masks.data) == 0:
            out = InstancePredictions.empty(*shape)
            out.extra["boxes_without_mask"] = len(boxes)
            return out
        every = to_numpy(everything.masks.data) > 0.5
        if every.shape[1:] != shape:  # retina masks are at native size; anything else is a bug
            raise LabglassError(f"FastSAM returned {every.shape[1:]} masks for a {shape} image")
        choice = select_mask_per_box(every, boxes)
        out = predictions_from_arrays(
            every[choice], scores, cats, boxes, shape, source="yolo-fastsam"
        )
        out.extra["boxes_without_mask"] = 0
        return out

    def forward_only(self, image: np.ndarray) -> Callable[[], Any] | None:
        """Both networks' forward passes (detector, then FastSAM), without pre/post-processing."""
        import torch

        det_pred = _warm_predictor(self.detector, image, self._yolo_kwargs())
        fs_pred = _warm_predictor(self.fastsam, image, self._fastsam_kwargs())
        det_in = det_pred.preprocess([image])
        fs_in = fs_pred.preprocess([image])
        self._input_hw = [int(det_in.shape[2]), int(det_in.shape[3])]

        def run() -> Any:
            with torch.inference_mode():
                return det_pred.inference(det_in), fs_pred.inference(fs_in)

        return run

    def metadata(self) -> AdapterMetadata:
        hw = self._input_hw or [480, 640]
        det, fs = self.detector.model, self.fastsam.model
        f1, f2 = count_flops_g(det, *hw), count_flops_g(fs, *hw)
        return AdapterMetadata(
            adapter=self.name,
            framework="ultralytics",
            framework_version=package_version("ultralytics"),
            model=f"{self.weights.name} + {self.fastsam_weights.name}",
            weights=str(self.weights),
            weights_sha256=sha256_file(self.weights),
            params=count_params(det) + count_params(fs),
            flops_g=None if f1 is None or f2 is None else f1 + f2,
            flops_input=hw,
            input_size=hw,
            settings={
                **self.settings,
                "fastsam_weights": str(self.fastsam_weights),
                "fastsam_weights_sha256": sha256_file(self.fastsam_weights),
                "label_map": self.labels.describe(),
            },
            notes=["params and FLOPs are detector + FastSAM together"],
        )


def select_mask_per_box(masks: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Index of the mask a single-box FastSAM prompt returns, for every box (see module doc)."""
    h, w = masks.shape[1:]
    full = masks.reshape(len(masks), -1).sum(axis=1).astype(np.int64)
    b = boxes.astype(np.int32)  # torch.as_tensor(..., dtype=int32) truncates toward zero
    b[:, [0, 2]] = b[:, [0, 2]].clip(0, w)
    b[:, [1, 3]] = b[:, [1, 3]].clip(0, h)
    out = np.zeros(len(b), dtype=np.int64)
    for k, (x0, y0, x1, y1) in enumerate(b):
        inside = masks[:, y0:y1, x0:x1].sum(axis=(1, 2)).astype(np.int64)
        union = (int(x1) - int(x0)) * (int(y1) - int(y0)) + full - inside
        out[k] = int(np.argmax(inside.astype(np.float32) / union.astype(np.float32)))
    return out


def dry_run(weights: str | Path | None, settings: Mapping[str, Any] | None) -> list[DryRunCheck]:
    s = dict(settings or {})
    checks = [
        check_module("ultralytics", INSTALL),
        check_file(weights, "YOLO detector weights"),
        check_file(s.get("fastsam_weights"), "settings.fastsam_weights (FastSAM-x.pt)"),
    ]
    checks.append(check_settings(s, DEFAULTS))
    return checks
