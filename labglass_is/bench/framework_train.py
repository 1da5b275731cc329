"""Train the paper's framework baselines (SOLO/SOLOv2, YOLACT, PointRend, Mask R-CNN) on COCO.

Each framework trains with its own loop and recipe, from random initialisation (no pretrained
weights can be downloaded here, and none are), under a stated budget: at most ``max_iters``
iterations and ``time_budget_s`` seconds of wall clock, whichever comes first (checked after
each iteration, so at least one runs). The last checkpoint is written (no selection on any test
split) in the form the adapter loads.

- MMDetection (``solo``, ``yolact``, ``pointrend``): the config from the mmdet wheel adapted by
  :func:`labglass_is.adapters.mmdet_models.labglass_config`, run by mmengine's ``Runner`` with an
  iteration-based loop, the config's optimiser with its lr scaled linearly from the config's base
  batch to ours (mmdet's ``--auto-scale-lr``) and its linear warm-up (the configs' step decay
  is epoch-based and far beyond a CPU budget, so it is dropped, and said so in the budget line);
  the backbone is trained whole, norms included (frozen parts only make sense for pretrained
  weights: :func:`labglass_is.adapters.mmdet_models.labglass_config`).
- torchvision (``maskrcnn``): ``maskrcnn_resnet50_fpn`` and the reference recipe of
  ``references/detection`` (SGD momentum 0.9, weight decay 1e-4, lr 0.02 per 16 images, linear
  warm-up from 1/1000, horizontal flip).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LabglassError
from ..progress import Progress
from ..taxonomy import Taxonomy, default_taxonomy

# seconds between the progress lines of the Mask R-CNN loop off a terminal (an hour's run was
# otherwise silent)
_PROGRESS_S = 60.0

#: the config each adapter trains by default (the paper's rows: R50 models)
DEFAULT_CONFIGS = {
    "solo": "solov2/solov2_r50_fpn_ms-3x_coco.py",
    "yolact": "yolact/yolact_r50_1xb8-55e_coco.py",
    "pointrend": "point_rend/point-rend_r50-caffe_fpn_ms-1x_coco.py",
}
FRAMEWORK_ADAPTERS = (*DEFAULT_CONFIGS, "maskrcnn")


@dataclass
class FrameworkTrainResult:
    weights: Path
    adapter: str
    budget: str
    iterations: int
    seconds: float
    settings: dict[str, Any] = field(default_factory=dict)


def split_classes(train_json: Path, taxonomy: Taxonomy | None = None) -> list[str]:
    """The split's category names in file order: the order mmdet's CocoDataset gives labels."""
    tax = taxonomy or default_taxonomy()
    try:
        doc = json.loads(Path(train_json).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise LabglassError(f"cannot read the training split: {exc}", path=train_json) from exc
    cats = doc.get("categories") if isinstance(doc, dict) else None
    if not isinstance(cats, list) or not cats:
        raise LabglassError("the training split has no categories", path=train_json)
    names = [str(c.get("name")) for c in cats if isinstance(c, dict)]
    unknown = [n for n in names if not tax.has_name(n)]
    if unknown:
        raise LabglassError(f"categories not in the taxonomy: {unknown}", path=train_json)
    return names


def train_framework(
    adapter: str,
    train_json: str | Path,
    images: str | Path,
    out_dir: str | Path,
    *,
    config: str | None = None,
    image_size: int = 640,
    max_iters: int = 1000,
    time_budget_s: float | None = None,
    batch_size: int = 2,
    seed: int = 0,
    threads: int = 1,
    device: str = "cpu",
) -> FrameworkTrainResult:
    """Train ``adapter``'s framework model on ``device``; the checkpoint is
    ``out_dir/<adapter>.pth``."""
    if adapter not in FRAMEWORK_ADAPTERS:
        raise LabglassError(
            f"no framework training for adapter {adapter!r}; known: {', '.join(FRAMEWORK_ADAPTERS)}"
        )
    if max_iters < 1 or image_size < 32 or batch_size < 1:
        raise LabglassError("max_iters and batch_size must be >= 1 and image_size >= 32")
    train_json, images, out_dir = Path(train_json), Path(images), Path(out_dir)
    if not images.is_dir():
        raise LabglassError("image folder not found", path=images)
    import torch

    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    _check_device(device, mmengine=adapter != "maskrcnn")
    common = dict(
        image_size=image_size,
        max_iters=max_iters,
        time_budget_s=time_budget_s,
        batch_size=batch_size,
        seed=seed,
        device=device,
    )
    if adapter == "maskrcnn":
        return _train_maskrcnn(train_json, images, out_dir, **common)
    return _train_mmdet(
        adapter, config or DEFAULT_CONFIGS[adapter], train_json, images, out_dir, **common
    )


def check_device(device: str, *, present: bool = True) -> None:
    """``device`` is ``cpu`` or ``cuda[:N]`` and, with ``present``, torch can see a CUDA device
    for it; otherwise a one-line error. The campaign and every trainer check through this."""
    import re

    if device != "cpu" and not re.fullmatch(r"cuda(:\d+)?", device):
        raise LabglassError(f"device must be cpu or cuda[:N], not {device!r}")
    if present and device != "cpu":
        import torch

        if not torch.cuda.is_available():
            raise LabglassError(f"device {device!r} asked for, but torch sees no CUDA device")


def _check_device(device: str, *, mmengine: bool) -> None:
    import torch

    check_device(device)
    # mmengine's Runner puts the model on whatever get_device() finds and takes no device
    # argument: a CPU row trained where a GPU is visible would quietly be a GPU row
    if mmengine and device == "cpu" and torch.cuda.is_available():
        raise LabglassError(
            "an MMDetection row for the CPU track was asked for on a machine with a CUDA "
            "device, which mmengine would use anyway; run it with CUDA_VISIBLE_DEVICES="
        )
    if mmengine and device not in ("cpu", "cuda", "cuda:0"):
        raise LabglassError(
            f"mmengine's Runner trains on the first visible CUDA device, not {device!r}; "
            "choose it with CUDA_VISIBLE_DEVICES and ask for cuda"
        )


def _budget_line(what: str, n: int, seconds: float, a: dict[str, Any]) -> str:
    cap = "" if a.get("time_budget_s") is None else f", wall-clock cap {a['time_budget_s']:g} s"
    on = "" if a.get("device", "cpu") == "cpu" else f", on {a['device']}"
    return (
        f"{what} from random init, {n} iterations (max {a['max_iters']}{cap}), "
        f"{seconds:.0f} s, batch {a['batch_size']}, image side {a['image_size']}, "
        f"seed {a['seed']}{on}; last checkpoint"
    )


# --------------------------------------------------------------------------------------------
# MMDetection: mmengine's Runner


def _train_mmdet(
    adapter: str,
    config: str,
    train_json: Path,
    images: Path,
    out_dir: Path,
    **a: Any,
) -> FrameworkTrainResult:
    from ..adapters import mmdet_models as mm

    mm.ensure_mmdet()
    from mmengine.hooks import Hook
    from mmengine.runner import Runner

    classes = split_classes(train_json)
    cfg = mm.labglass_config(config, classes, image_size=a["image_size"])
    run_cfg = _runner_config(cfg, train_json, images, out_dir, **a)

    budget = a["time_budget_s"]
    started = time.monotonic()

    losses: list[tuple[float, float]] = []

    class WallClockBudget(Hook):
        """Stops the loop after the iteration that crosses the wall-clock budget; keeps each
        iteration's total loss for the learning curve."""

        def after_train_iter(self, runner, batch_idx, data_batch=None, outputs=None) -> None:
            total = (outputs or {}).get("loss") if isinstance(outputs, dict) else None
            if total is not None:
                value = total.detach() if hasattr(total, "detach") else total
                losses.append((time.monotonic() - started, float(value)))
            if budget is not None and time.monotonic() - started >= budget:
                runner.train_loop.stop_training = True

    from mmengine.config import Config

    runner = Runner.from_cfg(Config(run_cfg))
    runner.register_hook(WallClockBudget(), priority="LOWEST")
    runner.train()
    seconds = time.monotonic() - started
    iters = int(runner.iter)
    weights = out_dir / f"{adapter}.pth"
    lr = run_cfg["optim_wrapper"]["optimizer"]["lr"]
    line = _budget_line(
        f"mmdet {Path(config).name} (its optimiser, lr {lr:g} scaled linearly to the batch, its "
        "warm-up, no step decay; backbone unfrozen, norms trained)",
        iters,
        seconds,
        a,
    )
    model = runner.model.module if hasattr(runner.model, "module") else runner.model
    mm.save_checkpoint(model, cfg, weights, extra={"budget": line, "iterations": iters})
    return FrameworkTrainResult(
        weights=weights,
        adapter=adapter,
        budget=line,
        iterations=iters,
        seconds=seconds,
        settings={"config": config, **a, "loss_curve": loss_curve(losses)},
    )


