"""``labglass predict``: run a trained model on a folder of images, write COCO results JSON."""

from __future__ import annotations

import argparse

from ..threads import add_threads_flag


def register(sub) -> None:
    p = sub.add_parser(
        "predict",
        help="predict instance masks with a trained checkpoint",
        description="Run a checkpoint of `labglass train` on every image of a folder (or the "
        "images a COCO file names, with their ids) and write the instances as COCO results "
        "JSON (RLE masks at native resolution), ready for `labglass eval`.",
    )
    p.add_argument("--weights", required=True, help="checkpoint (best.pt / last.pt)")
    p.add_argument("--images", required=True, help="image folder")
    p.add_argument("--data", help="COCO JSON naming the images and their ids (else: all files)")
    p.add_argument("--out", required=True, help="COCO results JSON to write")
    p.add_argument("--imgsz", type=int, default=640, help="inference size, px (default 640)")
    p.add_argument("--conf", type=float, default=0.25, help="score threshold (default 0.25)")
    p.add_argument("--iou", type=float, default=0.45, help="NMS IoU threshold (default 0.45)")
    p.add_argument(
        "--max-det", type=int, default=100, help="detections kept per image (default 100)"
    )
    p.add_argument("--batch", type=int, default=1, help="images per forward pass (default 1)")
    p.add_argument("--device", default="cpu", help="cpu or cuda[:i] (default cpu)")
    add_threads_flag(p)
    p.add_argument("--quiet", action="store_true", help="no progress reporting")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ._output import refuse_overwriting_inputs

    # before torch is imported, which takes seconds
    inputs = [args.weights, args.data]
    refuse_overwriting_inputs(args, inputs, outputs=("out",), roots=[args.images])
    from ..atomic import write_json
    from ..errors import LabglassError
    from ..models.predict import predict_folder
    from ..threads import apply_threads, plan_threads

    folder = Path(args.images)
    if not folder.is_dir():
        raise LabglassError("image folder not found", path=folder, record="--images")
    apply_threads(plan_threads(args.threads))
    results, n_images = predict_folder(
        args.weights,
        folder,
        data=args.data,
        imgsz=args.imgsz,
        conf=args.conf,
        iou=args.iou,
        max_det=args.max_det,
        batch=args.batch,
        device=args.device,
        progress=not args.quiet,
    )
    write_json(args.out, results, indent=None)
    print(f"{len(results)} instances in {n_images} images -> {args.out}")
    return 0
