"""``labglass bench ablation``: the paper's Table II on the synthetic benchmark.

Every configuration (baseline, simam, p2, p2-edge, full, full-lite, full-fast) is trained with
the *same* stated budget (epochs, image size, batch, seeds, and a wall-clock cap per run) and
scored with ``bench run`` on the same held-out scenes; each run's last checkpoint is used (no
selection on the test split). The table has BF, mAP50, mAP50:95, mIoU (strict and the authors'
optimistic reference), end-to-end and model-only latency, parameters and FLOPs; with several
seeds the scores are mean ± standard deviation. The numbers are synthetic-benchmark results:
what they are, not what the paper reports.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..atomic import write_json, write_text
from ..errors import LabglassError
from ..metrics.headline import LABELS, Headline
from .runner import BenchRun, run_benchmark

ALL_CONFIGS = ("baseline", "simam", "p2", "p2-edge", "full", "full-lite", "full-fast")
#: The paper's Table II score columns (headline names), each with its ``*_std`` over seeds.
ABLATION_SCORES = ("BF", "slender_BF", "mAP50", "mAP50_95", "mIoU", "mIoU_reference")


@dataclass
class AblationConfig:
    data: Path  # folder with train.json, test.json, images/ (bench.synthetic_data layout)
    out: Path = Path("leaderboard")
    configs: list[str] = field(default_factory=lambda: list(ALL_CONFIGS))
    size: str = "n"
    epochs: int = 3
    imgsz: int = 320
    batch: int = 4
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])  # Table II: over 3 seeds
    time_budget_min: float | None = None
    threads: int = 1
    repeats: int = 50
    warmup: int = 10
    runs_dir: Path = Path("runs/ablation")
    optimizer: str = "adam"
    data_name: str | None = None
    progress: bool = False
    notes: list[str] = field(default_factory=list)  # copied into every record
    #: the budget's words when the rows were trained elsewhere (the campaign's wall clock)
    budget_override: str | None = None


@dataclass
class AblationTable:
    rows: list[dict[str, Any]]
    markdown: str
    path: Path
    json_path: Path


def budget_text(cfg: AblationConfig) -> str:
    if cfg.budget_override:
        return cfg.budget_override
    cap = f", at most {cfg.time_budget_min:g} min wall-clock per run" if cfg.time_budget_min else ""
    return (
        f"size {cfg.size}, {cfg.epochs} epochs, imgsz {cfg.imgsz}, batch {cfg.batch}, "
        f"{cfg.optimizer}, seeds {cfg.seeds}{cap}, {cfg.threads} CPU thread(s); last checkpoint"
    )


def _train_one(cfg: AblationConfig, model: str, seed: int) -> Path:
    from ..models.train import TrainConfig, train

    run_dir = cfg.runs_dir / f"{model}-{cfg.size}-seed{seed}"
    tc = TrainConfig(
        data=str(cfg.data / "train.json"),
        images=str(cfg.data / "images"),
        val=None,
        model=model,
        size=cfg.size,
        epochs=cfg.epochs,
        batch=cfg.batch,
        imgsz=cfg.imgsz,
        optimizer=cfg.optimizer,
        seed=seed,
        out=str(run_dir),
        max_minutes=cfg.time_budget_min,
        device="cpu",
        threads=cfg.threads,
        progress=cfg.progress,
    )
    if _finished_run_matches(run_dir, tc):
        return run_dir / "last.pt"
    out = train(tc)
    last = Path(out) / "last.pt"
    if not last.is_file():
        raise LabglassError("training wrote no last.pt", path=out)
    return last


def _finished_run_matches(run_dir: Path, tc: Any) -> bool:
    """True when ``run_dir`` holds a finished run of exactly this training configuration, so
    scoring can be redone (e.g. after a crash while scoring) without training again."""
    summary, config, last = run_dir / "summary.json", run_dir / "config.json", run_dir / "last.pt"
    if not (summary.is_file() and config.is_file() and last.is_file()):
        return False
    stored = json.loads(config.read_text(encoding="utf-8")).get("train_config", {})
    wanted = tc.to_dict()
    volatile = {"progress", "resume"}
    return all(stored.get(k) == v for k, v in wanted.items() if k not in volatile)


def _mean_std(vals: list[float | None]) -> tuple[float | None, float | None]:
    v = [x for x in vals if x is not None]
    if not v:
        return None, None
    return statistics.fmean(v), (statistics.stdev(v) if len(v) > 1 else None)


def ablation_row(model: str, recs: list[dict[str, Any]]) -> dict[str, Any]:
    """One Table II row (mean and std over seeds) from the benchmark records of one config."""
    row: dict[str, Any] = {"config": model, "n_seeds": len(recs)}
    heads = [Headline.from_dict(r["headline"]) for r in recs]
    for key in ABLATION_SCORES:
        row[key], row[f"{key}_std"] = _mean_std([getattr(h, key) for h in heads])
    t = recs[0]["timing"]
    row["ms_end_to_end"] = (t.get("end_to_end_ms") or {}).get("median")
    row["ms_model_only"] = (t.get("model_only_ms") or {}).get("median")
    row["params"] = recs[0]["model"].get("params")
    row["gflops"] = recs[0]["model"].get("flops_g")
    row["gflops_input"] = recs[0]["model"].get("flops_input")
    row["hardware"] = recs[0]["hardware"]
    row["epochs_completed"] = [(r.get("training") or {}).get("epochs_completed") for r in recs]
    row["stop_reason"] = [(r.get("training") or {}).get("stop_reason") for r in recs]
    row["records"] = [f"results/{Path(r['name']).name}.json" for r in recs]
    return row


def run_ablation(
    cfg: AblationConfig,
    *,
    train_fn: Callable[[AblationConfig, str, int], Path] | None = None,
) -> AblationTable:
    """Train, score and tabulate every configuration; records go to ``out/results``."""
    train_fn = train_fn or _train_one
    unknown = [c for c in cfg.configs if c not in ALL_CONFIGS]
    if unknown:
        raise LabglassError(f"unknown configuration(s) {unknown}; known: {', '.join(ALL_CONFIGS)}")
    test = cfg.data / "test.json"
    for p in (cfg.data / "train.json", test, cfg.data / "images"):
        if not p.exists():
            raise LabglassError("ablation data needs train.json, test.json and images/", path=p)
    rows = []
    for model in cfg.configs:
        recs = []
        for seed in cfg.seeds:
            weights = train_fn(cfg, model, seed)
            training: dict[str, Any] = {"budget": budget_text(cfg), "seed": seed, "config": model}
            summary = Path(weights).parent / "summary.json"
            if summary.is_file():  # how the run actually ended (cap hit or all epochs done)
                s = json.loads(summary.read_text(encoding="utf-8"))
                training.update(
                    {k: s.get(k) for k in ("stop_reason", "epochs_completed", "elapsed_s")}
                )
            name = f"edge-yolo-{model}-{cfg.size}" + (f"-seed{seed}" if len(cfg.seeds) > 1 else "")
            rec = run_benchmark(
                BenchRun(
                    gt=test,
                    images=cfg.data / "images",
                    out=cfg.out / "results" / f"{name}.json",
                    adapter="edge-yolo",
                    weights=weights,
                    settings={"imgsz": cfg.imgsz},  # scored at the size it was trained at
                    name=name,
                    warmup=cfg.warmup,
                    repeats=cfg.repeats,
                    threads=cfg.threads,
                    copy_gt_to=cfg.out / "data" / "synthetic_test.json",
                    data_name=cfg.data_name or "synthetic benchmark (held-out scenes)",
                    training=training,
                    notes=[f"trained here: {budget_text(cfg)}", *cfg.notes],
                )
            )
            recs.append(rec)
        rows.append(ablation_row(model, recs))
    return write_ablation_table(rows, cfg)


def tabulate_ablation(cfg: AblationConfig) -> AblationTable:
    """Re-tabulate from the stored records of ``cfg.configs`` (e.g. after configs were trained
    in separate processes, each of which wrote a partial table)."""
    rows = []
    for model in cfg.configs:
        recs = []
        for seed in cfg.seeds:
            name = f"edge-yolo-{model}-{cfg.size}" + (f"-seed{seed}" if len(cfg.seeds) > 1 else "")
            path = cfg.out / "results" / f"{name}.json"
            if not path.is_file():
                raise LabglassError("no benchmark record for this configuration", path=path)
            recs.append(json.loads(path.read_text(encoding="utf-8")))
        rows.append(ablation_row(model, recs))
    return write_ablation_table(rows, cfg)


def write_ablation_table(rows: list[dict[str, Any]], cfg: AblationConfig) -> AblationTable:
    from .seed_intervals import ablation_intervals

    intervals = ablation_intervals(cfg.out, rows)
    md = render_table(rows, cfg, intervals)
    path = write_text(cfg.out / "ablation.md", md)
    json_path = write_json(
        cfg.out / "ablation.json",
        {
            "budget": budget_text(cfg),
            "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()},
            "rows": rows,
            "intervals": intervals,
        },
    )
    return AblationTable(rows, md, path, json_path)


def _caveat(cfg: AblationConfig) -> list[str]:
    """What the table is not, in the words that fit how its rows were trained."""
    if not cfg.budget_override:  # trained here for a number of epochs
        at_most = "at most " if cfg.time_budget_min else ""
        return [
            f"These are synthetic-benchmark results after {at_most}{cfg.epochs} epoch(s) on the "
            "CPU;",
            "they are not the paper's numbers and say little about the real LabGlass-IS data.",
        ]
    return [  # trained by the campaign: one wall clock for every row
        "These are synthetic-benchmark results; they are not the paper's numbers and say little",
        "about the real LabGlass-IS data.",
        "Every row had the same wall clock, not the same number of epochs: a configuration",
        "that costs more per step fits fewer epochs in it (last column). The paper's Table II",
        "adds the modules at equal training, so a gap here is what a module gives per hour of",
        "this hardware, not what it adds once both are trained to the end.",
    ]


def render_table(
    rows: list[dict[str, Any]], cfg: AblationConfig, intervals: dict[str, Any] | None = None
) -> str:
    intervals = intervals or {}
    reference = intervals.get("difference_from")

    def f(v: float | None, sd: float | None = None, nd: int = 1) -> str:
        if v is None:
            return "–"
        return f"{v:.{nd}f}" + ("" if sd is None else f" ± {sd:.{nd}f}")

    def cell(r: dict[str, Any], key: str) -> str:
        text = f(r[key], r[f"{key}_std"])
        iv = (intervals.get("configs", {}).get(r["config"]) or {}).get(key)
        if r[key] is None or not iv:
            return text
        diff = intervals.get("differences", {}).get(r["config"], {}).get(key)
        ns = "ⁿˢ" if diff is not None and not diff["significant"] else ""
        return f"{text} [{iv[0]:.1f}, {iv[1]:.1f}]{ns}"

    lines = [
        "# Ablation on the synthetic benchmark (Table II-like)",
        "",
        f"Budget, identical for every row: {budget_text(cfg)}.",
        "Scored with `labglass bench run` on held-out synthetic scenes; scores ×100.",
        *_caveat(cfg),
        "",
        f"| Config | {' | '.join(LABELS[k] for k in ABLATION_SCORES)} | ms (e2e) "
        "| ms (model) | Params (M) | GFLOPs | seeds | epochs done |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        hw = r.get("gflops_input")
        gf = f(r["gflops"], nd=2) + (f" @{hw[1]}x{hw[0]}" if hw and r["gflops"] else "")
        scores = " | ".join(cell(r, k) for k in ABLATION_SCORES)
        epochs = ", ".join(str(e) for e in r["epochs_completed"] if e is not None) or "–"
        lines.append(
            f"| {r['config']} | {scores} "
            f"| {f(r['ms_end_to_end'])} | {f(r['ms_model_only'])} "
            f"| {f(None if r['params'] is None else r['params'] / 1e6, nd=2)} | {gf} "
            f"| {r.get('n_seeds', '–')} | {epochs} |"
        )
    hw = rows[0]["hardware"] if rows else "?"
    if intervals.get("configs"):
        lines += [
            "",
            f"Mean ± standard deviation over the seeds (seed noise); in brackets the 95 % "
            f"bootstrap interval of the seed mean over the {intervals['n_images']} test images "
            f"({intervals['resamples']} resamples, seed {intervals['seed']}, the same draws for "
            f'every seed and configuration; docs/metrics.md "Intervals"). ⁿˢ: the paired '
            f"difference from {reference} has an interval containing 0 (not significant).",
        ]
    lines += [
        "",
        f"Hardware: {hw}. Latency: batch 1, 640x480 frames letterboxed to long side {cfg.imgsz}"
        f" (the training size), median of {cfg.repeats} timed calls after {cfg.warmup} warm-up.",
    ]
    return "\n".join(lines) + "\n"
