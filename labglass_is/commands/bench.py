"""``labglass bench list | run | ablation | train``: adapters, runner, ablation, training."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from ..threads import add_threads_flag, plan_threads
from ._output import (
    add_output_flags,
    add_overwrite_flag,
    refuse_overwriting_inputs,
    save_report,
    show_progress,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="score models on the benchmark (list adapters, run, ablation)")
    bsub = p.add_subparsers(dest="bench_command", metavar="SUBCOMMAND")

    ls = bsub.add_parser("list", help="the adapters, what each needs installed, and if it is")
    add_output_flags(ls, what="adapter list")
    ls.set_defaults(func=_list)

    r = bsub.add_parser(
        "run",
        help="predict a split with one adapter, score it, time it, write a results record",
        description="Writes OUT (the record) and OUT's .predictions.json (COCO results). "
        "Resumable: an interrupted run continues from OUT's .partial.jsonl.",
    )
    r.add_argument(
        "--adapter", help="registry name (labglass bench list); or take it from --config"
    )
    r.add_argument("--config", type=Path, help="baselines/X.yaml")
    r.add_argument("--weights", type=Path, help="weights file (overrides the config's)")
    r.add_argument(
        "--model-config", type=Path, help="framework config (mmdet .py, detectron2 .yaml)"
    )
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="adapter setting, repeatable (e.g. --set conf=0.001 --set device=cuda:0)",
    )
    r.add_argument("--data", type=Path, help="test split, COCO JSON")
    r.add_argument("--images", type=Path, help="image folder of the split")
    r.add_argument("--out", type=Path, help="record path, e.g. leaderboard/results/NAME.json")
    r.add_argument("--name", help="row name (default: the config's name or OUT's stem)")
    r.add_argument(
        "--bf-tolerance",
        type=float,
        default=2.0,
        help="boundary tolerance: >= 1 pixels, < 1 fraction of the diagonal (default 2)",
    )
    r.add_argument(
        "--score-threshold",
        type=float,
        default=0.25,
        help="deployment score threshold for BF and mIoU (default 0.25)",
    )
    r.add_argument("--slender", help="comma-separated slender category names (default: taxonomy's)")
    r.add_argument("--warmup", type=int, default=10, help="untimed warm-up calls (default 10)")
    r.add_argument("--repeats", type=int, default=50, help="timed calls (default 50)")
    r.add_argument("--timing-images", type=int, default=5, help="images cycled while timing")
    r.add_argument("--no-timing", action="store_true", help="skip latency measurement")
    r.add_argument(
        "--timing-conf",
        default="0.25",
        help="confidence for end-to-end timing (deployment; default 0.25); 'none': as scored",
    )
    add_threads_flag(r)
    r.add_argument("--restart", action="store_true", help="ignore a partial run and start over")
    r.add_argument(
        "--store-gt",
        type=Path,
        help="copy the GT here and point the record at it (for committed records; a name "
        "ending in .gz stores it compressed)",
    )
    r.add_argument("--data-name", help="name of the split shown on the leaderboard")
    r.add_argument("--note", action="append", default=[], help="note stored in the record")
    r.add_argument(
        "--dry-run",
        action="store_true",
        help="check paths, configs and frameworks without loading a model",
    )
    r.add_argument(
        "--allow-empty",
        action="store_true",
        help="exit 0 even when no prediction reaches the score threshold (the record is "
        "written either way)",
    )
    r.add_argument("--quiet", action="store_true", help="no progress reporting")
    r.set_defaults(func=_run)

    a = bsub.add_parser(
        "ablation",
        help="train and score baseline, simam, p2, p2-edge, full, full-lite, full-fast on the "
        "synthetic benchmark with one fixed budget; write a Table II-like table",
    )
    a.add_argument(
        "--data",
        type=Path,
        required=True,
        help="folder with train.json, test.json and images/ (rendered when absent)",
    )
    a.add_argument("--out", type=Path, default=Path("leaderboard"), help="leaderboard folder")
    # spelled out (not imported from bench.ablation) so that `labglass --help` stays light;
    # a test keeps it equal to ALL_CONFIGS
    a.add_argument(
        "--configs",
        default="baseline,simam,p2,p2-edge,full,full-lite,full-fast",
        help="comma-separated configurations (default: all seven)",
    )
    a.add_argument("--size", default="n", help="model size n/s/m (default n, CPU-friendly)")
    a.add_argument("--epochs", type=int, default=3, help="epochs per run (default 3)")
    a.add_argument("--imgsz", type=int, default=320, help="training and test size (default 320)")
    a.add_argument("--batch", type=int, default=4, help="batch size (default 4)")
    a.add_argument(
        "--seeds",
        default="0,1,2",
        help="comma-separated training seeds (default 0,1,2: each row's mean ± std over seeds and "
        "the interval of the seed mean, so a gap can be read against seed noise)",
    )
    a.add_argument(
        "--time-budget-min",
        type=float,
        default=None,
        help="wall-clock cap per training run, minutes (same for every config)",
    )
    a.add_argument("--threads", type=int, default=1, help="torch threads per run (default 1)")
    a.add_argument("--quiet", action="store_true", help="no progress reporting")
    a.add_argument("--repeats", type=int, default=50, help="timed calls per row (default 50)")
    a.add_argument("--warmup", type=int, default=10, help="untimed warm-up calls (default 10)")
    a.add_argument(
        "--runs-dir",
        type=Path,
        default=Path("runs/ablation"),
        help="training runs (reused when finished; default runs/ablation)",
    )
    a.add_argument(
        "--scenes",
        type=int,
        default=10,
        help="when DATA has no train.json: render this many synthetic scenes into it",
    )
    a.add_argument(
        "--frames-per-scene", type=int, default=6, help="views per rendered scene (default 6)"
    )
    a.add_argument("--test-scenes", type=int, default=2, help="scenes held out for scoring")
    a.add_argument("--data-seed", type=int, default=0, help="seed of the rendered data")
    a.set_defaults(func=_ablation)
    _register_train(bsub)
    k = bsub.add_parser(
        "track",
        help="render the pinned benchmark track (lab backdrops, every category in every split) "
        "with its dataset card",
    )
    k.add_argument("--out", type=Path, required=True, help="folder for the track")
    # spelled out (not imported from bench.track) so that `labglass --help` stays light
    k.add_argument("--version", default="v1", choices=("v1", "mini"), help="track (default v1)")
    add_overwrite_flag(k)
    add_output_flags(k, what="dataset card", progress=True)
    k.set_defaults(func=_track)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _list(args: argparse.Namespace) -> int:
    from ..adapters import ADAPTERS

    refuse_overwriting_inputs(args, [])

    rows = []
    for s in ADAPTERS.values():
        missing = s.missing() or s.missing_for_default_route()
        rows.append(
            {
                "name": s.name,
                "family": s.family,
                "framework": s.framework,
                "available": not missing,
                "missing": missing,
                "install": s.install,
                "native_output": s.native_output,
                "also_needs": s.external or None,
            }
        )
    save_report(args, rows)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in rows:
        if not r["available"]:
            state = f"needs {', '.join(r['missing'])}: {r['install']}"
        elif r["also_needs"]:
            state = f"needs {r['also_needs']}: {r['install']}"
        else:
            state = "ready"
        print(f"{r['name']:<13} {r['family']}")
        print(f"{'':<13} framework: {r['framework']}; {state}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from ..adapters import dry_run
    from ..bench.runner import BenchRun, parse_settings, run_benchmark
    from ..errors import LabglassError

    settings = parse_settings(args.set)
    if args.dry_run:
        from ..adapters.base import DryRunCheck

        checks = dry_run(
            args.adapter,
            config=args.config,
            weights=args.weights,
            settings=settings,
            model_config=args.model_config,
        )
        for what, path, is_dir in (("data", args.data, False), ("images", args.images, True)):
            if path is not None:
                ok = path.is_dir() if is_dir else path.is_file()
                checks.append(DryRunCheck(what, ok, str(path)))
        for c in checks:
            print(c.line())
        return 0 if all(c.ok for c in checks) else 1
    from ..adapters.registry import resolve

    resolve(args.adapter, args.config)  # an unknown adapter is named before anything else
    for flag, val in (("--data", args.data), ("--out", args.out)):
        if val is None:
            raise LabglassError(f"{flag} is required (unless --dry-run)")
    _refuse_overwriting_run_inputs(args)
    run = BenchRun(
        gt=args.data,
        images=args.images,
        out=args.out,
        adapter=args.adapter,
        config=args.config,
        weights=args.weights,
        model_config=args.model_config,
        settings=settings,
        name=args.name,
        bf_tolerance=args.bf_tolerance,
        score_threshold=args.score_threshold,
        slender=None if args.slender is None else [s for s in args.slender.split(",") if s],
        timing=not args.no_timing,
        warmup=args.warmup,
        repeats=args.repeats,
        timing_images=args.timing_images,
        timing_conf=None if str(args.timing_conf).lower() == "none" else float(args.timing_conf),
        threads=plan_threads(args.threads).threads,
        resume=not args.restart,
        copy_gt_to=args.store_gt,
        data_name=args.data_name,
        notes=args.note,
        progress=False if args.quiet else None,
    )
    rec = run_benchmark(run)
    h, t = rec["headline"], rec["timing"]

    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    e2e = (t.get("end_to_end_ms") or {}).get("median")
    mo = (t.get("model_only_ms") or {}).get("median")
    print(
        f"{rec['name']}: BF {f(h['BF'])}  slender BF {f(h['slender_BF'])}  mAP50 {f(h['mAP50'])}  "
        f"mAP75 {f(h['mAP75'])}  mAP50:95 {f(h['mAP50_95'])}  mIoU {f(h['mIoU'])}"
    )
    print(f"latency end-to-end {f(e2e)} ms, model-only {f(mo)} ms on {rec['hardware']}")
    print(f"wrote {args.out} and {rec['predictions']['path']}")
    return _refuse_empty_run(rec, args.allow_empty)


def _refuse_empty_run(rec: dict, allow: bool) -> int:
    """A run whose model predicts nothing scoreable measured nothing: say so, and fail.

    BF, slender BF and mIoU count only predictions at or above the score threshold, so a model
    with none there scores 0 by construction, which reads like a result; an untrained checkpoint
    is the usual cause.
    """
    pred = rec["predictions"]
    n, at = pred["n"], pred.get("n_at_threshold", pred["n"])
    thr = rec["evaluation"]["score_threshold"]
    if at > 0:
        return 0
    what = "no predictions" if n == 0 else f"none of its {n} predictions reaches score {thr:g}"
    level = "warning" if allow else "error"
    print(
        f"labglass bench run: {level}: {rec['name']} made {what} on "
        f"{rec['data']['n_images']} images: BF and mIoU are 0 by construction and the record "
        "measures nothing (an untrained checkpoint?)"
        + ("" if allow else "; --allow-empty to accept"),
        file=sys.stderr,
    )
    return 0 if allow else 1


def _refuse_overwriting_run_inputs(args: argparse.Namespace) -> None:
    """The record, its predictions and partial files and --store-gt may not hit an input."""
    from ..bench.runner import partial_path_for, predictions_path_for
    from ._output import check_output_path

    inputs = [args.config, args.weights, args.model_config, args.data]
    roots = [] if args.images is None else [args.images]
    refuse_overwriting_inputs(args, inputs, outputs=("out", "store_gt"), roots=roots)
    sources = [p for p in inputs if p is not None]
    derived = {
        "predictions": predictions_path_for(args.out),
        "partial run": partial_path_for(args.out),
    }
    for what, path in derived.items():
        check_output_path(path, f"--out's {what}", sources, folder=False, roots=roots)


def _ablation(args: argparse.Namespace) -> int:
    from ..bench.ablation import AblationConfig, run_ablation
    from ..bench.synthetic_data import prepare_synthetic_benchmark

    # --data is rendered when absent, and read; --out and --runs-dir accumulate (resumable)
    refuse_overwriting_inputs(args, [], outputs=(), folders=("out", "runs_dir"))
    data_name = None
    if not (args.data / "train.json").is_file():
        split = prepare_synthetic_benchmark(
            args.data,
            n_scenes=args.scenes,
            frames_per_scene=args.frames_per_scene,
            test_scenes=args.test_scenes,
            seed=args.data_seed,
        )
        data_name = split.description
        print(f"rendered {split.description}")
    cfg = AblationConfig(
        data_name=data_name,
        data=args.data,
        out=args.out,
        configs=[c for c in args.configs.split(",") if c],
        size=args.size,
        epochs=args.epochs,
        imgsz=args.imgsz,
        batch=args.batch,
        seeds=[int(s) for s in args.seeds.split(",") if s],
        time_budget_min=args.time_budget_min,
        threads=args.threads,
        repeats=args.repeats,
        warmup=args.warmup,
        runs_dir=args.runs_dir,
    )
    table = run_ablation(cfg)
    print(table.markdown)
    print(f"wrote {table.path}")
    return 0


def _track(args: argparse.Namespace) -> int:
    from ..bench.track import prepare_track

    refuse_overwriting_inputs(args, [])
    track = prepare_track(
        args.out, args.version, overwrite=args.overwrite, progress=show_progress(args)
    )
    card = track.card
    save_report(args, card)
    if args.json:
        print(json.dumps(card, indent=2))
        return 0
    tr, te = card["train"], card["test"]
    fewest = min(te["per_category"].items(), key=lambda kv: kv[1])
    print(f"track {card['track']} in {track.root}")
    print(f"  train: {tr['images']} images, {tr['instances']} instances ({track.train})")
    print(f"  test:  {te['images']} images, {te['instances']} instances ({track.test})")
    print(
        f"  fewest test instances: {fewest[0]} {fewest[1]} (floor "
        f"{card['spec']['min_test_instances']}); card: {track.root / 'card.json'}"
    )
    return 0


def _register_train(bsub: argparse._SubParsersAction) -> None:
    t = bsub.add_parser(
        "train",
        help="train a framework baseline (solo, yolact, pointrend: MMDetection; maskrcnn: "
        "torchvision) on a COCO split with its own loop; writes the checkpoint its adapter loads",
    )
    # spelled out (not imported from bench.framework_train) so that `labglass --help` stays light
    t.add_argument("--adapter", required=True, choices=("solo", "yolact", "pointrend", "maskrcnn"))
    t.add_argument("--data", type=Path, required=True, help="COCO training split (train.json)")
    t.add_argument("--images", type=Path, required=True, help="folder of the split's images")
    t.add_argument("--out", type=Path, required=True, help="folder for <adapter>.pth and logs")
    t.add_argument(
        "--model-config",
        default=None,
        help="MMDetection config: a file or a name in the mmdet wheel (default: the R50 model "
        "of the paper's row, e.g. solov2/solov2_r50_fpn_ms-3x_coco.py)",
    )
    t.add_argument("--imgsz", type=int, default=640, help="longer image side (default 640)")
    t.add_argument("--iters", type=int, default=1000, help="training iterations (default 1000)")
    t.add_argument("--time-budget-min", type=float, default=None, help="wall-clock cap, minutes")
    t.add_argument("--batch", type=int, default=2, help="images per iteration (default 2)")
    t.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    t.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    t.add_argument(
        "--restart",
        action="store_true",
        help="train afresh, ignoring the resume state in --out (<adapter>.resume.pt[h]: written "
        "every few minutes and on Ctrl-C; by default the same command continues from it)",
    )
    add_output_flags(t, what="training summary", progress=True)
    t.set_defaults(func=_train)


def _train(args: argparse.Namespace) -> int:
    from ..bench.framework_train import train_framework

    refuse_overwriting_inputs(args, [args.data, args.images], folders=("out",))
    # the frameworks (pycocotools, mmengine's logger) print on stdout: keep it for our output
    with contextlib.redirect_stdout(sys.stderr):
        res = train_framework(
            args.adapter,
            args.data,
            args.images,
            args.out,
            config=args.model_config,
            image_size=args.imgsz,
            max_iters=args.iters,
            time_budget_s=None if args.time_budget_min is None else args.time_budget_min * 60,
            batch_size=args.batch,
            seed=args.seed,
            threads=args.threads,
            resume=not args.restart,
        )
    record = {
        "adapter": res.adapter,
        "weights": str(res.weights),
        "iterations": res.iterations,
        "seconds": round(res.seconds, 1),
        "budget": res.budget,
    }
    save_report(args, record)
    if args.json:
        print(json.dumps(record, indent=2))
    else:
        print(f"wrote {res.weights}\n{res.budget}")
    return 0
