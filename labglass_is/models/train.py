"""Training: ``train(TrainConfig(...)) -> run directory``.

A run directory holds ``config.json``, ``last.pt`` and ``best.pt`` (weights, EMA, optimiser,
progress, RNG state, the config, the taxonomy and SHA-256 hashes of the annotation files),
``results.csv`` (one row per epoch, or per partial epoch when a time budget stops the run),
``results.png`` (loss and metric curves) and ``summary.json``.

Resume (``TrainConfig(resume=RUN_DIR_or_last.pt)``) continues exactly where the checkpoint
left off, mid-epoch included, with the stored configuration (only the budget, device,
workers, threads and progress settings come from the new config): the learning rate is a
function of the step, each epoch's sample order and every augmentation are drawn from
generators seeded by (seed, epoch[, index]), and torch's RNG state (dropout) is restored, so
an interrupted and resumed run reproduces the uninterrupted one (single process).
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..atomic import write_bytes, write_json, write_text
from ..errors import LabglassError
from ..io.coco import read_coco
from ..progress import Progress
from .checkpoint import read_checkpoint, save_checkpoint, taxonomy_to_dict
from .data import AugmentConfig, SegDataset, collate, file_sha256
from .ddp import (
    DistInfo,
    any_rank,
    barrier,
    broadcast_object,
    cleanup_distributed,
    setup_distributed,
    shard_indices,
)
from .evaluate import fitness as val_fitness
from .evaluate import validate
from .loss import LossWeights, SegLoss
from .model import EdgeYOLO, build_model
from .targets import EDGE_LABEL_KINDS

LOSS_KEYS = ("box", "seg", "obj", "cls", "edge")


@dataclass
class TrainConfig:
    """Every knob of a training run (stored in each checkpoint and in ``config.json``)."""

    data: str = ""
    images: str = ""
    val: str | None = None
    val_images: str | None = None  # defaults to ``images``
    model: str = "full"
    size: str = "s"
    epochs: int = 100
    batch: int = 16  # total over all processes
    imgsz: int = 640
    optimizer: str = "adam"  # the paper: Adam 1e-3; the authors' code: SGD 0.01
    lr: float | None = None  # None: 1e-3 for Adam, 1e-2 for SGD
    lrf: float = 0.01  # final LR fraction of the linear schedule
    momentum: float = 0.937
    weight_decay: float = 5e-4
    warmup_epochs: float = 3.0
    warmup_min_iters: int = 100
    grad_clip: float = 10.0
    seed: int = 0
    edge_label: str = "reference"
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    loss: LossWeights = field(default_factory=LossWeights)
    ema: bool = True
    ema_decay: float = 0.9999
    ema_tau: float = 2000.0
    val_every: int = 1
    save_period: int = 1  # epochs between last.pt writes (always at the end and on a stop)
    val_conf: float = 0.001
    val_iou: float = 0.6
    max_det: int = 100
    out: str | None = None  # run directory; default runs/train/<model>-<size>[-k]
    resume: str | None = None
    max_minutes: float | None = None
    # False: validation (the learning curve) does not count against max_minutes; the deadline
    # moves by each validation's time, so a budget buys the same training whatever it costs
    budget_counts_val: bool = True
    max_steps: int | None = None  # stop after this many optimiser steps in this session
    # with max_minutes: after each epoch of a fresh run, set ``epochs`` to those that fit the
    # budget at the pace measured so far, so the LR schedule ends with the budget (as
    # Ultralytics' ``time=`` does); ``epochs`` is the first plan only (docs/model.md, "Budgets")
    fit_epochs: bool = False
    device: str = "cpu"
    workers: int = 0
    amp: bool = True  # CUDA only
    # NHWC activations and weights in training: oneDNN's convolutions are faster so on CPU
    # (docs/model.md, "Training throughput"); None: on for CPU, off elsewhere (not measured).
    channels_last: bool | None = None
    threads: int | None = None
    progress: bool = True

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["augment"] = self.augment.to_dict()
        d["loss"] = self.loss.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        d = {k: v for k, v in d.items() if k in known}
        if isinstance(d.get("augment"), dict):
            d["augment"] = AugmentConfig(**d["augment"])
        if isinstance(d.get("loss"), dict):
            d["loss"] = LossWeights.from_dict(d["loss"])
        return cls(**d)


class ModelEMA:
    """Exponential moving average of weights with YOLOv5's ramp d = decay (1 - exp(-t/tau))."""

    def __init__(self, model: EdgeYOLO, decay: float, tau: float, updates: int = 0) -> None:
        self.ema = build_model(model.config.name, model.nc, model.size.name)
        self.ema.load_state_dict(model.state_dict())
        self.ema.to(next(model.parameters()).device).eval()
        for p in self.ema.parameters():
            p.requires_grad_(False)
        self.decay, self.tau, self.updates = decay, tau, updates
        self._pairs_key: tuple[int, ...] | None = None
        self._pairs_cache: tuple[list[torch.Tensor], ...] = ()

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = self.decay * (1 - math.exp(-self.updates / self.tau))
        ema_f, model_f, ema_i, model_i = self._pairs(model)
        # One call over all tensors instead of two per tensor (about 180 in a size-n model);
        # the arithmetic is the same multiply and add, so the values are bit-identical.
        torch._foreach_mul_(ema_f, d)
        torch._foreach_add_(ema_f, model_f, alpha=1 - d)
        for v, m in zip(ema_i, model_i):
            v.copy_(m)

    def _pairs(self, model: nn.Module) -> tuple[list[torch.Tensor], ...]:
        # Walking two state_dicts per step costs about as much as the update itself. The
        # parameter and buffer objects are found once and reused while they are the same
        # objects (optimiser steps, BN statistics and load_state_dict all update them in
        # place; a module conversion that replaces them is seen here and re-pairs).
        def tensors(m: nn.Module) -> dict[str, torch.Tensor]:
            return {**dict(m.named_parameters()), **dict(m.named_buffers())}

        key = tuple(map(id, (*model.parameters(), *model.buffers())))
        key += tuple(map(id, (*self.ema.parameters(), *self.ema.buffers())))
        if self._pairs_key != key:
            ours, theirs = tensors(self.ema), tensors(model)
            ema_f, model_f, ema_i, model_i = [], [], [], []
            for k in self.ema.state_dict():
                v = ours[k]
                floating = v.dtype.is_floating_point
                (ema_f if floating else ema_i).append(v)
                (model_f if floating else model_i).append(theirs[k])
            self._pairs_cache = (ema_f, model_f, ema_i, model_i)
            self._pairs_key = key
        return self._pairs_cache


