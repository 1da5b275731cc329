"""Helpers shared by the format readers and writers (private to :mod:`labglass_is.io`)."""

from __future__ import annotations

import io
import json
import math
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import masks
from ..dataset import Image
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


def image_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from the file header, or None if it cannot be read."""
    from PIL import Image as PILImage

    try:
        with PILImage.open(path) as im:
            return int(im.size[0]), int(im.size[1])
    except (OSError, ValueError):
        return None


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
