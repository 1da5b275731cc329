"""The format registry and its two entry points, :func:`read_dataset` and :func:`write_dataset`.

A format is a name (plus aliases), a reader and/or a writer, and the options class of each
(:mod:`labglass_is.io.options`). A reader returns the dataset on the *source's own* labels plus
counters of what it skipped (:data:`~labglass_is.io._common.Notes`); mapping onto target
categories is a separate stage (:func:`labglass_is.label_map.apply_categories`), never a
reader's job. A writer returns a :class:`~labglass_is.io._common.WriteReport` (paths and lossy
counts). ``labglass convert`` and ``labglass validate`` read and write only through here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal

from ..dataset import Dataset
from ..errors import LabglassError
from . import coco, cvat, labelme, labpics, mask_png, via, yolo_seg
from ._common import Notes, WriteReport, read_json, without_box_only
from .image_files import resolve_image_path
from .options import (
    CocoReadOptions,
    CocoWriteOptions,
    CvatReadOptions,
    CvatWriteOptions,
    LabelmeReadOptions,
    LabelmeWriteOptions,
    LabpicsReadOptions,
    MaskPngReadOptions,
    ReadOptions,
    ViaReadOptions,
    WriteOptions,
    YoloSegReadOptions,
    YoloSegWriteOptions,
)

#: ``reader(src, **options)``: the dataset on the source's own labels, and notes.
Reader = Callable[..., tuple[Dataset, Notes]]
#: ``writer(ds, dst, **options)``: what was written and what was lossy.
Writer = Callable[..., WriteReport]

NAME_IT = "name it (convert --from, validate --format)"
_VERB = {"read": "read", "write": "written"}


@dataclass(frozen=True)
class FormatSpec:
    """One registered format: how to read it and how to write it, each with its options type."""

    name: str
    description: str
    reader: Reader | None
    read_options: type[ReadOptions] | None
    writer: Writer | None
    write_options: type[WriteOptions] | None
    aliases: tuple[str, ...] = ()
    #: whether the writer holds box-only instances; for the others write_dataset leaves them
    #: out, counted as lossy ``box_only_dropped``
    holds_box_only: bool = False

    def checked_read_options(self, options: ReadOptions | None) -> ReadOptions:
        """``options``, or this format's defaults for None; another format's options raise."""
        return _checked(self, "read", self.read_options, options)

    def checked_write_options(self, options: WriteOptions | None) -> WriteOptions:
        """As :meth:`checked_read_options`, for writing."""
        return _checked(self, "write", self.write_options, options)


def _checked(spec: FormatSpec, need: str, cls: type | None, options: Any) -> Any:
    if cls is None:
        raise LabglassError(f"format {spec.name!r} cannot be {_VERB[need]}")
    if options is None:
        return cls()
    if not isinstance(options, cls):
        raise LabglassError(
            f"format {spec.name!r} takes {cls.__name__} to {need}, got {type(options).__name__}"
        )
    return options


def _as_kwargs(options: ReadOptions | WriteOptions) -> dict[str, Any]:
    # shallow on purpose: option values (paths, flags) go to the reader as they are
    return {f.name: getattr(options, f.name) for f in fields(options)}


def _read_coco(
    src: Path, *, images_dir: Path | None = None, allow_outside_root: bool = False
) -> tuple[Dataset, Notes]:
    if src.is_dir():
        cands = sorted(src.glob("*.json"))
        if len(cands) != 1:
            raise LabglassError("give the COCO JSON file itself", path=src)
        src = cands[0]
    ds, notes = coco.load_coco(src)
    _locate_images(ds, images_dir, src, allow_outside_root)
    return ds, notes


def _write_coco(ds: Dataset, dst: Path, *, indent: int | None = None) -> WriteReport:
    path = coco.coco_output_path(dst)
    return WriteReport(paths=[coco.write_coco(ds, path, indent=indent)])


def _read_cvat(
    src: Path, *, images_dir: Path | None = None, allow_outside_root: bool = False
) -> tuple[Dataset, Notes]:
    ds, notes = cvat.load_cvat(src)
    xml = src / "annotations.xml" if src.is_dir() else src
    _locate_images(ds, images_dir, xml, allow_outside_root)
    return ds, notes


def _locate_images(
    ds: Dataset, images_dir: Path | None, annotation: Path, allow_outside_root: bool
) -> None:
    # COCO and CVAT name images relative to a folder the file does not record; a name that
    # leads out of it (``..``, absolute, a symlink) is refused before any writer sees it
    if images_dir is not None:
        for img in ds.images:
            img.source_image = resolve_image_path(
                images_dir,
                img.file_name,
                allow_outside=allow_outside_root,
                annotation=annotation,
                record=f"image {img.id} ({img.file_name})",
            )


FORMATS: dict[str, FormatSpec] = {
    f.name: f
    for f in (
        FormatSpec(
            "coco",
            "COCO instances JSON (polygons, RLE, crowd)",
            _read_coco,
            CocoReadOptions,
            _write_coco,
            CocoWriteOptions,
            holds_box_only=True,
        ),
        FormatSpec(
            "labelme",
            "LabelMe JSON, one file per image",
            labelme.load_labelme,
            LabelmeReadOptions,
            labelme.write_labelme,
            LabelmeWriteOptions,
        ),
        FormatSpec(
            "cvat",
            "CVAT for images 1.1 XML",
            _read_cvat,
            CvatReadOptions,
            cvat.write_cvat,
            CvatWriteOptions,
        ),
        FormatSpec(
            "via",
            "VGG Image Annotator 1.x/2.x JSON (read only)",
            via.load_via,
            ViaReadOptions,
            None,
            None,
        ),
        FormatSpec(
            "yolo_seg",
            "Ultralytics YOLO-seg (images/, labels/, data.yaml)",
            yolo_seg.load_yolo_seg,
            YoloSegReadOptions,
            yolo_seg.write_yolo_seg,
            YoloSegWriteOptions,
            aliases=("yolo", "yolo-seg", "ultralytics"),
        ),
        FormatSpec(
            "mask_png",
            "instance-id / binary mask PNGs (read only)",
            mask_png.load_mask_png,
            MaskPngReadOptions,
            None,
            None,
            aliases=("masks", "mask-png", "voc"),
        ),
        FormatSpec(
            "labpics",
            "LabPics V2 (a folder per image: Image.jpg, Data.json, vessel masks; read only)",
            labpics.load_labpics,
            LabpicsReadOptions,
            None,
            None,
            aliases=("labpics_v2", "labpics-v2"),
        ),
    )
}


def get_format(name: str, *, need: Literal["read", "write"]) -> FormatSpec:
    """The registered format ``name`` (or alias) that can ``need`` ('read' or 'write')."""
    key = name.lower().replace("-", "_")
    spec = FORMATS.get(key) or next(
        (f for f in FORMATS.values() if name.lower() in f.aliases), None
    )
    if spec is None:
        raise LabglassError(f"unknown format {name!r}; known: {', '.join(FORMATS)}")
    if need == "read" and spec.reader is None or need == "write" and spec.writer is None:
        can = [f.name for f in FORMATS.values() if (f.reader if need == "read" else f.writer)]
        raise LabglassError(
            f"format {spec.name!r} cannot be {_VERB[need]}; formats that can: {', '.join(can)}"
        )
    return spec


def read_dataset(
    fmt: str | None, src: str | Path, options: ReadOptions | None = None
) -> tuple[Dataset, Notes]:
    """Read ``src`` in format ``fmt`` (a name or alias; None: detected from ``src``).

    Returns the dataset on the source's own labels and the reader's notes. ``options`` must be
    the format's read options class (None: its defaults); anything else raises
    :class:`LabglassError` before the source is opened.
    """
    src = Path(src)
    spec = get_format(fmt if fmt is not None else detect_format(src), need="read")
    opts = spec.checked_read_options(options)
    return spec.reader(src, **_as_kwargs(opts))  # type: ignore[misc]


#: formats whose output is a folder of many files, built whole beside ``dst`` (atomic_dir)
FOLDER_FORMATS = frozenset({"labelme", "yolo_seg"})


def write_dataset(
    fmt: str,
    ds: Dataset,
    dst: str | Path,
    options: WriteOptions | None = None,
    *,
    overwrite: bool = False,
) -> WriteReport:
    """Write ``ds`` to ``dst`` in format ``fmt`` (a name or alias); see :func:`read_dataset`.

    A folder format (:data:`FOLDER_FORMATS`) is written into a hidden sibling of ``dst`` and
    renamed into place when complete, so an error or a kill leaves no half dataset; an existing
    non-empty ``dst`` is refused unless ``overwrite``, which replaces it whole. Single-file
    formats replace their file atomically.
    """
    from ..atomic import atomic_dir, check_folder_target

    spec = get_format(fmt, need="write")
    opts = spec.checked_write_options(options)
    dropped = 0
    if not spec.holds_box_only:
        ds, dropped = without_box_only(ds)
    dst = Path(dst)
    if spec.name in FOLDER_FORMATS:
        check_folder_target(dst, overwrite=overwrite)  # before any work
        with atomic_dir(dst, overwrite=overwrite) as tmp:
            rep = spec.writer(ds, tmp, **_as_kwargs(opts))  # type: ignore[misc]
        # report where the files are now, not where they were built
        rep.paths = [dst / Path(p).relative_to(tmp) for p in rep.paths]
    else:
        rep = spec.writer(ds, dst, **_as_kwargs(opts))  # type: ignore[misc]
    if dropped:
        rep.lossy["box_only_dropped"] += dropped
    return rep


def detect_format(src: str | Path) -> str:
    """Guess the format of ``src`` from its layout and first bytes; raises if unsure."""
    src = Path(src)
    if src.is_dir():
        if _holds_labpics(src):
            return "labpics"
        if (src / "data.yaml").is_file():
            return "yolo_seg"
        if (src / "annotations.xml").is_file():
            return "cvat"
        if (src / "SegmentationObject").is_dir():
            return "mask_png"
        jsons = sorted(src.glob("*.json"))
        if jsons:
            return "labelme" if _json_kind(jsons[0]) == "labelme" else _json_kind(jsons[0])
        if sorted(src.glob("*.png")):
            return "mask_png"
    elif src.is_file():
        suffix = src.suffix.lower()
        if suffix == ".xml":
            return "cvat"
        if suffix in (".yaml", ".yml"):
            return "yolo_seg"
        if suffix == ".png":
            return "mask_png"
        if src.name == labpics.DATA_NAME:
            return "labpics"
        if suffix == ".json":
            return _json_kind(src)
    elif not src.exists():
        raise LabglassError("source not found", path=src)
    raise LabglassError("cannot tell the format; " + NAME_IT, path=src)


def _holds_labpics(src: Path) -> bool:
    # a sample folder, a split folder, a set (Train/, Test/) or the root of both sets
    patterns = [("*/" * depth) + labpics.DATA_NAME for depth in range(4)]
    return any(next(src.glob(p), None) is not None for p in patterns)


def _json_kind(path: Path) -> str:
    # the reader's own message (not UTF-8 at byte N, line/column, too deep) says what is wrong
    doc = read_json(path)
    if isinstance(doc, dict):
        if "annotations" in doc and "images" in doc:
            return "coco"
        if "shapes" in doc:
            return "labelme"
        if "_via_img_metadata" in doc or any(
            isinstance(v, dict) and "filename" in v and "regions" in v for v in doc.values()
        ):
            return "via"
    raise LabglassError("cannot tell the format of this JSON; " + NAME_IT, path=path)
