"""Helpers shared by the format readers and writers (private to :mod:`labglass_is.io`)."""

from __future__ import annotations

import io
import math
import os
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import limits, masks
from ..dataset import Dataset, Image
from ..errors import LabglassError
from ..label_map import IGNORE_ALL_ID, IGNORE_LABEL

# the one way user JSON/YAML files are read; here for the readers, in the core for the rest
from ..userfiles import (  # noqa: F401  (re-exported)
    decode_utf8,
    json_depth,
    json_type,
    parse_json,
    read_json,
    read_json_text,
    read_user_bytes,
    read_yaml,
)
from . import image_files

#: A reader's output: the dataset on its source's labels, and counters of what it could not
#: represent (e.g. ``non_area_shapes_skipped``), which the conversion report shows.
Notes = Counter

_NUM = (int, float)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


class RecordError(LabglassError):
    """A bad value in one record; ``code`` is the validation finding it stands for, so that
    ``labglass validate`` can report it and go on while every other command stops on it."""

    def __init__(
        self, message: str, *, code: str, path: str | Path | None, record: str | None
    ) -> None:
        super().__init__(message, path=path, record=record)
        self.code = code


@dataclass
class WriteReport:
    """What a writer produced and what it had to approximate or leave out (counted)."""

    paths: list[Path] = field(default_factory=list)
    lossy: Counter = field(default_factory=Counter)
    images: Counter = field(default_factory=Counter)  # copied / linked / written / missing
    notes: list[str] = field(default_factory=list)


