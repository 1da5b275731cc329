"""The leaderboard campaign: every row trained on the benchmark track under one declared budget.

Issue #13's rule for rows that mean something: the same data (a pinned track,
:mod:`labglass_is.bench.track`), the same image size and the same wall-clock budget on the same
threads for every model, each trained with its framework's own loop, the last checkpoint scored
(no selection on the test split), and every row carrying the budget it used, how it stopped and
its learning curve. docs/benchmark_track.md ("The campaign") states the rules in prose.

How each trainer meets a wall-clock budget without a truncated schedule:

* the project's edge-aware model (``edge-yolo``): a calibration run of a few optimiser steps
  measures seconds per step and sets the first plan of epochs; after every epoch the trainer
  re-plans them from the pace measured so far (``fit_epochs``), so the linear learning-rate
  schedule runs to its end with the budget, and the budget is also a hard cap (``max_minutes``);
  the campaign's validation split (the last ``val_scenes`` training scenes, never the test
  split) gives its learning curve every ``VAL_EVERY`` epochs, outside the budget
  (``budget_counts_val=False``: the other trainers validate nothing);
* Ultralytics (YOLO11n-seg, YOLOv8n-seg, and FastSAM's class-agnostic training): its own
  ``time`` argument, which re-plans the epochs after the first one;
* MMDetection and torchvision: iteration-based loops with the budget as a cap on the wall clock
  (their step decays are epoch-based and far beyond a CPU budget; :mod:`.framework_train`).

The campaign is resumable at every level: a trained row whose settings match is not retrained,
a scored row whose record matches is not rescored, and an interrupted ``bench run`` resumes
from its partial file. ``leaderboard/campaign.py`` is the command line.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from ..atomic import write_json
from ..errors import LabglassError
from ..io.coco import read_coco, write_coco
from .framework_train import check_device
from .synthetic_data import split_by_scene
from .track import Track, prepare_track

#: the file in each row's folder that says what was trained, with which settings
TRAINED_FILE = "trained.json"
#: the board's folder for the records of seeds after the first (they feed Table II only)
SEEDS_DIR = "seeds"
#: steps timed to set the edge model's epochs (after two steps of warm-up)
CALIBRATION_STEPS = 12
#: epochs between points of the edge model's learning curve (and the last epoch)
VAL_EVERY = 3


@dataclass(frozen=True)
class CampaignBudget:
    """What every row gets; a new value is a new campaign (rows are retrained)."""

    track: str = "v1"
    minutes: float = 60.0  # wall clock per trained model, on ``threads``
    imgsz: int = 320
    batch: int = 8
    threads: int = 2
    seed: int = 0
    val_scenes: int = 10
    device: str = "cpu"  # "cuda" / "cuda:N": the GPU track (leaderboard/gpu/)
    half: bool = False  # fp16 inference when scoring (CUDA only)

    def __post_init__(self) -> None:
        check_device(self.device, present=False)  # a budget is also written where no GPU is
        if self.half and self.device == "cpu":
            raise LabglassError("half (fp16 inference) needs a CUDA device, not the CPU")

    def key(self) -> dict[str, Any]:
        """What a row's training and record are matched on. The GPU fields appear only where
        they differ from the CPU track's defaults: rows trained before the fields existed keep
        matching and are not retrained."""
        d = asdict(self)
        for name in ("device", "half"):
            if d[name] == CampaignBudget.__dataclass_fields__[name].default:
                del d[name]
        return d

    def line(self, seeds: Sequence[int] | None = None) -> str:
        """The budget in words; ``seeds`` names the seeds of a table that pools several."""
        seed = f"seed {self.seed}" if seeds is None else _seeds_text(seeds)
        if self.device == "cpu":
            where = f"{self.threads} CPU thread(s)"
        else:
            where = f"{self.device} ({self.threads} CPU thread(s) beside it)"
        return (
            f"track {self.track}, {self.minutes:g} min wall-clock of training per model on "
            f"{where} (learning-curve validation not counted), "
            f"imgsz {self.imgsz}, batch {self.batch}, {seed}, from random "
            "initialisation; last checkpoint" + ("; fp16 inference" if self.half else "")
        )

    def score_settings(self) -> dict[str, Any]:
        """Adapter settings every row is scored with (none on the CPU track)."""
        if self.device == "cpu":
            return {}
        return {"device": self.device, **({"half": True} if self.half else {})}


def _seeds_text(seeds: Sequence[int]) -> str:
    """ "seed 0" or "seeds 0, 1, 2": a pooled table's budget names every seed in it."""
    return ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(str(s) for s in seeds)


