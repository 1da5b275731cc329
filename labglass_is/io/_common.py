"""Helpers shared by the format readers and writers (private to :mod:`labglass_is.io`)."""

from __future__ import annotations

import io
import json
import math
import os
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import masks
from ..dataset import Dataset, Image
from ..errors import LabglassError
from ..label_map import IGNORE_ALL_ID, IGNORE_LABEL

#: A reader's output: the dataset on its source's labels, and counters of what it could not
#: represent (e.g. ``non_area_shapes_skipped``), which the conversion report shows.
Notes = Counter

_NUM = (int, float)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


@dataclass
class WriteReport:
    """What a writer produced and what it had to approximate or leave out (counted)."""

    paths: list[Path] = field(default_factory=list)
    lossy: Counter = field(default_factory=Counter)
    images: Counter = field(default_factory=Counter)  # copied / linked / written / missing
    notes: list[str] = field(default_factory=list)


def read_json(path: Path) -> Any:
    """Parse a JSON file; every failure is one :class:`LabglassError` naming the file."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LabglassError("file not found", path=path) from None
    except UnicodeDecodeError:
        raise LabglassError("not UTF-8 text", path=path) from None
    except IsADirectoryError:
        raise LabglassError("is a directory, expected a JSON file", path=path) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise LabglassError(
            f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})", path=path
        ) from None


def number(v: Any, path: Path, rec: str, what: str) -> float:
    """A finite JSON number (bools and strings refused, as they are always a mistake here)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise LabglassError(
            f"{what} must be a number, got {type(v).__name__} {str(v)[:20]!r}",
            path=path,
            record=rec,
        )
    if not math.isfinite(v):
        raise LabglassError(f"{what} must be finite, got {v}", path=path, record=rec)
    return float(v)


def positive_int(v: Any, path: Path, rec: str, what: str) -> int:
    x = number(v, path, rec, what)
    if x <= 0 or x != int(x):
        raise LabglassError(f"{what} must be a positive integer, got {v}", path=path, record=rec)
    return int(x)


def points_array(v: Any, path: Path, rec: str) -> np.ndarray:
    """``[[x, y], ...]`` -> (N, 2) float array, refusing anything that is not numbers."""
    if not isinstance(v, list):
        raise LabglassError(f"points must be a list, got {type(v).__name__}", path=path, record=rec)
    # fast path: exact int/float pairs (bool is a subclass of int, hence the type() test)
    if all(
        type(p) is list and len(p) == 2 and type(p[0]) in _NUM and type(p[1]) in _NUM for p in v
    ):
        arr = np.array(v, dtype=np.float64).reshape(-1, 2)
        if np.isfinite(arr).all():
            return arr
    out = np.empty((len(v), 2), dtype=np.float64)
    for k, p in enumerate(v):
        if not isinstance(p, (list, tuple)) or len(p) != 2:
            raise LabglassError(f"point {k} is not an [x, y] pair", path=path, record=rec)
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


#: The EXIF tag that says how the stored pixels are to be turned for display.
EXIF_ORIENTATION = 0x0112
#: Orientations that turn the picture by 90 degrees, so the displayed width is the stored height.
TRANSPOSING_ORIENTATIONS = (5, 6, 7, 8)


@dataclass(frozen=True)
class ImageProbe:
    """An image file's stored pixel size and its EXIF orientation (1 when it has none)."""

    stored_width: int
    stored_height: int
    orientation: int = 1

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) as displayed: what annotation tools, browsers, OpenCV's ``imread``
        and Ultralytics place labels in (EXIF orientation applied)."""
        if self.orientation in TRANSPOSING_ORIENTATIONS:
            return self.stored_height, self.stored_width
        return self.stored_width, self.stored_height

    @property
    def turned(self) -> bool:
        return self.size != (self.stored_width, self.stored_height)


def _orientation(im: Any) -> int:
    try:
        value = im.getexif().get(EXIF_ORIENTATION, 1)
    except (OSError, ValueError, SyntaxError, TypeError, KeyError):
        return 1  # a broken EXIF block: the pixels are shown as stored
    return int(value) if isinstance(value, int) and 1 <= value <= 8 else 1


def probe_image(path: Path, *, decode: bool = False) -> ImageProbe:
    """Stored size and orientation of an image file; ``decode`` also decodes the pixels (to
    catch truncated files). Raises PIL's OSError/ValueError/SyntaxError on unreadable files."""
    from PIL import Image as PILImage

    with PILImage.open(path) as im:
        probe = ImageProbe(int(im.size[0]), int(im.size[1]), _orientation(im))
        if decode:
            im.load()
    return probe


def image_size(path: Path) -> tuple[int, int] | None:
    """(width, height) *as displayed* (EXIF orientation applied), or None if unreadable.

    A phone photo is often stored landscape with orientation 6 and shown portrait; every tool
    that draws labels on it (and Ultralytics, which checks labels against ``exif_size``) uses
    the displayed frame, so sizes read for annotations must too.
    """
    try:
        return probe_image(path).size
    except (OSError, ValueError, SyntaxError):
        return None


def displayed_image_bytes(data: bytes) -> tuple[bytes, bool]:
    """The image with its EXIF orientation applied to the pixels, and whether it changed.

    Embedded image data is decoded without looking at EXIF (labelme checks ``imageHeight``
    against the decoded size), so a turned image is stored turned, as labelme itself does:
    re-encoded as JPEG at quality 95, or PNG where there is alpha. Unturned bytes stay as they
    are.
    """
    from PIL import Image as PILImage
    from PIL import ImageOps

    with PILImage.open(io.BytesIO(data)) as im:
        if _orientation(im) == 1:
            return data, False
        turned = ImageOps.exif_transpose(im)
        buf = io.BytesIO()
        if "A" in turned.mode:
            turned.save(buf, format="PNG")
        else:
            turned.convert("RGB").save(buf, format="JPEG", quality=95)
    return buf.getvalue(), True


def png_bytes(mask: np.ndarray) -> bytes:
    from PIL import Image as PILImage

    buf = io.BytesIO()
    PILImage.fromarray((np.asarray(mask) > 0).astype(np.uint8) * 255, mode="L").save(
        buf, format="PNG"
    )
    return buf.getvalue()


def decode_image_bytes(data: bytes, path: Path, rec: str) -> np.ndarray:
    """Decode image bytes (PNG/JPEG) to an array; grey or RGB(A) as stored."""
    from PIL import Image as PILImage

    try:
        with PILImage.open(io.BytesIO(data)) as im:
            return np.array(im)
    except (OSError, ValueError):
        raise LabglassError(
            "embedded image data cannot be decoded", path=path, record=rec
        ) from None


def image_source(img: Image, image_root: Path | None) -> Path | None:
    """The image file to copy: ``image_root/file_name`` if a root is given, else where the
    reader found it, else None."""
    if image_root is not None:
        return Path(image_root) / img.file_name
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
