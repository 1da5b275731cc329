"""Train an Ultralytics YOLO-seg baseline on a COCO split (for the leaderboard's measured rows).

The split is converted with :func:`labglass_is.io.yolo_seg.write_yolo_seg` (lossy steps are
counted in its report), the model is built from Ultralytics' yaml (random initialisation: no
pretrained weights exist offline, and none are downloaded) and trained on the CPU with a stated
budget; the last checkpoint is returned (no selection on the test split).
"""

from __future__ import annotations

import csv
import importlib.util
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import LabglassError
from ..io.coco import read_coco


@dataclass
class UltralyticsTrainResult:
    weights: Path
    budget: str
    conversion: dict[str, Any]


def train_ultralytics_seg(
    train_json: Path,
    images: Path,
    out_dir: Path,
    *,
    model_yaml: str = "yolo11n-seg.yaml",
    epochs: int = 3,
    imgsz: int = 320,
    batch: int = 4,
    seed: int = 0,
    threads: int = 1,
    time_hours: float | None = None,
    single_cls: bool = False,
    device: str = "cpu",
) -> UltralyticsTrainResult:
    """Train ``model_yaml`` from scratch; ``time_hours`` makes the budget wall-clock
    (Ultralytics then sets the epochs that fit it, so its schedule runs to the end), and
    ``single_cls`` trains one class-agnostic "object" class (FastSAM's training)."""
    from ..adapters.base import require_module
    from ..adapters.ultralytics_seg import INSTALL, ensure_offline, keep_torch_threads
    from ..io.yolo_seg import write_yolo_seg

    require_module("ultralytics", "Ultralytics", INSTALL)
    ensure_offline()
    import torch
    from ultralytics import YOLO

    torch.set_num_threads(threads)
    keep_torch_threads()
    ds = read_coco(train_json)
    for im in ds.images:
        im.attributes["split"] = "train"
    yolo_dir = out_dir / "yolo_seg"
    rep = write_yolo_seg(ds, yolo_dir, image_root=images, link=True)
    data_yaml = yolo_dir / "data.yaml"
    if not data_yaml.is_file():
        raise LabglassError("write_yolo_seg wrote no data.yaml", path=yolo_dir)
    model = YOLO(model_yaml)
    if importlib.util.find_spec("polars") is None:
        model.add_callback("on_pretrain_routine_start", _results_without_polars)
    kwargs: dict[str, Any] = {
        "data": str(data_yaml),
        "epochs": epochs,
        "imgsz": imgsz,
        "batch": batch,
        "device": device,
        "workers": 0,
        "seed": seed,
        "deterministic": True,
        "pretrained": False,
        # mixed precision where the edge model's trainer uses it too (CUDA); Ultralytics' own
        # AMP check wants to download a model, so it warns offline and keeps AMP on
        "amp": device != "cpu",
        "plots": False,
        "val": False,
        "project": str(out_dir.resolve()),
        "name": "train",
        "exist_ok": True,
        "verbose": False,
        # the same optimiser as the project's models get (the paper's Adam at 1e-3)
        "optimizer": "Adam",
        "lr0": 1e-3,
    }
    # Ultralytics' ``time`` *replaces* ``epochs`` by as many epochs as fit in the time: right
    # for a wall-clock budget, wrong for an epoch budget (the default, None, keeps epochs).
    if time_hours is not None:
        kwargs["time"] = float(time_hours)
    if single_cls:
        kwargs["single_cls"] = True
    model.train(**kwargs)
    last = out_dir / "train" / "weights" / "last.pt"
    if not last.is_file():
        raise LabglassError("Ultralytics training wrote no last.pt", path=out_dir)
    span = f"{epochs} epochs" if time_hours is None else f"{time_hours * 60:g} min wall-clock"
    budget = (
        f"{model_yaml} from scratch, {span}, imgsz {imgsz}, batch {batch}, Adam lr0 1e-3, "
        f"Ultralytics' default augmentation{', one class' if single_cls else ''}, seed {seed}, "
        + (f"{threads} CPU thread(s)" if device == "cpu" else f"{device}, AMP")
        + "; last checkpoint"
    )
    return UltralyticsTrainResult(
        weights=last,
        budget=budget,
        conversion={"lossy": dict(rep.lossy), "images": dict(rep.images), "notes": rep.notes},
    )


def _results_without_polars(trainer: Any) -> None:
    """Ultralytics reads its results.csv back with polars only to store it in the checkpoint;
    where polars is missing (the GPU image: its 52 MB wheel does not fit the transfer) the
    stdlib reads it instead, column by column as polars' ``to_dict`` gives it."""

    def read_results_csv() -> dict[str, list[Any]]:
        try:
            with open(trainer.csv, encoding="utf-8", newline="") as fh:
                rows = list(csv.reader(fh))
        except OSError:
            return {}
        if not rows:
            return {}
        cols: dict[str, list[Any]] = {name: [] for name in rows[0]}
        for row in rows[1:]:
            for name, value in zip(rows[0], row):
                try:
                    cols[name].append(float(value))
                except ValueError:
                    cols[name].append(value)
        return cols

    trainer.read_results_csv = read_results_csv