def loss_curve(losses: Sequence[tuple[float, float]], points: int = 100) -> list[dict[str, float]]:
    """Per-iteration ``(seconds, loss)`` as at most ``points`` window means (iteration = the
    window's last, 1-based), so that a long run's curve stays a few kilobytes in its record."""
    n = len(losses)
    if n == 0:
        return []
    edges = np.unique(np.linspace(0, n, min(points, n) + 1).round().astype(int))
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        window = losses[a:b]
        out.append(
            {
                "iteration": int(b),
                "time_s": round(window[-1][0], 2),
                "loss": float(np.mean([v for _, v in window])),
            }
        )
    return out


def _runner_config(
    cfg: dict[str, Any], train_json: Path, images: Path, out_dir: Path, **a: Any
) -> dict[str, Any]:
    import copy

    run = copy.deepcopy(cfg)
    run.pop("labglass", None)
    pipeline = run["train_pipeline"]
    run["train_dataloader"] = {
        "batch_size": a["batch_size"],
        "num_workers": 0,
        "persistent_workers": False,
        "sampler": {"type": "DefaultSampler", "shuffle": True},
        "batch_sampler": {"type": "AspectRatioBatchSampler"},
        "dataset": {
            "type": "CocoDataset",
            "data_root": "",
            "ann_file": str(train_json.resolve()),
            "data_prefix": {"img": str(images.resolve()) + "/"},
            "metainfo": {"classes": tuple(cfg["labglass"]["classes"])},
            "filter_cfg": {"filter_empty_gt": True, "min_size": 0},
            "pipeline": pipeline,
        },
    }
    for key in ("val_dataloader", "val_evaluator", "val_cfg"):
        run[key] = None
    for key in ("test_dataloader", "test_evaluator", "test_cfg"):
        run.pop(key, None)
    run["train_cfg"] = {"type": "IterBasedTrainLoop", "max_iters": a["max_iters"]}
    # the linear scaling rule, as mmdet's --auto-scale-lr applies it: the configs' lr is for
    # their base batch (16 for most, 8 for YOLACT), ours is smaller
    base = int((run.get("auto_scale_lr") or {}).get("base_batch_size") or a["batch_size"])
    optimizer = run["optim_wrapper"]["optimizer"]
    optimizer["lr"] = float(optimizer["lr"]) * a["batch_size"] / base
    run.pop("auto_scale_lr", None)
    warmups = [
        dict(s, end=min(int(s.get("end", 500)), a["max_iters"]))
        for s in run.get("param_scheduler") or []
        if s.get("type") == "LinearLR" and not s.get("by_epoch", True)
    ]
    run["param_scheduler"] = warmups or None
    run["default_hooks"] = {
        "timer": {"type": "IterTimerHook"},
        "logger": {"type": "LoggerHook", "interval": 50},
        "param_scheduler": {"type": "ParamSchedulerHook"},
        # the final weights are written by save_checkpoint (with the config the adapter needs)
        "checkpoint": {"type": "CheckpointHook", "interval": 10**9, "save_last": False},
        "sampler_seed": {"type": "DistSamplerSeedHook"},
    }
    run["log_processor"] = {"type": "LogProcessor", "window_size": 50, "by_epoch": False}
    run["log_level"] = "WARNING"
    run["visualizer"] = None
    run["work_dir"] = str(out_dir / "mmdet_work")
    run["randomness"] = {"seed": a["seed"], "deterministic": False}
    run["launcher"] = "none"
    run["load_from"] = None
    run["resume"] = False
    return run


