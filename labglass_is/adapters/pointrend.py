"""PointRend: through MMDetection 3.3 by default, or detectron2 for a detectron2 ``.yaml`` config.

MMDetection (``mmdet/.mim/configs/point_rend``): :class:`MMDetPointRendAdapter`, the real
framework on ``mmcv-lite``; PointRend's two compiled ops, ``nms`` and RoIAlign, come from
torchvision through :mod:`labglass_is.adapters.mmcv_ops_shim`, its point sampling is plain torch.
The model comes from a checkpoint of ``labglass bench train --adapter pointrend`` (which records
its config) or a checkpoint plus an mmdet config.

detectron2 (:class:`PointRendAdapter`, chosen when the model config is a ``.yaml``) is not on
PyPI; it is built from source against the user's torch. That path follows
``projects/PointRend/train_net.py``'s config setup: ``get_cfg()``, ``add_pointrend_config(cfg)``,
``merge_from_file(config)``, ``MODEL.WEIGHTS``; ``DefaultPredictor`` takes BGR frames and returns
``{"instances": Instances}`` with masks pasted at the input size.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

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
    require_file,
    require_module,
    settings_with_defaults,
    sha256_file,
)
from .mmdet_adapter import MMDetAdapter, mmdet_dry_run
from .native import from_detectron2
from .profiling import count_params

INSTALL = (
    "pip install 'git+https://github.com/facebookresearch/detectron2.git' "
    "(builds against your torch)"
)

DEFAULTS: dict[str, Any] = {"device": "cpu", "score_thresh": 0.05, "label_map": None}


class MMDetPointRendAdapter(MMDetAdapter):
    name = "pointrend"
    model_family = "PointRend"
    expected_types = ("PointRend",)


def uses_detectron2(config: str | Path | None) -> bool:
    """A detectron2 config is a ``.yaml``; mmdet's are ``.py`` (or none: recorded in ours)."""
    return config is not None and Path(config).suffix.lower() in (".yaml", ".yml")


class PointRendAdapter:
    """detectron2's PointRend (``DefaultPredictor``) for a detectron2 ``.yaml`` config."""

    name = "pointrend"

    def __init__(
        self,
        weights: str | Path,
        *,
        config: str | Path | None,
        settings: Mapping[str, Any] | None = None,
        taxonomy: Taxonomy | None = None,
        config_path: str | Path | None = None,
    ):
        self.settings = settings_with_defaults(settings, DEFAULTS, source=str(config_path or ""))
        require_module("detectron2", "detectron2", INSTALL)
        self.config = require_file(
            config, "PointRend config (projects/PointRend/configs/...)", config=config_path
        )
        self.weights = require_file(weights, "PointRend weights", config=config_path)
        from detectron2.config import get_cfg
        from detectron2.engine import DefaultPredictor
        from detectron2.projects import point_rend

        cfg = get_cfg()
        point_rend.add_pointrend_config(cfg)
        cfg.merge_from_file(str(self.config))
        cfg.MODEL.WEIGHTS = str(self.weights)
        cfg.MODEL.DEVICE = self.settings["device"]
        cfg.MODEL.ROI_HEADS.SCORE_THRESH_TEST = float(self.settings["score_thresh"])
        self.predictor = DefaultPredictor(cfg)
        self.labels = LabelMap(
            default_tax(taxonomy), explicit=self.settings["label_map"], source=str(self.weights)
        )

    def predict(
        self, images: Sequence[np.ndarray], image_ids: Sequence[int] | None = None
    ) -> list[InstancePredictions]:
        return [
            from_detectron2(self.predictor(img), self.labels, source=self.name) for img in images
        ]

    def forward_only(self, image: np.ndarray) -> Callable[[], Any] | None:
        return None  # DefaultPredictor resizes inside the call; end-to-end only

    def metadata(self) -> AdapterMetadata:
        return AdapterMetadata(
            adapter=self.name,
            framework="detectron2",
            framework_version=package_version("detectron2"),
            model=self.config.name,
            weights=str(self.weights),
            weights_sha256=sha256_file(self.weights),
            params=count_params(self.predictor.model),
            settings={**self.settings, "config": str(self.config)},
        )


def dry_run(
    config: str | Path | None, weights: str | Path | None, settings: Mapping[str, Any] | None
) -> list[DryRunCheck]:
    if not uses_detectron2(config):
        return mmdet_dry_run(config, weights, settings, family_words=("PointRend", "point_rend"))
    checks = [
        check_module("detectron2", INSTALL),
        check_file(config, "PointRend config"),
        check_file(weights, "weights"),
    ]
    if config and Path(config).is_file():
        text = Path(config).read_text(encoding="utf-8", errors="replace")
        checks.append(
            DryRunCheck(
                "config uses the PointRend ROI heads", "PointRend" in text, Path(config).name
            )
        )
    checks.append(check_settings(settings, DEFAULTS))
    return checks
