"""``labglass validate DATASET``: geometry, image and id checks with one line per finding."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._output import add_output_flags, emit, refuse_overwriting_inputs


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "validate",
        help="check an annotation set: polygons, images, ids, overlaps",
        description=(
            "Validate a dataset (COCO JSON, or any readable format with --format). Prints one "
            "line per finding naming the file and the record; exits 1 if there are errors, "
            "0 with warnings only."
        ),
    )
    p.add_argument("dataset", type=Path, help="COCO JSON, or a file/folder of another format")
    p.add_argument(
        "--format",
        dest="fmt",
        default=None,
        help="source format (coco, labelme, cvat, via, yolo_seg, mask_png); detected when omitted",
    )
    p.add_argument("--images", type=Path, help="folder holding the images (file_name root)")
    p.add_argument(
        "--allow-outside-root",
        action="store_true",
        help="accept image paths that lead outside the image root (.., absolute paths, "
        "symlinks out); refused by default",
    )
    p.add_argument(
        "--overlap-threshold",
        type=float,
        default=0.5,
        help="flag instance pairs of one image with mask IoU above this (default 0.5)",
    )
    p.add_argument(
        "--no-decode",
        action="store_true",
        help="check image headers only, do not decode pixels (faster)",
    )
    p.add_argument(
        "--max-lines",
        type=int,
        default=200,
        help="print at most this many findings (all go to --json / --report)",
    )
    add_output_flags(p, what="summary and every finding", progress=True)
    p.set_defaults(func=_run_in_root)


def _run_in_root(args: argparse.Namespace) -> int:
    from ..io.image_files import outside_root_allowed

    with outside_root_allowed(args.allow_outside_root):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from ..errors import LabglassError
    from ..validate import ERROR, summarize, validate_path

    if not 0.0 <= args.overlap_threshold <= 1.0:
        raise LabglassError(f"--overlap-threshold must be in [0, 1], got {args.overlap_threshold}")
    refuse_overwriting_inputs(args, [args.dataset], roots=[args.images])
    ds, findings = validate_path(
        args.dataset,
        fmt=args.fmt,
        images_dir=args.images,
        overlap_threshold=args.overlap_threshold,
        check_pixels=not args.no_decode,
    )
    findings = sorted(findings, key=lambda f: f.severity != ERROR)
    summary = summarize(findings)
    n_img = 0 if ds is None else len(ds.images)
    # counted as convert and stats count them (Dataset.counts): an ignore region once
    counts = {} if ds is None else ds.counts()
    n_inst = counts.get("instances", 0)
    lines = [f.one_line() for f in findings[: args.max_lines]]
    if len(findings) > args.max_lines:
        lines.append(f"... {len(findings) - args.max_lines} more (see --report)")
    regions = ", ".join(
        f"{counts[k]} {what}"
        for k, what in (
            ("crowd_regions", "crowd region(s)"),
            ("ignore_regions", "ignore region(s)"),
            ("box_only", "box-only"),
        )
        if counts.get(k)
    )
    lines.append(
        f"validated {args.dataset}: {n_img} images, {n_inst} instances"
        f"{f' ({regions})' if regions else ''}: "
        f"{summary['errors']} error(s), {summary['warnings']} warning(s)"
    )
    record = {
        "dataset": str(args.dataset),
        "images": n_img,
        "instances": n_inst,
        "crowd_regions": counts.get("crowd_regions", 0),
        "ignore_regions": counts.get("ignore_regions", 0),
        "box_only_instances": counts.get("box_only", 0),
        "summary": summary,
        "findings": [f.to_dict() for f in findings],
    }
    emit(args, record, "\n".join(lines))
    return 1 if summary["errors"] else 0
