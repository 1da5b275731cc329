"""Reproduce the leaderboard's measured rows on this machine (CPU).

    python leaderboard/reproduce.py                  # everything, in one process

Renders the synthetic benchmark into runs/measured/, trains baseline, simam, p2, p2-edge, full,
full-lite, full-fast and an Ultralytics YOLO11n-seg with one stated budget, scores each with
`labglass bench run` into leaderboard/results/, writes leaderboard/ablation.md and renders
leaderboard/README.md + pareto.png. The stored rows were made on 2 cores as two processes:

    python leaderboard/reproduce.py --prepare-only
    python leaderboard/reproduce.py --configs full baseline simam --no-ultralytics &
    python leaderboard/reproduce.py --configs p2-edge full-lite p2 &
    wait; python leaderboard/reproduce.py --tabulate

and the full-fast row later, alone, with the same budget:

    OMP_NUM_THREADS=1 python leaderboard/reproduce.py --configs full-fast --no-ultralytics
    python leaderboard/reproduce.py --tabulate

A finished run whose training configuration matches is reused, not retrained, so a repeated
command only scores again.
"""

import argparse
from dataclasses import asdict

from labglass_is.bench.ablation import ALL_CONFIGS
from labglass_is.bench.measured import MeasuredBudget, reproduce_measured_rows
from labglass_is.bench.synthetic_data import prepare_synthetic_benchmark

# The budget of the stored rows (every model the same).
BUDGET = MeasuredBudget(
    n_scenes=12, frames_per_scene=10, test_scenes=3, epochs=15, imgsz=256, batch=8, cap_min=9.0
)

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="*", default=list(ALL_CONFIGS), choices=ALL_CONFIGS)
    ap.add_argument("--no-ultralytics", action="store_true")
    ap.add_argument("--prepare-only", action="store_true", help="only render the data")
    ap.add_argument("--tabulate", action="store_true", help="only re-tabulate stored records")
    args = ap.parse_args()
    if args.prepare_only:
        from pathlib import Path

        b = BUDGET
        split = prepare_synthetic_benchmark(
            Path("runs/measured/synthetic_bench"),
            n_scenes=b.n_scenes,
            frames_per_scene=b.frames_per_scene,
            test_scenes=b.test_scenes,
            seed=b.data_seed,
        )
        print(f"data ready: {split.root} ({asdict(b)})")
    else:
        build = reproduce_measured_rows(
            budget=BUDGET,
            configs=tuple(args.configs) if not args.tabulate else tuple(ALL_CONFIGS),
            ultralytics=not args.no_ultralytics and not args.tabulate,
            train=not args.tabulate,
        )
        print(f"wrote {build.readme} ({build.n_measured} measured, {build.n_reported} reported)")