# --------------------------------------------------------------------------------------------
# torchvision Mask R-CNN: the reference recipe in a plain loop


def _coco_targets(train_json: Path, images: Path, classes: Sequence[str]) -> list[dict[str, Any]]:
    from pycocotools.coco import COCO

    coco = COCO(str(train_json))
    by_cat = {c["id"]: classes.index(c["name"]) + 1 for c in coco.loadCats(coco.getCatIds())}
    items = []
    for img_id in sorted(coco.getImgIds()):
        info = coco.loadImgs(img_id)[0]
        anns = [
            a
            for a in coco.loadAnns(coco.getAnnIds(imgIds=img_id, iscrowd=False))
            if a["bbox"][2] >= 1 and a["bbox"][3] >= 1
        ]
        if not anns:
            continue
        boxes = np.array([[x, y, x + w, y + h] for x, y, w, h in (a["bbox"] for a in anns)])
        items.append(
            {
                "path": images / info["file_name"],
                "boxes": boxes.astype(np.float32),
                "labels": np.array([by_cat[a["category_id"]] for a in anns], dtype=np.int64),
                "masks": np.stack([coco.annToMask(a) for a in anns]).astype(np.uint8),
            }
        )
    if not items:
        raise LabglassError("the training split has no image with annotations", path=train_json)
    return items


