"""MMDetection models built from the configs inside the ``mmdet`` wheel, and our checkpoints.

One place for what the SOLO/SOLOv2, YOLACT and PointRend adapters and their training share:

- the framework import, with the :mod:`mmcv_ops_shim` stand-in installed first (``mmcv-lite``
  ships no compiled ops) and the pinned versions checked;
- a config from ``mmdet/.mim/configs`` (or a file), adapted to LabGlass-IS: every
  ``num_classes`` set to the taxonomy's size, backbone ``init_cfg`` removed (no pretrained weights
  can be downloaded: random initialisation) and nothing in it frozen (frozen stages and norms
  only make sense for pretrained weights), the image size scaled to ours;
- a checkpoint of our own training that records the whole resolved config and the class names,
  so the adapter rebuilds exactly the trained model from the weights file alone.
"""

from __future__ import annotations

import copy
import importlib.metadata
import importlib.util
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import LabglassError, MissingDependencyError

#: what works on torch 2.14 from PyPI (mmdet 3.3.0 refuses mmcv >= 2.2; mmcv-lite has no ops)
PINS = {"mmdet": "3.3.0", "mmengine": "0.10.7", "mmcv-lite": "2.1.0"}
INSTALL = (
    'pip install --no-deps "mmengine==0.10.7" "mmcv-lite==2.1.0" && '
    'pip install "labglass_is[baselines]"'
)
#: key in our checkpoints' ``meta`` holding the resolved config (a plain dict)
META_KEY = "labglass_config"


def configs_root() -> Path:
    spec = importlib.util.find_spec("mmdet")
    if spec is None or not spec.submodule_search_locations:
        raise MissingDependencyError("MMDetection (module mmdet)", INSTALL)
    return Path(list(spec.submodule_search_locations)[0]) / ".mim" / "configs"


def ensure_mmdet() -> None:
    """Import MMDetection with the ops stand-in; one-line errors for missing or wrong versions."""
    for module in ("mmdet", "mmengine", "mmcv"):
        if importlib.util.find_spec(module) is None:
            raise MissingDependencyError(f"MMDetection (module {module})", INSTALL)
    for dist, want in PINS.items():
        if dist == "mmcv-lite" and _version("mmcv-lite") is None:
            continue  # a full mmcv build brings its own compiled ops
        have = _version(dist)
        if have != want:
            raise LabglassError(
                f"{dist} {have} is installed but the adapters are tested with {dist}=={want}; "
                f"{INSTALL}"
            )
    from . import mmcv_ops_shim

    mmcv_ops_shim.install()
    from mmdet.utils import register_all_modules
    from mmengine.logging import MMLogger

    register_all_modules(init_default_scope=True)
    # mmengine logs one INFO line per parameter when it initialises a model
    MMLogger.get_current_instance().setLevel(logging.WARNING)


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def resolve_config_file(config: str | Path) -> Path:
    """A config file path, or a name relative to the wheel's configs (``solov2/x.py``)."""
    p = Path(config).expanduser()
    if p.is_file():
        return p
    q = configs_root() / str(config)
    if q.is_file():
        return q
    raise LabglassError(f"MMDetection config not found (as a file or in {configs_root()})", path=p)


def _set_everywhere(node: Any, key: str, value: Any) -> None:
    if isinstance(node, dict):
        for k in list(node):
            if k == key:
                node[k] = value
            else:
                _set_everywhere(node[k], key, value)
    elif isinstance(node, list | tuple):
        for item in node:
            _set_everywhere(item, key, value)


def _scale(value: Any, factor: float) -> Any:
    return tuple(max(32, int(round(v * factor))) for v in value)


def _resize_pipeline(pipeline: list[Any], factor: float) -> None:
    for step in pipeline:
        if step.get("type") in ("Resize", "mmdet.Resize") and "scale" in step:
            step["scale"] = _scale(step["scale"], factor)
        elif step.get("type") in ("RandomChoiceResize", "mmdet.RandomChoiceResize"):
            step["scales"] = [_scale(s, factor) for s in step["scales"]]
        elif step.get("type") in ("RandomResize", "mmdet.RandomResize") and "scale" in step:
            step["scale"] = _scale(step["scale"], factor)


def test_resize(cfg: Any) -> tuple[tuple[int, int], bool]:
    """The test pipeline's Resize: ``scale`` (w, h) as mmdet writes it, and ``keep_ratio``."""
    for step in cfg["test_pipeline"]:
        if step.get("type") in ("Resize", "mmdet.Resize") and "scale" in step:
            w, h = step["scale"]
            return (int(w), int(h)), bool(step.get("keep_ratio", False))
    raise LabglassError("the config's test_pipeline has no Resize step to scale")


def size_factor(cfg: Any, image_size: int) -> float:
    """The factor on every scale of the config so that a 4:3 frame is seen ``image_size`` wide.

    A keep-ratio Resize fits the frame inside (long, short); the COCO configs' (1333, 800) is
    wider than 4:3, so the short side binds: it becomes 3/4 of ``image_size`` (with 640, a
    640x480 frame is seen at 640x480). A fixed-size Resize (YOLACT's 550x550 square) scales its
    long side to ``image_size``.
    """
    (w, h), keep = test_resize(cfg)
    if keep:
        # the frame's own scale is min(long * f / W, short * f / H); it is 1 for this f
        return max(image_size / max(w, h), image_size * 3 / 4 / min(w, h))
    return image_size / max(w, h)


