"""``labglass demo``: the whole pipeline on the built-in synthetic scenes."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..threads import add_threads_flag
from ._output import add_output_flags, emit, refuse_overwriting_inputs, show_progress


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="run every stage on the built-in synthetic data (render ... QA recording)",
        description=(
            "Render a seeded synthetic benchmark and run every stage on it: frames, convert, "
            "validate, split, dataset card, train, benchmark + leaderboard, geometry Table III, "
            "QA recording. Prints what it wrote and the headline numbers."
        ),
    )
    p.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder")
    p.add_argument("--quick", action="store_true", help="a smaller run (under 2 minutes)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")
    p.add_argument(
        "--allow-degraded",
        action="store_true",
        help="exit 0 even when a stage produced nothing usable (e.g. an untrained model)",
    )
    p.add_argument(
        "--scenes", type=int, help="synthetic scenes to render (default 30; --quick: 10)"
    )
    p.add_argument(
        "--until",
        metavar="STAGE",
        help="stop after this stage: render, frames, convert, validate, split, card, train, "
        "bench, geometry or qa (default: all)",
    )
    p.add_argument(
        "--train-minutes",
        type=float,
        help="time budget of the train stage, validation included (default 5; --quick: none)",
    )
    p.add_argument(
        "--train-epochs", type=int, help="epochs of the train stage (default 12; --quick: 2)"
    )
    p.add_argument(
        "--train-steps",
        type=int,
        help="optimiser-step budget of the train stage (--quick: 6; 0: no step budget)",
    )
    add_threads_flag(p)
    add_output_flags(p, what="summary", progress=True)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from ..demo import DemoConfig, run_demo

    refuse_overwriting_inputs(args, [], folders=("out",))
    cfg = replace(
        DemoConfig.for_mode(args.out, quick=args.quick, seed=args.seed),
        progress=show_progress(args),
        threads=args.threads,
        until=args.until,
    )
    if args.scenes is not None:
        if args.scenes < 3:
            from ..errors import LabglassError

            raise LabglassError("the split needs at least 3 scenes", record="--scenes")
        cfg = replace(cfg, n_scenes=args.scenes)
    if args.train_minutes is not None:
        cfg = replace(cfg, train_minutes=args.train_minutes or None)
    if args.train_epochs is not None:
        cfg = replace(cfg, train_epochs=args.train_epochs)
    if args.train_steps is not None:
        cfg = replace(cfg, train_steps=args.train_steps or None)
    summary = run_demo(cfg)
    emit(args, summary.to_dict(), f"{summary.text()}\n\nall outputs are under {cfg.out.resolve()}")
    if summary.degraded and not args.allow_degraded:
        names = ", ".join(s.name for s in summary.degraded)
        print(
            f"labglass demo: error: degraded stages: {names} (--allow-degraded to accept)",
            file=sys.stderr,
        )
        return 1
    return 0