def _unwrap(model: nn.Module) -> EdgeYOLO:
    return model.module if hasattr(model, "module") else model  # type: ignore[return-value]


def _param_groups(model: EdgeYOLO, weight_decay: float) -> list[dict[str, Any]]:
    """YOLOv5's three groups: decayed weights, BN weights and biases (no decay)."""
    decay, no_decay, biases = [], [], []
    for mod in model.modules():
        for name, p in mod.named_parameters(recurse=False):
            if name == "bias":
                biases.append(p)
            elif isinstance(mod, nn.BatchNorm2d):
                no_decay.append(p)
            else:
                decay.append(p)
    return [
        {"params": decay, "weight_decay": weight_decay, "kind": "weight"},
        {"params": no_decay, "weight_decay": 0.0, "kind": "bn"},
        {"params": biases, "weight_decay": 0.0, "kind": "bias"},
    ]


def make_optimizer(model: EdgeYOLO, cfg: TrainConfig) -> torch.optim.Optimizer:
    groups = _param_groups(model, cfg.weight_decay)
    lr = base_lr(cfg)
    # foreach: torch picks the per-tensor loop on CPU by default; the multi-tensor path does
    # the same arithmetic (bit-identical steps, checked in tests/test_models_train.py) with a
    # fraction of the Python dispatch.
    if cfg.optimizer == "adam":
        return torch.optim.Adam(groups, lr=lr, betas=(cfg.momentum, 0.999), foreach=True)
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(groups, lr=lr, momentum=cfg.momentum, nesterov=True, foreach=True)
    raise LabglassError(
        f"unknown optimizer {cfg.optimizer!r}; use adam or sgd", record="--optimizer"
    )


def base_lr(cfg: TrainConfig) -> float:
    if cfg.lr is not None:
        return cfg.lr
    return 1e-3 if cfg.optimizer == "adam" else 1e-2


