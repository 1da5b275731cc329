"""The leaderboard's measured rows, end to end, and the small run ``labglass demo`` ends with.

:func:`reproduce_measured_rows` renders the synthetic benchmark, trains the project's
configurations (via the ablation) and an Ultralytics YOLO11n-seg with the same stated CPU budget,
scores everything with ``bench run``, and renders the leaderboard. :func:`run_demo_benchmark`
scores one checkpoint on a split and renders a leaderboard around it.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from .ablation import ALL_CONFIGS, AblationConfig, budget_text, run_ablation, tabulate_ablation
from .leaderboard import REPORTED_FILE, LeaderboardBuild, build_leaderboard
from .runner import BenchRun, run_benchmark
from .synthetic_data import prepare_synthetic_benchmark

REPO_LEADERBOARD = Path(__file__).resolve().parents[2] / "leaderboard"


@dataclass
class MeasuredBudget:
    n_scenes: int = 10
    frames_per_scene: int = 6
    test_scenes: int = 2
    data_seed: int = 0
    size: str = "n"
    epochs: int = 5
    imgsz: int = 256
    batch: int = 4
    seeds: tuple[int, ...] = (0,)
    cap_min: float | None = 3.0
    threads: int = 1
    repeats: int = 50
    warmup: int = 10


def copy_reported_table(board: Path) -> None:
    """The paper's Tables I-II as transcribed (``leaderboard/reported_in_paper.yaml``), into a
    board that has none, so that it renders both tables (never mixed)."""
    rep = REPO_LEADERBOARD / REPORTED_FILE
    if rep.is_file() and not (board / REPORTED_FILE).exists():
        board.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(rep, board / REPORTED_FILE)


def reproduce_measured_rows(
    leaderboard: Path = Path("leaderboard"),
    work: Path = Path("runs/measured"),
    *,
    budget: MeasuredBudget | None = None,
    configs: tuple[str, ...] = ALL_CONFIGS,
    ultralytics: bool = True,
    train: bool = True,
) -> LeaderboardBuild:
    """Train and score ``configs`` (and YOLO11n-seg) under one budget; re-render the board.

    ``train=False`` only re-tabulates Table II from the stored records of ``configs``: several
    processes can each train a share of the configurations, then one call tabulates them all.
    """
    b = budget or MeasuredBudget()
    t0 = time.perf_counter()
    split = prepare_synthetic_benchmark(
        work / "synthetic_bench",
        n_scenes=b.n_scenes,
        frames_per_scene=b.frames_per_scene,
        test_scenes=b.test_scenes,
        seed=b.data_seed,
    )
    cfg = AblationConfig(
        data=split.root,
        out=leaderboard,
        configs=list(configs),
        size=b.size,
        epochs=b.epochs,
        imgsz=b.imgsz,
        batch=b.batch,
        seeds=list(b.seeds),
        time_budget_min=b.cap_min,
        threads=b.threads,
        repeats=b.repeats,
        warmup=b.warmup,
        runs_dir=work / "ablation",
        data_name=split.description,
        notes=["train + score: python leaderboard/reproduce.py"],
    )
    if not train:
        tabulate_ablation(cfg)
        return build_leaderboard(leaderboard)
    run_ablation(cfg)
    if ultralytics:
        from .ultralytics_train import train_ultralytics_seg

        res = train_ultralytics_seg(
            split.train,
            split.images,
            work / "ultralytics",
            epochs=b.epochs,
            imgsz=b.imgsz,
            batch=b.batch,
            seed=b.seeds[0],
            threads=b.threads,
        )
        run_benchmark(
            BenchRun(
                gt=split.test,
                images=split.images,
                out=leaderboard / "results" / "yolo11n-seg.json",
                adapter="ultralytics",
                weights=res.weights,
                settings={"imgsz": b.imgsz},
                name="yolo11n-seg (Ultralytics)",
                warmup=b.warmup,
                repeats=b.repeats,
                threads=b.threads,
                copy_gt_to=leaderboard / "data" / "synthetic_test.json",
                data_name=split.description,
                training={"budget": res.budget, "conversion": res.conversion},
                notes=[
                    f"trained here: {res.budget}",
                    "train + score: python leaderboard/reproduce.py",
                ],
            )
        )
    print(f"measured rows: {budget_text(cfg)}; total {time.perf_counter() - t0:.0f} s")
    return build_leaderboard(leaderboard)


def run_demo_benchmark(
    gt: Path,
    images: Path,
    weights: Path,
    out_root: Path,
    *,
    adapter: str = "edge-yolo",
    name: str = "demo",
    warmup: int = 2,
    repeats: int = 10,
    imgsz: int | None = None,
    notes: list[str] | None = None,
    progress: bool | None = None,
    threads: int | None = None,
) -> LeaderboardBuild:
    """Score ``weights`` on a split into ``out_root/results/NAME.json``; render the board.

    For ``labglass demo``: by default few timing repeats (flagged ``protocol_ok: false`` in the
    record), the paper's reported rows copied in so the rendered board shows both tables.
    """
    out_root.mkdir(parents=True, exist_ok=True)
    copy_reported_table(out_root)
    run_benchmark(
        BenchRun(
            gt=gt,
            images=images,
            out=out_root / "results" / f"{name}.json",
            adapter=adapter,
            weights=weights,
            settings={} if imgsz is None else {"imgsz": imgsz},
            name=name,
            warmup=warmup,
            repeats=repeats,
            copy_gt_to=out_root / "data" / f"{name}_gt.json",
            notes=notes or ["demo run: short timing, not the benchmark's timing protocol"],
            progress=progress,
            threads=threads,
        )
    )
    return build_leaderboard(out_root)
