"""YOLACT through MMDetection 3.3, and YOLACT / YOLACT++ from a checkout of ``dbolya/yolact``.

Without ``settings.checkout``, ``yolact`` is :class:`MMDetYolactAdapter`: MMDetection's YOLACT
(``mmdet/.mim/configs/yolact``), the real framework on ``mmcv-lite`` (YOLACT calls no compiled
op), from a checkpoint of ``labglass bench train --adapter yolact`` (which records its config) or
a checkpoint plus an mmdet config. YOLACT++ needs DCNv2 (deformable convs), which neither
mmcv-lite nor the stand-in ops provide, so ``yolact++`` is the upstream checkout only.

The upstream code is not a package: the user clones it (and for YOLACT++ builds its DCNv2
extension) and passes the checkout path in ``settings.checkout``. Inference follows the upstream
``eval.py``: ``set_cfg(config)``, ``Yolact().load_weights(w)``, ``FastBaseTransform`` on the BGR
frame, ``net(batch)``, then ``layers.output_utils.postprocess(preds, w, h, crop_masks=True)``, whose
``[classes, scores, boxes, masks]`` output :func:`~labglass_is.adapters.native.from_yolact`
converts.
"""

from __future__ import annotations

import sys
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
    check_settings,
    default_tax,
    require_file,
    settings_with_defaults,
    sha256_file,
)
from .mmdet_adapter import MMDetAdapter, mmdet_dry_run
from .native import from_yolact
from .profiling import count_params

INSTALL = (
    "git clone https://github.com/dbolya/yolact && pass settings.checkout=<that folder> "
    "(YOLACT++ also: cd yolact/external/DCNv2 && python setup.py build develop)"
)
UPSTREAM_FILES = ("yolact.py", "data/config.py", "layers/output_utils.py", "utils/augmentations.py")

DEFAULTS: dict[str, Any] = {
    "checkout": None,
    "config": "yolact_base_config",
    "score_threshold": 0.0,
    "top_k": 100,
    "device": "cpu",
    "label_map": None,
}


def _checkout(settings: Mapping[str, Any], source: str) -> Path:
    raw = settings.get("checkout")
    if not raw:
        raise LabglassError(
            f"settings.checkout (the yolact checkout) is required; {INSTALL}", path=source
        )
    path = Path(str(raw)).expanduser()
    missing = [f for f in UPSTREAM_FILES if not (path / f).is_file()]
    if missing:
        raise LabglassError(
            f"{path} is not a yolact checkout (missing {', '.join(missing)})", path=source
        )
    return path


class MMDetYolactAdapter(MMDetAdapter):
    name = "yolact"
    model_family = "YOLACT"
    expected_types = ("YOLACT",)


def uses_checkout(settings: Mapping[str, Any] | None) -> bool:
    """The upstream code is used exactly when a checkout is given."""
    return bool((settings or {}).get("checkout"))


class YolactAdapter:
    """Upstream YOLACT from ``settings.checkout``."""

    name = "yolact"
    plus_plus = False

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
        self.checkout = _checkout(self.settings, src)
        self.weights = require_file(weights, "YOLACT weights", config=config_path)
        if self.plus_plus and not _dcn_built(self.checkout):
            raise LabglassError(
                f"YOLACT++ needs DCNv2 built in {self.checkout}; {INSTALL}", path=src
            )
        import torch

        sys.path.insert(0, str(self.checkout))
        from data import cfg, set_cfg  # type: ignore[import-not-found]
        from layers.output_utils import postprocess  # type: ignore[import-not-found]
        from utils.augmentations import FastBaseTransform  # type: ignore[import-not-found]
        from yolact import Yolact  # type: ignore[import-not-found]

        set_cfg(self.settings["config"])
        cfg.mask_proto_debug = False
        self._postprocess = postprocess
        self._transform = FastBaseTransform()
        self._torch = torch
        net = Yolact()
        net.load_weights(str(self.weights))
        net.eval()
        self.net = net.to(self.settings["device"])
        names = list(getattr(cfg.dataset, "class_names", []) or [])
        self.labels = LabelMap(
            default_tax(taxonomy),
            model_names=names or None,
            explicit=self.settings["label_map"],
            source=str(self.weights),
        )

    def _batch(self, img: np.ndarray) -> Any:
        frame = (
            self._torch.from_numpy(np.ascontiguousarray(img)).float().to(self.settings["device"])
        )
        return self._transform(frame.unsqueeze(0))

    def predict(
        self, images: Sequence[np.ndarray], image_ids: Sequence[int] | None = None
    ) -> list[InstancePredictions]:
        out = []
        for img in images:
            h, w = img.shape[:2]
            with self._torch.no_grad():
                preds = self.net(self._batch(img))
                t = self._postprocess(
                    preds, w, h, crop_masks=True, score_threshold=self.settings["score_threshold"]
                )
            out.append(
                from_yolact(t, (h, w), self.labels, top_k=self.settings["top_k"], source=self.name)
            )
        return out

    def forward_only(self, image: np.ndarray) -> Callable[[], Any] | None:
        batch = self._batch(image)

        def run() -> Any:
            with self._torch.no_grad():
                return self.net(batch)

        return run

    def metadata(self) -> AdapterMetadata:
        return AdapterMetadata(
            adapter=self.name,
            framework="yolact (upstream checkout)",
            framework_version=_git_head(self.checkout),
            model=self.settings["config"],
            weights=str(self.weights),
            weights_sha256=sha256_file(self.weights),
            params=count_params(self.net),
            settings={**self.settings, "checkout": str(self.checkout)},
        )


class YolactPlusPlusAdapter(YolactAdapter):
    name = "yolact++"
    plus_plus = True


def _dcn_built(checkout: Path) -> bool:
    dcn = checkout / "external" / "DCNv2"
    return any(dcn.glob("_ext*.so")) or any(dcn.glob("build/**/_ext*.so"))


def _git_head(checkout: Path) -> str | None:
    head = checkout / ".git" / "HEAD"
    try:
        ref = head.read_text().strip()
        if ref.startswith("ref:"):
            return (checkout / ".git" / ref.split(" ", 1)[1]).read_text().strip()[:12]
        return ref[:12]
    except OSError:
        return None


def dry_run(
    weights: str | Path | None,
    settings: Mapping[str, Any] | None,
    *,
    plus_plus: bool,
    config: str | Path | None = None,
) -> list[DryRunCheck]:
    if not plus_plus and not uses_checkout(settings):
        return mmdet_dry_run(config, weights, settings, family_words=("YOLACT",))
    s = dict(settings or {})
    checks: list[DryRunCheck] = []
    try:
        path = _checkout(s, "settings")
        checks.append(DryRunCheck("yolact checkout", True, str(path)))
        cfg_text = (path / "data" / "config.py").read_text(encoding="utf-8", errors="replace")
        name = str(s.get("config") or DEFAULTS["config"])
        checks.append(
            DryRunCheck(f"config {name} defined in data/config.py", f"{name} =" in cfg_text)
        )
        if plus_plus:
            checks.append(
                DryRunCheck("DCNv2 extension built", _dcn_built(path), str(path / "external/DCNv2"))
            )
    except LabglassError as exc:
        checks.append(DryRunCheck("yolact checkout", False, exc.message))
    checks.append(check_file(weights, "weights"))
    checks.append(check_settings(s, DEFAULTS))
    return checks
