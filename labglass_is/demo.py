"""``labglass demo``: every stage of the product on the built-in synthetic data, in order.

render -> frames -> convert -> validate -> split -> dataset card -> train -> benchmark +
leaderboard -> geometry Table III -> QA recording. Each stage is a library call with typed
inputs and outputs; this module only chains them, times them and collects the headline numbers.
The same seed gives the same data (the training timing budget is the only non-deterministic
knob: a time budget stops at a wall-clock moment, so ``--quick`` uses a step budget instead).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .atomic import write_json, write_text
from .errors import LabglassError
from .threads import apply_threads, plan_threads

if TYPE_CHECKING:
    from .dataset import Dataset
    from .synth.benchmark import BenchmarkPaths


@dataclass(frozen=True)
class DemoConfig:
    """Sizes of each stage. ``quick`` is the under-2-minute smoke run of the whole chain."""

    out: Path = Path("demo_out")
    seed: int = 0
    quick: bool = False
    # many short scenes rather than a few long ones: a split by scene then still sees every
    # category in training (30 scenes x 1-5 vessels of 21 classes)
    n_scenes: int = 30
    frames_per_scene: int = 9
    # full-lite: the edge-aware model whose edge branch costs 30 % of the authors' (docs/model.md),
    # so a CPU demo gets about twice the optimiser steps of ``full`` in the same minutes
    train_model: str = "full-lite"
    train_size: str = "n"
    train_imgsz: int = 256
    train_epochs: int = 12
    train_minutes: float | None = 5.0
    train_steps: int | None = None
    #: ``--threads``: a count, ``auto`` (idle usable cores) or ``torch`` (library defaults)
    threads: int | str = "auto"
    #: run the stages up to and including this one (a key of :data:`STAGES`), then stop
    until: str | None = None
    progress: bool = True

    @classmethod
    def for_mode(cls, out: Path, *, quick: bool, seed: int = 0) -> DemoConfig:
        if quick:
            # small enough for < 2 minutes on 2 cores: a fixed step budget keeps it repeatable
            return cls(
                out=out,
                seed=seed,
                quick=True,
                n_scenes=10,
                frames_per_scene=4,
                train_imgsz=256,
                train_epochs=2,
                train_minutes=None,
                train_steps=6,
            )
        return cls(out=out, seed=seed)


@dataclass
class StageOutput:
    """What a stage function returns: paths it wrote and the numbers worth printing.

    ``problems`` says why a stage that ran produced nothing usable (a model that never finished
    an epoch, a benchmark with no prediction); such a stage is *degraded*, and the stages that
    need its output are skipped rather than run on it.
    """

    outputs: dict[str, str] = field(default_factory=dict)
    numbers: dict[str, Any] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)


@dataclass
class StageResult:
    name: str
    seconds: float
    outputs: dict[str, str] = field(default_factory=dict)
    numbers: dict[str, Any] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    skipped: bool = False

    @property
    def degraded(self) -> bool:
        return bool(self.problems)


@dataclass
class DemoSummary:
    config: dict[str, Any]
    stages: list[StageResult]
    seconds: float

    @property
    def degraded(self) -> list[StageResult]:
        """The stages that produced nothing usable or were skipped because of one that did."""
        return [s for s in self.stages if s.degraded]

    def to_dict(self) -> dict[str, Any]:
        return {
            "config": self.config,
            "seconds": round(self.seconds, 2),
            "degraded": [s.name for s in self.degraded],
            "stages": [
                {
                    "name": s.name,
                    "seconds": round(s.seconds, 2),
                    "outputs": s.outputs,
                    "numbers": s.numbers,
                    "problems": s.problems,
                    "skipped": s.skipped,
                }
                for s in self.stages
            ],
        }

    def text(self) -> str:
        lines = [f"labglass demo finished in {self.seconds:.1f} s", ""]
        for s in self.stages:
            tag = " SKIPPED" if s.skipped else (" DEGRADED" if s.degraded else "")
            lines.append(f"[{s.name}] {s.seconds:.1f} s{tag}")
            for problem in s.problems:
                lines.append(f"    !! {problem}")
            for k, v in s.numbers.items():
                lines.append(f"    {k}: {_fmt(v)}")
            for k, v in s.outputs.items():
                lines.append(f"    {k} -> {v}")
        if self.degraded:
            names = ", ".join(s.name for s in self.degraded)
            lines += [
                "",
                f"DEGRADED RUN: {len(self.degraded)} stage(s) produced nothing usable "
                f"or were skipped: {names}",
            ]
        return "\n".join(lines)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.2f}"
    return str(v)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@dataclass
class DemoState:
    """What the stages hand on to each other; each stage fills in the fields it produces."""

    out: Path
    synth: BenchmarkPaths | None = None
    manifest: Path | None = None
    coco: Path | None = None
    images: Path | None = None
    dataset: Dataset | None = None
    findings: Path | None = None
    splits: dict[str, Dataset] = field(default_factory=dict)
    split_files: dict[str, Path] = field(default_factory=dict)
    weights: Path | None = None
    train_budget: str = ""
    threads: int | None = None
    predictions: Path | None = None

    def need(self, name: str) -> Any:
        """A field an earlier stage must have produced (a clear error if it did not)."""
        value = getattr(self, name)
        if value is None or value == {}:
            raise LabglassError(f"demo: the stage that produces {name!r} has not run")
        return value


def stage_render(cfg: DemoConfig, st: DemoState) -> StageOutput:
    from .synth.benchmark import render_benchmark

    paths = render_benchmark(
        st.out / "synth",
        n_scenes=cfg.n_scenes,
        frames_per_scene=cfg.frames_per_scene,
        seed=cfg.seed,
        fmt="labelme",
        video=True,
        progress=cfg.progress,
    )
    st.synth = paths
    st.images = paths.images_dir
    return StageOutput(
        outputs={
            "images": str(paths.images_dir),
            "labelme": str(paths.annotations),
            "scene files": str(paths.root / "scenes"),
            "videos": str(paths.root / "videos"),
            "contact sheet": str(paths.contact_sheet),
        },
        numbers={"scenes": cfg.n_scenes, "frames": paths.n_images, "instances": paths.n_instances},
    )


def stage_frames(cfg: DemoConfig, st: DemoState) -> StageOutput:
    from .frames import FrameFilterConfig, extract_frames

    rep = extract_frames(
        sorted(st.need("synth").videos),
        st.out / "frames",
        FrameFilterConfig(),
        workers=1 if cfg.quick else 2,
        progress=cfg.progress,
    )
    total = rep.kept + sum(rep.dropped.values())
    st.manifest = Path(rep.manifest_path)
    return StageOutput(
        outputs={"manifest": rep.manifest_path},
        numbers={
            "video frames read": total,
            "kept": rep.kept,
            "kept fraction": rep.kept / max(total, 1),
            "dropped": dict(rep.dropped),
            "near-duplicate clusters (video frames)": rep.clusters,
        },
    )


def stage_convert(cfg: DemoConfig, st: DemoState) -> StageOutput:
    from .conversion import convert
    from .io.options import YoloSegWriteOptions

    coco = st.out / "dataset" / "annotations.json"
    rep = convert(st.need("synth").annotations, coco, "labelme", "coco")
    yolo = st.out / "dataset" / "yolo_seg"
    yolo_opts = YoloSegWriteOptions(image_root=st.need("images"))
    # the demo owns its output folder: a rerun replaces its stages' folders whole
    rep_y = convert(coco, yolo, "coco", "yolo-seg", write_options=yolo_opts, overwrite=True)
    st.coco = coco
    return StageOutput(
        outputs={"COCO": str(coco), "YOLO-seg": str(yolo)},
        numbers={
            "images": rep.images,
            "instances": rep.instances,
            "YOLO-seg lossy steps": dict(rep_y.lossy),
        },
    )


def stage_validate(cfg: DemoConfig, st: DemoState) -> StageOutput:
    from .io.coco import read_coco
    from .validate import summarize, validate_dataset

    ds = read_coco(st.need("coco"))
    findings = validate_dataset(ds, st.need("images"))
    summ = summarize(findings)
    path = write_json(st.out / "dataset" / "findings.json", [f.to_dict() for f in findings])
    st.dataset = ds
    st.findings = path
    errors = sum(1 for f in findings if f.severity == "error")
    if errors:
        raise LabglassError(f"the rendered dataset has {errors} validation errors; see {path}")
    return StageOutput(
        outputs={"findings": str(path)},
        numbers={
            "errors": errors,
            "warnings": len(findings) - errors,
            "findings by code": summ.get("by_code", {}),
        },
    )


def stage_split(cfg: DemoConfig, st: DemoState) -> StageOutput:
    from .splits import cluster_from_images, split_and_audit

    ds = st.need("dataset")
    # the rendered images' own near-duplicate clusters (the frames stage's are of the video
    # frames, a different set), so that the dataset card counts what the dataset holds
    cluster_from_images(ds, st.need("images"))
    run = split_and_audit(
        ds,
        st.out / "splits",
        ratios=(0.6, 0.2, 0.2),
        group_by="scene",
        seed=cfg.seed,
        images=st.need("images"),
        overwrite=True,
    )
    st.splits = run.result.splits
    st.split_files = run.paths
    rep = run.result.report
    return StageOutput(
        outputs={k: str(v) for k, v in run.paths.items()},
        numbers={
            **{f"{k} images": len(v) for k, v in st.splits.items()},
            "worst category deviation (pp)": rep.max_abs_deviation_pp,
            "random split's worst deviation (pp)": rep.random_max_abs_deviation_pp,
            "near-duplicate clusters (dataset images)": len(
                {img.provenance.cluster_id for img in ds.images}
            ),
            "cross-split near-duplicates": len(run.leaks),
            **({"warnings": rep.warnings} if rep.warnings else {}),
        },
    )


def stage_card(cfg: DemoConfig, st: DemoState) -> StageOutput:
    from .stats import write_dataset_card

    path = write_dataset_card(
        st.need("splits"), st.out / "card", title="Synthetic LabGlass demo", overwrite=True
    )
    return StageOutput(outputs={"card": str(path)})


def _train_budget(cfg: DemoConfig) -> str:
    caps = [f"{cfg.train_steps} optimiser steps"] if cfg.train_steps else []
    caps += [f"{cfg.train_minutes:g} min"] if cfg.train_minutes else []
    cap = f" (at most {' and '.join(caps)})" if caps else ""
    return f"{cfg.train_epochs} epochs{cap}"


def stage_train(cfg: DemoConfig, st: DemoState) -> StageOutput:
    from .models.train import TrainConfig
    from .models.train import train as train_model

    files = st.need("split_files")
    run_dir = Path(
        train_model(
            TrainConfig(
                data=str(files["train"]),
                val=str(files["val"]),
                images=str(st.need("images")),
                model=cfg.train_model,
                size=cfg.train_size,
                epochs=cfg.train_epochs,
                batch=8,
                imgsz=cfg.train_imgsz,
                optimizer="adam",
                warmup_epochs=0.5,
                warmup_min_iters=10,
                max_minutes=cfg.train_minutes,
                max_steps=cfg.train_steps,
                seed=cfg.seed,
                out=str(st.out / "train"),
                progress=cfg.progress,
                val_every=10**6 if cfg.quick else 4,
                threads=st.threads,
            )
        )
    )
    best, last = run_dir / "best.pt", run_dir / "last.pt"
    st.weights = best if best.exists() else last
    st.train_budget = _train_budget(cfg)
    run_summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    problems = []
    if not run_summary.get("epochs_completed"):
        problems.append(
            f"the model did not complete one epoch within {st.train_budget} "
            f"(stopped by {run_summary.get('stop_reason')}): nothing trained to score"
        )
        st.weights = None
    return StageOutput(
        problems=problems,
        outputs={"run": str(run_dir), "weights": str(st.weights)},
        numbers={
            "model": f"{cfg.train_model}-{cfg.train_size} at {cfg.train_imgsz} px",
            "budget": st.train_budget,
            "stopped by": run_summary.get("stop_reason"),
            "epochs completed": run_summary.get("epochs_completed"),
            "training seconds": run_summary.get("elapsed_s"),
        },
    )


def stage_bench(cfg: DemoConfig, st: DemoState) -> StageOutput:
    from .bench.measured import run_demo_benchmark

    name = f"edge-yolo-{cfg.train_model}-{cfg.train_size}-demo"
    board = st.out / "leaderboard"
    build = run_demo_benchmark(
        Path(st.need("split_files")["test"]),
        Path(st.need("images")),
        st.need("weights"),
        board,
        name=name,
        # a demo's timing is indicative (the record says so): few calls, each one shown
        warmup=2 if cfg.quick else 5,
        repeats=5 if cfg.quick else 20,
        imgsz=cfg.train_imgsz,
        notes=[f"demo run: trained for {st.train_budget} on the demo's split"],
        progress=cfg.progress,
        threads=st.threads,
    )
    record_path = board / "results" / f"{name}.json"
    record = json.loads(record_path.read_text(encoding="utf-8"))
    st.predictions = record_path.parent / record["predictions"]["path"]
    h = record["headline"]
    problems = []
    scores = [h.get(k) for k in ("BF", "mAP50", "mAP50_95")]
    if not record["predictions"]["n"]:
        problems.append("the trained model predicted no instance on the test split")
        st.predictions = None
    elif all(not v for v in scores):
        # predictions that score 0 on every metric measure nothing: say so, do not rank them
        problems.append(
            f"the model's {record['predictions']['n']} predictions score 0 on BF, mAP50 and "
            f"mAP50:95: trained too little ({st.train_budget}) to measure anything; give the "
            "train stage more time (--train-minutes)"
        )
    return StageOutput(
        problems=problems,
        outputs={
            "record": str(record_path),
            "leaderboard": str(build.readme),
            "pareto plot": str(build.plot),
        },
        numbers={
            "BF": h.get("BF"),
            "slender BF": h.get("slender_BF"),
            "mAP50": h.get("mAP50"),
            "mAP50:95": h.get("mAP50_95"),
            "predictions": record["predictions"]["n"],
            "ms end-to-end (median)": record["timing"]["end_to_end_ms"]["median"],
        },
    )


def stage_geometry(cfg: DemoConfig, st: DemoState) -> StageOutput:
    from .studies.table3 import Table3Config, run_table3

    out = st.out / "geometry"
    rep = run_table3(Table3Config(quick=True, studies=not cfg.quick, out_dir=out, seed=cfg.seed))
    numbers: dict[str, Any] = {
        "objects": len(rep.objects),
        "mean error mm": rep.overall.mean_mm,
        "max error mm": rep.overall.max_mm,
    }
    if rep.recommendation.get("text"):
        numbers["recommendation"] = rep.recommendation["text"]
    return StageOutput(outputs={"table": str(out / "table3.md")}, numbers=numbers)


def stage_qa(cfg: DemoConfig, st: DemoState) -> StageOutput:
    from .qa.recording import build_qa_recording

    rep = build_qa_recording(
        st.need("splits")["test"],
        st.need("images"),
        st.out / "qa" / "qa.rrd",
        predictions=st.predictions,
        scenes=sorted((st.need("synth").root / "scenes").glob("*.json")),
        findings=st.need("findings"),
        # worst-first needs scores to rank by; without predictions, keep the dataset's order
        sort="worst-bf" if st.predictions is not None else "dataset",
        progress=cfg.progress,
    )
    return StageOutput(
        outputs={"recordings": ", ".join(str(p) for p in rep.paths)},
        numbers={"frames": rep.n_frames},
    )


@dataclass(frozen=True)
class Stage:
    """One step of the demo: its name in the summary, what the log says, the function, and the
    state fields it cannot do without (when an earlier stage left one empty, it is skipped)."""

    key: str  # what ``--until`` names
    name: str
    title: str
    run: Callable[[DemoConfig, DemoState], StageOutput]
    needs: tuple[str, ...] = ()


#: The demo, in the order the data flows.
STAGES: tuple[Stage, ...] = (
    Stage("render", "render", "render synthetic scenes", stage_render),
    Stage("frames", "frames", "extract frames from the trajectory videos", stage_frames),
    Stage("convert", "convert", "convert LabelMe -> COCO -> YOLO-seg", stage_convert),
    Stage("validate", "validate", "validate", stage_validate),
    Stage("split", "split", "split by scene + leak audit", stage_split),
    Stage("card", "dataset card", "dataset card", stage_card),
    Stage("train", "train", "train the edge-aware model", stage_train),
    Stage(
        "bench", "benchmark + leaderboard", "benchmark run + leaderboard", stage_bench, ("weights",)
    ),
    Stage("geometry", "geometry Table III", "geometry Table III", stage_geometry),
    Stage("qa", "QA recording", "QA recording", stage_qa),
)


def stages_until(key: str | None) -> tuple[Stage, ...]:
    """The stages from the first up to and including ``key`` (all of them for None)."""
    if key is None:
        return STAGES
    keys = [s.key for s in STAGES]
    if key not in keys:
        raise LabglassError(f"unknown stage {key!r}; stages: {', '.join(keys)}", record="--until")
    return STAGES[: keys.index(key) + 1]


def run_stage(
    k: int, stage: Stage, cfg: DemoConfig, st: DemoState, n_stages: int = len(STAGES)
) -> StageResult:
    """Run one stage, announcing it on stderr and timing it."""
    missing = [n for n in stage.needs if getattr(st, n) is None]
    if missing:
        why = f"skipped: no {', '.join(missing)} from an earlier stage"
        _log(f"== [{k}/{n_stages}] {stage.title} {why}")
        return StageResult(stage.name, 0.0, problems=[why], skipped=True)
    _log(f"== [{k}/{n_stages}] {stage.title} ...")
    t0 = time.perf_counter()
    out = stage.run(cfg, st)
    res = StageResult(stage.name, time.perf_counter() - t0, out.outputs, out.numbers, out.problems)
    state = "DEGRADED: " + "; ".join(res.problems) if res.degraded else "done"
    _log(f"== [{k}/{n_stages}] {stage.title} {state} in {res.seconds:.1f} s")
    return res


def run_demo(cfg: DemoConfig) -> DemoSummary:
    """Run the whole pipeline into ``cfg.out``; returns what was written and the headlines."""
    stages = stages_until(cfg.until)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    state = DemoState(out=out)
    plan = apply_threads(plan_threads(cfg.threads))
    state.threads = plan.threads
    _log(f"== threads: {plan.threads or 'library defaults'} ({plan.reason})")
    results = [run_stage(k, stage, cfg, state, len(stages)) for k, stage in enumerate(stages, 1)]
    summary = DemoSummary(
        config={k: str(v) if isinstance(v, Path) else v for k, v in cfg.__dict__.items()},
        stages=results,
        seconds=time.perf_counter() - t_start,
    )
    write_json(out / "demo_summary.json", json.loads(json.dumps(summary.to_dict(), default=str)))
    write_text(out / "demo_summary.txt", summary.text() + "\n")
    return summary