@dataclass(frozen=True)
class CampaignRow:
    """One leaderboard row: ``kind`` picks the trainer, ``model`` is what it builds."""

    name: str
    kind: str  # "edge-yolo" | "ultralytics" | "framework" | "yolo-fastsam"
    adapter: str
    model: str
    note: str = ""
    seeds: tuple[int, ...] = (0,)


ROWS: tuple[CampaignRow, ...] = (
    CampaignRow("edge-yolo-full-lite-n", "edge-yolo", "edge-yolo", "full-lite"),
    # three seeds each, so that Table II's gap can be read against seed noise
    CampaignRow("edge-yolo-full-n", "edge-yolo", "edge-yolo", "full", seeds=(0, 1, 2)),
    CampaignRow("edge-yolo-baseline-n", "edge-yolo", "edge-yolo", "baseline", seeds=(0, 1, 2)),
    CampaignRow("yolo11n-seg", "ultralytics", "ultralytics", "yolo11n-seg.yaml"),
    CampaignRow("yolov8n-seg", "ultralytics", "ultralytics", "yolov8n-seg.yaml"),
    CampaignRow(
        "solov2-light-r18",
        "framework",
        "solo",
        "solov2/solov2-light_r18_fpn_ms-3x_coco.py",
        note="the paper's SOLO row; SOLOv2-light R18 is the lightest SOLO MMDetection ships "
        "(R50 costs about 3x its CPU time per image)",
    ),
    CampaignRow("yolact-r50", "framework", "yolact", "yolact/yolact_r50_1xb8-55e_coco.py"),
    CampaignRow(
        "pointrend-r50",
        "framework",
        "pointrend",
        "point_rend/point-rend_r50-caffe_fpn_ms-1x_coco.py",
    ),
    CampaignRow("maskrcnn-r50", "framework", "maskrcnn", "maskrcnn_resnet50_fpn"),
    CampaignRow(
        "yolo11n-seg+fastsam-s",
        "yolo-fastsam",
        "yolo-fastsam",
        "yolov8s-seg.yaml",
        note="the authors' protocol: the yolo11n-seg row's detector prompts a FastSAM-s-shaped "
        "model (yolov8s-seg, trained class-agnostic with the same budget; FastSAM's published "
        "weights cannot be downloaded here)",
    ),
)
ROW_NAMES = tuple(r.name for r in ROWS)


@dataclass
class CampaignData:
    track: Track
    train: Path  # the track's train split less the validation scenes
    val: Path
    n_train: int  # images in ``train``

    @property
    def test(self) -> Path:
        return self.track.test

    @property
    def images(self) -> Path:
        return self.track.images


@dataclass
class RowResult:
    row: CampaignRow
    record: Path
    trained: dict[str, Any] = field(default_factory=dict)
    retrained: bool = False
    rescored: bool = False
    seed_records: list[Path] = field(default_factory=list)  # seeds after the first (Table II)

    def empty_records(self) -> list[Path]:
        """This row's records (every seed) with no prediction at the score threshold: they
        measure nothing (an undertrained model), however complete they look."""
        out = []
        for p in [self.record, *self.seed_records]:
            pred = json.loads(p.read_text(encoding="utf-8"))["predictions"]
            if pred.get("n_at_threshold", pred["n"]) == 0:
                out.append(p)
        return out


def prepare_data(work: Path, budget: CampaignBudget, *, progress: bool = False) -> CampaignData:
    """The track (rendered once) and the campaign's train/val split of its training scenes."""
    track = prepare_track(work / f"track_{budget.track}", budget.track, progress=progress)
    split_dir = work / f"split_{budget.track}_val{budget.val_scenes}"
    train, val = split_dir / "train.json", split_dir / "val.json"
    if not (train.is_file() and val.is_file()):
        fit, held = split_by_scene(read_coco(track.train), budget.val_scenes)
        for im in held.images:
            im.attributes["split"] = "val"
        write_coco(fit, train)
        write_coco(held, val)
        n_train = len(fit.images)
    else:
        n_train = len(read_coco(train).images)
    return CampaignData(track, train, val, n_train)


def _row_dir(work: Path, row: CampaignRow) -> Path:
    return work / "rows" / row.name


