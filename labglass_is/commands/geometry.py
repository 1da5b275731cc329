"""``labglass geometry``: the triangulation accuracy suite (Table III) and the simulated
collision-avoidance trials (Table IV)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ._output import add_output_flags, refuse_overwriting_inputs, save_report, show_progress


def register(sub) -> None:
    p = sub.add_parser(
        "geometry",
        help="triangulation accuracy suite (table3) and simulated avoidance (avoid)",
        description="Mask centroids to 3D obstacles on synthetic scenes with exact ground truth.",
    )
    gsub = p.add_subparsers(dest="geometry_command", metavar="SUBCOMMAND")

    t = gsub.add_parser("table3", help="the paper's Table III on synthetic scenes, plus studies")
    t.add_argument("--out", type=Path, required=True, help="output folder (md, json, plots)")
    t.add_argument(
        "--plan",
        choices=["grid", "grid_snake", "grid_drift", "arc", "free"],
        default="grid",
        help="view plan of the main table (default: the authors' 27-view ±1 cm grid)",
    )
    t.add_argument("--step", type=float, default=0.01, help="grid step in metres (default 0.01)")
    t.add_argument("--views", type=int, default=27, help="views for arc/free plans")
    t.add_argument("--span", type=float, default=60.0, help="arc span in degrees")
    t.add_argument("--distance", type=float, default=0.6, help="camera distance to the scene (m)")
    t.add_argument(
        "--centroid",
        choices=["mask", "box", "true"],
        default="mask",
        help="2D point: mask centroid, box centre, or projected true centroid",
    )
    t.add_argument("--noise", type=float, default=0.0, help="centroid pixel noise sigma (px)")
    t.add_argument("--pose-noise-mm", type=float, default=0.0, help="camera position noise (mm)")
    t.add_argument("--pose-noise-deg", type=float, default=0.0, help="camera rotation noise (deg)")
    t.add_argument(
        "--wrong-assoc",
        type=float,
        default=0.0,
        help="fraction of rays wrongly associated (needs --association oracle)",
    )
    t.add_argument("--robust", choices=["none", "ransac", "irls"], default="none")
    t.add_argument(
        "--association",
        choices=["tracker", "oracle"],
        default="tracker",
        help="Algorithm 1's tracker (default) or ground-truth association",
    )
    t.add_argument("--scenes", type=int, default=5, help="scenes S1..SN (N vessels in SN)")
    t.add_argument("--repeats", type=int, default=1, help="independent scene sets")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--full", action="store_true", help="the full study set (more plans, noise)")
    t.add_argument("--no-studies", action="store_true", help="only the main table")
    t.add_argument("--no-plots", action="store_true")
    add_output_flags(t, progress=True)
    t.set_defaults(func=_table3)

    a = gsub.add_parser("avoid", help="simulated Table IV: online avoidance trials")
    a.add_argument("--out", type=Path, required=True, help="output folder (md, json, plots)")
    a.add_argument("--trials", type=int, default=10, help="trials per level (default 10)")
    a.add_argument("--levels", default="Easy,Medium,Hard", help="comma-separated levels")
    a.add_argument("--radius", type=float, default=0.03, help="tool sphere radius (m)")
    a.add_argument("--speed", type=float, default=0.1, help="tool speed (m/s)")
    a.add_argument("--height", type=float, default=0.06, help="tool height above the table (m)")
    a.add_argument("--fps", type=float, default=10.0)
    a.add_argument("--views", type=int, default=25, help="camera views along the arc")
    a.add_argument("--span", type=float, default=60.0, help="camera arc span (deg)")
    a.add_argument("--centroid", choices=["mask", "box"], default="mask")
    a.add_argument("--noise", type=float, default=0.5, help="centroid pixel noise sigma (px)")
    a.add_argument("--drop-rate", type=float, default=0.0, help="missed-detection probability")
    a.add_argument(
        "--box",
        choices=["category", "authors"],
        default="category",
        help="per-category boxes, or the authors' fixed 0.1x0.1x0.2 m box",
    )
    a.add_argument("--k-sigma", type=float, default=3.0, help="covariance margin in sigmas")
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--no-plots", action="store_true")
    add_output_flags(a, progress=True)
    a.set_defaults(func=_avoid)

    p.set_defaults(func=lambda args: _help(p, args))


def _help(p: argparse.ArgumentParser, args) -> int:
    if getattr(args, "geometry_command", None) is None:
        p.print_help()
        return 2
    return 0


def _table3(args) -> int:
    from ..errors import LabglassError
    from ..studies.table3 import Setting, Table3Config, ViewPlan, run_table3

    refuse_overwriting_inputs(args, [], folders=("out",))
    if args.wrong_assoc > 0 and args.association != "oracle":
        raise LabglassError("--wrong-assoc needs --association oracle (the tracker makes its own)")
    cfg = Table3Config(
        plan=ViewPlan(
            args.plan,
            step=args.step,
            n_views=args.views,
            span_deg=args.span,
            distance=args.distance,
        ),
        setting=Setting(
            centroid=args.centroid,
            noise_px=args.noise,
            pose_noise_mm=args.pose_noise_mm,
            pose_noise_deg=args.pose_noise_deg,
            wrong_assoc=args.wrong_assoc,
            robust=args.robust,
            association=args.association,
        ),
        seed=args.seed,
        repeats=args.repeats,
        n_scenes=args.scenes,
        studies=not args.no_studies,
        quick=not args.full,
        out_dir=args.out,
        plots=not args.no_plots,
        progress=show_progress(args),
    )
    report = run_table3(cfg)
    save_report(args, report.to_dict())
    if args.json:
        json.dump(report.to_dict(), sys.stdout, indent=2, allow_nan=False)
        print()
    else:
        print(report.to_markdown())
        print(
            f"written: {args.out / 'table3.md'}, {args.out / 'table3.json'}"
            + (f", {len(report.plots)} plots" if report.plots else "")
        )
    return 0


def _avoid(args) -> int:
    from ..studies.avoid import AvoidConfig, _json_safe, run_avoid

    refuse_overwriting_inputs(args, [], folders=("out",))
    levels = tuple(x.strip() for x in args.levels.split(",") if x.strip())
    cfg = AvoidConfig(
        trials_per_level=args.trials,
        levels=levels,
        seed=args.seed,
        tool_radius=args.radius,
        tool_speed=args.speed,
        tool_height=args.height,
        fps=args.fps,
        views=args.views,
        arc_span_deg=args.span,
        centroid=args.centroid,
        noise_px=args.noise,
        drop_rate=args.drop_rate,
        box=args.box,
        k_sigma=args.k_sigma,
        out_dir=args.out,
        plots=not args.no_plots,
    )
    report = run_avoid(cfg, progress=show_progress(args))
    save_report(args, _json_safe(report.summary))
    if args.json:
        json.dump(_json_safe(report.summary), sys.stdout, indent=2, allow_nan=False)
        print()
    else:
        print(report.to_markdown())
        print(f"written: {args.out / 'table4.md'}, {args.out / 'table4.json'}")
    return 0
