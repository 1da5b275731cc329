"""``labglass train``: train an edge-aware YOLOv5-Seg model (or resume a run)."""

from __future__ import annotations

import argparse
import json
import os

from ..threads import add_threads_flag
from ._output import add_output_flags, refuse_overwriting_inputs, save_report


def register(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train an edge-aware YOLOv5-Seg model on COCO data",
        description="Train one configuration of the edge-aware model (docs/model.md) on COCO "
        "annotations, validating with the benchmark's metrics; writes last.pt, best.pt, "
        "results.csv and summary.json into the run folder. --resume continues a run exactly.",
    )
    p.add_argument(
        "--model", default="full", help="baseline, simam, p2, p2-edge, full, full-lite, full-fast"
    )
    p.add_argument("--size", default="s", choices=["n", "s", "m"], help="width/depth (default s)")
    p.add_argument("--data", help="training annotations (COCO JSON)")
    p.add_argument("--val", help="validation annotations (COCO JSON)")
    p.add_argument("--images", help="image folder (file_name is relative to it)")
    p.add_argument("--val-images", help="validation image folder (default: --images)")
    p.add_argument("--epochs", type=int, default=None, help="default 100")
    p.add_argument("--batch", type=int, default=16, help="total batch size")
    p.add_argument("--imgsz", type=int, default=640)
    p.add_argument("--optimizer", choices=["adam", "sgd"], default="adam")
    p.add_argument("--lr", type=float, default=None, help="default 1e-3 (adam) / 1e-2 (sgd)")
    p.add_argument("--resume", metavar="RUN", help="run directory or last.pt to continue")
    p.add_argument("--out", metavar="RUNDIR", help="run directory (default runs/train/...)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--edge-label", choices=["reference", "contour"], default="reference")
    p.add_argument("--max-minutes", type=float, default=None, help="stop after this wall time")
    p.add_argument(
        "--fit-epochs",
        action="store_true",
        help="with --max-minutes: re-plan the epochs after each one so the LR schedule ends "
        "with the budget (--epochs is the first plan)",
    )
    p.add_argument("--mosaic", type=float, default=0.0, help="mosaic probability (authors: 1.0)")
    p.add_argument("--scale", type=float, default=0.0, help="random scale +- (authors: 0.5)")
    p.add_argument("--no-ema", action="store_true")
    p.add_argument("--edge-weight", type=float, default=2.0, help="Dice edge loss weight")
    p.add_argument("--val-every", type=int, default=1)
    p.add_argument("--save-period", type=int, default=1)
    p.add_argument("--device", default="cpu", help="cpu or cuda[:i]")
    p.add_argument("--workers", type=int, default=0, help="DataLoader worker processes (default 0)")
    add_threads_flag(p)
    add_output_flags(p, what="run summary", progress=True)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    # the run folder is resumable (--resume continues it): refused only when it hits an input;
    # checked before torch is imported, which takes seconds
    roots = [args.images, args.val_images]
    refuse_overwriting_inputs(args, [args.data, args.val], folders=("out",), roots=roots)
    from ..models.data import AugmentConfig
    from ..models.loss import LossWeights
    from ..models.train import TrainConfig, train
    from ..threads import apply_threads, plan_threads

    plan = apply_threads(plan_threads(args.threads, args.workers))
    cfg = TrainConfig(
        data=args.data or "",
        images=args.images or "",
        val=args.val,
        val_images=args.val_images,
        model=args.model,
        size=args.size,
        epochs=args.epochs if args.epochs is not None else 100,
        batch=args.batch,
        imgsz=args.imgsz,
        optimizer=args.optimizer,
        lr=args.lr,
        seed=args.seed,
        edge_label=args.edge_label,
        augment=AugmentConfig(
            mosaic=args.mosaic, scale=args.scale, translate=0.1 * bool(args.scale)
        ),
        loss=LossWeights(edge=args.edge_weight),
        ema=not args.no_ema,
        val_every=args.val_every,
        save_period=args.save_period,
        out=args.out,
        resume=args.resume,
        max_minutes=args.max_minutes,
        fit_epochs=args.fit_epochs,
        device=args.device,
        workers=args.workers,
        threads=plan.threads,
        progress=not args.quiet,
    )
    if args.resume and args.epochs is not None:
        from ..errors import LabglassError

        raise LabglassError("a resumed run keeps its stored --epochs", record="--epochs")
    if not args.resume:
        from ..models.configs import get_config

        get_config(cfg.model)  # a clear error for an unknown name before any data is read
    run_dir = train(cfg)
    if int(os.environ.get("RANK", "0")) != 0:
        return 0  # under torchrun only rank 0 reports
    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    save_report(args, summary)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"run: {run_dir}")
        print(f"stopped: {summary['stop_reason']}; epochs completed: {summary['epochs_completed']}")
        print(f"best: {summary['best']}  last: {summary['last']}")
    return 0
