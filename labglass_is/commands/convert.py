"""``labglass convert SRC DST --from FMT --to FMT``: annotation format conversion."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..io.options import ReadOptions, WriteOptions


def register(sub: argparse._SubParsersAction) -> None:
    # spelled out rather than imported from the registry, so `labglass --help` stays fast
    readable = "coco, labelme, cvat, via, yolo_seg, mask_png, labpics"
    writable = "coco, labelme, cvat, yolo_seg"
    p = sub.add_parser(
        "convert",
        help="convert annotations between COCO, LabelMe, CVAT, VIA, YOLO-seg, mask PNGs and "
        "LabPics",
        description=(
            "Read annotations, map their labels onto the target categories (the 21 glassware "
            "categories unless --categories/--keep-categories), and write another format. "
            "Prints a report; lossy steps are listed with counts."
        ),
    )
    p.add_argument("src", type=Path, help="source file or folder")
    p.add_argument("dst", type=Path, help="destination file (COCO .json, CVAT .xml) or folder")
    p.add_argument(
        "--from",
        dest="from_fmt",
        default=None,
        help=f"source format ({readable}); detected when omitted",
    )
    p.add_argument("--to", dest="to_fmt", required=True, help=f"target format ({writable})")
    p.add_argument("--label-map", type=Path, help="YAML: source label -> category name")
    cats = p.add_mutually_exclusive_group()
    cats.add_argument(
        "--categories",
        type=Path,
        help="target categories: categories YAML, COCO JSON or labels.txt",
    )
    cats.add_argument(
        "--keep-categories",
        action="store_true",
        help="keep the source's own categories instead of the glassware taxonomy",
    )
    p.add_argument(
        "--drop-unknown",
        action="store_true",
        help="drop labels not in the target categories (counted) instead of stopping",
    )
    p.add_argument("--images", type=Path, help="folder holding the source images")
    p.add_argument(
        "--allow-outside-root",
        action="store_true",
        help="accept image paths that lead outside the image root (.., absolute paths, "
        "symlinks out); refused by default, so an annotation cannot pull in other files",
    )
    p.add_argument(
        "--link-images",
        action="store_true",
        help="symlink images into the YOLO-seg layout instead of copying",
    )
    p.add_argument(
        "--labels-only",
        action="store_true",
        help="YOLO-seg output: write the labels without the images (otherwise an image with "
        "no file to copy is an error)",
    )
    p.add_argument("--report", type=Path, help="also save the conversion report as JSON here")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress reporting")
    p.add_argument("--label-attribute", help="VIA: the region attribute holding the label")
    p.add_argument(
        "--default-label",
        metavar="NAME",
        help="VIA: the label of regions without one (e.g. empty region_attributes)",
    )
    p.add_argument(
        "--manifest",
        type=Path,
        help="manifest.jsonl of `labglass frames`: give the images the provenance (video, "
        "frame, cluster) of the frame of the same file name, for split --group-by",
    )
    p.add_argument(
        "--mask-label",
        default="object",
        help="mask PNGs: the label of binary-mask components (default: object)",
    )
    p.add_argument(
        "--min-area",
        type=int,
        default=0,
        help="mask PNGs: drop components smaller than this many pixels",
    )
    p.add_argument(
        "--connectivity",
        type=int,
        choices=(4, 8),
        default=8,
        help="mask PNGs: pixel connectivity of components (default 8)",
    )
    p.add_argument(
        "--rle-as",
        choices=("mask", "polygon"),
        default="mask",
        help="LabelMe output: write RLE instances as mask shapes or traced polygons",
    )
    p.add_argument(
        "--embed-images",
        action="store_true",
        help="LabelMe output: store the image bytes in imageData",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a non-empty DST folder whole, once the new one is complete (default: refuse)",
    )
    p.set_defaults(func=_run_in_root)


def _run_in_root(args: argparse.Namespace) -> int:
    # the readers without an options flag (mask PNGs, LabPics) follow the command's choice too
    from ..io.image_files import outside_root_allowed

    with outside_root_allowed(args.allow_outside_root):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from ..atomic import write_json
    from ..conversion import convert
    from ..errors import LabglassError
    from ..io.formats import detect_format, get_format

    # the options to build depend on the formats, so settle them first
    dst_fmt = get_format(args.to_fmt, need="write").name
    _refuse_overwriting_inputs(args, dst_fmt)  # before detecting the format reads the source
    src_fmt = get_format(args.from_fmt or detect_format(args.src), need="read").name
    if args.images is not None and not args.images.is_dir():
        raise LabglassError("images folder not found", path=args.images)
    report = convert(
        args.src,
        args.dst,
        src_fmt,
        dst_fmt,
        label_map=args.label_map,
        categories=args.categories,
        keep_categories=args.keep_categories,
        drop_unknown=args.drop_unknown,
        read_options=_read_options(src_fmt, args),
        write_options=_write_options(dst_fmt, args),
        manifest=args.manifest,
        overwrite=args.overwrite,
    )
    if args.report:
        write_json(args.report, report.to_dict())
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(report.summary())
        if args.report:
            print(f"  report saved to {args.report}")
    return 0


CVAT_NAME = "annotations.xml"  # what io.cvat writes into a folder DST


def _refuse_overwriting_inputs(args: argparse.Namespace, dst_fmt: str) -> None:
    """DST and --report may not be, hold, or lie inside an input; checked before reading."""
    from ..errors import LabglassError
    from ..io.coco import coco_output_path
    from ..io.formats import FOLDER_FORMATS
    from ._output import check_output_path, refuse_overwriting_inputs

    inputs = [args.src, args.label_map, args.categories, args.manifest]
    roots = [] if args.images is None else [args.images]  # images are looked up by name
    refuse_overwriting_inputs(args, inputs, outputs=("report",), roots=roots)
    sources = [Path(p) for p in inputs if p is not None]
    if dst_fmt in FOLDER_FORMATS:
        check_output_path(args.dst, "DST", sources, folder=True, roots=roots)
        dst_path = args.dst
    else:
        # COCO and CVAT write one file: DST itself, or a fixed name inside the folder DST
        if dst_fmt == "coco":
            dst_path = coco_output_path(args.dst)
        else:
            dst_path = args.dst if args.dst.suffix.lower() == ".xml" else args.dst / CVAT_NAME
        check_output_path(dst_path, "DST", sources, folder=False, roots=roots)
    if args.report is not None:
        report, out = args.report.resolve(), dst_path.resolve()
        if report == out or (dst_fmt in FOLDER_FORMATS and report.is_relative_to(out)):
            raise LabglassError("--report would overwrite the converted output", path=args.report)


def _read_options(fmt: str, args: argparse.Namespace) -> ReadOptions | None:
    """The source format's options from the flags that concern it (None: its defaults)."""
    from ..io import options as o

    outside = args.allow_outside_root
    if fmt == "coco":
        return o.CocoReadOptions(images_dir=args.images, allow_outside_root=outside)
    if fmt == "cvat":
        return o.CvatReadOptions(images_dir=args.images, allow_outside_root=outside)
    if fmt == "via":
        return o.ViaReadOptions(
            images_dir=args.images,
            label_attribute=args.label_attribute,
            default_label=args.default_label,
            allow_outside_root=outside,
        )
    if fmt == "mask_png":
        return o.MaskPngReadOptions(
            images_dir=args.images,
            label=args.mask_label,
            min_area=args.min_area,
            connectivity=args.connectivity,
        )
    # LabelMe and YOLO-seg locate their images themselves
    if fmt == "labelme":
        return o.LabelmeReadOptions(allow_outside_root=outside)
    if fmt == "yolo_seg":
        return o.YoloSegReadOptions(allow_outside_root=outside)
    return None


def _write_options(fmt: str, args: argparse.Namespace) -> WriteOptions | None:
    """The target format's options from the flags that concern it (None: its defaults)."""
    from ..io import options as o

    if fmt == "labelme":
        return o.LabelmeWriteOptions(
            image_root=args.images,
            embed_images=args.embed_images,
            rle_as=args.rle_as,
            allow_outside_root=args.allow_outside_root,
        )
    if fmt == "yolo_seg":
        return o.YoloSegWriteOptions(
            image_root=args.images,
            link=args.link_images,
            labels_only=args.labels_only,
            allow_outside_root=args.allow_outside_root,
        )
    return None