def number(v: Any, path: Path, rec: str, what: str) -> float:
    """A finite JSON number (bools and strings refused, as they are always a mistake here)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise RecordError(
            f"{what} must be a number, got {json_type(v)} {str(v)[:20]!r}",
            code="invalid_number",
            path=path,
            record=rec,
        )
    try:
        x = float(v)
    except OverflowError:  # an int beyond float range
        x = math.inf
    if not math.isfinite(x):
        raise RecordError(
            f"{what} must be finite, got {str(v)[:20]}",
            code="invalid_number",
            path=path,
            record=rec,
        )
    return x


def positive_int(v: Any, path: Path, rec: str, what: str) -> int:
    x = number(v, path, rec, what)
    if x <= 0 or x != int(x):
        raise RecordError(
            f"{what} must be a positive integer, got {v}",
            code="invalid_number",
            path=path,
            record=rec,
        )
    return int(x)


def check_dims(width: int, height: int, path: Path | str, rec: str) -> None:
    """:func:`labglass_is.limits.check_image_size` as a record error (code ``image_too_large``)."""
    try:
        limits.check_image_size(width, height, path=path, record=rec)
    except LabglassError as exc:
        raise RecordError(exc.message, code="image_too_large", path=path, record=rec) from None


def flag01(v: Any, path: Path, rec: str, what: str) -> bool:
    """A COCO 0/1 flag (``iscrowd``, ``ignore``); ``true``/``false`` accepted, nothing else."""
    if v is True or v is False:
        return v
    if type(v) in _NUM and v in (0, 1):
        return bool(v)
    raise RecordError(
        f"{what} must be 0 or 1, got {str(v)[:20]!r}", code="invalid_flag", path=path, record=rec
    )


def check_vertices(pts: np.ndarray, width: int, height: int, path: Path, rec: str) -> None:
    """Refuse vertices that are not finite or lie more than
    :data:`~labglass_is.limits.COORDINATE_MARGIN` image sizes outside the image.

    One min/max pass per coordinate: NaN fails every comparison, so it is caught by the same
    test as a far-off vertex. Vertices outside the image but within the margin are kept (the
    rasteriser clips them; writers that clip count it).
    """
    if pts.size == 0:
        return
    m = limits.COORDINATE_MARGIN
    side = min(width, height)
    # one min and max over all values settles the usual case (every vertex near the image)
    if pts.min() >= -m * side and pts.max() <= (1 + m) * side:
        return
    lo = pts.min(axis=0)
    hi = pts.max(axis=0)
    mx, my = m * width, m * height
    if lo[0] >= -mx and lo[1] >= -my and hi[0] <= width + mx and hi[1] <= height + my:
        return
    if not np.isfinite(pts).all():
        raise RecordError(
            "a vertex is not a finite number", code="invalid_coordinates", path=path, record=rec
        )
    far = np.max(np.maximum.reduce([-pts[:, 0], -pts[:, 1], pts[:, 0] - width, pts[:, 1] - height]))
    raise RecordError(
        f"a vertex lies {far:.6g} px outside the {width}x{height} image (more than "
        f"{limits.COORDINATE_MARGIN:g} image size(s) away): not a coordinate of this image",
        code="coordinates_out_of_bounds",
        path=path,
        record=rec,
    )


def points_array(v: Any, path: Path, rec: str) -> np.ndarray:
    """``[[x, y], ...]`` -> (N, 2) float array, refusing anything that is not finite numbers."""
    if not isinstance(v, list):
        raise RecordError(
            f"points must be a list, got {json_type(v)}",
            code="invalid_coordinates",
            path=path,
            record=rec,
        )
    # fast path: exact int/float pairs (bool is a subclass of int, hence the type() test)
    if all(
        type(p) is list and len(p) == 2 and type(p[0]) in _NUM and type(p[1]) in _NUM for p in v
    ):
        try:
            arr = np.array(v, dtype=np.float64).reshape(-1, 2)
        except OverflowError:  # an int beyond float range: the slow path names it
            arr = np.full((1, 2), np.nan)
        if np.isfinite(arr).all():
            return arr
    out = np.empty((len(v), 2), dtype=np.float64)
    for k, p in enumerate(v):
        if not isinstance(p, (list, tuple)) or len(p) != 2:
            raise RecordError(
                f"point {k} is not an [x, y] pair",
                code="invalid_coordinates",
                path=path,
                record=rec,
            )
        out[k, 0] = number(p[0], path, rec, f"point {k} x")
        out[k, 1] = number(p[1], path, rec, f"point {k} y")
    return out


def list_files(src: Path | list[Path], suffixes: tuple[str, ...], what: str) -> list[Path]:
    """The files to read: a file, a list of files, or every matching file under a folder."""
    if isinstance(src, (list, tuple)):
        files = [Path(p) for p in src]
        for p in files:
            if not p.is_file():
                raise LabglassError("file not found", path=p)
        return files
    src = Path(src)
    if src.is_file():
        return [src]
    if not src.is_dir():
        raise LabglassError(f"no such file or folder (expected {what})", path=src)
    files = sorted(
        p
        for p in src.rglob("*")
        if p.is_file()
        and p.suffix.lower() in suffixes
        and not any(part.startswith(".") for part in p.relative_to(src).parts)
    )
    if not files:
        raise LabglassError(f"no {what} found", path=src)
    return files


def common_root(files: list[Path]) -> Path:
    parents = [os.path.dirname(os.path.abspath(p)) for p in files]
    return Path(os.path.commonpath(parents))


def rel_posix(path: Path | str, root: Path | str) -> str:
    """``path`` relative to ``root`` with forward slashes (lexically: symlinks are not followed,
    which also keeps this cheap for thousands of files)."""
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(root))
    return rel.replace(os.sep, "/")


# The image functions live in image_files (checked before anything is decoded); these names
# stay here for the readers and writers that import them from _common.
EXIF_ORIENTATION = image_files.EXIF_ORIENTATION
TRANSPOSING_ORIENTATIONS = image_files.TRANSPOSING_ORIENTATIONS
ImageProbe = image_files.ImageProbe
displayed_image_bytes = image_files.displayed_image_bytes


def probe_image(path: Path, *, decode: bool = False, record: str | None = None) -> ImageProbe:
    """Stored size and orientation of an image file; ``decode`` also decodes the pixels (to
    catch truncated files). Raises :class:`~labglass_is.io.image_files.ImageFileError` (a
    ``ValueError``) on a file that is no image, is too large or cannot be read."""
    return image_files.probe_image_file(path, record=record, decode=decode)


def image_size(path: Path) -> tuple[int, int] | None:
    """(width, height) *as displayed* (EXIF orientation applied), or None if missing or
    unreadable; a file beyond the size limits raises (it must not be mistaken for a missing one).

    A phone photo is often stored landscape with orientation 6 and shown portrait; every tool
    that draws labels on it (and Ultralytics, which checks labels against ``exif_size``) uses
    the displayed frame, so sizes read for annotations must too.
    """
    try:
        return probe_image(path).size
    except image_files.ImageTooLargeError:
        raise
    except image_files.ImageFileError:
        return None


def png_bytes(mask: np.ndarray) -> bytes:
    from PIL import Image as PILImage

    buf = io.BytesIO()
    PILImage.fromarray((np.asarray(mask) > 0).astype(np.uint8) * 255, mode="L").save(
        buf, format="PNG"
    )
    return buf.getvalue()


def decode_image_bytes(data: bytes, path: Path, rec: str) -> np.ndarray:
    """Decode image bytes (e.g. a labelme mask shape) to an array; grey or RGB(A) as stored.
    Refused (one line naming ``path`` and ``rec``) unless they are an image within the limits."""
    return image_files.decode_image_bytes(data, path=path, record=rec)


def image_source(
    img: Image,
    image_root: Path | None,
    *,
    allow_outside: bool = False,
    annotation: Path | str | None = None,
) -> Path | None:
    """The image file to copy: ``image_root/file_name`` if a root is given (refused if that
    leaves the root, unless ``allow_outside``), else where the reader found it (checked by the
    reader), else None."""
    if image_root is not None:
        return image_files.resolve_image_path(
            image_root,
            img.file_name,
            allow_outside=allow_outside,
            annotation=annotation,
            record=f"image {img.id} ({img.file_name})",
        )
    return img.source_image


def without_box_only(ds: Dataset) -> tuple[Dataset, int]:
    """The dataset less its box-only instances, and how many there were (the input is kept).

    For writers of formats that hold only masks or polygons: a box drawn as a polygon would be
    scored as a mask, so the instance is left out, counted as ``box_only_dropped``.
    """
    n = sum(inst.box_only for _, inst in ds.iter_instances())
    if not n:
        return ds, 0
    images = [
        replace(img, instances=[i for i in img.instances if not i.box_only]) for img in ds.images
    ]
    return Dataset(images=images, taxonomy=ds.taxonomy, info=dict(ds.info)), n


def source_category(
    label: str, labels: dict[str, int], *, crowd: bool, ignore: bool
) -> tuple[int, bool, bool]:
    """(category id, iscrowd, ignore) of one instance on the source's own labels.

    A new label gets the next id (first seen first). The ignore label is a region ignored for
    every category; an ignored instance is also crowd, as COCOeval honours only ``iscrowd``.
    """
    if label == IGNORE_LABEL:
        return IGNORE_ALL_ID, True, True
    return labels.setdefault(label, len(labels) + 1), crowd or ignore, ignore


def parts_geometry(
    polys: list[np.ndarray], bitmaps: list[np.ndarray], h: int, w: int, notes: Notes
) -> dict[str, Any]:
    """The geometry keyword (``polygons=`` or ``rle=``) of an instance drawn in parts.

    Polygons alone stay polygons; once any part is a bitmap, every part is unioned into one RLE.
    """
    if len(polys) + len(bitmaps) > 1:
        notes["multi_part_instances"] += 1
    if not bitmaps:
        return {"polygons": polys}
    union = np.zeros((h, w), dtype=np.uint8)
    for b in bitmaps:
        union |= b
    if polys:
        union |= masks.polygons_to_mask(polys, h, w)
    return {"rle": masks.mask_to_rle(union)}
