"""Mask R-CNN (R50-FPN) through torchvision's ``maskrcnn_resnet50_fpn``.

The model is built with ``weights=None, weights_backbone=None`` (nothing is downloaded) and
``num_classes`` = categories + background, then loaded from a checkpoint of our own training
(:func:`labglass_is.bench.framework_train.train_framework`), which records the class names and
the image size. torchvision's ``GeneralizedRCNNTransform`` resizes inside the model (shorter
side ``min_size``, longer side at most ``max_size``) and pastes the masks back at the input size,
so predictions come at native resolution: ``masks`` (N, 1, H, W) probabilities, thresholded at
``mask_thr``; labels are 1-based (0 is background).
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
    half_precision,
    package_version,
    predictions_from_arrays,
    require_file,
    require_module,
    settings_with_defaults,
    sha256_file,
    to_numpy,
)
from .profiling import count_params

INSTALL = 'pip install "torchvision==0.29.1"  (the build that pairs with torch 2.14.1)'
DEFAULTS: dict[str, Any] = {
    "device": "cpu",
    "half": False,  # fp16 autocast (CUDA only)
    "score_thr": 0.05,
    "mask_thr": 0.5,
    "image_size": None,  # longer side; None = the size the checkpoint was trained at
    "max_detections": 100,
    "label_map": None,
}
FORMAT = "labglass_is maskrcnn checkpoint v1"


def build_maskrcnn(num_categories: int, image_size: int, **kwargs: Any) -> Any:
    """Randomly initialised Mask R-CNN for ``num_categories`` (+ background) at ``image_size``."""
    from torchvision.models.detection import maskrcnn_resnet50_fpn

    return maskrcnn_resnet50_fpn(
        weights=None,
        weights_backbone=None,
        num_classes=num_categories + 1,
        min_size=max(32, int(image_size) * 3 // 4),
        max_size=int(image_size),
        **kwargs,
    )


def save_maskrcnn_checkpoint(
    model: Any, path: Path, *, classes: Sequence[str], image_size: int, budget: str = ""
) -> Path:
    import torch

    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "format": FORMAT,
            "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
            "classes": list(classes),
            "image_size": int(image_size),
            "budget": budget,
        },
        path,
    )
    return path


def _read(weights: Path) -> dict[str, Any]:
    import torch

    try:
        ckpt = torch.load(str(weights), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 — any unreadable file is one user-facing error
        raise LabglassError(f"cannot read checkpoint: {exc}", path=weights) from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise LabglassError(
            f"not a {FORMAT} (train one with: labglass bench train --adapter maskrcnn)",
            path=weights,
        )
    return ckpt


class TorchvisionMaskRCNNAdapter:
    name = "maskrcnn"

    def __init__(
        self,
        weights: str | Path,
        *,
        settings: Mapping[str, Any] | None = None,
        taxonomy: Taxonomy | None = None,
        config_path: str | Path | None = None,
    ):
        self.settings = settings_with_defaults(settings, DEFAULTS, source=str(config_path or ""))
        require_module("torchvision", "torchvision", INSTALL)
        import torch

        self._torch = torch
        src = str(config_path or "")
        self._half = lambda: half_precision(self.settings, source=src)
        self._half()  # half on the CPU is refused here, before the weights are read
        self.weights = require_file(weights, "Mask R-CNN weights", config=config_path)
        ckpt = _read(self.weights)
        self.classes = [str(c) for c in ckpt["classes"]]
        size = int(self.settings["image_size"] or ckpt["image_size"])
        self.image_size = size
        self.model = build_maskrcnn(
            len(self.classes),
            size,
            box_score_thresh=float(self.settings["score_thr"]),
            box_detections_per_img=int(self.settings["max_detections"]),
        )
        missing, unexpected = self.model.load_state_dict(ckpt["state_dict"], strict=False)
        if missing or unexpected:
            raise LabglassError(
                f"checkpoint does not fit the model: missing {missing[:3]}, "
                f"unexpected {unexpected[:3]}",
                path=self.weights,
            )
        self.model.eval().to(self.settings["device"])
        self.labels = LabelMap(
            default_tax(taxonomy),
            model_names=self.classes,
            explicit=self.settings["label_map"],
            source=str(self.weights),
        )
        self.budget = str(ckpt.get("budget") or "")

    def _tensor(self, img: np.ndarray) -> Any:
        rgb = np.ascontiguousarray(img[:, :, ::-1])  # the adapters get BGR; torchvision RGB
        t = self._torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255)
        return t.to(self.settings["device"])

    def predict(
        self, images: Sequence[np.ndarray], image_ids: Sequence[int] | None = None
    ) -> list[InstancePredictions]:
        out = []
        for img in images:
            h, w = img.shape[:2]
            with self._torch.inference_mode(), self._half():
                res = self.model([self._tensor(img)])[0]
            scores = to_numpy(res["scores"])
            if len(scores) == 0:
                out.append(InstancePredictions.empty(h, w))
                continue
            masks = to_numpy(res["masks"])[:, 0] >= float(self.settings["mask_thr"])
            labels = self.labels(to_numpy(res["labels"]).astype(np.int64) - 1)
            out.append(
                predictions_from_arrays(
                    masks, scores, labels, to_numpy(res["boxes"]), (h, w), source=self.name
                )
            )
        return out

    def forward_only(self, image: np.ndarray) -> Callable[[], Any] | None:
        batch = [self._tensor(image)]

        def run() -> Any:
            with self._torch.inference_mode(), self._half():
                return self.model(batch)

        return run  # includes torchvision's in-model resize and mask pasting

    def metadata(self) -> AdapterMetadata:
        side = self.image_size
        return AdapterMetadata(
            adapter=self.name,
            framework="torchvision",
            framework_version=package_version("torchvision"),
            model="maskrcnn_resnet50_fpn",
            weights=str(self.weights),
            weights_sha256=sha256_file(self.weights),
            params=count_params(self.model),
            input_size=[max(32, side * 3 // 4), side],
            settings=dict(self.settings),
            notes=[self.budget] if self.budget else [],
        )


def dry_run(weights: str | Path | None, settings: Mapping[str, Any] | None) -> list[DryRunCheck]:
    checks = [check_module("torchvision", INSTALL), check_file(weights, "weights")]
    checks.append(check_settings(settings, DEFAULTS))
    return checks
