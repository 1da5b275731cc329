"""SOLO / SOLOv2 through MMDetection 3.3 (``mmdet/.mim/configs/solo``, ``solov2``).

Runs the real framework on ``mmcv-lite`` (SOLO's heads call no compiled op; the import of
``mmcv.ops`` is satisfied by :mod:`labglass_is.adapters.mmcv_ops_shim`). The model comes from a
checkpoint of ``labglass bench train --adapter solo`` (which records its config), or from a
checkpoint plus a config (a file or a name in the wheel, e.g.
``solov2/solov2_r50_fpn_ms-3x_coco.py``). Deformable-conv variants (``*-dcn_*``) cannot run on
``mmcv-lite``: their first call raises an error naming the op.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .base import DryRunCheck
from .mmdet_adapter import DEFAULTS, MMDetAdapter, mmdet_dry_run
from .mmdet_models import INSTALL

__all__ = ["DEFAULTS", "INSTALL", "MMDetSOLOAdapter", "dry_run"]


class MMDetSOLOAdapter(MMDetAdapter):
    name = "solo"
    model_family = "SOLO/SOLOv2"
    expected_types = ("SOLO",)


def dry_run(
    config: str | Path | None, weights: str | Path | None, settings: Mapping[str, Any] | None
) -> list[DryRunCheck]:
    return mmdet_dry_run(config, weights, settings, family_words=("SOLO",))