def set_lr(
    opt: torch.optim.Optimizer, cfg: TrainConfig, epoch: int, step: int, warmup_iters: int
) -> float:
    """LR (and SGD momentum) of every group at global ``step`` in ``epoch``; returns the LR."""
    lr0 = base_lr(cfg)
    frac = epoch / max(cfg.epochs, 1)
    target = lr0 * ((1 - frac) * (1.0 - cfg.lrf) + cfg.lrf)
    for g in opt.param_groups:
        lr = target
        if step < warmup_iters:
            w = step / warmup_iters
            start = 0.1 if (g["kind"] == "bias" and cfg.optimizer == "sgd") else 0.0
            lr = start + (target - start) * w
            if cfg.optimizer == "sgd":
                g["momentum"] = 0.8 + (cfg.momentum - 0.8) * w
        g["lr"] = lr
    return target if step >= warmup_iters else opt.param_groups[0]["lr"]


def epoch_order(n: int, seed: int, epoch: int) -> list[int]:
    g = torch.Generator().manual_seed(seed * 1_000_003 + epoch)
    return torch.randperm(n, generator=g).tolist()


def _default_out(cfg: TrainConfig) -> Path:
    base = Path("runs") / "train" / f"{cfg.model}-{cfg.size}"
    out, k = base, 2
    while out.exists():
        out = base.with_name(f"{base.name}-{k}")
        k += 1
    return out


def _resume_source(resume: str) -> Path:
    p = Path(resume)
    return p / "last.pt" if p.is_dir() else p


def _check_config(cfg: TrainConfig) -> None:
    if not cfg.data or not cfg.images:
        raise LabglassError("training needs --data (COCO JSON) and --images (image folder)")
    if cfg.edge_label not in EDGE_LABEL_KINDS:
        raise LabglassError(
            f"unknown edge label {cfg.edge_label!r}; use {' or '.join(EDGE_LABEL_KINDS)}",
            record="--edge-label",
        )
    if cfg.epochs < 1 or cfg.batch < 1:
        raise LabglassError("epochs and batch must be >= 1")
    if cfg.fit_epochs and cfg.max_minutes is None:
        raise LabglassError("fit_epochs needs a time budget (max_minutes)", record="--fit-epochs")
    if cfg.imgsz % 32 or cfg.imgsz < 64:
        raise LabglassError(f"imgsz must be a multiple of 32 and >= 64, got {cfg.imgsz}")
    for p, what in ((cfg.data, "--data"), (cfg.val, "--val")):
        if p is not None and not Path(p).is_file():
            raise LabglassError("annotation file not found", path=p, record=what)
    for p, what in ((cfg.images, "--images"), (cfg.val_images, "--val-images")):
        if p is not None and not Path(p).is_dir():
            raise LabglassError("image folder not found", path=p, record=what)


def _write_log(run_dir: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        return
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in keys})
    write_text(run_dir / "results.csv", buf.getvalue())


