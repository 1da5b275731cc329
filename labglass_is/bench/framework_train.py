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

Both loops can resume. Every ``_STATE_EVERY_S`` seconds of training, and when interrupted
(Ctrl-C), the loop's state goes to ``out_dir/<adapter>.resume.pt(h)`` with the settings it
belongs to and the budget spent so far. Run the same command again and it continues from
there: the iteration count, the learning-rate schedule, the loss curve and the wall-clock budget
carry on where they stopped, and the state is removed once the final checkpoint is written. A
state written under other settings is ignored (and said so), never mixed in. The Mask R-CNN loop
resumes exactly (the same weights as a run never interrupted); mmengine's loop re-reads the data
it had already trained on to reach its place in the data order, and that time is not counted.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_path
from ..errors import LabglassError
from ..progress import Progress
from ..taxonomy import Taxonomy, default_taxonomy

# seconds between the progress lines of the Mask R-CNN loop off a terminal (an hour's run was
# otherwise silent)
_PROGRESS_S = 60.0
# seconds of training between two saves of the resume state (an R50 state is ~0.5 GB to write)
_STATE_EVERY_S = 300.0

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
    resume: bool = True,
) -> FrameworkTrainResult:
    """Train ``adapter``'s framework model on ``device``; the checkpoint is
    ``out_dir/<adapter>.pth``. ``resume``: continue from a resume state of the same settings in
    ``out_dir`` (see the module's docstring); False starts afresh and replaces it."""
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
    config = None if adapter == "maskrcnn" else config or DEFAULT_CONFIGS[adapter]
    state = _ResumeState(adapter, config, train_json, images, out_dir, common, resume)
    if adapter == "maskrcnn":
        return _train_maskrcnn(train_json, images, out_dir, state, **common)
    assert config is not None
    return _train_mmdet(adapter, config, train_json, images, out_dir, state, **common)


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


class _ResumeState:
    """Where a framework loop's resume state lives, and whether the one there is ours.

    ``key`` holds every setting that decides the training (the split by the SHA-256 of its
    bytes): a state is only resumed by a run whose key is equal.
    """

    def __init__(
        self,
        adapter: str,
        config: str | None,
        train_json: Path,
        images: Path,
        out_dir: Path,
        settings: dict[str, Any],
        resume: bool,
    ) -> None:
        import hashlib

        self.adapter = adapter
        self.path = out_dir / f"{adapter}.resume.{'pt' if adapter == 'maskrcnn' else 'pth'}"
        try:
            split_hash = hashlib.sha256(train_json.read_bytes()).hexdigest()
        except OSError as exc:
            raise LabglassError(f"cannot read the training split: {exc}", path=train_json) from exc
        self.key = {
            "adapter": adapter,
            "config": config,
            "train_sha256": split_hash,
            "images": str(images.resolve()),
            **{k: settings[k] for k in sorted(settings)},
        }
        self.resume = resume
        self.saved_at = time.monotonic()

    def load(self) -> dict[str, Any] | None:
        """The labglass part of the state (``key``, ``elapsed_s``, ``losses``, the loop's own
        entries), or None when there is none to resume; a state of other settings or one that
        cannot be read is reported on stderr and ignored."""
        import torch

        if not self.resume or not self.path.is_file():
            return None
        try:
            doc = torch.load(self.path, map_location="cpu", weights_only=False)
            ours = doc["labglass"] if "labglass" in doc else doc["meta"]["labglass"]
        except Exception as exc:  # a torn or foreign file: training afresh is the safe answer
            print(f"{self.path}: unreadable resume state ({exc}); training afresh", file=sys.stderr)
            return None
        if ours.get("key") != self.key:
            differ = sorted(
                k for k in set(self.key) | set(ours.get("key") or {})
                if (ours.get("key") or {}).get(k) != self.key.get(k)
            )  # fmt: skip
            print(
                f"{self.path}: resume state of other settings ({', '.join(differ)}); "
                "training afresh",
                file=sys.stderr,
            )
            return None
        if "meta" in doc:  # mmengine's checkpoint: the loop's iteration is its own
            ours["iterations"] = int(doc["meta"]["iter"])
        return ours

    def labglass(self, elapsed_s: float, losses: list[tuple[float, float]], **more: Any) -> dict:
        return {"key": self.key, "elapsed_s": elapsed_s, "losses": list(losses), **more}

    def due(self) -> bool:
        return time.monotonic() - self.saved_at >= _STATE_EVERY_S

    def write(self, document: dict[str, Any]) -> None:
        """Write ``document`` atomically (a kill while writing leaves the previous state)."""
        import torch

        self.write_by_name(lambda tmp: torch.save(document, tmp))

    def write_by_name(self, save: Callable[[Path], Any]) -> None:
        """Atomically, with ``save(path)`` writing the state to a temporary sibling by name
        (mmengine's ``save_checkpoint`` takes a folder and a file name)."""
        with atomic_path(self.path) as tmp:
            save(tmp)
        self.saved_at = time.monotonic()

    def announce(self, ours: dict[str, Any], iterations: int) -> None:
        print(
            f"{self.adapter}: resuming {self.path} at iteration {iterations}, "
            f"{ours['elapsed_s']:.0f} s of training done",
            file=sys.stderr,
        )

    def finished(self) -> None:
        self.path.unlink(missing_ok=True)


