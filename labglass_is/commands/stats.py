"""``labglass stats DATASET --out DIR``: the dataset card (markdown + plots)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._output import add_overwrite_flag, refuse_overwriting_inputs


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "stats",
        help="write a dataset card (markdown tables + matplotlib plots)",
        description="DATASET is a COCO instances JSON, or a folder of train/val/test.json "
        "written by `labglass split` (adds the split-balance section).",
    )
    p.add_argument("dataset", type=Path, metavar="DATASET")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--title", default=None, help="card title (default: from the input name)")
    add_overwrite_flag(p)
    p.add_argument("--quiet", action="store_true", help="no progress reporting")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..io.coco import read_coco
    from ..splits import read_splits
    from ..stats import write_dataset_card

    refuse_overwriting_inputs(args, [args.dataset], outputs=(), folders=("out",))
    data = read_splits(args.dataset) if args.dataset.is_dir() else read_coco(args.dataset)
    title = args.title or f"Dataset card: {args.dataset.name}"
    path = write_dataset_card(data, args.out, title=title, overwrite=args.overwrite)
    print(f"dataset card: {path}")
    return 0
