"""The one protocol every model family is scored through, and the pieces adapters share.

An adapter is built from a baseline config (``baselines/*.yaml``) plus a weights file. It takes
BGR ``uint8`` images at native resolution and returns one :class:`InstancePredictions` per image
with masks at that same resolution, taxonomy category ids (1..K) and scores in [0, 1]. It also
describes itself (:class:`AdapterMetadata`: framework and version, parameter count, FLOPs,
weights hash) and can hand the runner a closure that runs only the network forward pass, so
model-only latency is timed separately from end-to-end latency.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import importlib.util
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..errors import LabglassError, MissingDependencyError
from ..masks import mask_box_xyxy
from ..predictions import InstancePredictions
from ..taxonomy import Taxonomy, default_taxonomy


@dataclass
class AdapterMetadata:
    """What a results record says about the model that produced it."""

    adapter: str
    framework: str
    framework_version: str | None = None
    model: str | None = None
    weights: str | None = None
    weights_sha256: str | None = None
    params: int | None = None
    flops_g: float | None = None
    flops_input: list[int] | None = None  # (H, W) the FLOPs were counted at
    input_size: list[int] | None = None  # (H, W) the network sees for a 640x480 frame
    settings: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class DryRunCheck:
    """One item of a ``--dry-run``: what was checked and whether it is fine."""

    what: str
    ok: bool
    detail: str = ""

    def line(self) -> str:
        mark = "ok  " if self.ok else "FAIL"
        return f"[{mark}] {self.what}" + (f": {self.detail}" if self.detail else "")


@runtime_checkable
class Adapter(Protocol):
    """The protocol. ``image_ids`` is needed only by adapters that look predictions up by id."""

    name: str

    def predict(
        self, images: Sequence[np.ndarray], image_ids: Sequence[int] | None = None
    ) -> list[InstancePredictions]: ...

    def metadata(self) -> AdapterMetadata: ...

    def forward_only(self, image: np.ndarray) -> Callable[[], Any] | None: ...


# --------------------------------------------------------------------------------------------
# helpers shared by adapters


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while True:
            block = fh.read(chunk)
            if not block:
                break
            h.update(block)
    return h.hexdigest()


#: distributions that install a framework under another name (same module, other packaging)
_DIST_ALIASES = {"ultralytics": ("ultralytics", "ultralytics-opencv-headless")}


def package_version(dist: str) -> str | None:
    """The installed version of ``dist`` (or of a distribution packaging the same module)."""
    for name in _DIST_ALIASES.get(dist, (dist,)):
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return None


def require_module(module: str, what: str, install: str) -> None:
    """Raise the one-line :class:`MissingDependencyError` when ``module`` cannot be imported."""
    if importlib.util.find_spec(module) is None:
        raise MissingDependencyError(what, install)


def require_file(path: str | Path | None, what: str, *, config: str | Path | None = None) -> Path:
    if path is None or str(path) == "":
        raise LabglassError(f"{what} is required but was not given", path=config)
    p = Path(path).expanduser()
    if not p.is_file():
        raise LabglassError(f"{what} not found: {p}", path=config)
    return p


def check_file(path: str | Path | None, what: str) -> DryRunCheck:
    if path is None or str(path) == "":
        return DryRunCheck(what, False, "not given")
    p = Path(path).expanduser()
    return DryRunCheck(what, p.is_file(), str(p) if p.is_file() else f"missing: {p}")


def check_settings(
    settings: Mapping[str, Any] | None, defaults: Mapping[str, Any], *, detail: str = "known keys"
) -> DryRunCheck:
    """The ``settings`` item of a ``--dry-run``: does :func:`settings_with_defaults` take them?"""
    try:
        settings_with_defaults(settings, defaults, source="settings")
    except LabglassError as exc:
        return DryRunCheck("settings", False, exc.message)
    return DryRunCheck("settings", True, detail)


def check_module(module: str, install: str) -> DryRunCheck:
    found = importlib.util.find_spec(module) is not None
    return DryRunCheck(f"python module {module}", found, "importable" if found else install)


class LabelMap:
    """Model label (0-based index, or class name) to taxonomy category id.

    Default: taxonomy id = index + 1 (the authors' YOLO convention; docs/conventions.md,
    Taxonomy). When the model carries class names and every one is a taxonomy name, names win,
    so a model trained with a different class order is still scored correctly. An explicit
    ``{index: id}`` map overrides.
    """

    def __init__(
        self,
        taxonomy: Taxonomy,
        *,
        model_names: Mapping[int, str] | Sequence[str] | None = None,
        explicit: Mapping[int, int] | None = None,
        source: str = "model",
    ):
        self.taxonomy = taxonomy
        self.source = source
        if isinstance(model_names, Sequence) and not isinstance(model_names, str):
            model_names = dict(enumerate(model_names))
        self.model_names = dict(model_names or {})
        if explicit:
            self.table = {int(k): int(v) for k, v in explicit.items()}
            self.mode = "explicit"
        elif self.model_names and all(taxonomy.has_name(n) for n in self.model_names.values()):
            self.table = {int(k): taxonomy.by_name(n).id for k, n in self.model_names.items()}
            self.mode = "by_name"
        else:
            self.table = {}
            self.mode = "index_plus_one"
        for label, cid in self.table.items():
            if cid not in taxonomy.ids:
                raise LabglassError(f"label {label} maps to unknown category id {cid}", path=source)

    def __call__(self, labels: np.ndarray) -> np.ndarray:
        labels = np.asarray(labels, dtype=np.int64).reshape(-1)
        if self.mode == "index_plus_one":
            out = labels + 1
        else:
            out = np.array([self.table.get(int(v), -1) for v in labels], dtype=np.int64)
        known = set(self.taxonomy.ids)
        bad = [int(v) for v, c in zip(labels, out) if int(c) not in known]
        if bad:
            raise LabglassError(
                f"model label(s) {sorted(set(bad))} have no category in the taxonomy "
                f"(mapping {self.mode}); set settings.label_map in the baseline config",
                path=self.source,
            )
        return out

    def describe(self) -> str:
        return self.mode


def predictions_from_arrays(
    masks: np.ndarray,
    scores: np.ndarray,
    category_ids: np.ndarray,
    boxes: np.ndarray | None,
    image_shape: tuple[int, int],
    *,
    source: str,
) -> InstancePredictions:
    """Build :class:`InstancePredictions`, checking what every framework tends to get wrong.

    Masks must be at the image's native size (an adapter that forgets to paste masks back would
    otherwise be silently scored at the wrong resolution); boxes that are missing or all zero (as
    MMDetection's SOLO heads emit) are recomputed from the masks.
    """
    h, w = image_shape
    masks = np.asarray(masks)
    n = len(np.asarray(scores).reshape(-1))
    if n == 0:
        return InstancePredictions.empty(h, w)
    if masks.ndim == 4 and masks.shape[1] == 1:
        masks = masks[:, 0]
    if masks.ndim != 3 or masks.shape[0] != n:
        raise LabglassError(
            f"masks have shape {masks.shape}, expected ({n}, {h}, {w})", path=source
        )
    if masks.shape[1:] != (h, w):
        raise LabglassError(
            f"masks are {masks.shape[1]}x{masks.shape[2]} but the image is {h}x{w}; "
            "pass masks pasted back at native resolution",
            path=source,
        )
    if masks.dtype != bool:
        masks = masks >= 0.5
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    if boxes is None or np.asarray(boxes).size == 0 or not np.any(np.asarray(boxes)):
        boxes = np.array([mask_box_xyxy(m) for m in masks]).reshape(-1, 4)
    return InstancePredictions(
        masks=masks, scores=scores, category_ids=category_ids, boxes=np.asarray(boxes, float)
    )


def to_numpy(x: Any) -> np.ndarray:
    """A torch tensor (any device) or array-like as a numpy array."""
    if hasattr(x, "detach"):
        x = x.detach()
    if hasattr(x, "cpu"):
        x = x.cpu()
    if hasattr(x, "numpy"):
        return x.numpy()
    return np.asarray(x)


def settings_with_defaults(
    settings: Mapping[str, Any] | None, defaults: Mapping[str, Any], *, source: str
) -> dict[str, Any]:
    """Merge user settings over the adapter's defaults, refusing unknown keys (typos)."""
    merged = dict(defaults)
    for key, value in (settings or {}).items():
        if key not in defaults:
            raise LabglassError(
                f"unknown adapter setting {key!r}; known: {', '.join(sorted(defaults))}",
                path=source,
            )
        merged[key] = value
    return merged


def half_precision(
    settings: Mapping[str, Any], *, source: str
) -> contextlib.AbstractContextManager[Any]:
    """fp16 autocast for inference when ``settings["half"]`` is set: it needs a CUDA device,
    so on the CPU it is refused rather than quietly timed in fp32."""
    if not settings.get("half"):
        return contextlib.nullcontext()
    device = str(settings.get("device", "cpu"))
    if not device.startswith("cuda"):
        raise LabglassError(
            f"setting half=true needs a CUDA device, not device={device!r}", path=source
        )
    import torch

    return torch.autocast("cuda", dtype=torch.float16)


def default_tax(taxonomy: Taxonomy | None) -> Taxonomy:
    return taxonomy if taxonomy is not None else default_taxonomy()