class _StopAtIterationEnd:
    """Ctrl-C (SIGINT) or SIGTERM during training: finish the iteration under way, save the
    resume state, then stop with KeyboardInterrupt. Stopping inside a step could save weights
    the optimiser had half updated. A second signal stops at once, as it always did."""

    def __init__(self) -> None:
        self.requested: int | None = None
        self._before: dict[int, Any] = {}

    def __enter__(self) -> _StopAtIterationEnd:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():  # handlers live there only
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._before[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        import signal

        self.requested = signum
        for sig, handler in self._before.items():  # the next one is not deferred
            signal.signal(sig, handler)
        self._before.clear()

    def __exit__(self, *exc: object) -> None:
        import signal

        for sig, handler in self._before.items():
            signal.signal(sig, handler)
        self._before.clear()


# --------------------------------------------------------------------------------------------
# MMDetection: mmengine's Runner


def _train_mmdet(
    adapter: str,
    config: str,
    train_json: Path,
    images: Path,
    out_dir: Path,
    state: _ResumeState,
    **a: Any,
) -> FrameworkTrainResult:
    from ..adapters import mmdet_models as mm

    mm.ensure_mmdet()
    from mmengine.hooks import Hook
    from mmengine.runner import Runner

    classes = split_classes(train_json)
    cfg = mm.labglass_config(config, classes, image_size=a["image_size"])
    run_cfg = _runner_config(cfg, train_json, images, out_dir, **a)
    ours = state.load()
    if ours is not None:  # mmengine's own resume: weights, optimiser, schedules, iteration
        run_cfg["load_from"], run_cfg["resume"] = _RESUME_SCHEME + str(state.path), True
        _register_resume_scheme()

    budget = a["time_budget_s"]
    started = time.monotonic()
    losses: list[tuple[float, float]] = [] if ours is None else list(ours["losses"])
    stop = _StopAtIterationEnd()

    def write_state(runner: Any) -> None:
        meta = {"labglass": state.labglass(time.monotonic() - started, losses)}
        state.write_by_name(
            lambda tmp: runner.save_checkpoint(str(tmp.parent), tmp.name, meta=meta, by_epoch=False)
        )

    class WallClockBudget(Hook):
        """Stops the loop after the iteration that crosses the wall-clock budget; keeps each
        iteration's total loss for the learning curve; saves the resume state."""

        def before_train(self, runner) -> None:
            nonlocal started
            if ours is not None:
                started = time.monotonic() - float(ours["elapsed_s"])
                if budget is not None and float(ours["elapsed_s"]) >= budget:
                    runner.train_loop.stop_training = True  # spent: only the checkpoint is left

        def before_train_iter(self, runner, batch_idx, data_batch=None) -> None:
            nonlocal started
            if ours is not None and not getattr(self, "clock_set", False):
                # a resumed session counts from its first iteration: building the model and
                # re-reading the data already trained on are not training
                started = time.monotonic() - float(ours["elapsed_s"])
                self.clock_set = True

        def after_train_iter(self, runner, batch_idx, data_batch=None, outputs=None) -> None:
            total = (outputs or {}).get("loss") if isinstance(outputs, dict) else None
            if total is not None:
                value = total.detach() if hasattr(total, "detach") else total
                losses.append((time.monotonic() - started, float(value)))
            out_of_time = budget is not None and time.monotonic() - started >= budget
            if out_of_time:
                runner.train_loop.stop_training = True
            last = runner.iter + 1 >= runner.train_loop.max_iters
            if stop.requested is not None or (state.due() and not out_of_time and not last):
                write_state(runner)
            if stop.requested is not None:
                runner.train_loop.stop_training = True

    from mmengine.config import Config

    runner = Runner.from_cfg(Config(run_cfg))
    runner.register_hook(WallClockBudget(), priority="LOWEST")
    with stop:
        if ours is not None:
            state.announce(ours, int(ours["iterations"]))
        runner.train()
    if stop.requested is not None:
        print(f"{adapter}: stopped; resume state saved to {state.path}", file=sys.stderr)
        raise KeyboardInterrupt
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
    state.finished()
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


# mmengine 0.10 reads checkpoints with torch.load's default, which torch >= 2.6 made
# weights_only: its own checkpoints (message hub, config text) are then refused. The resume
# state is a file this module wrote into the output folder, read through a scheme of its own.
_RESUME_SCHEME = "labglass-resume://"


def _register_resume_scheme() -> None:
    from mmengine.runner import CheckpointLoader

    def load_resume_state(filename: str, map_location: Any = None) -> Any:
        import torch

        path = filename[len(_RESUME_SCHEME) :]
        return torch.load(path, map_location=map_location, weights_only=False)

    CheckpointLoader.register_scheme(_RESUME_SCHEME, load_resume_state, force=True)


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
    train_json: Path, images: Path, out_dir: Path, state: _ResumeState, **a: Any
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
    order: list[int] = []
    it = 0
    losses_seen: list[tuple[float, float]] = []
    elapsed_before = 0.0
    ours = state.load()
    if ours is not None:
        model.load_state_dict(ours["model"])
        opt.load_state_dict(ours["optimizer"])
        sched.load_state_dict(ours["scheduler"])
        rng.bit_generator.state = ours["numpy_rng"]
        torch.set_rng_state(ours["torch_rng"])
        order, it = list(ours["order"]), int(ours["iterations"])
        losses_seen, elapsed_before = list(ours["losses"]), float(ours["elapsed_s"])
        state.announce(ours, it)
        del ours  # its tensors are in the model and optimiser now
    started = time.monotonic() - elapsed_before

    def save_state() -> None:
        doc = state.labglass(
            time.monotonic() - started,
            losses_seen,
            model=model.state_dict(),
            optimizer=opt.state_dict(),
            scheduler=sched.state_dict(),
            numpy_rng=rng.bit_generator.state,
            torch_rng=torch.get_rng_state(),
            order=order,
            iterations=it,
        )
        state.write({"labglass": doc})

    budget = a["time_budget_s"]
    bar = Progress(
        None if budget is not None else a["max_iters"], "maskrcnn", unit="iteration",
        every_s=_PROGRESS_S, initial=it,
    )  # fmt: skip
    out_of_time = budget is not None and it > 0 and time.monotonic() - started >= budget
    with _StopAtIterationEnd() as stop:
        while it < a["max_iters"] and not out_of_time:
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
            out_of_time = budget is not None and time.monotonic() - started >= budget
            if stop.requested is not None:
                bar.close()
                save_state()
                print(f"maskrcnn: stopped; resume state saved to {state.path}", file=sys.stderr)
                raise KeyboardInterrupt
            if state.due() and it < a["max_iters"] and not out_of_time:
                save_state()
    bar.close()
    seconds = time.monotonic() - started
    line = _budget_line(
        f"torchvision maskrcnn_resnet50_fpn (reference recipe, lr {lr:g})", it, seconds, a
    )
    weights = out_dir / "maskrcnn.pth"
    save_maskrcnn_checkpoint(
        model, weights, classes=classes, image_size=a["image_size"], budget=line
    )
    state.finished()
    return FrameworkTrainResult(
        weights=weights,
        adapter="maskrcnn",
        budget=line,
        iterations=it,
        seconds=seconds,
        settings={**a, "loss_curve": loss_curve(losses_seen)},
    )
