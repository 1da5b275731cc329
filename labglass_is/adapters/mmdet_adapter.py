"""The adapter shared by the MMDetection baselines (SOLO/SOLOv2, YOLACT, PointRend).

Built from a checkpoint of our own training (which records the resolved config: see
:mod:`labglass_is.adapters.mmdet_models`), or from a checkpoint plus an MMDetection config (a
file, or a name inside the wheel such as ``solov2/solov2_r50_fpn_ms-3x_coco.py``). Inference is
mmdet's own ``inference_detector`` on the BGR frame; its ``DetDataSample`` is converted by
:func:`labglass_is.adapters.native.from_mmdet` (masks at the frame's size, boxes rebuilt from
masks where the SOLO heads leave them zero).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LabglassError
from ..predictions import InstancePredictions
from ..taxonomy import Taxonomy
from . import mmdet_models as mm
from .base import (
    AdapterMetadata,
    DryRunCheck,
    LabelMap,
    check_file,
    check_module,
    check_settings,
    default_tax,
    half_precision,
    package_version,
    require_file,
    settings_with_defaults,
    sha256_file,
)
from .native import from_mmdet
from .profiling import count_params

DEFAULTS: dict[str, Any] = {
    "device": "cpu",
    "half": False,  # fp16 autocast (CUDA only)
    "score_thr": 0.0,
    "image_size": None,  # longer side when building from a config; None = the config's own
    "max_per_img": None,  # detections kept per image; None = the config's (100)
    "label_map": None,
}


class MMDetAdapter:
    """One MMDetection instance-segmentation model behind the :class:`Adapter` protocol."""

    name = "mmdet"
    model_family = "MMDetection model"
    #: words one of which the model type must contain (catches a config of the wrong family)
    expected_types: tuple[str, ...] = ()

    def __init__(
        self,
        weights: str | Path,
        *,
        config: str | Path | None = None,
        settings: Mapping[str, Any] | None = None,
        taxonomy: Taxonomy | None = None,
        config_path: str | Path | None = None,
    ):
        src = str(config_path or "")
        self.settings = settings_with_defaults(settings, DEFAULTS, source=src)
        self._half = lambda: half_precision(self.settings, source=src)
        self._half()  # half on the CPU is refused here, before the model is built
        self.weights = require_file(weights, f"{self.model_family} weights", config=config_path)
        tax = default_tax(taxonomy)
        self.model, self.cfg = mm.load_model(
            self.weights,
            config=config,
            classes=tax.names,
            image_size=self.settings["image_size"],
            max_per_img=self.settings["max_per_img"],
            device=self.settings["device"],
        )
        model_type = str(self.cfg["model"].get("type", ""))
        if self.expected_types and not any(t in model_type for t in self.expected_types):
            raise LabglassError(
                f"the config builds a {model_type}, not a {self.model_family}", path=self.weights
            )
        names = getattr(self.model, "dataset_meta", {}).get("classes")
        self.labels = LabelMap(
            tax,
            model_names=list(names) if names else None,
            explicit=self.settings["label_map"],
            source=str(self.weights),
        )

    def predict(
        self, images: Sequence[np.ndarray], image_ids: Sequence[int] | None = None
    ) -> list[InstancePredictions]:
        from mmdet.apis import inference_detector

        thr = float(self.settings["score_thr"])
        out = []
        for img in images:
            with self._half():
                res = inference_detector(self.model, img)  # BGR ndarray, as mmdet expects
            pred = from_mmdet(res, img.shape[:2], self.labels, source=str(self.weights))
            out.append(pred.select(pred.scores >= thr))
        return out

    def forward_only(self, image: np.ndarray) -> Callable[[], Any] | None:
        """The network's forward (``mode='tensor'``) on one pre-processed frame."""
        import torch
        from mmcv.transforms import Compose
        from mmdet.utils import get_test_pipeline_cfg

        steps = get_test_pipeline_cfg(self.model.cfg).copy()
        steps[0] = dict(steps[0], type="mmdet.LoadImageFromNDArray")
        data = Compose(steps)(dict(img=image, img_id=0))
        batch = self.model.data_preprocessor(
            {"inputs": [data["inputs"]], "data_samples": [data["data_samples"]]}, False
        )

        def run() -> Any:
            with torch.no_grad(), self._half():
                return self.model(batch["inputs"], batch["data_samples"], mode="tensor")

        return run

    def metadata(self) -> AdapterMetadata:
        lab = self.cfg.get("labglass", {})
        return AdapterMetadata(
            adapter=self.name,
            framework="mmdet",
            framework_version=package_version("mmdet"),
            model=str(lab.get("source_config") or self.cfg["model"].get("type")),
            weights=str(self.weights),
            weights_sha256=sha256_file(self.weights),
            params=count_params(self.model),
            input_size=mm.network_input(self.cfg),
            settings={
                **self.settings,
                "image_size": lab.get("image_size"),
                "mmcv_ops": "labglass_is stand-in (torchvision nms/roi_align)"
                if _stand_in()
                else "mmcv compiled ops",
            },
        )


def _stand_in() -> bool:
    from . import mmcv_ops_shim

    return mmcv_ops_shim.installed()


def mmdet_dry_run(
    config: str | Path | None,
    weights: str | Path | None,
    settings: Mapping[str, Any] | None,
    *,
    family_words: Sequence[str],
) -> list[DryRunCheck]:
    """Modules, files and settings; the config is optional (our checkpoints record theirs)."""
    checks = [
        check_module("mmdet", mm.INSTALL),
        check_module("mmengine", mm.INSTALL),
        check_module("mmcv", mm.INSTALL),
        check_file(weights, "weights"),
    ]
    if config:
        try:
            path = mm.resolve_config_file(config)
        except LabglassError as exc:
            checks.append(DryRunCheck("MMDetection model config", False, exc.message))
        else:
            text = path.read_text(encoding="utf-8", errors="replace").lower()
            ok = any(w.lower() in text or w.lower() in path.name.lower() for w in family_words)
            checks.append(DryRunCheck("MMDetection model config", True, str(path)))
            checks.append(
                DryRunCheck(f"config describes a {'/'.join(family_words)} model", ok, path.name)
            )
    checks.append(check_settings(settings, DEFAULTS))
    return checks