def network_input(cfg: Any, height: int = 480, width: int = 640) -> list[int]:
    """(H, W) the network sees for a ``height`` x ``width`` frame (before padding)."""
    (w, h), keep = test_resize(cfg)
    if not keep:
        return [h, w]
    s = min(max(w, h) / max(height, width), min(w, h) / min(height, width))
    return [int(height * s + 0.5), int(width * s + 0.5)]


def labglass_config(
    config: str | Path, classes: Sequence[str], *, image_size: int | None = None
) -> dict[str, Any]:
    """The wheel's config adapted to our classes and image size, as a plain dict."""
    from mmengine.config import Config

    cfg = Config.fromfile(str(resolve_config_file(config))).to_dict()
    cfg["model"] = copy.deepcopy(cfg["model"])
    _set_everywhere(cfg["model"], "num_classes", len(classes))
    backbone = cfg["model"].get("backbone", {})
    backbone["init_cfg"] = None
    backbone.pop("pretrained", None)
    _trainable_from_scratch(backbone)
    cfg["model"].pop("pretrained", None)
    if image_size is not None:
        factor = size_factor(cfg, int(image_size))
        for key in ("train_pipeline", "test_pipeline"):
            if key in cfg:
                _resize_pipeline(cfg[key], factor)
        for loader in ("train_dataloader", "val_dataloader", "test_dataloader"):
            ds = (cfg.get(loader) or {}).get("dataset") or {}
            while "dataset" in ds:  # RepeatDataset / ConcatDataset wrappers
                ds = ds["dataset"]
            if "pipeline" in ds:
                _resize_pipeline(ds["pipeline"], factor)
    cfg["labglass"] = {
        "source_config": str(config),
        "classes": list(classes),
        "image_size": image_size,
    }
    return cfg


def _trainable_from_scratch(backbone: dict[str, Any]) -> None:
    """Unfreeze what the configs freeze for ImageNet weights. Frozen stages and batch norm
    in eval mode keep pretrained statistics; from random weights they keep a random stem and
    normalisation by mean 0, variance 1 forever (PointRend's caffe config freezes every norm
    layer), which trains a deep ResNet with no normalisation at all. Training from scratch
    needs every layer and every norm trained (He et al., "Rethinking ImageNet Pre-training")."""
    if not backbone.get("type", "").startswith("ResNet"):
        return
    backbone["frozen_stages"] = -1
    backbone["norm_eval"] = False
    norm = dict(backbone.get("norm_cfg") or {"type": "BN"})
    norm["requires_grad"] = True
    backbone["norm_cfg"] = norm


def build_model(cfg: dict[str, Any], device: str = "cpu") -> Any:
    """The detector of ``cfg`` with random initialisation, ``cfg`` attached as mmdet expects."""
    ensure_mmdet()
    from mmdet.registry import MODELS
    from mmengine.config import Config

    config = Config(copy.deepcopy(cfg))
    model = MODELS.build(config.model)
    model.init_weights()
    model.cfg = config
    model.dataset_meta = {"classes": tuple(cfg["labglass"]["classes"])}
    return model.to(device)


def save_checkpoint(model: Any, cfg: dict[str, Any], path: Path, *, extra: dict | None = None):
    """Weights plus the resolved config and classes (plain types: loadable ``weights_only``)."""
    import torch

    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        META_KEY: _plain(cfg),
        "dataset_meta": {"classes": list(cfg["labglass"]["classes"])},
        "labglass": dict(extra or {}),
    }
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    torch.save({"state_dict": state, "meta": meta}, path)
    return path


def _plain(node: Any) -> Any:
    if isinstance(node, dict):
        return {str(k): _plain(v) for k, v in node.items()}
    if isinstance(node, list | tuple):
        return type(node)(_plain(v) for v in node)
    if node is None or isinstance(node, bool | int | float | str):
        return node
    raise LabglassError(f"config value of type {type(node).__name__} cannot be stored: {node!r}")


def read_checkpoint_config(weights: Path) -> dict[str, Any] | None:
    import torch

    try:
        ckpt = torch.load(str(weights), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 — any unreadable file is one user-facing error
        raise LabglassError(f"cannot read checkpoint: {exc}", path=weights) from exc
    meta = ckpt.get("meta") if isinstance(ckpt, dict) else None
    return (meta or {}).get(META_KEY)


def load_model(
    weights: Path,
    *,
    config: str | Path | None = None,
    classes: Sequence[str],
    image_size: int | None = None,
    max_per_img: int | None = None,
    device: str = "cpu",
) -> tuple[Any, dict[str, Any]]:
    """The trained model: from the config recorded in our checkpoint, else from ``config``.

    ``max_per_img`` overrides the config's cap on detections per image (100 in the COCO
    configs), wherever its ``test_cfg`` sets one.
    """
    ensure_mmdet()
    from mmdet.apis import init_detector
    from mmengine.config import Config

    cfg = read_checkpoint_config(weights)
    if cfg is None:
        if config is None:
            raise LabglassError(
                "the checkpoint records no config (not written by labglass bench train); "
                "give the MMDetection model config",
                path=weights,
            )
        cfg = labglass_config(config, classes, image_size=image_size)
    if max_per_img is not None:
        cfg = copy.deepcopy(cfg)
        _set_everywhere(cfg["model"].get("test_cfg") or {}, "max_per_img", int(max_per_img))
    model = init_detector(Config(copy.deepcopy(cfg)), str(weights), device=device)
    return model, cfg
