"""``labglass split``: group-aware stratified train/val/test splits, and their leak audit."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import LabglassError
from ._output import (
    add_output_flags,
    add_overwrite_flag,
    refuse_overwriting_inputs,
    save_report,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "split",
        help="group-aware stratified splits (no video/cluster/scene straddles) + leak audit",
        description="labglass split DATASET --out DIR [...] writes train/val/test COCO files "
        "and a split report, then audits them for leaks; labglass split --audit SPLITDIR "
        "audits existing splits. Exit 1 when the audit finds leaks.",
    )
    p.add_argument(
        "dataset",
        nargs="?",
        type=Path,
        metavar="DATASET",
        help="COCO instances JSON whose images carry labglass_provenance, or the output "
        "folder / manifest.jsonl of `labglass frames`",
    )
    p.add_argument("--out", type=Path, help="output folder for the split files")
    p.add_argument(
        "--ratios",
        type=float,
        nargs="+",
        default=[0.7, 0.1, 0.2],
        metavar="R",
        help="train val test (or train test) ratios (default 0.7 0.1 0.2)",
    )
    p.add_argument(
        "--group-by",
        default=None,
        help="video, cluster, scene, image, or a union such as video+cluster (default video; "
        "with --audit: also check that no such group is in two splits). Clusters missing "
        "from the dataset are computed from the images; 'image' (one group per image) warns "
        "that near-duplicate frames may leak",
    )
    p.add_argument(
        "--manifest",
        type=Path,
        default=None,
        help="manifest.jsonl of `labglass frames`: join the frames' provenance (video, frame, "
        "cluster) onto the images by file name, for datasets annotated without it (with "
        "--audit: onto the split files, for --group-by)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--images",
        type=Path,
        default=None,
        help="image root the file_names are relative to (default: the dataset's "
        "folder); needed for the perceptual-hash part of the audit",
    )
    p.add_argument(
        "--allow-outside-root",
        action="store_true",
        help="accept image paths that lead outside the image root (.., absolute paths, "
        "symlinks out); refused by default",
    )
    p.add_argument(
        "--threshold",
        type=int,
        default=6,
        help="leak when two images in different splits are within this many pHash bits (default 6)",
    )
    p.add_argument(
        "--audit",
        type=Path,
        metavar="SPLITDIR",
        default=None,
        help="audit the train/val/test.json in SPLITDIR instead of splitting",
    )
    p.add_argument("--no-audit", action="store_true", help="skip the audit after splitting")
    add_overwrite_flag(p)
    add_output_flags(p, progress=True)
    p.set_defaults(func=_run_in_root)


def _run_in_root(args: argparse.Namespace) -> int:
    from ..io.image_files import outside_root_allowed

    with outside_root_allowed(args.allow_outside_root):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from ..splits import (
        audit_images_root,
        audit_leaks,
        read_split_source,
        read_splits,
        split_and_audit,
        summarise_leaks,
    )

    if args.audit is not None:
        refuse_overwriting_inputs(args, [args.audit, args.manifest], roots=[args.images])
        splits = read_splits(args.audit)
        if args.manifest is not None:  # splits made elsewhere: their groups come from the frames
            from ..frames.provenance import join_manifest

            for split in splits.values():
                print(join_manifest(split, args.manifest).summary())
        sample = next((im.file_name for s in splits.values() for im in s.images), None)
        root, note = audit_images_root(args.images, args.audit, sample)
        leaks = audit_leaks(splits, root, args.threshold, group_by=args.group_by)
        if note:
            print(f"labglass split: warning: {note}", file=sys.stderr)
        save_report(args, [leak.__dict__ for leak in leaks])
        _print_leaks(leaks, args.json)
        print(summarise_leaks(leaks))
        return 1 if leaks else 0

    if args.dataset is None or args.out is None:
        raise LabglassError("give DATASET and --out to split, or --audit SPLITDIR")
    inputs = [args.dataset, args.manifest]
    refuse_overwriting_inputs(args, inputs, folders=("out",), roots=[args.images])
    run = split_and_audit(
        read_split_source(args.dataset),
        args.out,
        ratios=args.ratios,
        group_by=args.group_by or "video",
        seed=args.seed,
        images=args.images,
        default_images=args.dataset if args.dataset.is_dir() else args.dataset.parent,
        threshold=args.threshold,
        audit=not args.no_audit,
        manifest=args.manifest,
        overwrite=args.overwrite,
    )
    if not args.json:
        for note in run.notes:
            print(note)
    for note in run.warnings:
        print(f"labglass split: warning: {note}", file=sys.stderr)
    rep = run.result.report
    save_report(args, rep.to_dict())
    if args.json:
        print(json.dumps(rep.to_dict(), indent=2))
    else:
        sizes = ", ".join(
            f"{n} {rep.images[n]} images / {rep.groups[n]} groups" for n in rep.images
        )
        print(f"split by {rep.group_by} (seed {rep.seed}): {sizes}")
        print(
            f"per-category deviation: max {rep.max_abs_deviation_pp:.2f} pp, mean "
            f"{rep.mean_abs_deviation_pp:.2f} pp (random grouping: max "
            f"{rep.random_max_abs_deviation_pp:.2f} pp)"
        )
        for w in rep.warnings:
            print(f"labglass split: warning: {w}", file=sys.stderr)
        print(f"report: {run.paths['report_md']}")
    if run.audited:
        _print_leaks(run.leaks, False)
        print(f"leak audit: {summarise_leaks(run.leaks)}")
    return 1 if run.leaks else 0


def _print_leaks(leaks: list, as_json: bool) -> None:
    if as_json:
        print(json.dumps([leak.__dict__ for leak in leaks], indent=2))
        return
    for leak in leaks[:50]:
        print(
            f"leak ({leak.kind}): {leak.split_a}:{leak.file_a} ~ {leak.split_b}:"
            f"{leak.file_b} {leak.detail}",
            file=sys.stderr,
        )
    if len(leaks) > 50:
        print(f"... and {len(leaks) - 50} more", file=sys.stderr)
