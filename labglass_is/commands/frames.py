"""``labglass frames VIDEO... --out DIR``: kept frames + manifest.jsonl from videos."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..frames.config import FrameFilterConfig, settings_flags
from ..threads import add_threads_flag
from ._output import add_output_flags, emit, refuse_overwriting_inputs, show_progress


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "frames",
        help="extract non-redundant frames from videos (manifest.jsonl, resumable)",
        description="Decode videos, drop redundant frames (minimum interval, sharpness floor, "
        "temporal gate, global near-duplicate pass) and write the kept frames plus "
        "manifest.jsonl. Re-running on the same --out continues where it stopped.",
    )
    p.add_argument("videos", nargs="+", type=Path, metavar="VIDEO")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    groups = {name: p.add_argument_group(name) for name in ("decoding", "filters", "output")}
    for s in settings_flags():
        default = "the end" if s.default is None else s.default
        groups[s.group].add_argument(
            s.flag,
            dest=s.field,
            type=s.type,
            default=s.default,
            choices=s.choices,
            metavar=None if s.choices else s.flag.lstrip("-").upper().replace("-", "_"),
            help=f"{s.help} (default: {default})".replace("%", "%%"),
        )
    o = groups["output"]
    o.add_argument(
        "--workers",
        type=int,
        default=None,
        help="videos decoded in parallel processes, each on one OpenCV thread (default: "
        "min(4, --threads, videos))",
    )
    add_threads_flag(o)
    o.add_argument(
        "--hold-mb",
        type=int,
        default=None,
        metavar="MB",
        help="memory for the candidate frames held per video being decoded (default 768); "
        "more means fewer overflow passes, faster on long still footage, same output",
    )
    o.add_argument(
        "--restart",
        action="store_true",
        help="forget the resume state of --out (needed after changing settings)",
    )
    add_output_flags(o, progress=True)
    p.set_defaults(func=_run)


def _hold_bytes(mb: int) -> int:
    from ..errors import LabglassError

    if mb < 1:
        raise LabglassError(f"--hold-mb must be at least 1, not {mb}", record="--hold-mb")
    return mb << 20


def _run(args: argparse.Namespace) -> int:
    from ..frames import extract_frames
    from ..threads import apply_threads, plan_threads

    refuse_overwriting_inputs(args, args.videos, folders=("out",))
    config = FrameFilterConfig(**{s.field: getattr(args, s.field) for s in settings_flags()})
    # a short sample of the CPU counters: on a short video the default 0.2 s was a tenth of the run
    plan = plan_threads(args.threads, sample_s=0.05)
    workers = args.workers or min(4, plan.threads or os.cpu_count() or 1, len(args.videos))
    if workers <= 1:
        apply_threads(plan, libraries=("cv2",))
    report = extract_frames(
        args.videos,
        args.out,
        config,
        workers=workers,
        progress=show_progress(args),
        restart=args.restart,
        hold_bytes=None if args.hold_mb is None else _hold_bytes(args.hold_mb),
    )
    for v in report.problems:
        print(f"labglass frames: warning: {v.one_line()}", file=sys.stderr)
    lines = []
    for v in report.videos:
        tag = " (resumed)" if v.resumed else ""
        lines.append(f"{v.video_id}: {v.status}{tag}, read {v.frames_read}, kept {v.kept}")
    drops = ", ".join(f"{k} {n}" for k, n in report.dropped.items()) or "nothing"
    lines.append(f"kept {report.kept} frame(s) in {report.clusters} cluster(s); dropped {drops}")
    lines.append(f"manifest: {report.manifest_path}")
    emit(args, report.to_dict(), "\n".join(lines))
    if not report.any_readable:
        print(
            "labglass frames: error: not a single frame could be read from any video",
            file=sys.stderr,
        )
        return 1
    return 0
