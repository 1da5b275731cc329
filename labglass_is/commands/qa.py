"""``labglass qa``: a Rerun recording for annotation and prediction QA."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._output import add_output_flags, emit, refuse_overwriting_inputs, show_progress


def register(sub) -> None:
    p = sub.add_parser(
        "qa",
        help="write a Rerun recording to scrub through every frame, mask, box and 3D estimate",
        description=(
            "Write a Rerun recording (.rrd) of a dataset: images (encoded), GT masks, outlines, "
            "boxes and edge targets; predictions labelled with score, IoU and BF against their "
            "matched GT; validation findings on their frames; the 3D scene when scene files "
            "are given. Open it with `rerun qa.rrd` (or --spawn)."
        ),
    )
    p.add_argument(
        "dataset", type=Path, help="COCO instances JSON (other formats: `labglass convert` first)"
    )
    p.add_argument("--out", type=Path, required=True, help="output .rrd (parts _000, _001, ...)")
    p.add_argument("--images", type=Path, help="image folder (default: the dataset's folder)")
    p.add_argument("--no-images", action="store_true", help="draw annotations without images")
    p.add_argument("--pred", type=Path, help="COCO results JSON (masks as RLE) to show and score")
    p.add_argument(
        "--scene",
        type=Path,
        nargs="+",
        action="extend",
        default=[],
        metavar="SCENE",
        help="scene file(s) of `labglass synth` (several after one flag, or the flag repeated)",
    )
    p.add_argument(
        "--geometry",
        action="append",
        default=[],
        metavar="[SCENE_ID=]PLANNING_SCENE",
        help="planning scene from `labglass geometry` (estimates + safety boxes) per scene",
    )
    p.add_argument("--manifest", type=Path, help="frames manifest.jsonl for the video timelines")
    p.add_argument("--findings", type=Path, help="findings JSON from `labglass validate --json`")
    p.add_argument(
        "--validate",
        action="store_true",
        help="run the dataset validation now and show its findings",
    )
    p.add_argument(
        "--sort",
        choices=["dataset", "worst-bf", "findings"],
        default="dataset",
        help="frame order: as in the dataset, worst frame BF first, or most findings first",
    )
    p.add_argument(
        "--max-frames-per-recording",
        type=int,
        default=1000,
        metavar="N",
        help="split into several recordings beyond N frames (default 1000)",
    )
    p.add_argument("--score-threshold", type=float, default=0.25, help="default 0.25")
    p.add_argument("--bf-tolerance", type=float, default=2.0, help="pixels (default 2)")
    p.add_argument(
        "--edge-label",
        choices=["contour", "reference"],
        default="contour",
        help="edge-target recipe to draw (default contour)",
    )
    p.add_argument(
        "--verify", action="store_true", help="read the written recordings back with Rerun"
    )
    p.add_argument("--spawn", action="store_true", help="open the recording in the Rerun viewer")
    add_output_flags(p, what="QA report", progress=True)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..errors import LabglassError
    from ..io.coco import read_coco
    from ..qa import build_qa_recording, spawn_viewer

    geometry = [item.partition("=")[2] or item for item in args.geometry]
    inputs = [args.dataset, args.pred, args.manifest, args.findings, *args.scene, *geometry]
    refuse_overwriting_inputs(args, inputs, outputs=("report", "out"), roots=[args.images])
    ds = read_coco(args.dataset)
    images = None if args.no_images else (args.images or args.dataset.parent)
    findings = args.findings
    if args.validate:
        if findings is not None:
            raise LabglassError("give --findings or --validate, not both")
        from ..validate import validate_dataset

        findings = validate_dataset(ds, images)
    estimates = {}
    for item in args.geometry:
        key, sep, value = item.partition("=")
        if not sep:
            key, value = "", item
        estimates[key] = Path(value)
    report = build_qa_recording(
        ds,
        images,
        args.out,
        predictions=args.pred,
        scenes=args.scene,
        estimates=estimates,
        findings=findings,
        manifest=args.manifest,
        sort=args.sort,
        max_frames=args.max_frames_per_recording,
        score_threshold=args.score_threshold,
        bf_tolerance=args.bf_tolerance,
        edge_kind=args.edge_label,
        progress=show_progress(args),
    )
    lines = [report.summary()]
    if args.verify:
        from ..qa.readback import verify_recordings

        lines += verify_recordings(report.paths)
    emit(args, report.to_dict(), "\n".join(lines))
    if args.spawn:
        spawn_viewer(report.paths)
    return 0
