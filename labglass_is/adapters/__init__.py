"""Baseline adapters: one protocol (:class:`Adapter`), one registry (:data:`ADAPTERS`).

Every model family — the project's edge-aware model, Ultralytics YOLO-seg, YOLO+FastSAM, SOLO,
YOLACT(++), PointRend, and predictions made elsewhere — is loaded with :func:`load_adapter` and
returns :class:`~labglass_is.predictions.InstancePredictions` at native resolution.
"""

from .base import Adapter, AdapterMetadata, DryRunCheck, LabelMap, sha256_file
from .baseline_config import BaselineConfig
from .registry import (
    ADAPTERS,
    AdapterSpec,
    dry_run,
    get_spec,
    load_adapter,
    load_baseline_config,
)

__all__ = [
    "ADAPTERS",
    "Adapter",
    "AdapterMetadata",
    "AdapterSpec",
    "BaselineConfig",
    "DryRunCheck",
    "LabelMap",
    "dry_run",
    "get_spec",
    "load_adapter",
    "load_baseline_config",
    "sha256_file",
]