def plot_results(run_dir: Path, rows: list[dict[str, Any]]) -> Path | None:
    """Loss components and validation metrics against epochs, as results.png."""
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [r["epoch"] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for k in (*LOSS_KEYS, "total"):
        axes[0].plot(x, [r[f"train_{k}"] for r in rows], label=k, marker="o" if len(x) < 3 else ".")
    title = "training loss (mean per step)"
    if len(rows) == 1:  # e.g. a budget stop in the first epoch: one point, said so
        title += ": one epoch, no curve yet"
    axes[0].set(title=title, xlabel="epoch", yscale="log")
    axes[0].legend(fontsize=8)
    plotted = False
    for k in ("mAP50", "mAP50_95", "box_mAP50", "box_mAP50_95", "BF", "slender_BF"):
        pts = [(r["epoch"], r[k]) for r in rows if r.get(k) not in (None, "")]
        if pts:
            axes[1].plot(*zip(*pts), label=k, marker="o" if len(pts) < 3 else ".")
            plotted = True
    axes[1].set(title="validation (percent)", xlabel="epoch", ylim=(0, 100))
    if plotted:
        axes[1].legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return write_bytes(run_dir / "results.png", buf.getvalue())


def _load_data(cfg: TrainConfig):
    train_ds = read_coco(cfg.data)
    if train_ds.num_instances == 0:
        raise LabglassError("the training set has no instances", path=cfg.data)
    val_ds = read_coco(cfg.val) if cfg.val else None
    if val_ds is not None and val_ds.taxonomy.ids != train_ds.taxonomy.ids:
        raise LabglassError(
            "validation categories differ from the training categories", path=cfg.val
        )
    hashes = {"train": file_sha256(cfg.data), "val": file_sha256(cfg.val) if cfg.val else None}
    return train_ds, val_ds, hashes


StepHook = Callable[[dict[str, Any]], None]


def train(cfg: TrainConfig, on_step: StepHook | None = None) -> Path:
    """Train (or resume) a model; returns the run directory (``best.pt``, ``last.pt``, logs).

    ``on_step`` (not stored anywhere) is called after every optimiser step with ``epoch``,
    ``batch`` (index in the epoch), ``step`` (global), ``images`` (in this step) and ``loss``;
    benchmarks time the steady state with it, without the setup or the epoch-end work.
    """
    ckpt: dict[str, Any] | None = None
    if cfg.resume:
        src = _resume_source(cfg.resume)
        ckpt = read_checkpoint(src)
        if "train_config" not in ckpt:
            raise LabglassError("checkpoint has no training state to resume", path=src)
        stored = TrainConfig.from_dict(ckpt["train_config"])
        cfg = replace(
            stored,
            resume=str(src),
            out=str(src.parent),
            max_minutes=cfg.max_minutes,
            max_steps=cfg.max_steps,
            device=cfg.device,
            workers=cfg.workers,
            threads=cfg.threads,
            progress=cfg.progress,
        )
    _check_config(cfg)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    info = setup_distributed(cfg.device)
    try:
        return _train(cfg, ckpt, info, on_step)
    finally:
        cleanup_distributed(info)


def _train(
    cfg: TrainConfig, ckpt: dict[str, Any] | None, info: DistInfo, on_step: StepHook | None = None
) -> Path:
    t_start = time.monotonic()
    deadline = None if cfg.max_minutes is None else t_start + cfg.max_minutes * 60
    train_ds, val_ds, hashes = _load_data(cfg)
    if ckpt is not None and ckpt.get("data_hashes", {}).get("train") != hashes["train"]:
        raise LabglassError(
            "the training annotations changed since this run started (hash differs); "
            "start a new run instead of resuming",
            path=cfg.data,
        )
    run_dir = Path(cfg.out) if cfg.out else _default_out(cfg)
    run_dir = Path(broadcast_path(run_dir, info))
    device = torch.device(info.device)

    torch.manual_seed(cfg.seed)
    model = build_model(cfg.model, len(train_ds.taxonomy), cfg.size).to(device)
    channels_last = device.type == "cpu" if cfg.channels_last is None else cfg.channels_last
    memory_format = torch.channels_last if channels_last else torch.contiguous_format
    # Only the layout changes, not what is computed; checkpoints load into either layout.
    model = model.to(memory_format=memory_format)
    dataset = SegDataset(train_ds, cfg.images, cfg.imgsz, cfg.augment, cfg.edge_label, cfg.seed)
    opt = make_optimizer(model, cfg)
    ema = ModelEMA(model, cfg.ema_decay, cfg.ema_tau) if cfg.ema else None
    criterion = SegLoss(model, cfg.loss, cfg.imgsz)
    use_amp = cfg.amp and device.type == "cuda"
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp)

    start_epoch, start_batch, best_fitness = 0, 0, -math.inf
    rows: list[dict[str, Any]] = []
    sums = {k: 0.0 for k in (*LOSS_KEYS, "total")}
    n_steps_epoch = 0
    elapsed_before = 0.0
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        if ema is not None and ckpt.get("ema") is not None:
            ema.ema.load_state_dict(ckpt["ema"])
            ema.updates = int(ckpt["ema_updates"])
        if ckpt.get("scaler"):
            scaler.load_state_dict(ckpt["scaler"])
        start_epoch, start_batch = int(ckpt["epoch"]), int(ckpt["next_batch"])
        best_fitness = float(ckpt["best_fitness"])
        rows = list(ckpt["rows"])
        sums = dict(ckpt["loss_sums"])
        n_steps_epoch = int(ckpt["steps_in_epoch"])
        elapsed_before = float(ckpt.get("elapsed_s", 0.0))
        torch.set_rng_state(ckpt["torch_rng"])

    ddp_model: nn.Module = model
    if info.enabled:
        ddp_model = nn.parallel.DistributedDataParallel(
            model, device_ids=[info.local_rank] if device.type == "cuda" else None
        )

    per_rank = max(cfg.batch // info.world_size, 1)
    n_batches = -(-len(shard_indices(list(range(len(dataset))), info)) // per_rank)
    warmup_iters = min(
        max(round(cfg.warmup_epochs * n_batches), cfg.warmup_min_iters),
        (cfg.epochs * n_batches) // 3,
    )
    if info.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_json(
            run_dir / "config.json",
            {
                "train_config": cfg.to_dict(),
                "arch": model.describe(),
                "params": int(sum(p.numel() for p in model.parameters())),
                "data_hashes": hashes,
                "world_size": info.world_size,
                "skipped_crowd_or_ignore_regions": dataset.skipped_regions,
                "versions": _versions(),
            },
        )

    def payload(epoch: int, next_batch: int) -> dict[str, Any]:
        return {
            "arch": model.describe(),
            "model": model.state_dict(),
            "ema": ema.ema.state_dict() if ema is not None else None,
            "ema_updates": ema.updates if ema is not None else 0,
            "optimizer": opt.state_dict(),
            "scaler": scaler.state_dict() if use_amp else None,
            "epoch": epoch,
            "next_batch": next_batch,
            "steps_in_epoch": n_steps_epoch,
            "loss_sums": dict(sums),
            "best_fitness": best_fitness,
            "rows": rows,
            "train_config": cfg.to_dict(),
            "taxonomy": taxonomy_to_dict(train_ds.taxonomy),
            "data_hashes": hashes,
            "torch_rng": torch.get_rng_state(),
            "elapsed_s": elapsed_before + time.monotonic() - t_start,
            "versions": _versions(),
        }

    stop_reason = "completed"
    epoch = start_epoch
    session_steps = 0
    last_saved = ckpt is not None  # the resumed state is on disk already

    n_val_budget = len(val_ds.images) if val_ds is not None and cfg.budget_counts_val else 0
    clock = _BudgetClock(per_rank, n_val_budget)
    val_total_s = 0.0
    # a resumed session has a deadline of its own, so only a fresh run re-plans its epochs
    fit = cfg.fit_epochs and deadline is not None and ckpt is None
    plans: list[int] = [cfg.epochs]
    t_loop = time.monotonic()
    end_s = t_end = val_before = 0.0  # the last epoch end's seconds in the budget

    def uncounted_val() -> float:
        """Validation seconds so far that the budget does not count."""
        return 0.0 if cfg.budget_counts_val else val_total_s

    def budget_spent() -> bool:
        # At least one step per session, so a tiny budget still leaves a usable checkpoint.
        if session_steps == 0:
            return False
        over = deadline is not None and clock.would_overrun(deadline)
        over = over or (cfg.max_steps is not None and session_steps >= cfg.max_steps)
        return any_rank(over, info)

    while epoch < cfg.epochs:
        dataset.set_epoch(epoch)
        order = shard_indices(epoch_order(len(dataset), cfg.seed, epoch), info)
        batches = [order[i : i + per_rank] for i in range(0, len(order), per_rank)]
        loader = torch.utils.data.DataLoader(
            dataset,
            batch_sampler=batches[start_batch:],
            collate_fn=collate,
            num_workers=cfg.workers,
            # Its own generator: the loader must not draw from torch's global RNG, or a
            # resumed run (one more loader) would see different dropout masks.
            generator=torch.Generator().manual_seed(cfg.seed * 7919 + epoch),
        )
        ddp_model.train()
        # a bar on a terminal; elsewhere a line every ~10 s and one when the epoch ends
        bar = Progress(
            len(batches) - start_batch,
            f"epoch {epoch + 1}/{cfg.epochs}",
            unit="step",
            enabled=cfg.progress and info.is_main,
        )
        stopped = False
        b_index = start_batch
        for batch in loader:
            if budget_spent():
                stopped = True
                break
            t_step = time.monotonic()
            step = epoch * n_batches + b_index
            lr = set_lr(opt, cfg, epoch, step, warmup_iters)
            imgs = batch["images"].to(device, non_blocking=True)
            imgs = imgs.contiguous(memory_format=memory_format)
            with torch.autocast(device.type, enabled=use_amp):
                out = ddp_model(imgs)
            loss, items = criterion(
                (out[0], out[1], out[2]),
                batch["targets"].to(device),
                batch["masks"].to(device),
                batch["edges"].to(device),
            )
            opt.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            scaler.unscale_(opt)
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip, foreach=True)
            scaler.step(opt)
            scaler.update()
            if ema is not None:
                ema.update(model)
            for k in LOSS_KEYS:
                sums[k] += items[k]
            sums["total"] += float(loss.detach()) / len(imgs)
            n_steps_epoch += 1
            session_steps += 1
            b_index += 1
            clock.stepped(time.monotonic() - t_step)
            bar.set_note(f"loss {sums['total'] / n_steps_epoch:.3f}, lr {lr:.2e}")
            bar.update()
            if on_step is not None:
                on_step(
                    {
                        "epoch": epoch,
                        "batch": b_index - 1,
                        "step": step,
                        "images": len(imgs),
                        "loss": float(loss.detach()),
                    }
                )
        bar.close()
        finished = b_index >= len(batches)
        if fit and finished and deadline is not None:
            # before this epoch's end is handled, so an epoch the new plan makes the last one
            # is validated and saved as the last
            now = time.monotonic()
            uncounted = uncounted_val()
            # this epoch's end (saves, logs, plots) is still to come: the last one stands in
            # for it, or the pace is too fast and the plan shrinks epoch after epoch
            planned = fit_epochs_to_budget(
                epoch + 1, now - t_loop - uncounted + end_s, deadline - now - end_s
            )
            t_end, val_before = now, uncounted
            # every rank must run the same schedule: rank 0's clock decides
            planned = int(broadcast_object(planned, info))
            if planned != cfg.epochs:
                cfg = replace(cfg, epochs=planned)
                plans.append(planned)
        if n_steps_epoch == 0:  # budget ran out before any step of this epoch
            if info.is_main and not last_saved:
                save_checkpoint(run_dir / "last.pt", payload(epoch, 0))
            stop_reason = "budget"
            break
        eval_now = finished and ((epoch + 1) % cfg.val_every == 0 or epoch + 1 == cfg.epochs)
        row: dict[str, Any] = {
            "epoch": epoch + 1,
            "steps": n_steps_epoch,
            "partial": int(not finished),
            "lr": opt.param_groups[0]["lr"],
            "time_s": round(elapsed_before + time.monotonic() - t_start, 2),
        }
        row.update({f"train_{k}": sums[k] / n_steps_epoch for k in (*LOSS_KEYS, "total")})
        last_epoch = epoch + 1 == cfg.epochs
        out_of_time = (deadline is not None and time.monotonic() > deadline) or (
            cfg.max_steps is not None and session_steps >= cfg.max_steps
        )
        periodic = last_epoch or out_of_time or (epoch + 1) % max(cfg.save_period, 1) == 0
        if info.is_main:
            scored = val_ds is not None and (eval_now or stopped)
            fitness = -row["train_total"]
            if scored:
                eval_model = ema.ema if ema is not None else model
                t_val = time.monotonic()
                headline = validate(
                    eval_model,
                    val_ds,
                    cfg.val_images or cfg.images,
                    imgsz=cfg.imgsz,
                    conf=cfg.val_conf,
                    iou=cfg.val_iou,
                    max_det=cfg.max_det,
                    device=str(device),
                )
                dt_val = time.monotonic() - t_val
                val_total_s += dt_val
                clock.validated(dt_val)
                if deadline is not None and not cfg.budget_counts_val:
                    deadline += dt_val
                fitness = val_fitness(headline)
                row.update(headline.to_dict(), fitness=fitness)
            # Without a validation set "best" is the lowest training loss among saved epochs.
            candidate = scored if val_ds is not None else (periodic or not finished)
            improved = candidate and fitness > best_fitness
            if improved:
                best_fitness = fitness
            if finished:
                rows.append(row)
                epoch_next, batch_next = epoch + 1, 0
                sums = {k: 0.0 for k in sums}
                n_steps_epoch = 0
            else:
                # The partial row goes to the CSV; the checkpoint keeps only complete rows, as
                # the resumed epoch will log its own full row.
                epoch_next, batch_next = epoch, b_index
            last_saved = False
            shown = rows if finished else [*rows, row]
            t_save = time.monotonic()
            if periodic or not finished or improved:
                ck = payload(epoch_next, batch_next)
                if periodic or not finished:
                    save_checkpoint(run_dir / "last.pt", ck)
                    last_saved = True
                if improved:
                    save_checkpoint(run_dir / "best.pt", ck)
            if periodic or not finished or scored:
                _write_log(run_dir, shown)
                plot_results(run_dir, shown)
            clock.saved(time.monotonic() - t_save)
        elif finished:
            sums = {k: 0.0 for k in sums}
            n_steps_epoch = 0
        barrier(info)
        if fit and finished:
            end_s = time.monotonic() - t_end - (uncounted_val() - val_before)
        if stopped or not finished:
            stop_reason = "budget"
            break
        epoch += 1
        start_batch = 0

    if info.is_main:
        write_json(
            run_dir / "summary.json",
            {
                "stop_reason": stop_reason,
                "epochs_completed": sum(1 for r in rows if not r["partial"]),
                "best_fitness": best_fitness if math.isfinite(best_fitness) else None,
                "last_row": rows[-1] if rows else None,
                "elapsed_s": round(elapsed_before + time.monotonic() - t_start, 2),
                "session_s": round(time.monotonic() - t_start, 2),
                "budget_s": None if cfg.max_minutes is None else cfg.max_minutes * 60,
                "budget_counts_val": cfg.budget_counts_val,
                "epochs_planned": cfg.epochs,
                "epoch_plans": plans,
                "val_s": round(val_total_s, 2),
                "threads": torch.get_num_threads(),
                "best": str(run_dir / "best.pt"),
                "last": str(run_dir / "last.pt"),
            },
        )
    barrier(info)  # other ranks return only once the run directory is complete
    return run_dir


def fit_epochs_to_budget(done: int, spent_s: float, left_s: float, margin: float = 0.02) -> int:
    """Epochs in all for a run that did ``done`` epochs in ``spent_s`` and has ``left_s`` left.

    The mean epoch so far sets the pace; ``margin`` of what is left is kept for the spread
    between epochs, so the last planned epoch ends before the deadline rather than being cut.
    """
    if done < 1 or spent_s <= 0:
        return max(done, 1)
    return done + max(0, math.floor((1.0 - margin) * max(left_s, 0.0) / (spent_s / done)))


class _BudgetClock:
    """When to stop so that a time budget covers the whole run, validation and saving included.

    A step is started only when it, the validation that follows the last step and the
    checkpoint writes all still fit before the deadline. Their durations are measured as the
    run goes; before the first validation it is estimated from the step time (a forward pass
    is about a third of a training step, plus post-processing and scoring), so even a run that
    never validated before stops in time (docs/model.md, "Budgets").
    """

    def __init__(self, batch: int, n_val_images: int) -> None:
        self.batch = max(batch, 1)
        self.n_val = n_val_images
        self.step_s: float | None = None
        self.val_s: float | None = None
        self.save_s = 1.0
        self.n_steps = 0

    def stepped(self, seconds: float) -> None:
        self.n_steps += 1
        if self.n_steps <= 2:
            # the first step of a session pays one-time costs (allocations, kernel choice, the
            # label cache of its images): the second, the first at the running rate, replaces it
            self.step_s = seconds
        else:
            # smoothed: one slow step (a page fault, a neighbour's burst) should not stop a
            # run, a machine that became busy should
            self.step_s = 0.7 * (self.step_s or seconds) + 0.3 * seconds

    def validated(self, seconds: float) -> None:
        self.val_s = seconds

    def saved(self, seconds: float) -> None:
        self.save_s = max(seconds, 0.2)

    def reserve(self) -> float:
        """Seconds the work after the last step will take."""
        step = self.step_s or 0.0
        if not self.n_val:
            val = 0.0
        elif self.val_s is not None:
            val = 1.1 * self.val_s
        else:
            val = 2.0 + self.n_val * 0.6 * step / self.batch
        return val + 1.5 * self.save_s

    def would_overrun(self, deadline: float) -> bool:
        if self.n_steps == 1:
            # the first step's time is not the rate (above): alone it never stops a run that
            # still has time (beside two burners a first step once took 20.4 s of a 45 s budget)
            return time.monotonic() > deadline
        return time.monotonic() + (self.step_s or 0.0) + self.reserve() > deadline


def broadcast_path(path: Path, info: DistInfo) -> str:
    from .ddp import broadcast_object

    return broadcast_object(str(path), info)


def _versions() -> dict[str, str]:
    import numpy

    return {
        "torch": str(torch.__version__),
        "numpy": str(numpy.__version__),
        "python": sys.version.split()[0],
    }


def load_json(path: str | Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text(encoding="utf-8"))
