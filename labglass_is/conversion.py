"""The conversion stage: read any format, map labels onto the target categories, write any format.

``convert`` = :func:`~labglass_is.io.formats.read_dataset` (source labels) ->
:func:`~labglass_is.label_map.apply_categories` (label map, unknown labels, class-agnostic
ignore regions) -> :func:`sanitize` (drop polygon parts a polygon format cannot hold) ->
:func:`~labglass_is.io.formats.write_dataset`. Every approximation on the way is counted in the
:class:`ConversionReport`; nothing is dropped silently. All input problems are raised before
the first output file is written, and every file is written atomically.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .atomic import check_folder_target
from .dataset import Dataset, Image, Instance
from .errors import LabglassError
from .frames.provenance import join_manifest
from .io.formats import FOLDER_FORMATS, detect_format, get_format, read_dataset, write_dataset
from .io.image_files import ImageFileError
from .io.options import ReadOptions, WriteOptions
from .label_map import apply_categories, load_categories, load_label_map
from .taxonomy import Taxonomy
from .validate import is_collinear

#: What each lossy counter means, for the human summary.
LOSSY_EXPLAINED: dict[str, str] = {
    "parts_bridged": "multi-part instances bridged into one polygon (YOLO-seg has one per object)",
    "rle_to_polygon": "RLE masks traced into polygons",
    "overlapping_parts_retraced": "multi-part instances whose parts overlap, retraced as a union",
    "holes_dropped": "holes dropped while tracing masks into polygons",
    "holes_bridged": "mask holes kept by bridging them into the polygon (even-odd fill)",
    "tiny_parts_dropped": "zero-extent mask parts dropped while tracing",
    "crowd_regions_dropped": "crowd regions left out (the format cannot hold crowd RLE)",
    "ignore_regions_dropped": "ignore regions left out (the format has no ignore regions)",
    "points_clipped": "polygon vertices outside the image clipped to its border",
    "degenerate_parts_dropped": "polygon parts with < 3 vertices or zero area dropped",
    "degenerate_instances_dropped": "instances with no valid polygon part left, dropped",
    "empty_masks_skipped": "empty masks skipped",
    "empty_instances_dropped": "instances with nothing left to write, dropped",
    "box_only_dropped": "box-only instances (a bbox, no mask) left out: the format holds masks",
    "images_unresolved": "images found nowhere: imagePath names no file (pass --images or "
    "--embed-images), so labelme cannot open these files",
    "short_masks_padded": "masks whose RLE stops short of their box, padded with background",
}

#: Reader notes that approximate the source: listed under LOSSY, not as plain read notes.
LOSSY_READ_NOTES = frozenset({"short_masks_padded"})


@dataclass
class ConversionReport:
    """What a conversion read, mapped, wrote and lost (all counts), for humans and JSON."""

    src: str
    dst: str
    from_format: str
    to_format: str
    images: int = 0
    instances: int = 0
    per_category: dict[str, int] = field(default_factory=dict)
    crowd_regions: int = 0
    ignore_regions: int = 0
    box_only: int = 0  # of ``instances``: a bbox and no mask (kept for box mAP only)
    read_notes: dict[str, int] = field(default_factory=dict)
    remap: dict[str, Any] = field(default_factory=dict)
    lossy: dict[str, int] = field(default_factory=dict)
    image_files: dict[str, int] = field(default_factory=dict)
    outputs: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0
    #: the manifest join (``--manifest``): images matched by file name, names not matched
    provenance: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "src": self.src,
            "dst": self.dst,
            "from": self.from_format,
            "to": self.to_format,
            "images": self.images,
            "instances": self.instances,
            "instances_per_category": dict(self.per_category),
            "crowd_regions": self.crowd_regions,
            "ignore_regions": self.ignore_regions,
            "box_only_instances": self.box_only,
            "read_notes": dict(self.read_notes),
            "remap": dict(self.remap),
            "lossy": dict(self.lossy),
            "image_files": dict(self.image_files),
            "n_outputs": len(self.outputs),
            "outputs": self.outputs[:20] + (["..."] if len(self.outputs) > 20 else []),
            "notes": list(self.notes),
            "seconds": round(self.seconds, 3),
            **({"provenance": dict(self.provenance)} if self.provenance else {}),
        }

    @property
    def lossless(self) -> bool:
        return not any(self.lossy.values()) and not self.remap.get("dropped_unknown")

    def summary(self) -> str:
        """A human-readable report; lossy steps are marked ``LOSSY`` with their counts."""
        lines = [
            f"converted {self.src} ({self.from_format}) -> {self.dst} ({self.to_format}) "
            f"in {self.seconds:.2f} s",
            f"  images: {self.images}   instances: {self.instances}   crowd regions: "
            f"{self.crowd_regions}   ignore regions: {self.ignore_regions}"
            + (f"   box-only instances: {self.box_only}" if self.box_only else ""),
        ]
        used = {k: v for k, v in self.per_category.items() if v}
        if used:
            lines.append(
                "  instances per category: " + ", ".join(f"{k} {v}" for k, v in used.items())
            )
        for k, v in sorted(self.read_notes.items()):
            lines.append(f"  read: {k} = {v}")
        if self.remap.get("mapped"):
            lines.append(
                "  labels mapped: "
                + ", ".join(f"{a} -> {b}" for a, b in self.remap["mapped"].items())
            )
        for k, v in sorted(self.remap.get("dropped_by_map", {}).items()):
            lines.append(f"  dropped by label map: {k!r} x{v}")
        for k, v in sorted(self.remap.get("dropped_unknown", {}).items()):
            lines.append(f"  LOSSY: unknown label {k!r} dropped x{v} (--drop-unknown)")
        for k, v in sorted(self.lossy.items()):
            if v:
                lines.append(f"  LOSSY: {v} {LOSSY_EXPLAINED.get(k, k)} [{k}]")
        if self.image_files:
            lines.append(
                "  image files: "
                + ", ".join(f"{k} {v}" for k, v in sorted(self.image_files.items()))
            )
        for n in self.notes:
            lines.append(f"  note: {n}")
        if self.lossless:
            lines.append("  lossless: nothing was approximated or dropped")
        return "\n".join(lines)


def sanitize(ds: Dataset) -> tuple[Dataset, Counter]:
    """Drop polygon parts with < 3 vertices or zero area (no polygon format can hold them).

    An instance left without parts is dropped. Both are counted; ``labglass validate`` lists
    them individually.
    """
    lossy: Counter = Counter()
    for img in ds.images:
        kept: list[Instance] = []
        for inst in img.instances:
            if inst.polygons:
                good = [p for p in inst.polygons if not is_collinear(p)]
                if len(good) < len(inst.polygons):
                    lossy["degenerate_parts_dropped"] += len(inst.polygons) - len(good)
                    if not good:
                        lossy["degenerate_instances_dropped"] += 1
                        continue
                    inst.polygons = good
            kept.append(inst)
        img.instances = kept
    return ds, lossy


def _count(ds: Dataset) -> tuple[int, int, int, int]:
    # the one way every command counts (Dataset.counts): a class-agnostic region once
    c = ds.counts()
    return c["instances"], c["crowd_regions"], c["ignore_regions"], c["box_only"]


def convert(
    src: str | Path,
    dst: str | Path,
    from_fmt: str | None,
    to_fmt: str,
    *,
    label_map: str | Path | dict[str, str | None] | None = None,
    categories: str | Path | Taxonomy | None = None,
    keep_categories: bool = False,
    drop_unknown: bool = False,
    read_options: ReadOptions | None = None,
    write_options: WriteOptions | None = None,
    manifest: str | Path | None = None,
    overwrite: bool = False,
) -> ConversionReport:
    """Convert an annotation set between formats; returns the report (see the module docstring).

    ``from_fmt=None`` detects the source format. ``categories`` is the target category set (a
    file: YAML, COCO JSON or labelme ``labels.txt``; default the 21 glassware categories);
    ``keep_categories`` keeps the source's own. ``read_options`` / ``write_options`` are the
    source and target formats' options (:mod:`labglass_is.io.options`; None: defaults), e.g.
    ``ViaReadOptions(images_dir=...)`` for VIA image sizes or
    ``YoloSegWriteOptions(image_root=..., link=True)`` to link images into YOLO-seg; another
    format's options raise before anything is read. ``manifest`` (a ``labglass frames``
    ``manifest.jsonl``) gives the images the provenance of the frames of the same file name
    (:func:`~labglass_is.frames.join_manifest`), which annotation tools do not keep; the report
    says how many matched. A folder ``dst`` that exists and is not empty is refused unless
    ``overwrite``, which replaces it whole once the new one is complete.
    """
    t0 = time.perf_counter()
    src, dst = Path(src), Path(dst)
    if not src.exists():
        raise LabglassError("source not found", path=src)
    reader = get_format(from_fmt if from_fmt else detect_format(src), need="read")
    writer = get_format(to_fmt, need="write")
    read_opts = reader.checked_read_options(read_options)
    write_opts = writer.checked_write_options(write_options)
    read_opts = _image_path_rule(reader.name, read_opts, writer.name, write_opts)
    if writer.name in FOLDER_FORMATS:
        check_folder_target(dst, overwrite=overwrite)  # refused before the source is read
    if keep_categories and categories is not None:
        raise LabglassError("give either --categories or --keep-categories, not both")
    target: Taxonomy | None
    if isinstance(categories, Taxonomy) or categories is None:
        target = categories
    else:
        target = load_categories(categories)
    lmap = label_map if isinstance(label_map, dict) else load_label_map(label_map)

    raw, read_notes = read_dataset(reader.name, src, read_opts)
    joined = join_manifest(raw, manifest) if manifest is not None else None
    ds, remap = apply_categories(
        raw,
        target,
        label_map=lmap,
        keep_categories=keep_categories,
        drop_unknown=drop_unknown,
        source=src,
    )
    ds, lossy = sanitize(ds)
    lossy.update({k: v for k, v in read_notes.items() if k in LOSSY_READ_NOTES})
    try:
        wrep = write_dataset(writer.name, ds, dst, write_opts, overwrite=overwrite)
    except ImageFileError as exc:
        if exc.path is not None:
            raise
        # a writer knows the image, not the annotation file it came from: name the source
        raise ImageFileError(exc.message, path=src, record=exc.record) from None
    lossy.update(wrep.lossy)

    n_inst, n_crowd, n_ignore, n_box = _count(ds)
    report = ConversionReport(
        src=str(src),
        dst=str(dst),
        from_format=reader.name,
        to_format=writer.name,
        images=len(ds.images),
        instances=n_inst,
        per_category=ds.instances_per_category(),
        crowd_regions=n_crowd,
        ignore_regions=n_ignore,
        box_only=n_box,
        read_notes={k: int(v) for k, v in sorted(read_notes.items()) if k not in LOSSY_READ_NOTES},
        remap=remap.to_dict(),
        lossy={k: int(v) for k, v in sorted(lossy.items()) if v},
        image_files={k: int(v) for k, v in sorted(wrep.images.items())},
        outputs=[str(p) for p in wrep.paths],
        notes=list(wrep.notes),
    )
    if joined is not None:
        report.provenance = joined.to_dict()
        report.notes.append(joined.summary())
    if writer.name in ("coco", "cvat") and ds.images:
        report.notes.append(
            "image file names are relative to " + _image_root_hint(ds.images[0], src)
        )
    report.seconds = time.perf_counter() - t0
    return report


def _pulls_found_images(writer: str, opts: WriteOptions) -> bool:
    """Whether ``writer`` copies, links or embeds image files from where the reader found them
    (with an ``image_root`` it reads ``image_root/file_name``, checked against that root)."""
    if getattr(opts, "image_root", None) is not None:
        return False
    if writer == "yolo_seg":
        return not getattr(opts, "labels_only", False)
    if writer == "labelme":
        return bool(getattr(opts, "embed_images", False))
    return False


def _image_path_rule(
    reader: str, read_opts: ReadOptions, writer: str, write_opts: WriteOptions
) -> ReadOptions:
    """The LabelMe read options for this conversion: ``imagePath`` outside the root refused only
    where the writer pulls that file's bytes into the output.

    ``imagePath`` is relative to each JSON, and ``../images/a.jpg`` is how labelme itself saves a
    file kept apart from its image (and how this project's LabelMe writer points at the real
    image), so a path leading out is only refused when its bytes would land in the output
    (YOLO-seg copies or links, ``--embed-images``); a COCO, CVAT or referencing LabelMe output
    only names it. Every other reader resolves names against a root the user gave, and always
    refuses.
    """
    if reader != "labelme" or _pulls_found_images(writer, write_opts):
        return read_opts
    return replace(read_opts, allow_outside_root=True)  # type: ignore[type-var]


def _image_root_hint(img: Image, src: Path) -> str:
    # where the reader found the image, less the file name: the folder file names start from
    found = img.source_image
    if found is not None and ".." not in Path(img.file_name).parts:
        parts = Path(img.file_name).parts
        root = Path(found)
        for _ in parts:
            root = root.parent
        return str(root)
    return f"the source's image folder (source: {src})"