def _load_sample(item: dict[str, Any], rng: np.random.Generator) -> tuple[Any, dict[str, Any]]:
    import cv2
    import torch

    img = cv2.imread(str(item["path"]), cv2.IMREAD_COLOR)
    if img is None:
        raise LabglassError("cannot read image", path=item["path"])
    rgb = torch.from_numpy(np.ascontiguousarray(img[:, :, ::-1])).permute(2, 0, 1).float() / 255
    boxes = torch.from_numpy(item["boxes"].copy())
    masks = torch.from_numpy(item["masks"].copy())
    if rng.random() < 0.5:  # the reference recipe's RandomHorizontalFlip(0.5)
        w = rgb.shape[-1]
        rgb, masks = rgb.flip(-1), masks.flip(-1)
        boxes = boxes[:, [2, 1, 0, 3]] * torch.tensor([-1.0, 1.0, -1.0, 1.0])
        boxes[:, [0, 2]] += w
    return rgb, {"boxes": boxes, "labels": torch.from_numpy(item["labels"]), "masks": masks}


def _train_maskrcnn(
    train_json: Path, images: Path, out_dir: Path, **a: Any
) -> FrameworkTrainResult:
    import torch

    from ..adapters.maskrcnn import build_maskrcnn, save_maskrcnn_checkpoint

    classes = split_classes(train_json)
    items = _coco_targets(train_json, images, classes)
    device = a["device"]
    model = build_maskrcnn(len(classes), a["image_size"]).to(device)
    model.train()
    lr = 0.02 * a["batch_size"] / 16
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.SGD(params, lr=lr, momentum=0.9, weight_decay=1e-4)
    warm = max(1, min(1000, a["max_iters"] - 1))
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda it: 1.0 if it >= warm else 1e-3 + (1 - 1e-3) * it / warm
    )
    rng = np.random.default_rng(a["seed"])
    started = time.monotonic()
    order: list[int] = []
    it = 0
    losses_seen: list[tuple[float, float]] = []
    budget = a["time_budget_s"]
    bar = Progress(
        None if budget is not None else a["max_iters"], "maskrcnn", unit="iteration",
        every_s=_PROGRESS_S,
    )  # fmt: skip
    while it < a["max_iters"]:
        batch = []
        for _ in range(a["batch_size"]):
            if not order:
                order = list(rng.permutation(len(items)))
            batch.append(_load_sample(items[order.pop()], rng))
        losses = model(
            [b[0].to(device) for b in batch],
            [{k: v.to(device) for k, v in b[1].items()} for b in batch],
        )
        loss = sum(losses.values())
        if not torch.isfinite(loss):
            raise LabglassError(f"Mask R-CNN loss is not finite at iteration {it}: {losses}")
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        it += 1
        losses_seen.append((time.monotonic() - started, float(loss.detach())))
        cap = "" if budget is None else f" of a {budget:.0f} s budget"
        bar.set_note(f"loss {losses_seen[-1][1]:.3f}, lr {opt.param_groups[0]['lr']:.2g}{cap}")
        bar.update()
        # checked after the step, as the mmdet hook does: every run trains at least once
        if budget is not None and time.monotonic() - started >= budget:
            break
    bar.close()
    seconds = time.monotonic() - started
    line = _budget_line(
        f"torchvision maskrcnn_resnet50_fpn (reference recipe, lr {lr:g})", it, seconds, a
    )
    weights = out_dir / "maskrcnn.pth"
    save_maskrcnn_checkpoint(
        model, weights, classes=classes, image_size=a["image_size"], budget=line
    )
    return FrameworkTrainResult(
        weights=weights,
        adapter="maskrcnn",
        budget=line,
        iterations=it,
        seconds=seconds,
        settings={**a, "loss_curve": loss_curve(losses_seen)},
    )
