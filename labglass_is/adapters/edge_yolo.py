"""The project's edge-aware YOLOv5-Seg (every configuration) behind the adapter protocol.

Loads a checkpoint written by ``labglass train`` (or :func:`labglass_is.models.checkpoint.
export_weights`) and runs :class:`labglass_is.models.predict.Predictor`: letterbox to a multiple
of 32 (640x480 stays 640x480), forward, NMS, masks assembled at native resolution.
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
    check_file,
    check_settings,
    package_version,
    require_file,
    settings_with_defaults,
    sha256_file,
)

#: ``imgsz`` None: the size the checkpoint was trained at (a model trained at 256 px and run at
#: 640 sees objects 2.5x larger than it learned), or 640 when the checkpoint does not say.
DEFAULTS: dict[str, Any] = {
    "imgsz": None,
    "conf": 0.001,
    "iou": 0.6,
    "max_det": 100,
    "device": "cpu",
    "half": False,
    "multi_label": False,
}


class EdgeYoloAdapter:
    name = "edge-yolo"

    def __init__(
        self,
        weights: str | Path,
        *,
        settings: Mapping[str, Any] | None = None,
        taxonomy: Taxonomy | None = None,
        config_path: str | Path | None = None,
    ):
        self.settings = settings_with_defaults(settings, DEFAULTS, source=str(config_path or ""))
        self.weights = require_file(weights, "edge-yolo checkpoint", config=config_path)
        from ..models.checkpoint import load_model
        from ..models.predict import Predictor

        model, tax, ckpt = load_model(self.weights)
        if taxonomy is not None and [c.name for c in taxonomy] != [c.name for c in tax]:
            raise LabglassError(
                "the checkpoint's categories differ from the benchmark's taxonomy",
                path=self.weights,
            )
        self.arch = dict(ckpt.get("arch", {}))
        s = self.settings
        if s["imgsz"] is None:
            s["imgsz"] = int((ckpt.get("train_config") or {}).get("imgsz") or 640)
        self.predictor = Predictor(
            model,
            imgsz=int(s["imgsz"]),
            conf=float(s["conf"]),
            iou=float(s["iou"]),
            max_det=int(s["max_det"]),
            device=str(s["device"]),
            taxonomy=tax,
            multi_label=bool(s["multi_label"]),
            half=bool(s["half"]),
        )
        self._input_hw: list[int] | None = None

    def predict(
        self, images: Sequence[np.ndarray], image_ids: Sequence[int] | None = None
    ) -> list[InstancePredictions]:
        return [self.predictor.predict_one(img) for img in images]

    def override_conf(self, conf: float) -> float:
        """Set the confidence threshold (for deployment-style timing); returns the old one."""
        prev = float(self.predictor.conf)
        self.predictor.conf = float(conf)
        return prev

    def forward_only(self, image: np.ndarray) -> Callable[[], Any] | None:
        import torch

        x, _ = self.predictor.preprocess([image])
        self._input_hw = [int(x.shape[2]), int(x.shape[3])]
        model = self.predictor.model

        def run() -> Any:
            with torch.no_grad():
                return model(x, return_edge=False)

        return run

    def metadata(self) -> AdapterMetadata:
        from ..models.flops import count_params, measure_flops

        hw = self._input_hw or [480, 640]
        model = self.predictor.model
        try:
            flops = measure_flops(model, (hw[0], hw[1]))[0] / 1e9
        except Exception:  # noqa: BLE001 — unknown rather than wrong
            flops = None
        name = self.arch.get("model", "?")
        return AdapterMetadata(
            adapter=self.name,
            framework="labglass_is",
            framework_version=package_version("labglass_is"),
            model=f"{name}-{self.arch.get('size', '?')}",
            weights=str(self.weights),
            weights_sha256=sha256_file(self.weights),
            params=count_params(model),
            flops_g=flops,
            flops_input=hw,
            input_size=hw,
            settings=dict(self.settings),
        )


def dry_run(weights: str | Path | None, settings: Mapping[str, Any] | None) -> list[DryRunCheck]:
    checks = [check_file(weights, "edge-yolo checkpoint")]
    if checks[0].ok:
        try:
            from ..models.checkpoint import read_checkpoint

            arch = read_checkpoint(weights).get("arch", {})  # type: ignore[arg-type]
            checks.append(DryRunCheck("checkpoint readable", True, f"{arch}"))
        except LabglassError as exc:
            checks.append(DryRunCheck("checkpoint readable", False, exc.message))
    checks.append(check_settings(settings, DEFAULTS))
    return checks