def _trained_matches(path: Path, wanted: dict[str, Any]) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        done = json.loads(path.read_text(encoding="utf-8"))
    except ValueError:
        return None
    weights = Path(done.get("weights", ""))
    if done.get("key") != wanted or not weights.is_file():
        return None
    return done


def read_curve(csv_path: Path, columns: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """A trainer's per-epoch CSV as rows of numbers (Ultralytics pads its names with blanks)."""
    if not csv_path.is_file():
        return []
    out = []
    with csv_path.open(encoding="utf-8", newline="") as fh:
        for raw in csv.DictReader(fh):
            row: dict[str, Any] = {}
            for k, v in raw.items():
                key = (k or "").strip()
                if columns is not None and key not in columns:
                    continue
                try:
                    row[key] = float(v)
                except (TypeError, ValueError):
                    row[key] = v
            out.append(row)
    return out


# ----------------------------------------------------------------------------- trainers


def _train_edge(row: CampaignRow, b: CampaignBudget, data: CampaignData, run: Path) -> dict:
    from ..models.train import TrainConfig, train

    base = dict(
        data=str(data.train),
        images=str(data.images),
        model=row.model,
        size="n",
        batch=b.batch,
        imgsz=b.imgsz,
        optimizer="adam",
        seed=b.seed,
        device=b.device,
        threads=b.threads,
        progress=False,
    )
    # calibration: seconds per optimiser step at steady state, in a scratch run
    stamps: list[float] = []
    calib = TrainConfig(
        **base, epochs=1000, val=None, out=str(run / "calibration"),
        max_steps=CALIBRATION_STEPS + 2,
    )  # fmt: skip
    train(calib, on_step=lambda _info: stamps.append(time.perf_counter()))
    if len(stamps) < 4:
        raise LabglassError("the calibration run made too few steps to time", path=run)
    s_per_step = (stamps[-1] - stamps[1]) / (len(stamps) - 2)
    steps_per_epoch = max(1, -(-data.n_train // b.batch))
    # validation is left out of the budget (below); 5 % is left for checkpoints and epoch ends
    epochs = max(1, int(0.95 * b.minutes * 60 / (s_per_step * steps_per_epoch)))
    cfg = TrainConfig(
        **base,
        epochs=epochs,
        val=str(data.val),
        out=str(run / "train"),
        max_minutes=b.minutes,
        # the calibration is only the first plan: after each epoch the epochs are re-planned
        # from the pace measured so far, so a calibration skewed by a busy machine (it once
        # planned 36 of the 60 minutes) no longer decides the schedule
        fit_epochs=True,
        # the learning curve is measured on the side: the other trainers validate nothing, and
        # scoring up to 8,000 detections cut into the schedule when it counted
        budget_counts_val=False,
        val_every=VAL_EVERY,
    )
    out = Path(train(cfg))
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    return {
        "weights": str(out / "last.pt"),
        "settings": {"imgsz": b.imgsz},
        "stop_reason": summary.get("stop_reason"),
        "epochs_planned": summary["epochs_planned"],
        "epoch_plans": summary["epoch_plans"],
        "epochs_completed": summary.get("epochs_completed"),
        "elapsed_s": summary.get("elapsed_s"),
        "val_s": summary.get("val_s"),
        "calibration": {"s_per_step": round(s_per_step, 4), "steps_per_epoch": steps_per_epoch},
        "steps": _steps_done(out / "results.csv"),
        "curve": read_curve(out / "results.csv"),
        "curve_split": "campaign val (last training scenes of the track)",
    }


def _steps_done(csv_path: Path) -> int | None:
    rows = read_curve(csv_path, ("steps",))
    return int(sum(r["steps"] for r in rows if isinstance(r.get("steps"), float))) or None


def _train_ultra(
    yaml: str, b: CampaignBudget, data: CampaignData, run: Path, *, single_cls: bool = False
) -> dict:
    from .ultralytics_train import train_ultralytics_seg

    t0 = time.perf_counter()
    res = train_ultralytics_seg(
        data.train,
        data.images,
        run,
        model_yaml=yaml,
        epochs=1000,  # replaced by the epochs that fit time_hours
        imgsz=b.imgsz,
        batch=b.batch,
        seed=b.seed,
        threads=b.threads,
        time_hours=b.minutes / 60,
        single_cls=single_cls,
        device=b.device,
    )
    curve = read_curve(run / "train" / "results.csv")
    return {
        "weights": str(res.weights),
        "settings": {"imgsz": b.imgsz},
        "stop_reason": "budget (Ultralytics fits its epochs to the time)",
        "epochs_completed": len(curve),
        "elapsed_s": round(time.perf_counter() - t0, 1),
        "curve": curve,
        "curve_split": "training loss (Ultralytics, val off)",
        "conversion": res.conversion,
        "trainer_budget": res.budget,
    }


def _train_framework(row: CampaignRow, b: CampaignBudget, data: CampaignData, run: Path) -> dict:
    from .framework_train import train_framework

    res = train_framework(
        row.adapter,
        data.train,
        data.images,
        run,
        config=None if row.adapter == "maskrcnn" else row.model,
        image_size=b.imgsz,
        max_iters=10**9,  # the wall clock stops it
        time_budget_s=b.minutes * 60,
        batch_size=b.batch,
        seed=b.seed,
        threads=b.threads,
        device=b.device,
    )
    return {
        "weights": str(res.weights),
        "settings": {},
        "stop_reason": "budget" if res.seconds >= b.minutes * 60 else "iterations",
        "iterations": res.iterations,
        "elapsed_s": round(res.seconds, 1),
        "curve": list(res.settings.get("loss_curve", [])),
        "curve_split": "training loss",
        "trainer_budget": res.budget,
    }


def _train_row(
    row: CampaignRow, b: CampaignBudget, data: CampaignData, run: Path, done: dict[str, dict]
) -> dict:
    if row.kind == "edge-yolo":
        return _train_edge(row, b, data, run)
    if row.kind == "ultralytics":
        return _train_ultra(row.model, b, data, run)
    if row.kind == "framework":
        return _train_framework(row, b, data, run)
    if row.kind == "yolo-fastsam":
        detector = done.get("yolo11n-seg")
        if detector is None:
            raise LabglassError(f"{row.name} needs the yolo11n-seg row trained first")
        sam = _train_ultra(row.model, b, data, run, single_cls=True)
        sam["settings"] = {"fastsam_weights": sam["weights"], "yolo_imgsz": b.imgsz,
                           "fastsam_imgsz": b.imgsz}  # fmt: skip
        sam["fastsam_weights"], sam["weights"] = sam["weights"], detector["weights"]
        return sam
    raise LabglassError(f"unknown row kind {row.kind!r} ({row.name})")


# ----------------------------------------------------------------------------- the campaign


def run_campaign(
    leaderboard: Path,
    work: Path,
    *,
    budget: CampaignBudget | None = None,
    rows: Sequence[str] | None = None,
    score: Callable[..., Any] | None = None,
    progress: bool = False,
    log: Callable[[str], None] = print,
    max_seeds: int | None = None,
) -> list[RowResult]:
    """Train and score ``rows`` (default: all, in :data:`ROWS` order) and re-render the board.

    Records go to ``leaderboard/results/<row>.json``; each row's training lives in
    ``work/rows/<row>/``. ``score`` replaces :func:`.runner.run_benchmark` (tests).
    ``max_seeds`` runs only the first seeds of each row (a session too short for all three
    trains one; a later run with more adds the rest and reuses what is done).
    """
    from .leaderboard import build_leaderboard
    from .measured import copy_reported_table
    from .runner import run_benchmark

    b = budget or CampaignBudget()
    wanted = list(rows) if rows else list(ROW_NAMES)
    unknown = [n for n in wanted if n not in ROW_NAMES]
    if unknown:
        raise LabglassError(f"unknown campaign row(s) {unknown}; known: {', '.join(ROW_NAMES)}")
    if max_seeds is not None and max_seeds < 1:
        raise LabglassError(f"max_seeds must be >= 1, got {max_seeds}")
    chosen = [r for r in ROWS if r.name in wanted]
    if any(r.kind == "yolo-fastsam" for r in chosen) and "yolo11n-seg" not in wanted:
        chosen.insert(0, next(r for r in ROWS if r.name == "yolo11n-seg"))  # its detector
    check_device(b.device)
    data = prepare_data(work, b, progress=progress)
    score = score or run_benchmark
    card = data.track.card
    data_name = (
        f"benchmark track {b.track}: {card['test']['images']} test images, "
        f"{card['test']['instances']} instances (docs/benchmark_track.md)"
    )
    done: dict[str, dict] = {}
    results: list[RowResult] = []
    for row in chosen:
        for k, row_seed in enumerate(row.seeds[:max_seeds]):
            rb = _seed_budget(b, row_seed)
            seed_name, out = _seed_record(leaderboard, row, k, row_seed)
            res = _run_one(row, rb, data, work / "rows" / seed_name, out, seed_name, done,
                           leaderboard=leaderboard, data_name=data_name, score=score,
                           progress=progress, log=log)  # fmt: skip
            if k == 0:
                done[row.name] = res.trained
                results.append(res)
            else:
                results[-1].seed_records.append(out)
    table = _seed_table(leaderboard, b, _seeded_records(leaderboard, b), data_name)
    if table is not None:
        log(f"campaign: Table II over seeds -> {table}")
    copy_reported_table(leaderboard)
    build_leaderboard(leaderboard)
    return results


def _run_one(
    row: CampaignRow,
    b: CampaignBudget,
    data: CampaignData,
    run: Path,
    out: Path,
    name: str,
    done: dict[str, dict],
    *,
    leaderboard: Path,
    data_name: str,
    score: Callable[..., Any],
    progress: bool,
    log: Callable[[str], None],
) -> RowResult:
    """Train (unless a matching run is there) and score (unless its record matches) one seed."""
    from .records import pack_predictions
    from .runner import BenchRun

    # as it reads back from JSON (tuples become lists), so that a rerun can match it
    key = json.loads(json.dumps({"budget": b.key(), "row": asdict(row)}))
    trained = _trained_matches(run / TRAINED_FILE, key)
    retrained = trained is None
    if trained is None:
        log(f"campaign: training {name} ({b.line()})")
        t0, cpu0 = time.perf_counter(), _cpu_seconds()
        with LoadSampler() as load:
            trained = _train_row(row, b, data, run, done)
        # a wall-clock budget is only fair if nothing else took the cores: say how busy it was
        trained["load_1min"] = load.summary()
        trained["n_train"] = data.n_train
        trained["key"] = key
        trained["wall_s"] = round(time.perf_counter() - t0, 1)
        # this process and its finished children (data-loader workers): core-seconds
        trained["core_s"] = round(_cpu_seconds() - cpu0, 1)
        cores = trained["core_s"] / max(trained["wall_s"], 1e-9)
        if b.device == "cpu" and cores < 0.75 * b.threads:
            log(
                f"campaign: warning: {name} kept {cores:.2f} cores busy of the {b.threads} its "
                "budget declares: its trainer did not use the threads it was given"
            )
        write_json(run / TRAINED_FILE, trained)
    training = {
        "budget": b.line(),
        "campaign": b.key(),
        **{k: v for k, v in trained.items() if k not in ("key", "settings")},
    }
    rescored = retrained or not _record_matches(out, training)
    if rescored:
        log(f"campaign: scoring {name} on the track's test split")
        score(
            BenchRun(
                gt=data.test,
                images=data.images,
                out=out,
                adapter=row.adapter,
                weights=Path(trained["weights"]),
                settings={**(trained.get("settings") or {}), **b.score_settings()},
                name=name,
                threads=b.threads,
                copy_gt_to=leaderboard / "data" / f"track_{b.track}_test.json.gz",
                data_name=data_name,
                training=training,
                notes=[f"trained here: {b.line()}"]
                + ([row.note] if row.note else [])
                + ["train + score: python leaderboard/campaign.py"],
                resume=not retrained,
                progress=progress,
            )
        )
    if out.is_file():  # a test's stand-in scorer may write nothing
        pack_predictions(out)  # a board is committed: a large prediction file goes as .gz
    return RowResult(row, out, trained, retrained, rescored)


def _seed_budget(b: CampaignBudget, seed: int) -> CampaignBudget:
    return b if seed == b.seed else replace(b, seed=seed)


def _seed_record(board: Path, row: CampaignRow, k: int, seed: int) -> tuple[str, Path]:
    """The name and record path of ``row``'s ``k``-th seed: the first seed is the board's row,
    the others only feed Table II (``seeds/``)."""
    name = row.name if k == 0 else f"{row.name}-seed{seed}"
    return name, (board / "results" if k == 0 else board / SEEDS_DIR) / f"{name}.json"


def _seeded_records(
    board: Path, b: CampaignBudget
) -> list[tuple[CampaignRow, list[Path], list[dict[str, Any]]]]:
    """Each seeded row's records on ``board`` made under budget ``b`` (its first seed's record
    and those of its other seeds that exist), with their contents, whichever rows this run
    trained, so that a run of one row rewrites Table II with the other rows' seeds still in it.
    Empty until some row has a second seed."""
    out = []
    for row in ROWS:
        if len(row.seeds) < 2:
            continue
        paths, recs = [], []
        for k, seed in enumerate(row.seeds):
            path = _seed_record(board, row, k, seed)[1]
            try:
                rec = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None
            except ValueError:
                rec = None  # a torn record is not a seed of this table
            made = rec is not None and (rec.get("training") or {}).get("campaign") == (
                _seed_budget(b, seed).key()
            )
            if not made and k == 0:
                break  # no board row for it under this budget: its other seeds wait for it
            if made:
                paths.append(path)
                recs.append(rec)
        if paths:
            out.append((row, paths, recs))
    return out if any(len(p) > 1 for _, p, _ in out) else []


def _seed_table(
    board: Path,
    b: CampaignBudget,
    rows: Sequence[tuple[CampaignRow, list[Path], list[dict[str, Any]]]],
    data_name: str,
) -> Path | None:
    """``board/ablation.md`` (+ ``.json``): the rows trained with several seeds, as Table II."""
    if not rows:
        return None
    from .ablation import AblationConfig, ablation_row, write_ablation_table

    table_rows, seeds = [], set()
    for row, paths, recs in rows:
        seeds.update(int(r["training"]["campaign"]["seed"]) for r in recs)
        entry = ablation_row(row.model, recs)
        entry["records"] = [p.relative_to(board).as_posix() for p in paths]
        table_rows.append(entry)
    cfg = AblationConfig(
        data=board,
        out=board,
        configs=[row.model for row, _, _ in rows],
        imgsz=b.imgsz,
        batch=b.batch,
        seeds=sorted(seeds),  # the seeds pooled, not those the rows declare
        threads=b.threads,
        data_name=data_name,
        budget_override=b.line(seeds=sorted(seeds)),
    )
    return write_ablation_table(table_rows, cfg).path


class LoadSampler:
    """The 1-minute load average, sampled every ``every_s`` seconds while a training runs."""

    def __init__(self, every_s: float = 30.0) -> None:
        import threading

        self.every_s = every_s
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        import os

        while True:
            self.samples.append(round(os.getloadavg()[0], 2))
            if self._stop.wait(self.every_s):
                return

    def __enter__(self) -> LoadSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def summary(self) -> dict[str, float | int]:
        s = self.samples or [0.0]
        return {"mean": round(sum(s) / len(s), 2), "max": max(s), "samples": len(self.samples),
                "every_s": self.every_s}  # fmt: skip


def _cpu_seconds() -> float:
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def images_seen(trained: dict[str, Any], n_train: int, batch: int) -> int | None:
    """Training images a row's trainer consumed, from what it reports."""
    if trained.get("iterations") is not None:
        return int(trained["iterations"]) * batch
    if trained.get("steps") is not None:
        return int(trained["steps"]) * batch
    if trained.get("epochs_completed") is not None:
        return int(trained["epochs_completed"]) * n_train
    return None


def throughput_table(records: Sequence[dict[str, Any]]) -> str:
    """Per row: training images/s, core-seconds of training, end-to-end latency (markdown)."""
    lines = [
        "| row | train images/s | core-s (training) | wall s | cores busy | e2e ms (median) |",
        "|---|---|---|---|---|---|",
    ]
    for rec in records:
        t = rec.get("training") or {}
        camp = t.get("campaign") or {}
        n = images_seen(t, int(t.get("n_train") or 0), int(camp.get("batch") or 0))
        wall = t.get("wall_s")
        ips = f"{n / wall:.2f}" if n and wall else "-"
        e2e = ((rec.get("timing") or {}).get("end_to_end_ms") or {}).get("median")
        core = t.get("core_s")
        busy = f"{core / wall:.2f}" if core is not None and wall else "-"
        lines.append(
            f"| {rec['name']} | {ips} | {'-' if core is None else core} | "
            f"{'-' if wall is None else wall} | {busy} | {'-' if e2e is None else f'{e2e:.1f}'} |"
        )
    return "\n".join(lines)


def _record_matches(path: Path, training: dict[str, Any]) -> bool:
    if not path.is_file():
        return False
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except ValueError:
        return False
    return rec.get("training") == json.loads(json.dumps(training))
